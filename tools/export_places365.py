#!/usr/bin/env python3
"""Export the places365 WideResNet-18 scene-attribute model (the 102 SUN attributes) to ONNX.

    python3 tools/export_places365.py \\
        --checkpoint wideresnet18_places365.pth.tar \\
        --attributes W_sceneattribute_wideresnet18.npy \\
        --labels ../shared/data/places365/labels_sunattribute.txt \\
        -o places365_attributes.onnx            # also writes places365_attributes.json

Inputs are the public files of the CSAILVision/places365 project (downloads from
http://places2.csail.mit.edu/models_places365/; labels_sunattribute.txt is in the repo and in
../shared/data/places365). The output ONNX maps image [N,3,224,224] (ImageNet-normalised RGB)
to attributes [N,102] = W_attribute @ f, f the 512-D pooled layer4 features, exactly what
run_placesCNN_unified.py computes (`responses_attribute = W_attribute.dot(features_blobs[1])`).
The manifest says `transform: minmax` (the paper normalises the responses to [0, 1] per frame).

torch is needed ONLY to read the .pth.tar (torch.load, map_location cpu). Everything else is
numpy + onnx.helper, so the graph builder (build_attribute_model) is tested without torch by
tools/test_export_places365.py. A state_dict saved as .npz (same key names) is also accepted.

Architecture, as verified in the places365 sources (CSAILVision/places365):
  * wideresnet.py, ResNet(BasicBlock, [2, 2, 2, 2]) via resnet18(num_classes=365):
    - conv1: Conv2d(3, 64, kernel 7, stride 2, padding 3, bias=False) -> bn1 -> relu
    - NO max-pool: `self.maxpool` is commented out in __init__ ("previous stride is 2") and
      `x = self.maxpool(x)` is commented out in forward. (This is the "wide" difference from
      torchvision's resnet18: the feature maps are twice as large.)
    - layer1: 2 BasicBlocks, 64 ch, stride 1, no downsample (inplanes == planes)
      layer2/3/4: 2 BasicBlocks, 128/256/512 ch; the first block has stride 2 in its conv1
      and a downsample = Conv2d(1x1, stride 2, bias=False) + BatchNorm2d
    - BasicBlock: conv3x3(stride, pad 1, no bias) -> bn1 -> relu -> conv3x3(pad 1) -> bn2,
      + (downsample(x) or x), -> relu
    - BatchNorm2d with default eps = 1e-5 (inference: running_mean / running_var)
    - spatial sizes at 224x224: 112 (conv1) -> 112 (layer1) -> 56 -> 28 -> 14 (layer4);
      run_placesCNN_unified.py: "this model has a last conv feature map as 14x14"
    - avgpool: nn.AvgPool2d(14) in wideresnet.py; run_placesCNN_unified.py replaces it with
      AvgPool2d(kernel_size=14, stride=1, padding=0). On the 14x14 layer4 map of a 224x224
      input both give 1x1, i.e. the global mean: this graph uses GlobalAveragePool, so the
      input must be 224x224 (fixed in the exported graph) to match the project.
    - fc: Linear(512, 365) (the scene categories) is not used for the attributes.
  * run_placesCNN_unified.py: forward hooks on 'layer4' and 'avgpool'; features_blobs[1] is the
    avgpool output squeezed to 512; `W_attribute = np.load('W_sceneattribute_wideresnet18.npy')`
    (102 x 512); responses = W_attribute.dot(features). Its preprocessing is
    trn.Resize((224,224)), ToTensor, Normalize(ImageNet mean/std) -- the manifest's defaults.
    The checkpoint is a dict whose 'state_dict' keys carry a DataParallel 'module.' prefix,
    which it strips (`str.replace(k, 'module.', '')`).
BN is folded into the convolutions (w' = w * g / sqrt(v + eps), b' = beta - m * g / sqrt(v + eps),
computed in float64), so the graph has only Conv, Relu, Add, GlobalAveragePool, Flatten, Gemm.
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
BN_EPS = 1e-5
NUM_ATTRIBUTES = 102
FEATURE_DIM = 512
IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]
STAGES = [(1, 64, 1), (2, 128, 2), (3, 256, 2), (4, 512, 2)]  # (layer index, planes, stride)
BN_PARTS = ("weight", "bias", "running_mean", "running_var")


class ExportError(Exception):
    pass


def expected_shapes(num_classes=365):
    """Key -> shape of the state_dict of places365 wideresnet.resnet18 (without 'module.')."""
    s = {"conv1.weight": (64, 3, 7, 7)}
    for p in BN_PARTS:
        s[f"bn1.{p}"] = (64,)
    cin = 64
    for li, planes, stride in STAGES:
        for b in range(2):
            pre = f"layer{li}.{b}"
            s[f"{pre}.conv1.weight"] = (planes, cin, 3, 3)
            s[f"{pre}.conv2.weight"] = (planes, planes, 3, 3)
            for p in BN_PARTS:
                s[f"{pre}.bn1.{p}"] = (planes,)
                s[f"{pre}.bn2.{p}"] = (planes,)
            if b == 0 and (stride != 1 or cin != planes):
                s[f"{pre}.downsample.0.weight"] = (planes, cin, 1, 1)
                for p in BN_PARTS:
                    s[f"{pre}.downsample.1.{p}"] = (planes,)
            cin = planes
    s["fc.weight"] = (num_classes, FEATURE_DIM)
    s["fc.bias"] = (num_classes,)
    return s


def normalise_state_dict(raw):
    """Strip 'module.' prefixes, drop num_batches_tracked, convert to float64 numpy, and check
    the keys and shapes against the architecture (fc.* may be absent or of any class count)."""
    sd = {}
    for k, v in raw.items():
        k = k[len("module."):] if k.startswith("module.") else k
        if k.endswith("num_batches_tracked"):
            continue
        sd[k] = np.asarray(v, dtype=np.float64)
    want = expected_shapes()
    missing = sorted(k for k in want if k not in sd and not k.startswith("fc."))
    unknown = sorted(k for k in sd if k not in want)
    if missing or unknown:
        raise ExportError(f"state_dict is not places365 wideresnet18: missing {missing[:8]}"
                          f"{'...' if len(missing) > 8 else ''}, unexpected {unknown[:8]}")
    for k, shape in want.items():
        if k.startswith("fc."):
            continue
        if tuple(sd[k].shape) != shape:
            raise ExportError(f"{k}: shape {tuple(sd[k].shape)}, expected {shape}")
    return sd


def fold_bn(w, sd, bn):
    scale = sd[f"{bn}.weight"] / np.sqrt(sd[f"{bn}.running_var"] + BN_EPS)
    w2 = w * scale[:, None, None, None]
    b2 = sd[f"{bn}.bias"] - sd[f"{bn}.running_mean"] * scale
    return w2, b2


def build_attribute_model(state_dict, w_attribute, input_hw=(224, 224)):
    """numpy state_dict (already normalised or raw) + W [102, 512] -> onnx.ModelProto.

    input_hw other than 224x224 is for tests only: the graph pools globally, which equals the
    project's AvgPool2d(14) only when layer4 is 14x14, i.e. for a 224x224 input."""
    sd = normalise_state_dict(state_dict)
    w_attr = np.asarray(w_attribute, dtype=np.float64)
    if w_attr.ndim != 2 or w_attr.shape[1] != FEATURE_DIM:
        raise ExportError(f"attribute matrix has shape {w_attr.shape}, expected [D, 512] (102 x 512)")
    nodes, inits = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.ascontiguousarray(arr, dtype=np.float32), name))
        return name

    def node(op, ins, out, **attrs):
        nodes.append(helper.make_node(op, ins, [out], name=out, **attrs))
        return out

    def conv_bn(x, conv, bn, stride, pad, out):
        w, b = fold_bn(sd[f"{conv}.weight"], sd, bn)
        k = w.shape[2]
        return node("Conv", [x, const(f"{conv}.weight_folded", w), const(f"{conv}.bias_folded", b)], out,
                    kernel_shape=[k, k], strides=[stride, stride], pads=[pad, pad, pad, pad])

    x = conv_bn("image", "conv1", "bn1", 2, 3, "conv1")
    x = node("Relu", [x], "relu1")
    # no max-pool here: wideresnet.py comments it out
    cin = 64
    for li, planes, stride in STAGES:
        for b in range(2):
            pre = f"layer{li}.{b}"
            s = stride if b == 0 else 1
            y = conv_bn(x, f"{pre}.conv1", f"{pre}.bn1", s, 1, f"{pre}.conv1")
            y = node("Relu", [y], f"{pre}.relu1")
            y = conv_bn(y, f"{pre}.conv2", f"{pre}.bn2", 1, 1, f"{pre}.conv2")
            if f"{pre}.downsample.0.weight" in sd:
                r = conv_bn(x, f"{pre}.downsample.0", f"{pre}.downsample.1", s, 0, f"{pre}.downsample")
            else:
                r = x
            y = node("Add", [y, r], f"{pre}.add")
            x = node("Relu", [y], f"{pre}.out")
            cin = planes
    x = node("GlobalAveragePool", [x], "avgpool")  # == AvgPool2d(14) on the 14x14 map at 224
    f = node("Flatten", [x], "features", axis=1)
    # attributes = features @ W^T  (W_attribute.dot(features) per frame); zero C for op support
    d = w_attr.shape[0]
    node("Gemm", [f, const("W_sceneattribute", w_attr), const("attr_zero_bias", np.zeros(d))],
         "attributes", transB=1)
    h, w = input_hw
    g = helper.make_graph(
        nodes, "places365_wideresnet18_attributes",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, h, w])],
        [helper.make_tensor_value_info("attributes", TensorProto.FLOAT, ["N", d])],
        initializer=inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", OPSET)],
                          producer_name="semseq tools/export_places365.py", producer_version="1",
                          doc_string="places365 wideresnet18 -> 102 SUN scene attributes "
                                     "(W_sceneattribute_wideresnet18 @ avgpool features)")
    m.ir_version = IR_VERSION
    onnx.checker.check_model(m)
    return m


