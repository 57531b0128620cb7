#!/usr/bin/env python3
"""Time onnxruntime on a folder of frames with the oracle's preprocessing (tools/onnx_oracle.py).

    python3 tools/bench_onnxruntime.py MODEL.onnx IMAGE_DIR --threads T --batch B [--repeat 3]
        [--manifest M.json]

Decode + convert + resize + normalise of all frames is timed on its own (best of --repeat), then
inference over all frames in batches of B, after one untimed warm-up batch (best of --repeat).
Prints one machine-readable line:
    onnxruntime frames=64 threads=2 batch=8 infer_fps=82.6 total_fps=70.1
infer_fps = frames / inference time; total_fps = frames / (preprocessing time + inference time).
Needs: pip install onnxruntime numpy pillow
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.dont_write_bytecode = True  # no __pycache__ in tools/
sys.path.insert(0, str(Path(__file__).resolve().parent))
import onnx_oracle as oo  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("image_dir")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--manifest")
    a = ap.parse_args()
    try:
        manifest, _ = oo.load_manifest(a.model, a.manifest)
        sess = oo.make_session(a.model, a.threads)
        iname, oname, fixed_n, hw = oo.resolve_io(sess, manifest)
        files = oo.list_images(a.image_dir)
    except oo.OracleError as e:
        print(f"bench_onnxruntime: error: {e}", file=sys.stderr)
        return 2
    if fixed_n and fixed_n != a.batch:
        print(f"bench_onnxruntime: error: the model's batch dim is fixed to {fixed_n}", file=sys.stderr)
        return 2

    pre_times = []
    for _ in range(max(1, a.repeat)):
        t0 = time.perf_counter()
        batch = oo.preprocess(files, hw, manifest)
        pre_times.append(time.perf_counter() - t0)

    sess.run([oname], {iname: batch[:a.batch]})  # warm-up
    inf_times = []
    for _ in range(max(1, a.repeat)):
        t0 = time.perf_counter()
        for i in range(0, len(batch), a.batch):
            sess.run([oname], {iname: batch[i:i + a.batch]})
        inf_times.append(time.perf_counter() - t0)

    n = len(files)
    t_pre, t_inf = min(pre_times), min(inf_times)
    print(f"onnxruntime frames={n} threads={a.threads} batch={a.batch} "
          f"infer_fps={n / t_inf:.1f} total_fps={n / (t_pre + t_inf):.1f} "
          f"preprocess_fps={n / t_pre:.1f} input={hw[0]}x{hw[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
