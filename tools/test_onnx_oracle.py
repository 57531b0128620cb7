#!/usr/bin/env python3
"""Self-tests of tools/onnx_oracle.py and tools/make_test_models.py on the committed fixtures.

    python3 tools/test_onnx_oracle.py     # exit status 0 iff all pass; last line "N passed, M failed"

Checks: the generator reproduces fixtures/models byte for byte; the manifest parser's strictness;
the transform formulas (incl. the minmax all-equal rule); identities between the tiny models
(tiny == sigmoid(tiny_raw) == tiny_dynamic at 24x32); preprocessing (resize only when needed,
greyscale -> RGB, mean/std); the CLI's JSON and its error exit status.
Needs: pip install onnx onnxruntime numpy pillow
"""
import json
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
from PIL import Image

TOOLS = Path(__file__).resolve().parent
REPO = TOOLS.parent
MODELS = REPO / "fixtures" / "models"
sys.dont_write_bytecode = True  # no __pycache__ in tools/
sys.path.insert(0, str(TOOLS))
import onnx_oracle as oo  # noqa: E402


def write_frames(d):
    rng = np.random.RandomState(5)
    d.mkdir(parents=True, exist_ok=True)
    for i in range(3):
        Image.fromarray(rng.randint(0, 256, (24, 32, 3)).astype(np.uint8)).save(d / f"a{i:02d}.png")
    Image.fromarray(rng.randint(0, 256, (48, 64, 3)).astype(np.uint8)).save(d / "b00.jpg", quality=92)
    Image.fromarray(rng.randint(0, 256, (24, 32)).astype(np.uint8), "L").save(d / "b01.PNG")
    (d / "readme.txt").write_text("not an image")
    return ["a00.png", "a01.png", "a02.png", "b00.jpg", "b01.PNG"]


def values(res):
    return np.array([f["values"] for f in res["frames"]])


def expect(fn, exc, text):
    try:
        fn()
    except exc as e:
        assert text in str(e), (text, str(e))
        return
    raise AssertionError(f"expected {exc.__name__} mentioning {text!r}")


TMP = Path(tempfile.mkdtemp(prefix="semseq_oracle_test_"))
FILES = write_frames(TMP / "frames")


def test_generator_reproduces_fixtures():
    out = TMP / "regen"
    subprocess.run([sys.executable, str(TOOLS / "make_test_models.py"), str(out)], check=True, capture_output=True)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(p.name for p in MODELS.iterdir() if p.suffix in (".onnx", ".json")), names
    for n in names:
        assert (out / n).read_bytes() == (MODELS / n).read_bytes(), f"{n} differs from fixtures/models"
        if n.endswith(".onnx"):
            assert (out / n).stat().st_size < 20_000


def test_manifest_strict():
    expect(lambda: oo.parse_manifest({"labels": [], "colour": 1}), oo.OracleError, "unknown key")
    expect(lambda: oo.parse_manifest({"mean": [0.5, 0.5]}), oo.OracleError, "mean")
    expect(lambda: oo.parse_manifest({"std": [0.5, 0, 0.5]}), oo.OracleError, "std")
    expect(lambda: oo.parse_manifest({"input_size": [24]}), oo.OracleError, "input_size")
    expect(lambda: oo.parse_manifest({"input_size": [24.0, 32]}), oo.OracleError, "input_size")
    expect(lambda: oo.parse_manifest({"transform": "tanh"}), oo.OracleError, "transform")
    expect(lambda: oo.parse_manifest({"labels": ["a", 3]}), oo.OracleError, "labels")
    m = oo.parse_manifest({})
    assert m["mean"] == [0.485, 0.456, 0.406] and m["std"] == [0.229, 0.224, 0.225] and m["transform"] == "none"
    for p in MODELS.glob("*.json"):
        oo.parse_manifest(json.loads(p.read_text()), str(p))


def test_transforms():
    x = np.array([[1.0, 2.0, 4.0], [3.0, 3.0, 3.0], [-1.0, 0.0, 1.0]], np.float32)
    mm = oo.apply_transform(x, "minmax")
    assert np.allclose(mm[0], [0.0, 1 / 3, 1.0]) and np.all(mm[1] == 0.5) and np.allclose(mm[2], [0, 0.5, 1])
    sg = oo.apply_transform(x, "sigmoid")
    assert np.allclose(sg[2], [1 / (1 + np.e), 0.5, 1 / (1 + np.exp(-1))])
    sm = oo.apply_transform(x, "softmax")
    assert np.allclose(sm.sum(1), 1) and np.allclose(sm[1], 1 / 3)
    assert np.allclose(sm[0], np.exp([1, 2, 4]) / np.exp([1, 2, 4]).sum())
    big = oo.apply_transform(np.array([[1000.0, 0.0]], np.float32), "softmax")  # no overflow
    assert np.allclose(big, [[1.0, 0.0]])
    assert np.array_equal(oo.apply_transform(x, "none"), x.astype(np.float64))
    expect(lambda: oo.apply_transform(np.array([[np.nan, 1.0]]), "none"), oo.OracleError, "NaN")


