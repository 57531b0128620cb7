#!/usr/bin/env python3
"""Run semseq on a Ray cluster (or a local Ray instance): docs/distributed.md.

Two modes:

  --shards N --out OUT [-- RUN_ARGS...]
      N Ray tasks, task K running `semseq run RUN_ARGS --query-shard K/N --out PARTS/K --no-rrd`,
      then `semseq merge PARTS/0 .. PARTS/N-1 --out OUT`: the sidecars of the one-process run.
      When the run segments the reference (the semantic method without --segments), one task
      first runs `semseq run RUN_ARGS --segment-only --out PARTS/segmentation` and every shard
      gets `--segmentation-from PARTS/segmentation`: the HMM is fitted once.

  --pairs MANIFEST --out OUT [-- RUN_ARGS...]
      one Ray task per reference/query pair of MANIFEST (CSV: name,reference,query,ground_truth
      and optionally args), each running `semseq run` then `semseq eval` into OUT/NAME; the
      figures of every eval.json are collected into OUT/summary.csv and OUT/summary.md.

The semseq binary is $SEMSEQ_BIN, else target/release/semseq of this repository. Paths are
passed to the workers as given: on a cluster, the binary, the inputs and OUT must be on a
filesystem every worker sees, under the same paths.

Exit codes: 0 success, 1 a shard, a pair or the merge failed, 2 a usage error.
"""

import argparse
import csv
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

USAGE_ERROR = 2
FAILED = 1

# Flags of `semseq run` that this script sets itself.
SHARD_OWNED = ("--query-shard", "--out", "--segment-only", "--segmentation-from", "--force")
PAIR_OWNED = ("--query-shard", "--out", "--reference", "--query", "--segment-only", "--segmentation-from", "--force")
# Ground-truth values of `semseq run/eval` that are not files.
TRUTH_KEYWORDS = ("identity", "query")
TRUTH_PREFIXES = ("gps:", "pose:")


class UsageError(Exception):
    pass


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def split_argv(argv):
    """The script's own arguments and the RUN_ARGS after the first `--`."""
    if "--" in argv:
        i = argv.index("--")
        return argv[:i], argv[i + 1 :]
    return argv, []


