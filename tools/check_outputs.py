#!/usr/bin/env python3
"""Independent check of a semseq OUT_DIR with the Python `mcap` reader (CRCs validated).

    python3 tools/check_outputs.py OUT_DIR [--recall-at-k GROUND_TRUTH.csv]

Checks that both sidecars read cleanly; that every message decodes against its channel's
schema (JSON messages validated with `jsonschema` against the JSON Schema document the file
carries, protobuf messages decoded with `mcap-protobuf-support` from the file's own descriptor
set); that every derived channel has the expected message counts; that the matrix rows are
semseq.DifferenceRow messages of n_ref values in query order, and the whole-matrix images
(--matrix-images) 32FC1 foxglove.RawImage holding exactly those rows; that each
/semseq/<method>/candidates message (search.candidates > 0) holds at most K candidates, the
first being the match's reference index, scores non-decreasing, distinct places (reference
indices pairwise further apart than the exclusion radius with OpenSeqSLAM's reported index);
and that the run metadata names no absolute path. With --recall-at-k, Recall@K (K = 1, 5, 10,
20) is computed here from the candidates and a ground-truth CSV (query_index,reference_index;
the reference side a space-separated list or one index) at the run's tolerance and compared
with OUT_DIR/eval.json. Exits 1 on the first problem.
"""
import json
import struct
import sys
from pathlib import Path

from mcap.reader import make_reader


def fail(msg):
    print(f"check_outputs: FAIL: {msg}")
    sys.exit(1)


