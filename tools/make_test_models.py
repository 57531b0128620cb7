#!/usr/bin/env python3
"""Deterministic generator of small ONNX test models (and their manifests) for semseq.

    python3 tools/make_test_models.py OUT_DIR
        writes the tiny fixtures (committed under fixtures/models/):
          tiny.onnx             image [N,3,24,32] -> attributes [N,6], ends in Sigmoid
          tiny.json             every manifest key spelled out (ImageNet mean/std), transform none
          tiny_raw.onnx         the same weights without the Sigmoid (logits, outside [0,1])
          tiny_raw.json         labels + transform minmax only (mean/std/input/output default)
          tiny_raw_sigmoid.json a second manifest for tiny_raw.onnx (transform sigmoid): pass it
                                explicitly; sigmoid(tiny_raw) == tiny
          tiny_dynamic.onnx     the tiny.onnx weights, input [N,3,H,W] with symbolic H and W,
                                no manifest beside it (a size must come from somewhere: error)
          tiny_dynamic_sized.json  manifest with input_size [24,32] for tiny_dynamic.onnx
                                (pass it explicitly); its outputs then equal tiny.onnx's
          tiny_softmax.onnx     other weights, input `data`, TWO outputs: `features` [N,8]
                                (pooled) first and `logits` [N,6] second
          tiny_softmax.json     mean/std 0.5, input `data`, output `logits`, transform softmax
          tiny_descriptor.onnx  image [N,3,24,32] -> `descriptor` [N,16], L2-normalised (ReduceL2,
                                Div): a descriptor model for `--descriptor model:` (no manifest:
                                ImageNet mean/std)
          tiny_featuremap.onnx  the same net cut at its feature map `features` [N,8,10,14]: not a
                                vector per frame (an error for attributes and descriptors)

    python3 tools/make_test_models.py --resnet18 OUT.onnx [--labels LABELS.txt]
        writes a ResNet-18-shaped benchmark network (random He-initialised weights, BN folded
        into conv biases, ~45 MB, NOT committed) and OUT.json with the 102 SUN-attribute labels.

Every run writes the same bytes: weights come from numpy's legacy RandomState (whose stream is
frozen across numpy versions) with fixed seeds, and nothing time- or host-dependent goes into
the files. Opset 13, ir_version 8 (loads in onnxruntime 1.2x/1.3x and tract-onnx 0.23).
Needs: pip install onnx numpy
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 13
IR_VERSION = 8
IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]
REPO = Path(__file__).resolve().parent.parent
DEFAULT_LABELS = REPO.parent / "shared" / "data" / "places365" / "labels_sunattribute.txt"


class Graph:
    """Tiny helper around onnx.helper: initializers + nodes with generated unique names."""

    def __init__(self):
        self.nodes = []
        self.inits = []
        self.count = 0

    def name(self, base):
        self.count += 1
        return f"{base}_{self.count}"

    def const(self, base, array):
        n = self.name(base)
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(array, dtype=np.float32), n))
        return n

    def op(self, op_type, inputs, out=None, **attrs):
        out = out or self.name(op_type.lower())
        self.nodes.append(helper.make_node(op_type, inputs, [out], name=self.name("n_" + op_type), **attrs))
        return out

    def conv(self, x, w, b, stride=1, pad=0, out=None):
        k = w.shape[2]
        return self.op(
            "Conv",
            [x, self.const("w", w), self.const("b", b)],
            out=out,
            kernel_shape=[k, k],
            strides=[stride, stride],
            pads=[pad, pad, pad, pad],
        )

    def model(self, inputs, outputs, doc):
        g = helper.make_graph(self.nodes, "semseq_test", inputs, outputs, initializer=self.inits)
        m = helper.make_model(
            g,
            opset_imports=[helper.make_opsetid("", OPSET)],
            producer_name="semseq tools/make_test_models.py",
            producer_version="1",
            doc_string=doc,
        )
        m.ir_version = IR_VERSION
        onnx.checker.check_model(m)
        return m


def he(rng, shape, gain=1.0):
    """He (Kaiming normal, fan-in) initialisation for a conv/linear weight."""
    fan_in = int(np.prod(shape[1:]))
    return rng.standard_normal(shape) * (gain * np.sqrt(2.0 / fan_in))


def tiny_weights(seed):
    rng = np.random.RandomState(seed)
    return {
        "c1w": he(rng, (4, 3, 3, 3)),
        "c1b": rng.uniform(-0.1, 0.1, 4),
        "c2w": he(rng, (8, 4, 3, 3)),
        "c2b": rng.uniform(-0.1, 0.1, 8),
        # logits spread over a few units: the raw model's outputs leave [0, 1]
        "fw": rng.standard_normal((6, 8)) * 1.0,
        "fb": rng.uniform(-1.5, 1.5, 6),
    }


def tiny_model(wt, sigmoid, hw=(24, 32), input_name="image", output_name="attributes",
               features_output=None, doc=""):
    g = Graph()
    x = g.conv(input_name, wt["c1w"], wt["c1b"], pad=1)
    x = g.op("Relu", [x])
    x = g.op("MaxPool", [x], kernel_shape=[2, 2], strides=[2, 2])
    x = g.conv(x, wt["c2w"], wt["c2b"])
    x = g.op("Relu", [x])
    x = g.op("GlobalAveragePool", [x])
    feats = g.op("Flatten", [x], out=features_output, axis=1)
    y = g.op("Gemm", [feats, g.const("fw", wt["fw"]), g.const("fb", wt["fb"])],
             out=None if sigmoid else output_name, transB=1)
    if sigmoid:
        g.op("Sigmoid", [y], out=output_name)
    inp = helper.make_tensor_value_info(input_name, TensorProto.FLOAT, ["N", 3, hw[0], hw[1]])
    outs = []
    if features_output:
        outs.append(helper.make_tensor_value_info(features_output, TensorProto.FLOAT, ["N", 8]))
    outs.append(helper.make_tensor_value_info(output_name, TensorProto.FLOAT, ["N", 6]))
    return g.model([inp], outs, doc)


def descriptor_weights(seed):
    rng = np.random.RandomState(seed)
    return {
        "c1w": he(rng, (4, 3, 3, 3)),
        "c1b": rng.uniform(-0.1, 0.1, 4),
        "c2w": he(rng, (8, 4, 3, 3)),
        "c2b": rng.uniform(-0.1, 0.1, 8),
        "fw": he(rng, (16, 32)),
        "fb": np.zeros(16),
    }


def descriptor_model(wt, feature_map=False, doc=""):
    """image [N,3,24,32] -> conv 3x3 (4) -> ReLU -> maxpool 2 -> conv 3x3 (8) -> ReLU [N,8,10,14]
    -> maxpool (5,7) [N,8,2,2] -> flatten 32 -> Gemm 16 -> L2-normalised `descriptor` [N,16]
    (ReduceL2 + Div). With feature_map, the output is the [N,8,10,14] map itself (not a vector)."""
    g = Graph()
    x = g.conv("image", wt["c1w"], wt["c1b"], pad=1)
    x = g.op("Relu", [x])
    x = g.op("MaxPool", [x], kernel_shape=[2, 2], strides=[2, 2])
    x = g.conv(x, wt["c2w"], wt["c2b"])
    inp = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, 24, 32])
    if feature_map:
        g.op("Relu", [x], out="features")
        out = helper.make_tensor_value_info("features", TensorProto.FLOAT, ["N", 8, 10, 14])
        return g.model([inp], [out], doc)
    x = g.op("Relu", [x])
    x = g.op("MaxPool", [x], kernel_shape=[5, 7], strides=[5, 7])
    x = g.op("Flatten", [x], axis=1)
    y = g.op("Gemm", [x, g.const("fw", wt["fw"]), g.const("fb", wt["fb"])], transB=1)
    norm = g.op("ReduceL2", [y], axes=[1], keepdims=1)
    g.op("Div", [y, norm], out="descriptor")
    out = helper.make_tensor_value_info("descriptor", TensorProto.FLOAT, ["N", 16])
    return g.model([inp], [out], doc)


TINY_LABELS = ["sky", "road", "trees", "buildings", "water", "indoor lighting"]


def save(model, path):
    data = model.SerializeToString()
    Path(path).write_bytes(data)
    return len(data)


def save_json(obj, path):
    Path(path).write_text(json.dumps(obj, indent=2) + "\n")


def write_tiny(out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a = tiny_weights(1)
    b = tiny_weights(2)
    sizes = {}
    sizes["tiny.onnx"] = save(tiny_model(a, True, doc="tiny test net, sigmoid outputs"), out / "tiny.onnx")
    save_json({
        "mean": IMAGENET_MEAN,
        "std": IMAGENET_STD,
        "input": "image",
        "output": "attributes",
        "labels": TINY_LABELS,
        "transform": "none",
    }, out / "tiny.json")

    sizes["tiny_raw.onnx"] = save(tiny_model(a, False, doc="tiny.onnx without the Sigmoid"), out / "tiny_raw.onnx")
    save_json({"labels": TINY_LABELS, "transform": "minmax"}, out / "tiny_raw.json")
    save_json({"labels": TINY_LABELS, "transform": "sigmoid"}, out / "tiny_raw_sigmoid.json")

    sizes["tiny_dynamic.onnx"] = save(
        tiny_model(a, True, hw=("H", "W"), doc="tiny.onnx with symbolic H and W"), out / "tiny_dynamic.onnx")
    save_json({"input_size": [24, 32], "labels": TINY_LABELS, "transform": "none"},
              out / "tiny_dynamic_sized.json")

    sizes["tiny_softmax.onnx"] = save(
        tiny_model(b, False, input_name="data", output_name="logits", features_output="features",
                   doc="tiny net with raw logits (second output) and pooled features (first output)"),
        out / "tiny_softmax.onnx")
    save_json({
        "mean": [0.5, 0.5, 0.5],
        "std": [0.5, 0.5, 0.5],
        "input": "data",
        "output": "logits",
        "labels": TINY_LABELS,
        "transform": "softmax",
    }, out / "tiny_softmax.json")
    d = descriptor_weights(3)
    sizes["tiny_descriptor.onnx"] = save(
        descriptor_model(d, doc="tiny descriptor net: 16 values per frame, L2-normalised"),
        out / "tiny_descriptor.onnx")
    sizes["tiny_featuremap.onnx"] = save(
        descriptor_model(d, feature_map=True, doc="tiny_descriptor.onnx cut at its feature map [N,8,10,14]"),
        out / "tiny_featuremap.onnx")
    for k, v in sizes.items():
        assert v < 20_000, (k, v)
        print(f"{out / k}: {v} bytes")


def resnet18_model(num_out=102, hw=(224, 224), seed=18):
    """ResNet-18 shape (torchvision layout): conv1 7x7/2 + BN(folded) + ReLU, maxpool 3x3/2 pad 1,
    4 stages x 2 BasicBlocks (64,128,256,512; stride 2 at the first block of stages 2-4 with a
    1x1/2 downsample conv), GlobalAveragePool, Gemm 512->num_out, Sigmoid."""
    rng = np.random.RandomState(seed)
    g = Graph()

    def bias(c):
        return rng.uniform(-0.05, 0.05, c)

    x = g.conv("image", he(rng, (64, 3, 7, 7)), bias(64), stride=2, pad=3)
    x = g.op("Relu", [x])
    x = g.op("MaxPool", [x], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
    cin = 64
    for stage, cout in enumerate([64, 128, 256, 512]):
        for blk in range(2):
            stride = 2 if (stage > 0 and blk == 0) else 1
            y = g.conv(x, he(rng, (cout, cin, 3, 3)), bias(cout), stride=stride, pad=1)
            y = g.op("Relu", [y])
            # the second conv of the residual branch is damped (like a small BN gamma) so that the
            # sum identity + branch keeps roughly the same scale through the 8 blocks
            y = g.conv(y, he(rng, (cout, cout, 3, 3), gain=0.5), bias(cout), pad=1)
            if stride != 1 or cin != cout:
                sc = g.conv(x, he(rng, (cout, cin, 1, 1), gain=0.7), bias(cout), stride=stride)
            else:
                sc = x
            x = g.op("Relu", [g.op("Add", [y, sc])])
            cin = cout
    x = g.op("GlobalAveragePool", [x])
    f = g.op("Flatten", [x], axis=1)
    # pooled ReLU features are positive with mean ~1: centre the logits with the bias
    fw = rng.standard_normal((num_out, 512)) * (1.0 / np.sqrt(512))
    y = g.op("Gemm", [f, g.const("fw", fw), g.const("fb", rng.uniform(-0.5, 0.5, num_out))], transB=1)
    g.op("Sigmoid", [y], out="attributes")
    inp = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, hw[0], hw[1]])
    outp = helper.make_tensor_value_info("attributes", TensorProto.FLOAT, ["N", num_out])
    return g.model([inp], [outp], "ResNet-18-shaped benchmark net, random weights")


def read_labels(path):
    labels = [ln.strip() for ln in Path(path).read_text().splitlines() if ln.strip()]
    return labels


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="OUT_DIR for the tiny models, or OUT.onnx with --resnet18")
    ap.add_argument("--resnet18", action="store_true", help="write the ResNet-18 benchmark model to OUT")
    ap.add_argument("--labels", default=str(DEFAULT_LABELS), help="labels_sunattribute.txt (102 lines)")
    a = ap.parse_args()
    if not a.resnet18:
        write_tiny(a.out)
        return 0
    labels = read_labels(a.labels)
    if len(labels) != 102:
        print(f"error: {a.labels}: expected 102 labels, found {len(labels)}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n = save(resnet18_model(len(labels)), out)
    save_json({
        "mean": IMAGENET_MEAN,
        "std": IMAGENET_STD,
        "input": "image",
        "output": "attributes",
        "labels": labels,
        "transform": "none",
    }, out.with_suffix(".json"))
    print(f"{out}: {n} bytes; {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