def parse_args(argv):
    own, run_args = split_argv(argv)
    p = argparse.ArgumentParser(
        prog="ray_semseq.py",
        description="Shard one semseq run, or run many reference/query pairs, as Ray tasks.",
        usage="%(prog)s (--shards N | --pairs MANIFEST) --out OUT [options] [-- RUN_ARGS...]",
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--shards", type=int, metavar="N", help="split the queries into N shards")
    mode.add_argument("--pairs", metavar="MANIFEST", help="CSV name,reference,query,ground_truth[,args]")
    p.add_argument("--out", required=True, metavar="OUT", help="output directory")
    p.add_argument("--address", metavar="ADDR", help="the Ray cluster to join (default: start a local instance)")
    p.add_argument("--num-cpus", type=int, metavar="C", help="CPUs of the local instance (default: all)")
    p.add_argument("--cpus-per-task", type=float, default=1.0, metavar="X", help="CPUs Ray reserves per task")
    p.add_argument("--parts", metavar="DIR", help="--shards: where the parts go (default: OUT.parts)")
    p.add_argument("--keep-parts", action="store_true", help="--shards: keep the parts after the merge")
    p.add_argument("--force", action="store_true", help="replace OUT (and parts) that semseq wrote")
    a = p.parse_args(own)
    if a.shards is not None and a.shards < 1:
        p.error("--shards must be at least 1")
    if a.num_cpus is not None and a.num_cpus < 1:
        p.error("--num-cpus must be at least 1")
    if a.cpus_per_task <= 0:
        p.error("--cpus-per-task must be positive")
    if a.address and a.num_cpus is not None:
        p.error("--num-cpus is for a local instance, not with --address")
    if a.pairs is not None and (a.parts or a.keep_parts):
        p.error("--parts and --keep-parts are for --shards")
    return a, run_args


def owned_flag(args, owned):
    """The first of `owned` that `args` sets (`--flag` or `--flag=value`), else None."""
    for x in args:
        for flag in owned:
            if x == flag or x.startswith(flag + "="):
                return flag
    return None


def semseq_bin():
    env = os.environ.get("SEMSEQ_BIN")
    if env:
        path = Path(env)
        where = "$SEMSEQ_BIN"
    else:
        path = Path(__file__).resolve().parent.parent / "target" / "release" / "semseq"
        where = "the default (cargo build --release, or set SEMSEQ_BIN)"
    if not path.is_file() or not os.access(path, os.X_OK):
        raise UsageError(f"the semseq binary {path} ({where}) does not exist or is not executable")
    return str(path.resolve())


def start_ray(a):
    import ray

    t = time.monotonic()
    if a.address:
        ray.init(address=a.address, logging_level="WARNING")
    else:
        ray.init(num_cpus=a.num_cpus or os.cpu_count(), include_dashboard=False, logging_level="WARNING")
    return ray, time.monotonic() - t


def run_command(cmd, cwd, threads=None):
    """Run `cmd` in `cwd` (when the worker has it), with RAYON_NUM_THREADS=`threads` unless the
    environment sets it; (exit code, stdout, stderr, seconds)."""
    t = time.monotonic()
    where = cwd if cwd and os.path.isdir(cwd) else None
    env = dict(os.environ)
    if threads is not None:
        env.setdefault("RAYON_NUM_THREADS", str(threads))
    try:
        o = subprocess.run(cmd, cwd=where, env=env, capture_output=True, text=True)
        rc, out, err = o.returncode, o.stdout, o.stderr
    except OSError as e:
        rc, out, err = -1, "", f"{cmd[0]}: {e}"
    return rc, out, err, time.monotonic() - t


def last_line(text):
    lines = [l.strip() for l in text.strip().splitlines() if l.strip()]
    return lines[-1] if lines else ""


# ---------------------------------------------------------------------------------------------
# --shards


def task_threads(cpus_per_task):
    """semseq's threads in a task: the CPUs Ray reserved for it (semseq would take every core)."""
    return max(1, int(cpus_per_task))


def needs_segmentation(run_args):
    """Whether the run segments the reference with the HMM: the semantic method (the default
    `--method both` includes it) without a given `--segments` file."""
    if "--segments" in run_args or any(a.startswith("--segments=") for a in run_args):
        return False
    for i, arg in enumerate(run_args):
        value = run_args[i + 1] if arg == "--method" and i + 1 < len(run_args) else None
        if arg.startswith("--method="):
            value = arg.split("=", 1)[1]
        if value is not None:
            return value != "vanilla"
    return True


def segment_task(binary, run_args, out_dir, force, cwd, threads):
    """The phase before the shards: `semseq run RUN_ARGS --segment-only`, the HMM fitted once."""
    cmd = [binary, "run", *run_args, "--segment-only", "--out", out_dir]
    if "--no-rrd" not in run_args:
        cmd.append("--no-rrd")
    if force:
        cmd.append("--force")
    rc, out, err, secs = run_command(cmd, cwd, threads)
    return {"k": "segmentation", "rc": rc, "stdout": out, "stderr": err, "seconds": secs, "cmd": cmd}


def shard_task(binary, run_args, k, n, part, force, cwd, threads, segmentation=None):
    cmd = [binary, "run", *run_args, "--query-shard", f"{k}/{n}", "--out", part]
    if segmentation:
        cmd += ["--segmentation-from", segmentation]
    if "--no-rrd" not in run_args:
        cmd.append("--no-rrd")
    if force:
        cmd.append("--force")
    rc, out, err, secs = run_command(cmd, cwd, threads)
    queries = None
    if rc == 0:
        try:
            with open(os.path.join(cwd or "", part, "part.json")) as f:
                lo, hi = json.load(f)["queries"]
            queries = hi - lo
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return {"k": k, "rc": rc, "stdout": out, "stderr": err, "seconds": secs, "queries": queries, "cmd": cmd}


def shards_mode(a, run_args):
    flag = owned_flag(run_args, SHARD_OWNED)
    if flag:
        raise UsageError(f"RUN_ARGS must not contain {flag}: the script sets it for each shard")
    binary = semseq_bin()
    n = a.shards
    out = Path(a.out)
    parts = Path(a.parts) if a.parts else out.with_name(out.name + ".parts")
    if out.exists() and not a.force:
        raise UsageError(f"{out} exists (add --force to replace it)")
    ours = [parts / str(k) for k in range(n)] + [parts / "segmentation"]
    existing = [d for d in ours if d.exists()]
    if existing and not a.force:
        raise UsageError(f"{existing[0]} exists (add --force to replace it, or --parts DIR)")
    # Removed on failure or after the merge: only what this run creates, never a directory that
    # was there before (semseq refuses to replace what it did not write; so does this script).
    global CREATED
    CREATED = {d for d in ours if not d.exists()}
    parts.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()

    t0 = time.monotonic()
    ray, startup = start_ray(a)
    log(f"ray: started in {startup:.1f} s; {n} shards")
    threads = task_threads(a.cpus_per_task)
    segmentation = None
    if needs_segmentation(run_args):
        # The reference segmentation once, handed to every shard (semseq run --segmentation-from).
        seg_dir = str(parts / "segmentation")
        seg = ray.remote(num_cpus=a.cpus_per_task, max_retries=0)(segment_task)
        try:
            r = ray.get(seg.remote(binary, run_args, seg_dir, a.force, cwd, threads))
        except Exception as e:  # the task itself failed (a worker lost, ...): a failed segmentation
            r = {"rc": -1, "stderr": f"ray: {e}", "cmd": [binary, "run", "...", "--segment-only"]}
        if r["rc"] != 0:
            log(f"--- segmentation failed (exit {r['rc']}): {shlex.join(r['cmd'])}")
            log(r["stderr"].rstrip())
            ray.shutdown()
            if not a.keep_parts:
                remove_parts(parts, n)
            log(f"nothing merged, {out} not written")
            return FAILED
        log(f"segmentation: {r['seconds']:.1f} s (once, for every shard)")
        segmentation = seg_dir
    task = ray.remote(num_cpus=a.cpus_per_task, max_retries=0)(shard_task)
    refs = {
        task.remote(binary, run_args, k, n, str(parts / str(k)), a.force, cwd, threads, segmentation): k
        for k in range(n)
    }
    pending, results = list(refs), {}
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        k = refs[done[0]]
        try:
            r = ray.get(done[0])
        except Exception as e:  # the task itself failed (a worker lost, ...): a failed shard
            r = {"k": k, "rc": -1, "stdout": "", "stderr": f"ray: {e}", "seconds": 0.0, "queries": None,
                 "cmd": [binary, "run", "...", "--query-shard", f"{k}/{n}"]}
        results[k] = r
        if r["rc"] == 0:
            log(f"shard {r['k']}/{n}: {r['seconds']:.1f} s, {r['queries']} queries")
        else:
            log(f"shard {r['k']}/{n}: FAILED (exit {r['rc']}) after {r['seconds']:.1f} s")
    ray.shutdown()
    shards_done = time.monotonic()

    failed = [results[k] for k in range(n) if results[k]["rc"] != 0]
    if failed:
        for r in failed:
            log(f"--- shard {r['k']}/{n}: {shlex.join(r['cmd'])}")
            log(r["stderr"].rstrip())
        if not a.keep_parts:
            remove_parts(parts, n)
        log(f"{len(failed)} of {n} shards failed: nothing merged, {out} not written")
        return FAILED

    merge = [binary, "merge", *[str(parts / str(k)) for k in range(n)], "--out", str(out)]
    if a.force:
        merge.append("--force")
    rc, mout, merr, msecs = run_command(merge, cwd)
    if rc != 0:
        log(f"--- merge failed (exit {rc}): {shlex.join(merge)}")
        log(merr.rstrip())
        return FAILED
    if not a.keep_parts:
        remove_parts(parts, n)
    total = time.monotonic() - t0
    print(mout.rstrip())
    print(f"wall time: {total:.1f} s (ray start {startup:.1f} s, shards {shards_done - t0 - startup:.1f} s, "
          f"merge {msecs:.1f} s)")
    for k in range(n):
        r = results[k]
        print(f"  shard {k}/{n}: {r['seconds']:.1f} s, {r['queries']} queries")
    return 0


# The part directories this run created (shards_mode): the only ones it removes.
CREATED = set()


def remove_parts(parts, n):
    for k in [*map(str, range(n)), "segmentation"]:
        if parts / k in CREATED:
            shutil.rmtree(parts / k, ignore_errors=True)
    try:
        parts.rmdir()  # only when empty: anything else in it is not ours
    except OSError:
        pass


# ---------------------------------------------------------------------------------------------
# --pairs

SUMMARY_FIELDS = [
    "name",
    "method",
    "status",
    "reference_frames",
    "query_frames",
    "max_f1",
    "precision_at_max_f1",
    "recall_at_max_f1",
    "max_f1_threshold",
    "recall_at_1",
    "recall_at_5",
    "seconds",
    "error",
]


def is_truth_keyword(value):
    return value in TRUTH_KEYWORDS or value.startswith(TRUTH_PREFIXES)


def read_manifest(path):
    base = Path(path).resolve().parent

    def resolve(p):
        return str(Path(p) if os.path.isabs(p) else base / p)

    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            header = reader.fieldnames or []
    except OSError as e:
        raise UsageError(f"cannot read the manifest {path}: {e}")
    need = ["name", "reference", "query", "ground_truth"]
    missing = [c for c in need if c not in header]
    if missing:
        raise UsageError(f"{path}: the header lacks {', '.join(missing)} (name,reference,query,ground_truth[,args])")
    if not rows:
        raise UsageError(f"{path}: no pairs")
    pairs, names = [], set()
    for line, row in enumerate(rows, start=2):
        if None in row or any(row[c] is None for c in need):
            raise UsageError(f"{path} line {line}: the wrong number of fields")
        name = row["name"].strip()
        if not name or name in (".", "..") or "/" in name or "\\" in name:
            raise UsageError(f"{path} line {line}: the name {name!r} is not a plain directory name")
        if name in names:
            raise UsageError(f"{path} line {line}: the name {name!r} is used twice")
        names.add(name)
        ref, query, truth = (row[c].strip() for c in ("reference", "query", "ground_truth"))
        if not ref or not query or not truth:
            raise UsageError(f"{path} line {line}: reference, query and ground_truth are required")
        try:
            extra = shlex.split(row.get("args") or "")
        except ValueError as e:
            raise UsageError(f"{path} line {line}: args: {e}")
        flag = owned_flag(extra, PAIR_OWNED)
        if flag:
            raise UsageError(f"{path} line {line}: args must not contain {flag}")
        pairs.append({
            "name": name,
            "reference": resolve(ref),
            "query": resolve(query),
            "ground_truth": truth if is_truth_keyword(truth) else resolve(truth),
            "args": extra,
        })
    return pairs


def pair_task(binary, pair, run_args, out_dir, force, cwd, threads):
    t = time.monotonic()
    name = pair["name"]
    result = {"name": name, "status": "ok", "error": "", "eval": None}
    run = [binary, "run", "--reference", pair["reference"], "--query", pair["query"], "--out", out_dir]
    run += ["--no-rrd", *run_args, *pair["args"]]
    if force:
        run.append("--force")
    truth = pair["ground_truth"]
    evaluate = [binary, "eval", out_dir, "--ground-truth", truth]
    if truth == "query" or truth.startswith(TRUTH_PREFIXES):
        evaluate += ["--reference", pair["reference"], "--query", pair["query"]]
    for what, cmd in (("run", run), ("eval", evaluate)):
        rc, _, err, _ = run_command(cmd, cwd, threads)
        if rc != 0:
            result.update(status="failed", error=f"semseq {what} exit {rc}: {last_line(err)}", stderr=err)
            break
    else:
        try:
            with open(os.path.join(cwd or "", out_dir, "eval.json")) as f:
                result["eval"] = json.load(f)
        except (OSError, ValueError) as e:
            result.update(status="failed", error=f"eval.json: {e}", stderr="")
    result["seconds"] = time.monotonic() - t
    return result


def at_max_f1(method):
    """Precision and recall of the curve point at max_f1_threshold (None when there is none)."""
    thr = method.get("max_f1_threshold")
    if thr is None:
        return None, None
    for p in method.get("curve", []):
        if p.get("threshold") == thr:
            return p.get("precision"), p.get("recall")
    return None, None


def summary_rows(result):
    base = {"name": result["name"], "status": result["status"], "seconds": round(result["seconds"], 3),
            "error": result["error"]}
    ev = result["eval"]
    if ev is None:
        return [dict(base, method="")]
    rows = []
    for m in ev.get("methods", []):
        precision, recall = at_max_f1(m)
        at_k = m.get("recall_at_k") or {}
        rows.append(dict(
            base,
            method=m.get("method", ""),
            reference_frames=ev.get("reference_frames"),
            query_frames=ev.get("query_frames"),
            max_f1=m.get("max_f1"),
            precision_at_max_f1=precision,
            recall_at_max_f1=recall,
            max_f1_threshold=m.get("max_f1_threshold"),
            recall_at_1=at_k.get("1"),
            recall_at_5=at_k.get("5"),
        ))
    return rows or [dict(base, method="")]


def csv_value(v):
    # repr of a float round-trips: the CSV holds the very numbers of eval.json.
    if v is None:
        return ""
    return repr(v) if isinstance(v, float) else str(v)


def md_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v).replace("|", "\\|")


