#!/usr/bin/env python3
"""Times numpy's `a @ b.T` on float32 arrays: the reference point of the descriptor kernel
(`semseq::descriptor::gemm::dot_block`) in `cargo bench --bench perf` (section `descriptors`).

    python3 tools/bench_numpy_matmul.py N M D REPEATS

a is M x D (queries), b is N x D (references), both float32 and C-contiguous; the product is
M x N, as `dot_block` returns it. One untimed warm-up, then REPEATS timed products; prints one
JSON line: {"n", "m", "d", "repeats", "best_s", "times_s", "numpy", "blas"}.

The thread count is numpy's BLAS default; set OPENBLAS_NUM_THREADS=1 (and OMP_NUM_THREADS=1,
MKL_NUM_THREADS=1) in the environment for one thread. The values are random: timing only.
Needs: pip install numpy
"""
import json
import sys
import time

import numpy as np


def blas_name():
    """The BLAS numpy was built against, as far as numpy tells (best effort)."""
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        return f'{blas.get("name", "?")} {blas.get("version", "")}'.strip()
    except Exception:  # older numpy: no mode="dicts"
        return "unknown"


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    n, m, d, repeats = (int(v) for v in sys.argv[1:])
    rng = np.random.default_rng(16)
    a = rng.standard_normal((m, d), dtype=np.float32)
    b = rng.standard_normal((n, d), dtype=np.float32)
    out = a @ b.T  # warm-up (thread pool start-up, page faults of the output)
    assert out.shape == (m, n) and out.dtype == np.float32
    times = []
    for _ in range(max(repeats, 1)):
        t = time.perf_counter()
        out = a @ b.T
        times.append(time.perf_counter() - t)
    print(
        json.dumps(
            {
                "n": n,
                "m": m,
                "d": d,
                "repeats": len(times),
                "best_s": min(times),
                "times_s": times,
                "numpy": np.__version__,
                "blas": blas_name(),
            }
        )
    )


if __name__ == "__main__":
    main()
