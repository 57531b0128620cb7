#!/usr/bin/env python3
"""Independent check of a `semseq layout` file against a run's outputs (Python `jsonschema`,
`mcap` and protobuf; none of semseq's code).

    python3 tools/check_layout.py LAYOUT.json OUT_DIR [--schema tools/foxglove-layout.schema.json]

Checks that the layout validates against the JSON Schema written from Foxglove's / Lichtblick's
layout types (tools/foxglove-layout.schema.json, which cites the source files); that every
panel id of the mosaic tree has a config and every config is in the tree once; that every topic
an Image panel or a message path names is a channel of OUT_DIR's sidecars (query.semseq.mcap,
reference.semseq.mcap), an Image panel's with the foxglove.CompressedImage or RawImage schema;
and that every message path's field is a field of that channel's schema (a property of its JSON
Schema, or a field of its protobuf message in the file's own descriptor set). Exits 1 on the
first problem.
"""
import argparse
import json
import sys
from pathlib import Path

import jsonschema
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader


def fail(msg):
    print(f"check_layout: FAIL: {msg}")
    sys.exit(1)


def channels(out_dir):
    """{topic: set of field names} of both sidecars, and {topic: schema name}."""
    fields, names = {}, {}
    for name in ("query.semseq.mcap", "reference.semseq.mcap"):
        with open(out_dir / name, "rb") as f:
            summary = make_reader(f).get_summary()
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            names[ch.topic] = schema.name
            if schema.encoding == "jsonschema":
                fields[ch.topic] = set(json.loads(schema.data).get("properties", {}))
            elif schema.encoding == "protobuf":
                fds = FileDescriptorSet.FromString(schema.data)
                package, _, message = schema.name.rpartition(".")
                msg = [m for f in fds.file if f.package == package for m in f.message_type if m.name == message]
                if not msg:
                    fail(f"{name}: {ch.topic}: {schema.name} is not in its descriptor set")
                fields[ch.topic] = {fd.name for fd in msg[0].field}
            else:
                fields[ch.topic] = set()
    return fields, names


def leaves(node, out):
    if isinstance(node, str):
        out.append(node)
    else:
        leaves(node["first"], out)
        leaves(node["second"], out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("layout", type=Path)
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--schema", type=Path, default=Path(__file__).with_name("foxglove-layout.schema.json"))
    a = ap.parse_args()
    layout = json.loads(a.layout.read_text())
    schema = json.loads(a.schema.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(layout), key=lambda e: list(e.path))
    if errors:
        fail(f"{a.layout}: {errors[0].message} at {'/'.join(map(str, errors[0].path))}")
    ids = []
    if "layout" in layout:
        leaves(layout["layout"], ids)
    if sorted(ids) != sorted(layout["configById"]) or len(set(ids)) != len(ids):
        fail(f"{a.layout}: the mosaic tree's panels {sorted(ids)} are not the configured ones {sorted(layout['configById'])}")
    fields, names = channels(a.out_dir)
    named = 0
    for pid, config in layout["configById"].items():
        if pid.startswith("Image!"):
            topic = config["imageMode"]["imageTopic"]
            if topic not in names:
                fail(f"{pid}: {topic} is not a channel of {a.out_dir}")
            if names[topic] not in ("foxglove.CompressedImage", "foxglove.RawImage"):
                fail(f"{pid}: {topic} is {names[topic]}, not an image")
            named += 1
        for p in config.get("paths", []):
            value = p["value"]
            last = value.rfind("/") + 1
            dot = value.index(".", last)
            topic, field = value[:dot], value[dot + 1 :].split("[")[0]
            if topic not in fields:
                fail(f"{pid}: {value}: {topic} is not a channel of {a.out_dir}")
            if field not in fields[topic]:
                fail(f"{pid}: {value}: {topic} ({names[topic]}) has no field {field!r} (it has {sorted(fields[topic])})")
            named += 1
    print(f"check_layout: OK: {len(ids)} panels, {named} topics and message paths, all written by the run")


if __name__ == "__main__":
    main()
