#!/usr/bin/env python3
"""Tests of tools/export_places365.py without torch and without the real weights.

    python3 tools/test_export_places365.py      # exit status 0 iff all pass; last line "N passed, M failed"

A random state_dict with the key names and shapes of places365's wideresnet18 checkpoint
(written out here independently of the exporter, with the DataParallel 'module.' prefix and
num_batches_tracked entries of newer PyTorch) and a random 102 x 512 attribute matrix go
through the graph builder; onnxruntime runs the ONNX; an independent float64 numpy forward pass
(im2col convolutions, unfolded BatchNorm, no max-pool, 14x14 average pool) must agree to 1e-4
relative. Also: the CLI end to end (.npz state_dict), the manifest, and the error paths.
Needs: pip install onnx onnxruntime numpy
"""
import json
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

TOOLS = Path(__file__).resolve().parent
sys.dont_write_bytecode = True  # no __pycache__ in tools/
sys.path.insert(0, str(TOOLS))
import export_places365 as ex  # noqa: E402
import onnx_oracle as oo  # noqa: E402

LABELS = TOOLS.parent.parent / "shared" / "data" / "places365" / "labels_sunattribute.txt"
EPS = 1e-5


# ---------------------------------------------------------------- random checkpoint

def random_checkpoint(seed=0):
    """{'module.<key>': array} like wideresnet18_places365.pth.tar's 'state_dict'."""
    rng = np.random.RandomState(seed)
    sd = {}

    def conv(name, o, i, k, gain=1.0):
        sd[name + ".weight"] = rng.standard_normal((o, i, k, k)) * gain * np.sqrt(2.0 / (i * k * k))

    def bn(name, c, gamma=1.0):
        sd[name + ".weight"] = rng.uniform(0.5, 1.5, c) * gamma
        sd[name + ".bias"] = rng.uniform(-0.2, 0.2, c)
        sd[name + ".running_mean"] = rng.standard_normal(c) * 0.2
        sd[name + ".running_var"] = rng.uniform(0.5, 2.0, c)
        sd[name + ".num_batches_tracked"] = np.array(1000, dtype=np.int64)

    conv("conv1", 64, 3, 7)
    bn("bn1", 64)
    inplanes = 64
    for layer, planes in zip((1, 2, 3, 4), (64, 128, 256, 512)):
        for block in (0, 1):
            p = f"layer{layer}.{block}"
            conv(p + ".conv1", planes, inplanes if block == 0 else planes, 3)
            bn(p + ".bn1", planes)
            conv(p + ".conv2", planes, planes, 3)
            bn(p + ".bn2", planes, gamma=0.5)
            if block == 0 and layer > 1:
                conv(p + ".downsample.0", planes, inplanes, 1)
                bn(p + ".downsample.1", planes)
        inplanes = planes
    sd["fc.weight"] = rng.standard_normal((365, 512)) * 0.05
    sd["fc.bias"] = rng.standard_normal(365) * 0.05
    sd = {"module." + k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in sd.items()}
    w_attr = (rng.standard_normal((102, 512)) * 0.05).astype(np.float32)
    return sd, w_attr


# ---------------------------------------------------------------- independent numpy forward

def conv2d(x, w, stride, pad):
    """x [N,C,H,W], w [O,C,k,k] -> [N,O,Ho,Wo] by im2col + matmul (float64)."""
    n, c, h, wd = x.shape
    o, _, kh, kw = w.shape
    xp = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    ho = (h + 2 * pad - kh) // stride + 1
    wo = (wd + 2 * pad - kw) // stride + 1
    cols = np.empty((n, c, kh, kw, ho, wo))
    for i in range(kh):
        for j in range(kw):
            cols[:, :, i, j] = xp[:, :, i:i + stride * (ho - 1) + 1:stride, j:j + stride * (wo - 1) + 1:stride]
    out = w.reshape(o, -1) @ cols.reshape(n, c * kh * kw, ho * wo)
    return out.reshape(n, o, ho, wo)


def batchnorm(x, sd, name):
    g, b = sd[name + ".weight"], sd[name + ".bias"]
    m, v = sd[name + ".running_mean"], sd[name + ".running_var"]
    s = (g / np.sqrt(v + EPS))[None, :, None, None]
    return (x - m[None, :, None, None]) * s + b[None, :, None, None]


