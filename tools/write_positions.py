#!/usr/bin/env python3
"""Write a recording of images and positions with independent writers: the tests of semseq's
position readers (`--ground-truth gps:RADIUS`, `pose:RADIUS`).

    python3 tools/write_positions.py FOLDER FIXES.csv OUT.mcap --format ros2|ros1|protobuf|json \
        --kind gps|pose [--pose-type odometry|posestamped] [--rate HZ] [--start SEC] \
        [--topic TOPIC] [--topic2 TOPIC] [--glob '*.jpg']

The images of FOLDER (natural sort order) are written 1 / rate s apart from START s, on
/camera/image, as the format's compressed image (ROS 2 / ROS 1 sensor_msgs CompressedImage,
foxglove.CompressedImage in protobuf or JSON). FIXES.csv rows are `time_ns,a,b,c[,status[,frame_id]]`
(a header line allowed; `nan` allowed): latitude, longitude, altitude (gps) or x, y, z (pose);
status is NavSatFix's status.status (default 0; -1 is STATUS_NO_FIX); frame_id default `map`.
Each row becomes one message at log time time_ns with that header stamp (timestamp) on TOPIC
(default /gps/fix or /odom), and again on TOPIC2 when given:

- ros2: `sensor_msgs/msg/NavSatFix`, `nav_msgs/msg/Odometry` or `geometry_msgs/msg/PoseStamped`
  in CDR by `mcap-ros2-support` (the message definitions below, from ros2/common_interfaces);
- ros1: `sensor_msgs/NavSatFix`, `nav_msgs/Odometry` or `geometry_msgs/PoseStamped` serialised
  by `rosbags` (its ROS 1 Noetic type store and message definitions), in MCAP by the `mcap` writer;
- protobuf: `foxglove.LocationFix` / `foxglove.PoseInFrame` by `mcap-protobuf-support` and
  `foxglove-schemas-protobuf`;
- json: the same Foxglove schemas as JSON (NaN written as null: JSON has no NaN) by the `mcap`
  writer.

Needs: pip install mcap mcap-ros2-support mcap-protobuf-support foxglove-schemas-protobuf rosbags
"""
import argparse
import base64
import csv
import json
import math
import re
from pathlib import Path

HEADER = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
SEP = "================================================================================\n"
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER
NAVSATFIX = (
    "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\n"
    "float64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n"
    + SEP + "MSG: sensor_msgs/NavSatStatus\nint8 status\nuint16 service\n" + HEADER
)
POSE = (
    SEP + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + SEP + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
)
ODOMETRY = (
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n"
    + SEP + "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n"
    + SEP + "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n"
    + SEP + "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
    + SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + POSE + HEADER
)
POSESTAMPED = "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + POSE + HEADER


def natural_key(p):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def read_fixes(path):
    rows = []
    with open(path) as f:
        for r in csv.reader(f):
            if not r or not r[0].strip().lstrip("-").isdigit():
                continue
            status = int(r[4]) if len(r) > 4 and r[4].strip() else 0
            frame = r[5].strip() if len(r) > 5 else "map"
            rows.append((int(r[0]), float(r[1]), float(r[2]), float(r[3]), status, frame))
    return rows


def stamp(t):
    return t // 10**9, t % 10**9


