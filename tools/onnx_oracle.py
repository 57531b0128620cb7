#!/usr/bin/env python3
"""Reference (oracle) pipeline for semseq's attribute stage: PIL + onnxruntime, independent of
the Rust code. The Rust tests compare `semseq attributes` against its JSON.

    python3 tools/onnx_oracle.py MODEL.onnx IMAGE_DIR --out OUT.json
        [--manifest M.json] [--threads 1] [--batch 8] [--tensor-out INPUT.npy]

Pipeline (docs/models.md has the exact contract):
  1. files of IMAGE_DIR whose names end in .png/.jpg/.jpeg (any case), in sorted() order of
     their names (plain code-point order: zero-pad frame numbers);
  2. PIL.Image.open(f).convert('RGB'); if its size is not (W, H) of the model input,
     .resize((W, H), Image.BILINEAR) -- what torchvision's transforms.Resize((H, W)) does on a PIL
     image (PIL's bilinear is a triangle filter whose support widens when downscaling);
  3. float32: x = u8 / 255, then (x - mean[c]) / std[c]; HWC -> NCHW;
  4. onnxruntime CPUExecutionProvider, intra_op threads as given, in batches;
  5. the manifest's transform, per frame, in float64 on the float32 outputs;
  6. JSON {"model": file name, "input_size": [H, W],
           "frames": [{"file": name, "values": [D floats]}, ...]}.
The manifest is MODEL.json beside MODEL.onnx unless --manifest is given; none at all = defaults.
Needs: pip install onnxruntime numpy pillow
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image

IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]
TRANSFORMS = ("none", "sigmoid", "softmax", "minmax")
MANIFEST_KEYS = ("mean", "std", "input", "output", "input_size", "labels", "transform")
IMAGE_EXTS = (".png", ".jpg", ".jpeg")
MINMAX_FLAT_VALUE = 0.5  # minmax on a frame whose values are all equal: every value becomes 0.5


class OracleError(Exception):
    pass


# ---------------------------------------------------------------- manifest

def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_manifest(obj, where="manifest"):
    """Validate a manifest dict as strictly as the Rust side: unknown keys are errors."""
    if not isinstance(obj, dict):
        raise OracleError(f"{where}: top level must be a JSON object")
    unknown = sorted(set(obj) - set(MANIFEST_KEYS))
    if unknown:
        raise OracleError(f"{where}: unknown key(s) {unknown}; known: {list(MANIFEST_KEYS)}")
    m = {
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
        "input": None,
        "output": None,
        "input_size": None,
        "labels": None,
        "transform": "none",
    }
    for key in ("mean", "std"):
        if key in obj:
            v = obj[key]
            if not (isinstance(v, list) and len(v) == 3 and all(_is_num(x) for x in v)):
                raise OracleError(f"{where}: `{key}` must be a list of 3 finite numbers")
            if key == "std" and any(x <= 0 for x in v):
                raise OracleError(f"{where}: `std` values must be > 0")
            m[key] = [float(x) for x in v]
    for key in ("input", "output"):
        if key in obj:
            if not (isinstance(obj[key], str) and obj[key]):
                raise OracleError(f"{where}: `{key}` must be a non-empty string")
            m[key] = obj[key]
    if "input_size" in obj:
        v = obj["input_size"]
        if not (isinstance(v, list) and len(v) == 2
                and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v)):
            raise OracleError(f"{where}: `input_size` must be [H, W], two positive integers")
        m["input_size"] = list(v)
    if "labels" in obj:
        v = obj["labels"]
        if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise OracleError(f"{where}: `labels` must be a list of strings")
        m["labels"] = list(v)
    if "transform" in obj:
        if obj["transform"] not in TRANSFORMS:
            raise OracleError(f"{where}: `transform` must be one of {'|'.join(TRANSFORMS)}")
        m["transform"] = obj["transform"]
    return m


def load_manifest(model_path, manifest_path=None):
    """--manifest if given, else MODEL.json beside MODEL.onnx if it exists, else the defaults."""
    p = Path(manifest_path) if manifest_path else Path(model_path).with_suffix(".json")
    if manifest_path is None and not p.exists():
        return parse_manifest({}), None
    try:
        obj = json.loads(Path(p).read_text())
    except (OSError, ValueError) as e:
        raise OracleError(f"{p}: cannot read manifest: {e}")
    return parse_manifest(obj, str(p)), p


# ---------------------------------------------------------------- model

def make_session(model_path, threads=1):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(model_path), sess_options=so, providers=["CPUExecutionProvider"])


def resolve_io(sess, manifest):
    """-> (input name, output name, fixed batch or None, (H, W)); raises OracleError."""
    inputs = {i.name: i for i in sess.get_inputs()}
    outputs = [o.name for o in sess.get_outputs()]
    if manifest["input"] is not None:
        if manifest["input"] not in inputs:
            raise OracleError(f"manifest input {manifest['input']!r} not in model inputs {list(inputs)}")
        iname = manifest["input"]
    elif len(inputs) == 1:
        iname = next(iter(inputs))
    else:
        raise OracleError(f"model has several inputs {list(inputs)}: name one with `input`")
    if manifest["output"] is not None:
        if manifest["output"] not in outputs:
            raise OracleError(f"manifest output {manifest['output']!r} not in model outputs {outputs}")
        oname = manifest["output"]
    elif len(outputs) == 1:
        oname = outputs[0]
    else:
        raise OracleError(f"model has several outputs {outputs}: name one with `output`")
    shape = inputs[iname].shape
    if inputs[iname].type != "tensor(float)":
        raise OracleError(f"input {iname!r} is {inputs[iname].type}, expected tensor(float)")
    if len(shape) != 4:
        raise OracleError(f"input {iname!r} has rank {len(shape)}, expected 4 (N,3,H,W)")
    n, c, h, w = [d if isinstance(d, int) and d > 0 else None for d in shape]
    if c is not None and c != 3:
        raise OracleError(f"input {iname!r} has {c} channels, expected 3")
    size = manifest["input_size"]
    if size is not None:
        for dim, want, what in ((h, size[0], "H"), (w, size[1], "W")):
            if dim is not None and dim != want:
                raise OracleError(f"manifest input_size {size} disagrees with the model's fixed {what}={dim}")
        hw = (size[0], size[1])
    else:
        if h is None or w is None:
            raise OracleError(f"input {iname!r} has dynamic H x W ({shape}) and the manifest gives no input_size")
        hw = (h, w)
    return iname, oname, n, hw


# ---------------------------------------------------------------- images

def list_images(image_dir):
    d = Path(image_dir)
    if not d.is_dir():
        raise OracleError(f"{d}: not a directory")
    files = sorted((p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS),
                   key=lambda p: p.name)
    if not files:
        raise OracleError(f"{d}: no .png/.jpg/.jpeg files")
    return files


def load_rgb(path, hw):
    """Decode, convert to RGB, resize to (H, W) only if needed: uint8 array [H, W, 3]."""
    h, w = hw
    with Image.open(path) as im:
        im = im.convert("RGB")
        if im.size != (w, h):
            im = im.resize((w, h), Image.BILINEAR)
        return np.asarray(im, dtype=np.uint8)


def normalise(rgb, mean, std):
    """uint8 [H, W, 3] -> float32 [3, H, W]: (u8 / 255 - mean) / std, all in float32."""
    x = rgb.astype(np.float32) / np.float32(255.0)
    x = (x - np.asarray(mean, dtype=np.float32)) / np.asarray(std, dtype=np.float32)
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def preprocess(files, hw, manifest):
    return np.stack([normalise(load_rgb(f, hw), manifest["mean"], manifest["std"]) for f in files])


# ---------------------------------------------------------------- inference + transforms

def run_batches(sess, iname, oname, batch, fixed_n, batch_size=8):
    """Run [F,3,H,W] through the model -> float32 [F, D]. A fixed batch dim n is honoured by
    running n frames at a time (the last chunk padded with zeros, padding dropped)."""
    bs = fixed_n or batch_size
    outs = []
    for i in range(0, len(batch), bs):
        chunk = batch[i:i + bs]
        k = len(chunk)
        if fixed_n and k < fixed_n:
            chunk = np.concatenate([chunk, np.zeros((fixed_n - k,) + chunk.shape[1:], np.float32)])
        y = sess.run([oname], {iname: chunk})[0]
        y = np.asarray(y, dtype=np.float32).reshape(len(chunk), -1)
        outs.append(y[:k])
    return np.concatenate(outs)


def apply_transform(values, transform):
    """values float32 [F, D] -> float64 [F, D]; per frame (row)."""
    x = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise OracleError("model output contains NaN or infinite values")
    if transform == "none":
        return x
    if transform == "sigmoid":
        return 1.0 / (1.0 + np.exp(-x))
    if transform == "softmax":
        e = np.exp(x - x.max(axis=1, keepdims=True))
        return e / e.sum(axis=1, keepdims=True)
    if transform == "minmax":
        lo = x.min(axis=1, keepdims=True)
        hi = x.max(axis=1, keepdims=True)
        span = hi - lo
        flat = span == 0
        out = (x - lo) / np.where(flat, 1.0, span)
        return np.where(flat, MINMAX_FLAT_VALUE, out)
    raise OracleError(f"unknown transform {transform!r}")


def run(model_path, image_dir, manifest_path=None, threads=1, batch_size=8, tensor_out=None):
    manifest, _ = load_manifest(model_path, manifest_path)
    sess = make_session(model_path, threads)
    iname, oname, fixed_n, hw = resolve_io(sess, manifest)
    files = list_images(image_dir)
    batch = preprocess(files, hw, manifest)
    if tensor_out:
        np.save(tensor_out, batch)
    raw = run_batches(sess, iname, oname, batch, fixed_n, batch_size)
    if manifest["labels"] is not None and len(manifest["labels"]) != raw.shape[1]:
        raise OracleError(f"manifest has {len(manifest['labels'])} labels, model output has {raw.shape[1]} values")
    vals = apply_transform(raw, manifest["transform"])
    return {
        "model": Path(model_path).name,
        "input_size": [int(hw[0]), int(hw[1])],
        "frames": [{"file": f.name, "values": [float(v) for v in row]} for f, row in zip(files, vals)],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("image_dir")
    ap.add_argument("--out", required=True, help="output JSON")
    ap.add_argument("--manifest", help="manifest JSON (default: MODEL.json beside the model, if any)")
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads")
    ap.add_argument("--batch", type=int, default=8, help="frames per run when the batch dim is dynamic")
    ap.add_argument("--tensor-out", help="save the preprocessed input batch [F,3,H,W] float32 as .npy")
    a = ap.parse_args()
    try:
        res = run(a.model, a.image_dir, a.manifest, a.threads, a.batch, a.tensor_out)
    except OracleError as e:
        print(f"onnx_oracle: error: {e}", file=sys.stderr)
        return 2
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(f"onnx_oracle: {len(res['frames'])} frames, input {res['input_size']}, "
          f"{len(res['frames'][0]['values'])} values each -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