def relu(x):
    return np.maximum(x, 0.0)


def numpy_forward(raw_sd, w_attr, x, pool=None):
    """places365 wideresnet18 up to avgpool, then W_attribute @ features.
    pool=None: AvgPool2d(14, stride 1) as in run_placesCNN_unified.py (needs a 14x14 map, i.e.
    224 input); pool='global': mean over the whole map (for small test inputs)."""
    sd = {k.replace("module.", ""): np.asarray(v, np.float64) for k, v in raw_sd.items()}
    x = np.asarray(x, np.float64)
    x = relu(batchnorm(conv2d(x, sd["conv1.weight"], 2, 3), sd, "bn1"))
    for layer in (1, 2, 3, 4):
        for block in (0, 1):
            p = f"layer{layer}.{block}"
            stride = 2 if (layer > 1 and block == 0) else 1
            y = relu(batchnorm(conv2d(x, sd[p + ".conv1.weight"], stride, 1), sd, p + ".bn1"))
            y = batchnorm(conv2d(y, sd[p + ".conv2.weight"], 1, 1), sd, p + ".bn2")
            if p + ".downsample.0.weight" in sd:
                r = batchnorm(conv2d(x, sd[p + ".downsample.0.weight"], stride, 0), sd, p + ".downsample.1")
            else:
                r = x
            x = relu(y + r)
    n, c, h, w = x.shape
    if pool is None:
        assert (h, w) == (14, 14), (h, w)
        # AvgPool2d(kernel 14, stride 1, pad 0) on 14x14 -> 1x1
        feats = x[:, :, 0:14, 0:14].sum(axis=(2, 3)) / 196.0
    else:
        feats = x.mean(axis=(2, 3))
    return np.stack([np.asarray(w_attr, np.float64).dot(f) for f in feats]), x.shape


def run_onnx(model, x):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    s = ort.InferenceSession(model.SerializeToString(), sess_options=so, providers=["CPUExecutionProvider"])
    return s.run(["attributes"], {"image": x.astype(np.float32)})[0]


def close(a, b, rtol=1e-4):
    """max |a-b| <= rtol * max |b| (relative to the output's scale)."""
    err = float(np.max(np.abs(a - b)))
    scale = float(np.max(np.abs(b)))
    return err <= rtol * scale, err, scale


# ---------------------------------------------------------------- tests

SD, W = random_checkpoint()


def test_keys_match_exporter_spec():
    ours = {k.replace("module.", "") for k in SD if not k.endswith("num_batches_tracked")}
    assert ours == set(ex.expected_shapes()), sorted(ours ^ set(ex.expected_shapes()))
    # conv1+bn1: 5, 8 blocks x (2 convs + 2 BNs x 4): 80, 3 downsamples x 5: 15, fc: 2
    assert len(ours) == 102, len(ours)


def test_224_batch1_matches_numpy():
    rng = np.random.RandomState(1)
    x = rng.standard_normal((1, 3, 224, 224)).astype(np.float32)
    m = ex.build_attribute_model(SD, W)
    got = run_onnx(m, x)
    want, fshape = numpy_forward(SD, W, x)
    assert fshape == (1, 512, 14, 14), fshape  # the "14x14 last conv feature map"
    assert got.shape == (1, 102), got.shape
    ok, err, scale = close(got, want)
    print(f"    224x224: max |onnx - numpy| = {err:.3g}, max |numpy| = {scale:.3g}")
    assert ok, (err, scale)
    assert np.std(want) > 1e-3 * scale  # not a degenerate constant output


def test_small_batch2_global_pool():
    rng = np.random.RandomState(2)
    x = rng.standard_normal((2, 3, 64, 96)).astype(np.float32)
    m = ex.build_attribute_model(SD, W, input_hw=(64, 96))
    got = run_onnx(m, x)
    want, fshape = numpy_forward(SD, W, x, pool="global")
    assert fshape == (2, 512, 4, 6), fshape
    ok, err, scale = close(got, want)
    assert ok, (err, scale)
    assert np.max(np.abs(want[0] - want[1])) > 1e-3 * scale  # frames are distinguished


