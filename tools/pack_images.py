#!/usr/bin/env python3
"""Pack an image folder into a foxglove.CompressedImage (protobuf) MCAP recording, with the
Python `mcap` writer: an independent writer for semseq's inputs (until `semseq import` exists).

    python3 tools/pack_images.py FOLDER OUT.mcap [--glob '*.png'] [--rate HZ] [--first N --last M]

Files are taken in natural sort order; bytes are copied as they are; log time = start + i / rate.
Needs: pip install mcap foxglove-schemas-protobuf mcap-protobuf-support
"""
import argparse
import re
from pathlib import Path

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap_protobuf.writer import Writer


def natural_key(p):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("out")
    ap.add_argument("--glob", default="*")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--start", type=int, default=1_600_000_000, help="first log time, seconds")
    ap.add_argument("--first", type=int, default=0, help="index of the first file to keep")
    ap.add_argument("--last", type=int, default=None, help="index of the last file to keep (inclusive)")
    ap.add_argument("--topic", default="/camera/image/compressed")
    a = ap.parse_args()
    files = sorted((p for p in Path(a.folder).glob(a.glob) if p.is_file()), key=natural_key)
    files = files[a.first : None if a.last is None else a.last + 1]
    with open(a.out, "wb") as f:
        w = Writer(f)
        for i, p in enumerate(files):
            t = a.start * 10**9 + int(round(i * 1e9 / a.rate))
            msg = CompressedImage(data=p.read_bytes(), format=p.suffix.lstrip(".").lower().replace("jpg", "jpeg"), frame_id="camera")
            msg.timestamp.FromNanoseconds(t)
            w.write_message(topic=a.topic, message=msg, log_time=t, publish_time=t)
        w.finish()
    print(f"wrote {len(files)} frames to {a.out}")


if __name__ == "__main__":
    main()