def test_model_identities():
    d = TMP / "frames"
    tiny = oo.run(MODELS / "tiny.onnx", d)
    assert [f["file"] for f in tiny["frames"]] == FILES and tiny["input_size"] == [24, 32]
    raw = oo.run(MODELS / "tiny_raw.onnx", d)  # its manifest: minmax
    raw_sig = oo.run(MODELS / "tiny_raw.onnx", d, manifest_path=MODELS / "tiny_raw_sigmoid.json")
    dyn = oo.run(MODELS / "tiny_dynamic.onnx", d, manifest_path=MODELS / "tiny_dynamic_sized.json")
    assert np.allclose(values(tiny), values(raw_sig), atol=1e-6)
    assert np.array_equal(values(tiny), values(dyn))
    v = values(raw)
    assert np.allclose(v.min(1), 0) and np.allclose(v.max(1), 1)
    none = oo.run(MODELS / "tiny_raw.onnx", d, manifest_path=_manifest({"transform": "none"}))
    assert values(none).min() < 0 and values(none).max() > 1  # raw outputs leave [0, 1]
    sm = oo.run(MODELS / "tiny_softmax.onnx", d)
    assert np.allclose(values(sm).sum(1), 1)
    b1 = oo.run(MODELS / "tiny.onnx", d, batch_size=1)
    assert np.allclose(values(b1), values(tiny), atol=1e-6)  # batching does not change results


def _manifest(obj):
    p = TMP / f"m{abs(hash(json.dumps(obj, sort_keys=True)))}.json"
    p.write_text(json.dumps(obj))
    return p


def test_model_io_errors():
    d = TMP / "frames"
    expect(lambda: oo.run(MODELS / "tiny_dynamic.onnx", d), oo.OracleError, "dynamic H x W")
    expect(lambda: oo.run(MODELS / "tiny.onnx", d, manifest_path=_manifest({"input_size": [48, 64]})),
           oo.OracleError, "disagrees")
    expect(lambda: oo.run(MODELS / "tiny_softmax.onnx", d, manifest_path=_manifest({})), oo.OracleError,
           "several outputs")
    expect(lambda: oo.run(MODELS / "tiny.onnx", d, manifest_path=_manifest({"labels": ["x"]})), oo.OracleError,
           "labels")
    expect(lambda: oo.run(MODELS / "tiny.onnx", TMP / "nothing_here"), oo.OracleError, "not a directory")
    # a larger input size on the dynamic model: every frame is resized to it
    big = oo.run(MODELS / "tiny_dynamic.onnx", d, manifest_path=_manifest({"input_size": [48, 64]}))
    assert big["input_size"] == [48, 64]


def test_preprocessing():
    d = TMP / "frames"
    t = oo.preprocess(oo.list_images(d), (24, 32), oo.parse_manifest({}))
    assert t.shape == (5, 3, 24, 32) and t.dtype == np.float32
    rgb = np.asarray(Image.open(d / "a00.png").convert("RGB"))
    mean = np.array([0.485, 0.456, 0.406], np.float32)
    std = np.array([0.229, 0.224, 0.225], np.float32)
    want = ((rgb.astype(np.float32) / np.float32(255) - mean) / std).transpose(2, 0, 1)
    assert np.array_equal(t[0], want)  # same size: no resize, exact float32 arithmetic
    small = np.asarray(Image.open(d / "b00.jpg").convert("RGB").resize((32, 24), Image.BILINEAR))
    assert np.array_equal(oo.load_rgb(d / "b00.jpg", (24, 32)), small)
    g = oo.load_rgb(d / "b01.PNG", (24, 32))
    assert g.shape == (24, 32, 3) and np.array_equal(g[..., 0], g[..., 1])


def test_cli():
    d = TMP / "frames"
    out, npy = TMP / "o.json", TMP / "t.npy"
    r = subprocess.run([sys.executable, str(TOOLS / "onnx_oracle.py"), str(MODELS / "tiny.onnx"), str(d),
                        "--out", str(out), "--threads", "1", "--tensor-out", str(npy)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert set(res) == {"model", "input_size", "frames"} and res["model"] == "tiny.onnx"
    assert all(set(f) == {"file", "values"} and len(f["values"]) == 6 for f in res["frames"])
    assert np.load(npy).shape == (5, 3, 24, 32)
    r = subprocess.run([sys.executable, str(TOOLS / "onnx_oracle.py"), str(MODELS / "tiny_dynamic.onnx"), str(d),
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "input_size" in r.stderr, (r.returncode, r.stderr)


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
    shutil.rmtree(TMP, ignore_errors=True)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