def test_graph_properties():
    m = ex.build_attribute_model(SD, W)
    assert m.ir_version == 8
    assert [(o.domain, o.version) for o in m.opset_import] == [("", 13)]
    ops = {n.op_type for n in m.graph.node}
    assert ops <= {"Conv", "Relu", "Add", "GlobalAveragePool", "Flatten", "Gemm"}, ops
    assert "MaxPool" not in ops
    assert sum(n.op_type == "Conv" for n in m.graph.node) == 20  # 1 + 8 blocks x 2 + 3 downsample
    dims = [d.dim_value or d.dim_param for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == ["N", 3, 224, 224], dims
    assert m.graph.output[0].name == "attributes"
    onnx.checker.check_model(m)


def test_rejects_bad_inputs():
    bad = dict(SD)
    del bad["module.layer3.0.downsample.0.weight"]
    expect_error(lambda: ex.build_attribute_model(bad, W), "missing")
    bad = dict(SD)
    bad["module.layer2.1.conv2.weight"] = np.zeros((128, 128, 1, 1), np.float32)
    expect_error(lambda: ex.build_attribute_model(bad, W), "shape")
    bad = dict(SD)
    bad["module.layer5.0.conv1.weight"] = np.zeros((1,), np.float32)
    expect_error(lambda: ex.build_attribute_model(bad, W), "unexpected")
    expect_error(lambda: ex.build_attribute_model(SD, W[:, :256]), "512")
    expect_error(lambda: ex.make_manifest(["a"] * 101), "102")


def test_no_prefix_and_without_fc():
    sd = {k.replace("module.", ""): v for k, v in SD.items() if ".fc." not in k and not k.startswith("module.fc")}
    m1 = ex.build_attribute_model(sd, W)
    m2 = ex.build_attribute_model(SD, W)
    assert m1.SerializeToString() == m2.SerializeToString()


def test_manifest():
    labels = ex.read_labels(LABELS)
    man = ex.make_manifest(labels)
    assert len(man["labels"]) == 102 and man["labels"][0] == "boating", man["labels"][:2]
    assert man["transform"] == "minmax"
    assert man["mean"] == [0.485, 0.456, 0.406] and man["std"] == [0.229, 0.224, 0.225]
    parsed = oo.parse_manifest(json.loads(json.dumps(man)))  # the oracle's strict parser accepts it
    assert parsed["transform"] == "minmax"


def test_cli_end_to_end_npz():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        np.savez(d / "sd.npz", **SD)
        np.save(d / "W.npy", W)
        out = d / "out" / "places365_attributes.onnx"
        r = subprocess.run([sys.executable, str(TOOLS / "export_places365.py"), "--checkpoint", str(d / "sd.npz"),
                            "--attributes", str(d / "W.npy"), "--labels", str(LABELS), "-o", str(out)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        man = json.loads(out.with_suffix(".json").read_text())
        assert len(man["labels"]) == 102 and man["transform"] == "minmax"
        m = onnx.load(str(out))
        x = np.random.RandomState(3).standard_normal((1, 3, 224, 224)).astype(np.float32)
        assert np.array_equal(run_onnx(m, x), run_onnx(ex.build_attribute_model(SD, W), x))
        # a wrong attribute matrix is refused with a message, exit status 2
        np.save(d / "W_bad.npy", W[:100])
        r = subprocess.run([sys.executable, str(TOOLS / "export_places365.py"), "--checkpoint", str(d / "sd.npz"),
                            "--attributes", str(d / "W_bad.npy"), "--labels", str(LABELS), "-o", str(out)],
                           capture_output=True, text=True)
        assert r.returncode == 2 and "102" in r.stderr, (r.returncode, r.stderr)


def expect_error(fn, text):
    try:
        fn()
    except ex.ExportError as e:
        assert text in str(e), (text, str(e))
        return
    raise AssertionError(f"expected ExportError mentioning {text!r}")


def main():
    tests = [(k, v) for k, v in globals().items() if k.startswith("test_") and callable(v)]
    passed = failed = 0
    for name, fn in tests:
        t0 = time.perf_counter()
        try:
            fn()
            passed += 1
            print(f"ok   {name} ({time.perf_counter() - t0:.1f}s)")
        except Exception:
            failed += 1
            print(f"FAIL {name}")
            traceback.print_exc()
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
