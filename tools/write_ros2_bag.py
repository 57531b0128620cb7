#!/usr/bin/env python3
"""Write a ROS 2 bag (MCAP, `sensor_msgs/msg/CompressedImage` or `sensor_msgs/msg/Image` mono8, CDR)
from an image folder with the Python `mcap-ros2-support` writer: an independent writer for the
tests of semseq's ROS 2 reader.

    python3 tools/write_ros2_bag.py FOLDER OUT.mcap [--raw] [--glob '*.jpg'] [--rate HZ]

--raw decodes each image to grey with Pillow and writes `sensor_msgs/msg/Image` (encoding mono8,
rows padded to a multiple of 4 bytes, to exercise `step`). Needs: pip install mcap-ros2-support
(and pillow for --raw).
"""
import argparse
import re
from pathlib import Path

from mcap_ros2.writer import Writer

HEADER = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER
RAW = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n" + HEADER
)


def natural_key(p):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("out")
    ap.add_argument("--glob", default="*")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--start", type=int, default=1_650_000_000)
    ap.add_argument("--raw", action="store_true")
    ap.add_argument("--topic", default=None)
    a = ap.parse_args()
    files = sorted((p for p in Path(a.folder).glob(a.glob) if p.is_file()), key=natural_key)
    with open(a.out, "wb") as f:
        w = Writer(f)
        if a.raw:
            from PIL import Image

            schema = w.register_msgdef("sensor_msgs/msg/Image", RAW)
            topic = a.topic or "/camera/image_raw"
        else:
            schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
            topic = a.topic or "/camera/image_raw/compressed"
        for i, p in enumerate(files):
            t = a.start * 10**9 + int(round(i * 1e9 / a.rate))
            header = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "camera"}
            if a.raw:
                img = Image.open(p).convert("L")
                width, height = img.size
                step = (width + 3) // 4 * 4
                px = img.tobytes()
                data = b"".join(px[y * width : (y + 1) * width] + b"\0" * (step - width) for y in range(height))
                msg = {"header": header, "height": height, "width": width, "encoding": "mono8",
                       "is_bigendian": 0, "step": step, "data": data}
            else:
                msg = {"header": header, "format": "jpeg" if p.suffix.lower() in (".jpg", ".jpeg") else "png",
                       "data": p.read_bytes()}
            w.write_message(topic, schema, msg, log_time=t, publish_time=t, sequence=i)
        w.finish()
    print(f"wrote {len(files)} frames to {a.out}")


if __name__ == "__main__":
    main()