def make_manifest(labels):
    if len(labels) != NUM_ATTRIBUTES:
        raise ExportError(f"expected {NUM_ATTRIBUTES} labels, got {len(labels)}")
    return {
        "mean": IMAGENET_MEAN,
        "std": IMAGENET_STD,
        "input": "image",
        "output": "attributes",
        "labels": list(labels),
        "transform": "minmax",
    }


def read_labels(path):
    return [ln.strip() for ln in Path(path).read_text().splitlines() if ln.strip()]


def load_state_dict(path, trust=False):
    """A .npz of arrays (torch-free), or a torch checkpoint (needs torch, CPU is enough)."""
    p = Path(path)
    if p.suffix == ".npz":
        with np.load(p) as z:
            return {k: z[k] for k in z.files}
    try:
        import torch
    except ImportError:
        raise ExportError("reading a .pth.tar needs torch (pip install torch --index-url "
                          "https://download.pytorch.org/whl/cpu); or give a .npz state_dict")
    try:
        ckpt = torch.load(str(p), map_location="cpu", weights_only=not trust)
    except TypeError:  # torch < 1.13 has no weights_only
        ckpt = torch.load(str(p), map_location="cpu")
    except Exception as e:
        raise ExportError(f"{p}: torch.load(weights_only=True) failed ({e}); if you trust the "
                          "file, rerun with --trust-checkpoint")
    sd = ckpt["state_dict"] if isinstance(ckpt, dict) and "state_dict" in ckpt else ckpt
    return {k: v.detach().cpu().numpy() for k, v in sd.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="wideresnet18_places365.pth.tar (or a .npz)")
    ap.add_argument("--attributes", required=True, help="W_sceneattribute_wideresnet18.npy (102 x 512)")
    ap.add_argument("--labels", required=True, help="labels_sunattribute.txt (102 lines)")
    ap.add_argument("-o", "--out", required=True, help="OUT.onnx (OUT.json is written beside it)")
    ap.add_argument("--trust-checkpoint", action="store_true",
                    help="torch.load with weights_only=False (runs pickled code: trusted files only)")
    a = ap.parse_args()
    try:
        labels = read_labels(a.labels)
        manifest = make_manifest(labels)
        w_attr = np.load(a.attributes)
        if w_attr.shape != (NUM_ATTRIBUTES, FEATURE_DIM):
            raise ExportError(f"{a.attributes}: shape {w_attr.shape}, expected (102, 512)")
        model = build_attribute_model(load_state_dict(a.checkpoint, a.trust_checkpoint), w_attr)
    except (ExportError, OSError, KeyError) as e:
        print(f"export_places365: error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(model.SerializeToString())
    out.with_suffix(".json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"export_places365: wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