def write_summary(out, rows):
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SUMMARY_FIELDS)
        for r in rows:
            w.writerow([csv_value(r.get(c)) for c in SUMMARY_FIELDS])
    md_fields = ["name", "method", "status", "reference_frames", "query_frames", "max_f1",
                 "precision_at_max_f1", "recall_at_max_f1", "recall_at_1", "recall_at_5", "seconds", "error"]
    titles = ["pair", "method", "status", "ref frames", "query frames", "max F1", "P at max F1",
              "R at max F1", "R@1", "R@5", "seconds", "error"]
    with open(out / "summary.md", "w") as f:
        f.write("| " + " | ".join(titles) + " |\n")
        f.write("|" + "|".join("---" for _ in titles) + "|\n")
        for r in rows:
            f.write("| " + " | ".join(md_value(r.get(c)) for c in md_fields) + " |\n")


def pairs_mode(a, run_args):
    flag = owned_flag(run_args, PAIR_OWNED)
    if flag:
        raise UsageError(f"RUN_ARGS must not contain {flag}: the manifest and the script set it")
    binary = semseq_bin()
    pairs = read_manifest(a.pairs)
    out = Path(a.out)
    if out.exists() and any(out.iterdir()) and not a.force:
        raise UsageError(f"{out} exists and is not empty (add --force to replace what semseq wrote)")
    out.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()

    t0 = time.monotonic()
    ray, startup = start_ray(a)
    log(f"ray: started in {startup:.1f} s; {len(pairs)} pairs")
    task = ray.remote(num_cpus=a.cpus_per_task, max_retries=0)(pair_task)
    threads = task_threads(a.cpus_per_task)
    refs = {
        task.remote(binary, p, run_args, str(out / p["name"]), a.force, cwd, threads): i
        for i, p in enumerate(pairs)
    }
    pending, results = list(refs), [None] * len(pairs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        i = refs[done[0]]
        try:
            r = ray.get(done[0])
        except Exception as e:  # the task itself failed (a worker lost, ...): a failed pair
            r = {"name": pairs[i]["name"], "status": "failed", "error": f"ray: {last_line(str(e))}",
                 "eval": None, "seconds": 0.0, "stderr": str(e)}
        results[i] = r
        if r["status"] == "ok":
            log(f"pair {r['name']}: {r['seconds']:.1f} s")
        else:
            log(f"pair {r['name']}: FAILED after {r['seconds']:.1f} s: {r['error']}")
    ray.shutdown()

    rows = [row for r in results for row in summary_rows(r)]
    write_summary(out, rows)
    failed = [r for r in results if r["status"] != "ok"]
    for r in failed:
        log(f"--- pair {r['name']}:")
        log(r.get("stderr", "").rstrip())
    print((out / "summary.md").read_text().rstrip())
    print(f"wall time: {time.monotonic() - t0:.1f} s (ray start {startup:.1f} s); "
          f"wrote {out / 'summary.csv'}, {out / 'summary.md'}")
    if failed:
        log(f"{len(failed)} of {len(pairs)} pairs failed")
        return FAILED
    return 0


def main(argv):
    a, run_args = parse_args(argv)
    try:
        if a.shards is not None:
            return shards_mode(a, run_args)
        return pairs_mode(a, run_args)
    except UsageError as e:
        log(f"error: {e}")
        return USAGE_ERROR


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