def ros2(a, images, fixes, topics):
    from mcap_ros2.writer import Writer

    with open(a.out, "wb") as f:
        w = Writer(f)
        img = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        if a.kind == "gps":
            pos = w.register_msgdef("sensor_msgs/msg/NavSatFix", NAVSATFIX)
        elif a.pose_type == "odometry":
            pos = w.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY)
        else:
            pos = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSESTAMPED)
        for t, p in images:
            s, n = stamp(t)
            msg = {"header": {"stamp": {"sec": s, "nanosec": n}, "frame_id": "camera"}, "format": "jpeg",
                   "data": p.read_bytes()}
            w.write_message("/camera/image", img, msg, log_time=t, publish_time=t)
        for t, x, y, z, status, frame in fixes:
            s, n = stamp(t)
            header = {"stamp": {"sec": s, "nanosec": n}, "frame_id": frame}
            if a.kind == "gps":
                msg = {"header": header, "status": {"status": status, "service": 1}, "latitude": x,
                       "longitude": y, "altitude": z, "position_covariance": [0.0] * 9,
                       "position_covariance_type": 0}
            else:
                pose = {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
                if a.pose_type == "odometry":
                    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
                    msg = {"header": header, "child_frame_id": "base_link",
                           "pose": {"pose": pose, "covariance": [0.0] * 36},
                           "twist": {"twist": {"linear": zero, "angular": zero}, "covariance": [0.0] * 36}}
                else:
                    msg = {"header": header, "pose": pose}
            for topic in topics:
                w.write_message(topic, pos, msg, log_time=t, publish_time=t)
        w.finish()


def ros1(a, images, fixes, topics):
    import numpy as np
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    if a.kind == "gps":
        typename = "sensor_msgs/msg/NavSatFix"
    elif a.pose_type == "odometry":
        typename = "nav_msgs/msg/Odometry"
    else:
        typename = "geometry_msgs/msg/PoseStamped"
    image_type = "sensor_msgs/msg/CompressedImage"

    def header(i, t, frame):
        s, n = stamp(t)
        return T["std_msgs/msg/Header"](seq=i, stamp=T["builtin_interfaces/msg/Time"](sec=s, nanosec=n), frame_id=frame)

    with open(a.out, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="write_positions.py (rosbags)")

        def channel(typename, topic):
            name = typename.replace("/msg/", "/")
            sid = w.register_schema(name=name, encoding="ros1msg", data=ts.generate_msgdef(typename)[0].encode())
            return w.register_channel(topic=topic, message_encoding="ros1", schema_id=sid)

        img = channel(image_type, "/camera/image")
        chans = [channel(typename, t) for t in topics]
        for i, (t, p) in enumerate(images):
            msg = T[image_type](header=header(i, t, "camera"), format="jpeg",
                                data=np.frombuffer(p.read_bytes(), dtype=np.uint8))
            w.add_message(img, log_time=t, publish_time=t, data=bytes(ts.serialize_ros1(msg, image_type)))
        for i, (t, x, y, z, status, frame) in enumerate(fixes):
            if a.kind == "gps":
                msg = T[typename](header=header(i, t, frame), status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
                                  latitude=x, longitude=y, altitude=z, position_covariance=np.zeros(9),
                                  position_covariance_type=0)
            else:
                pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                                                   orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
                if a.pose_type == "odometry":
                    v = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
                    msg = T[typename](header=header(i, t, frame), child_frame_id="base_link",
                                      pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                                      twist=T["geometry_msgs/msg/TwistWithCovariance"](
                                          twist=T["geometry_msgs/msg/Twist"](linear=v, angular=v), covariance=np.zeros(36)))
                else:
                    msg = T[typename](header=header(i, t, frame), pose=pose)
            data = bytes(ts.serialize_ros1(msg, typename))
            for c in chans:
                w.add_message(c, log_time=t, publish_time=t, data=data)
        w.finish()


def protobuf(a, images, fixes, topics):
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap_protobuf.writer import Writer

    with open(a.out, "wb") as f:
        w = Writer(f)
        for t, p in images:
            msg = CompressedImage(data=p.read_bytes(), format="jpeg", frame_id="camera")
            msg.timestamp.FromNanoseconds(t)
            w.write_message(topic="/camera/image", message=msg, log_time=t, publish_time=t)
        for t, x, y, z, _status, frame in fixes:
            if a.kind == "gps":
                msg = LocationFix(frame_id=frame, latitude=x, longitude=y, altitude=z)
            else:
                msg = PoseInFrame(frame_id=frame)
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
                msg.pose.orientation.w = 1.0
            msg.timestamp.FromNanoseconds(t)
            for topic in topics:
                w.write_message(topic=topic, message=msg, log_time=t, publish_time=t)
        w.finish()


def json_format(a, images, fixes, topics):
    from mcap.writer import Writer

    def num(v):
        return None if math.isnan(v) else v

    with open(a.out, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="write_positions.py (mcap)")

        def channel(name, topic):
            sid = w.register_schema(name=name, encoding="jsonschema", data=b'{"type": "object"}')
            return w.register_channel(topic=topic, message_encoding="json", schema_id=sid)

        img = channel("foxglove.CompressedImage", "/camera/image")
        name = "foxglove.LocationFix" if a.kind == "gps" else "foxglove.PoseInFrame"
        chans = [channel(name, t) for t in topics]
        for t, p in images:
            s, n = stamp(t)
            msg = {"timestamp": {"sec": s, "nsec": n}, "frame_id": "camera", "format": "jpeg",
                   "data": base64.b64encode(p.read_bytes()).decode()}
            w.add_message(img, log_time=t, publish_time=t, data=json.dumps(msg).encode())
        for t, x, y, z, _status, frame in fixes:
            s, n = stamp(t)
            if a.kind == "gps":
                msg = {"timestamp": {"sec": s, "nsec": n}, "frame_id": frame, "latitude": num(x),
                       "longitude": num(y), "altitude": num(z)}
            else:
                msg = {"timestamp": {"sec": s, "nsec": n}, "frame_id": frame,
                       "pose": {"position": {"x": num(x), "y": num(y), "z": num(z)},
                                "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
            data = json.dumps(msg, allow_nan=False).encode()
            for c in chans:
                w.add_message(c, log_time=t, publish_time=t, data=data)
        w.finish()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("fixes")
    ap.add_argument("out")
    ap.add_argument("--format", choices=["ros2", "ros1", "protobuf", "json"], required=True)
    ap.add_argument("--kind", choices=["gps", "pose"], required=True)
    ap.add_argument("--pose-type", choices=["odometry", "posestamped"], default="odometry")
    ap.add_argument("--glob", default="*.jpg")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--start", type=int, default=1_650_000_000, help="first image time, seconds")
    ap.add_argument("--topic", default=None)
    ap.add_argument("--topic2", default=None)
    a = ap.parse_args()
    files = sorted((p for p in Path(a.folder).glob(a.glob) if p.is_file()), key=natural_key)
    images = [(a.start * 10**9 + int(round(i * 1e9 / a.rate)), p) for i, p in enumerate(files)]
    fixes = read_fixes(a.fixes)
    topics = [a.topic or ("/gps/fix" if a.kind == "gps" else "/odom")] + ([a.topic2] if a.topic2 else [])
    {"ros2": ros2, "ros1": ros1, "protobuf": protobuf, "json": json_format}[a.format](a, images, fixes, topics)
    print(f"wrote {len(images)} frames and {len(fixes)} positions to {a.out}")


if __name__ == "__main__":
    main()