def read(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            fail(f"{path}: no summary section")
        msgs = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            msgs.setdefault(channel.topic, []).append((schema, channel, message))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return msgs, meta


def validate_every_message(path):
    """Decode every message of `path` against its schema; returns (json, protobuf) counts."""
    import jsonschema
    from mcap_protobuf.decoder import DecoderFactory

    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    protobuf = DecoderFactory()
    validators, decoders = {}, {}
    counts = {"json": 0, "protobuf": 0}
    # Readers that gather every schema's files into one descriptor pool refuse two different
    # files of one name (e.g. two google/protobuf/timestamp.proto): each name must have one content.
    proto_files = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                if schema is None or schema.encoding != "jsonschema":
                    fail(f"{path}: {channel.topic}: JSON channel without a JSON Schema")
                if schema.id not in validators:
                    doc = json.loads(schema.data)
                    cls = jsonschema.validators.validator_for(doc)
                    cls.check_schema(doc)
                    validators[schema.id] = cls(doc)
                try:
                    validators[schema.id].validate(json.loads(message.data))
                except jsonschema.ValidationError as e:
                    fail(f"{path}: {channel.topic} at {message.log_time}: {e.message}")
                counts["json"] += 1
            elif channel.message_encoding == "protobuf":
                if schema.id not in decoders:
                    for fd in FileDescriptorSet.FromString(schema.data).file:
                        seen = proto_files.setdefault(fd.name, fd.SerializeToString())
                        if seen != fd.SerializeToString():
                            fail(f"{path}: {channel.topic}: schema {schema.name} carries a {fd.name} "
                                 "that differs from another schema's")
                    decoders[schema.id] = protobuf.decoder_for("protobuf", schema)
                    if decoders[schema.id] is None:
                        fail(f"{path}: {channel.topic}: no protobuf decoder for schema {schema.name}")
                decoders[schema.id](message.data)
                counts["protobuf"] += 1
            else:
                fail(f"{path}: {channel.topic}: unexpected message encoding {channel.message_encoding}")
    return counts["json"], counts["protobuf"]


def decode_raw_image(data):
    """foxglove.RawImage decoded with the foxglove-schemas-protobuf package's own generated
    class, not with semseq's schema record."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    m = RawImage()
    m.ParseFromString(data)
    return m


def main():
    out = Path(sys.argv[1])
    q, qmeta = read(out / "query.semseq.mcap")
    r, rmeta = read(out / "reference.semseq.mcap")
    decoded = [validate_every_message(out / f) for f in ("query.semseq.mcap", "reference.semseq.mcap")]
    for meta in (qmeta, rmeta):
        run = meta.get("semseq.run")
        if run is None:
            fail("no semseq.run metadata")
        for k, v in run.items():
            if not k.endswith("topic") and (v.startswith("/") or "/work/" in v or "/home/" in v or "/tmp/" in v):
                fail(f"metadata {k} names an absolute path: {v}")
        json.loads(run["parameters"])
    run = qmeta["semseq.run"]
    n_ref, n_query = int(run["reference_frames"]), int(run["query_frames"])
    methods = run["methods"].split(",")
    for method in methods:
        topic = f"/semseq/{method}/match"
        rows = q.get(topic) or fail(f"missing {topic}")
        if len(rows) != n_query:
            fail(f"{topic}: {len(rows)} messages, expected {n_query}")
        for k, (schema, channel, message) in enumerate(rows):
            if schema.name != "semseq.PlaceMatch" or schema.encoding != "jsonschema":
                fail(f"{topic}: schema {schema.name}/{schema.encoding}")
            json.loads(schema.data)  # a real JSON Schema document
            m = json.loads(message.data)
            if m["query_index"] != k:
                fail(f"{topic}: query_index {m['query_index']} at position {k}")
            ts = m["timestamp"]
            if ts["sec"] * 10**9 + ts["nsec"] != message.log_time:
                fail(f"{topic}: timestamp differs from log time")
            if m["reference_index"] is not None and not (0 <= m["reference_index"]):
                fail(f"{topic}: bad reference_index")
            if m["accepted"] and m["score"] is None:
                fail(f"{topic}: accepted without a score")
    from mcap_protobuf.decoder import DecoderFactory

    protobuf = DecoderFactory()
    row_decoders = {}

    def row_values(topic):
        """The rows of `topic` as lists of floats, checked: semseq.DifferenceRow (protobuf,
        decoded from the file's own descriptor set), in query order, stamped with the log time,
        n_ref values each."""
        items = q.get(topic) or fail(f"missing {topic}")
        if len(items) != n_query:
            fail(f"{topic}: {len(items)} messages, expected {n_query}")
        out = []
        for k, (schema, channel, message) in enumerate(items):
            if schema.name != "semseq.DifferenceRow" or channel.message_encoding != "protobuf":
                fail(f"{topic}: {schema.name} / {channel.message_encoding}")
            if schema.id not in row_decoders:
                row_decoders[schema.id] = protobuf.decoder_for("protobuf", schema)
            row = row_decoders[schema.id](message.data)
            if row.query_index != k:
                fail(f"{topic}: query_index {row.query_index} at position {k}")
            if row.timestamp.seconds * 10**9 + row.timestamp.nanos != message.log_time:
                fail(f"{topic}: timestamp differs from log time")
            if len(row.values) != n_ref:
                fail(f"{topic}: {len(row.values)} values, expected {n_ref}")
            out.append(list(row.values))
        return out

    rows = {"/semseq/difference_matrix": row_values("/semseq/difference_row")}
    for method in methods:
        rows[f"/semseq/{method}/enhanced_matrix"] = row_values(f"/semseq/{method}/enhanced_row")
    # The whole matrices are written only with --matrix-images (metadata matrix_images=true).
    with_images = run.get("matrix_images") == "true"
    for topic, matrix_rows in rows.items():
        items = q.get(topic)
        if not with_images:
            if items:
                fail(f"{topic} written without matrix_images in the metadata")
            continue
        items or fail(f"missing {topic}")
        schema, channel, message = items[0]
        if schema.name != "foxglove.RawImage" or channel.message_encoding != "protobuf":
            fail(f"{topic}: {schema.name} / {channel.message_encoding}")
        img = decode_raw_image(message.data)
        if (img.width, img.height, img.encoding, img.step) != (n_ref, n_query, "32FC1", 4 * n_ref):
            fail(f"{topic}: {img.width}x{img.height} {img.encoding} step {img.step}")
        if len(img.data) != 4 * n_ref * n_query:
            fail(f"{topic}: {len(img.data)} bytes")
        # every image row is that query's row message, bit for bit
        want = struct.pack(f"<{n_ref * n_query}f", *(v for r in matrix_rows for v in r))
        if img.data != want:
            fail(f"{topic} differs from its row messages")
    params = json.loads(run["parameters"])
    candidates = check_candidates(q, methods, params["search"], n_query)
    if "--recall-at-k" in sys.argv[2:]:
        gt_path = sys.argv[sys.argv.index("--recall-at-k") + 1]
        check_recall_at_k(out, gt_path, candidates, params)
    if "semantic" in methods:
        seg = r.get("/semseq/segment") or fail("missing /semseq/segment")
        if len(seg) != n_ref:
            fail(f"/semseq/segment: {len(seg)} messages, expected {n_ref}")
        bounds = r.get("/semseq/segment_boundary") or fail("missing /semseq/segment_boundary")
        starts = [json.loads(m.data)["segment_start"] for _, _, m in bounds]
        if starts[0] != 0 or starts != sorted(starts):
            fail(f"segment boundaries out of order: {starts}")
        for _, _, m in seg:
            s = json.loads(m.data)
            if not (s["segment_start"] <= s["reference_index"] <= s["segment_end"]):
                fail(f"frame {s['reference_index']} outside its segment")
    print(
        f"check_outputs: OK: {n_ref} reference, {n_query} query frames, methods {methods}, "
        f"{sum(len(v) for v in q.values())} + {sum(len(v) for v in r.values())} messages read with CRCs validated, "
        f"{sum(j for j, _ in decoded)} JSON validated against their JSON Schema, "
        f"{sum(p for _, p in decoded)} protobuf decoded from the file's descriptors"
    )


def check_candidates(q, methods, search, n_query):
    """The candidates channels; returns {method: [[reference_index, ...] per query]}."""
    k_max = search.get("candidates", 20)  # serialised only when not the default, 20
    radius = search["exclusion_radius"]
    out = {}
    for method in methods:
        topic = f"/semseq/{method}/candidates"
        items = q.get(topic)
        if k_max == 0:
            if items:
                fail(f"{topic} written with search.candidates 0")
            continue
        items or fail(f"missing {topic}")
        if len(items) != n_query:
            fail(f"{topic}: {len(items)} messages, expected {n_query}")
        matches = [json.loads(m.data) for _, _, m in q[f"/semseq/{method}/match"]]
        lists = []
        for k, (schema, channel, message) in enumerate(items):
            if schema.name != "semseq.PlaceCandidates" or schema.encoding != "jsonschema":
                fail(f"{topic}: schema {schema.name}/{schema.encoding}")
            c = json.loads(message.data)
            if c["query_index"] != k:
                fail(f"{topic}: query_index {c['query_index']} at position {k}")
            ts = c["timestamp"]
            if ts["sec"] * 10**9 + ts["nsec"] != message.log_time:
                fail(f"{topic}: timestamp differs from log time")
            refs = [e["reference_index"] for e in c["candidates"]]
            scores = [e["score"] for e in c["candidates"]]
            if len(refs) > k_max:
                fail(f"{topic}: query {k}: {len(refs)} candidates, at most {k_max}")
            m = matches[k]
            if (refs[0] if refs else None) != m["reference_index"]:
                fail(f"{topic}: query {k}: first candidate {refs[:1]} is not the match {m['reference_index']}")
            if any(s is None for s in scores[1:]):
                fail(f"{topic}: query {k}: a candidate after the first without a finite score")
            finite = [s for s in scores if s is not None]
            if any(a > b for a, b in zip(finite, finite[1:])):
                fail(f"{topic}: query {k}: scores not non-decreasing: {scores}")
            if len(set(refs)) != len(refs):
                fail(f"{topic}: query {k}: a place twice: {refs}")
            if search["reported_index"] == "openseqslam":
                # start + ds/2: the starts are the indices shifted, outside each other's windows
                if any(abs(a - b) <= radius for i, a in enumerate(refs) for b in refs[i + 1 :]):
                    fail(f"{topic}: query {k}: candidates within the exclusion radius {radius}: {refs}")
            lists.append(refs)
        out[method] = lists
    return out


def check_recall_at_k(out, gt_path, candidates, params):
    """Recall@K from the candidates and the ground truth, against eval.json's recall_at_k."""
    import csv

    truth = {}
    with open(gt_path) as f:
        for row in csv.reader(f):
            if not row or not row[0].strip().isdigit():
                continue  # the header
            truth[int(row[0])] = [int(x) for x in row[1].split()]
    tol = params["tolerance"]
    report = json.loads((out / "eval.json").read_text())
    for entry in report["methods"]:
        lists = candidates.get(entry["method"]) or fail(f"no candidates of {entry['method']}")
        with_truth = [q for q in range(len(lists)) if truth.get(q)]
        got = {}
        for k in (1, 5, 10, 20):
            hits = sum(any(abs(r - t) <= tol for r in lists[q][:k] for t in truth[q]) for q in with_truth)
            got[str(k)] = hits / len(with_truth) if with_truth else 0.0
        want = entry.get("recall_at_k") or fail(f"eval.json: no recall_at_k for {entry['method']}")
        for k, v in got.items():
            if k not in want or abs(want[k] - v) > 1e-12:
                fail(f"eval.json {entry['method']} recall_at_k[{k}] = {want.get(k)}, computed here {v}")
    print(f"check_outputs: recall_at_k of eval.json equals the candidates against {Path(gt_path).name}")


if __name__ == "__main__":
    main()
