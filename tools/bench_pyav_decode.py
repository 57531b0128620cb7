#!/usr/bin/env python3
"""Times FFmpeg's H.264 decoder (or its AV1 decoder, libdav1d) through PyAV on the access units
of an MCAP video channel: the reference point of semseq's decoders
(`semseq::input::video::H264Decoder`, OpenH264; `Av1Decoder`, rav1d) in
`cargo bench --bench perf` (section `video`).

    python3 tools/bench_pyav_decode.py REC.mcap REPEATS [h264|av1]

Reads the `foxglove.CompressedVideo` (protobuf) messages of REC.mcap with the Python `mcap`
library, then decodes all of them REPEATS times, each time with a new decoder on one thread
(`thread_type` NONE, `thread_count` 1), frames in YUV as FFmpeg outputs them (no conversion).
Prints one JSON line: {"frames", "repeats", "best_s", "times_s", "ffmpeg"}.
Needs: pip install av mcap mcap-protobuf-support foxglove-schemas-protobuf
"""
import json
import sys
import time

import av
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.reader import make_reader


def access_units(path):
    units = []
    with open(path, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages(log_time_order=True):
            if schema is not None and schema.name == "foxglove.CompressedVideo":
                v = CompressedVideo()
                v.ParseFromString(message.data)
                units.append(v.data)
    return units


DECODERS = {"h264": "h264", "av1": "libdav1d"}


def decode_all(units, codec="h264"):
    ctx = av.CodecContext.create(DECODERS[codec], "r")
    ctx.thread_type = "NONE"
    ctx.thread_count = 1
    frames = 0
    for data in units + [None]:
        frames += len(ctx.decode(av.Packet(data) if data is not None else None))
    return frames


def main():
    path, repeats = sys.argv[1], int(sys.argv[2])
    codec = sys.argv[3] if len(sys.argv) > 3 else "h264"
    units = access_units(path)
    frames = decode_all(units, codec)  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        n = decode_all(units, codec)
        times.append(time.perf_counter() - t)
        assert n == frames
    print(json.dumps({"frames": frames, "repeats": repeats, "best_s": min(times), "times_s": times,
                      "ffmpeg": av.ffmpeg_version_info}))


if __name__ == "__main__":
    main()
