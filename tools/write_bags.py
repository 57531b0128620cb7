#!/usr/bin/env python3
"""Write ROS bags of an image folder with the independent `rosbags` library, for the tests of
semseq's bag readers (tests/integration/bags.rs).

    python3 tools/write_bags.py KIND FOLDER OUT [--glob '*.jpg'] [--rate HZ] [--start SEC]
                                [--chunk-threshold BYTES]

KIND:
  sqlite3     a ROS 2 bag directory OUT/ with sqlite3 storage (one .db3 file)
  mcap-split  a ROS 2 bag directory OUT/ with mcap storage split into 2 files: rosbags writes
              two bags (the first and second half of the messages by time) and this tool lists
              both files in one metadata.yaml (relative_file_paths, files, counts, times), as
              rosbag2 does for a bag split with --max-bag-size
  ros1-bz2    a ROS 1 bag OUT (chunks compressed with bz2)
  ros1-lz4    a ROS 1 bag OUT (chunks compressed with lz4)

ROS 1 chunks close after --chunk-threshold bytes (default 100000: about 10 chunks for Corridor).

Every bag carries the images as sensor_msgs CompressedImage on /camera/image_raw/compressed
(the file bytes as they are, log time = header stamp = START + i / RATE seconds, as
tools/write_ros2_bag.py stamps them) and a sensor_msgs NavSatFix on /gps/fix at 0.7 times the
image rate along a made-up straight path (latitude 47.0 + 1e-5 k, longitude 8.0 + 2e-5 k).
Needs: pip install rosbags==0.11.9
"""
import argparse
import copy
import re
import shutil
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

IMAGE_TOPIC = "/camera/image_raw/compressed"
GPS_TOPIC = "/gps/fix"


def natural_key(p):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def messages(files, start, rate):
    """(log time ns, kind, index, payload) in time order: images and GPS fixes."""
    out = []
    for i, p in enumerate(files):
        out.append((start * 10**9 + int(round(i * 1e9 / rate)), "image", i, p))
    span = len(files) / rate
    gps_rate = 0.7 * rate
    k = 0
    while k / gps_rate < span:
        out.append((start * 10**9 + int(round(k * 1e9 / gps_rate)) + 1, "gps", k, None))
        k += 1
    out.sort(key=lambda m: m[0])
    return out


def build(ts, ros1, t, kind, index, path):
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
    if ros1:
        header = Header(seq=index, stamp=stamp, frame_id="camera" if kind == "image" else "gps")
    else:
        header = Header(stamp=stamp, frame_id="camera" if kind == "image" else "gps")
    if kind == "image":
        import numpy as np

        fmt = "jpeg" if path.suffix.lower() in (".jpg", ".jpeg") else "png"
        msgtype = "sensor_msgs/msg/CompressedImage"
        msg = ts.types[msgtype](header=header, format=fmt, data=np.frombuffer(path.read_bytes(), dtype=np.uint8))
    else:
        import numpy as np

        msgtype = "sensor_msgs/msg/NavSatFix"
        Status = ts.types["sensor_msgs/msg/NavSatStatus"]
        msg = ts.types[msgtype](
            header=header,
            status=Status(status=0, service=1),
            latitude=47.0 + 1e-5 * index,
            longitude=8.0 + 2e-5 * index,
            altitude=400.0,
            position_covariance=np.zeros(9, dtype=np.float64),
            position_covariance_type=0,
        )
    data = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
    return msgtype, data


def write_ros2(out, msgs, plugin_name):
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.SQLITE3 if plugin_name == "sqlite3" else StoragePlugin.MCAP
    with Writer(out, version=8, storage_plugin=plugin) as w:
        conns = {}
        for t, kind, i, p in msgs:
            msgtype, data = build(ts, False, t, kind, i, p)
            if kind not in conns:
                conns[kind] = w.add_connection(IMAGE_TOPIC if kind == "image" else GPS_TOPIC, msgtype, typestore=ts)
            w.write(conns[kind], t, data)


def write_split(out, msgs):
    """Two rosbags bags of the two halves, joined into one directory with one metadata.yaml."""
    from ruamel.yaml import YAML

    half = len(msgs) // 2
    parts = [out.with_name(out.name + ".part0"), out.with_name(out.name + ".part1")]
    for part, chunk in zip(parts, [msgs[:half], msgs[half:]]):
        shutil.rmtree(part, ignore_errors=True)
        write_ros2(part, chunk, "mcap")
    yaml = YAML()
    metas = [yaml.load((part / "metadata.yaml").read_text()) for part in parts]
    out.mkdir()
    names = []
    for k, part in enumerate(parts):
        (src,) = list(part.glob("*.mcap"))
        name = f"{out.name}_{k}.mcap"
        shutil.move(str(src), out / name)
        names.append(name)
        shutil.rmtree(part)
    info = metas[0]["rosbag2_bagfile_information"]
    second = metas[1]["rosbag2_bagfile_information"]
    info["relative_file_paths"] = names
    files = []
    for name, m in zip(names, metas):
        i = m["rosbag2_bagfile_information"]
        files.append({"path": name, "starting_time": copy.deepcopy(i["starting_time"]),
                      "duration": copy.deepcopy(i["duration"]), "message_count": i["message_count"]})
    info["files"] = files
    info["message_count"] = info["message_count"] + second["message_count"]
    for a, b in zip(info["topics_with_message_count"], second["topics_with_message_count"]):
        a["message_count"] += b["message_count"]
    start = info["starting_time"]["nanoseconds_since_epoch"]
    end = second["starting_time"]["nanoseconds_since_epoch"] + second["duration"]["nanoseconds"]
    info["duration"]["nanoseconds"] = end - start
    with open(out / "metadata.yaml", "w") as f:
        yaml.dump(metas[0], f)


def write_ros1(out, msgs, compression, chunk_threshold):
    from rosbags.rosbag1 import Writer

    ts = get_typestore(Stores.ROS1_NOETIC)
    w = Writer(out)
    # rosbags' default is 1 MiB (one chunk for Corridor); smaller chunks give a bag of several,
    # so that a cut-off bag keeps complete ones (rosbag's own default is 768 KiB).
    w.chunk_threshold = chunk_threshold
    w.set_compression(Writer.CompressionFormat.BZ2 if compression == "bz2" else Writer.CompressionFormat.LZ4)
    with w:
        conns = {}
        for t, kind, i, p in msgs:
            msgtype, data = build(ts, True, t, kind, i, p)
            if kind not in conns:
                conns[kind] = w.add_connection(IMAGE_TOPIC if kind == "image" else GPS_TOPIC, msgtype, typestore=ts)
            w.write(conns[kind], t, data)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("kind", choices=["sqlite3", "mcap-split", "ros1-bz2", "ros1-lz4"])
    ap.add_argument("folder")
    ap.add_argument("out")
    ap.add_argument("--glob", default="*")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--start", type=int, default=1_650_000_000)
    ap.add_argument("--chunk-threshold", type=int, default=100_000, help="ROS 1 chunk size in bytes")
    a = ap.parse_args()
    files = sorted((p for p in Path(a.folder).glob(a.glob) if p.is_file()), key=natural_key)
    msgs = messages(files, a.start, a.rate)
    out = Path(a.out)
    if a.kind == "sqlite3":
        write_ros2(out, msgs, "sqlite3")
    elif a.kind == "mcap-split":
        write_split(out, msgs)
    else:
        write_ros1(out, msgs, a.kind.split("-")[1], a.chunk_threshold)
    print(f"wrote {len(files)} frames and {len(msgs) - len(files)} fixes to {out}")


if __name__ == "__main__":
    main()
