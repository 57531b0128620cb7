#!/usr/bin/env python3
"""Encode a folder of frames as a video stream in an MCAP, for the tests of semseq's video reader.

The encoder is FFmpeg (libx264 / libx265 / libsvtav1) through PyAV (pip `av`); the MCAP writer is the
Python `mcap` library with `mcap-protobuf-support`, the schema `foxglove.CompressedVideo` from
`foxglove-schemas-protobuf`: nothing of semseq's own. Each message is one access unit in
Annex B (start codes), as Foxglove documents the schema; with libx264 every keyframe carries
its parameter sets (SPS and PPS). For AV1 (`--codec av1`) each message is one temporal unit in
the low-overhead format, as FFmpeg's packets carry it.

    write_video.py IMAGES_DIR OUT.mcap [--codec h264|h265|av1] [--gop 30] [--bframes 0]
                   [--first K] [--topic /camera/video] [--rate 10] [--crf 23] [--luma OUT.bin]
                   [--json] [--size WxH] [--profile baseline|main|high] [--full-range] [--ten-bit] [--rgb DIR]
                   [--mp4 OUT.mp4 [--fragmented]]

`--first K` drops the access units before frame K (a stream that starts between keyframes);
`--bframes N` lets the encoder use N consecutive B-frames (out-of-order presentation).
`--json` writes the JSON form of the schema (`jsonschema` / `json`, `data` base64) instead of
protobuf. `--rgb DIR` writes FFmpeg's decoded frames as RGB PNGs into DIR (a model's input, to
compare against). `--luma OUT.bin` also decodes the written stream with FFmpeg (one thread) and writes the luma
planes of its frames, one after the other (width x height bytes each, in presentation order):
the reference decoder's output, which every conforming H.264 decoder reproduces bit for bit.
`--mp4 OUT.mp4` encodes into an MP4 file with FFmpeg's muxer instead, and the MCAP holds
the same stream as FFmpeg demuxes it from that file through its `h264_mp4toannexb` filter:
the pair `semseq import OUT.mp4 --start 1` is checked against. Its log times are the MP4's
presentation times from 1 s.
"""

import argparse
import base64
import fractions
import json
import os
import pathlib
import sys

# SVT-AV1 logs its configuration to stderr at every encoder start: errors only.
os.environ.setdefault("SVT_LOG", "1")

import av
from av.bitstream import BitStreamFilterContext
from av.video.reformatter import ColorRange
from PIL import Image
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.writer import Writer as JsonWriter
from mcap_protobuf.writer import Writer

CODECS = {"h264": "libx264", "h265": "libx265", "av1": "libsvtav1"}
# FFmpeg's decoders of the codecs, for --luma and --rgb (libdav1d: VideoLAN's dav1d, in C).
DECODERS = {"h264": "h264", "h265": "hevc", "av1": "libdav1d"}


def configure(ctx, size, codec, gop, bframes, rate, crf, profile=None, full_range=False, ten_bit=False):
    """The encoder settings of every stream this tool writes."""
    ctx.width, ctx.height = size
    if full_range:
        ctx.color_range = ColorRange.JPEG
    ctx.pix_fmt = "yuv420p10le" if ten_bit else "yuv420p"
    ctx.framerate = fractions.Fraction(rate, 1)
    ctx.time_base = fractions.Fraction(1, rate)
    ctx.gop_size = gop
    ctx.max_b_frames = bframes
    ctx.thread_count = 1
    if codec == "h264":
        ctx.options = {"bf": str(bframes), "sc_threshold": "0", "keyint_min": str(gop), "crf": str(crf)}
        if profile:
            ctx.options = {**ctx.options, "profile": profile}
    elif codec == "av1":
        # SVT-AV1: a key frame every `gop` frames (no scene-change key frames); its default
        # prediction structure reorders frames as hidden frames within temporal units.
        ctx.options = {"crf": str(crf), "preset": "10", "svtav1-params": f"keyint={gop}:scd=0:lp=1"}
    else:
        ctx.options = {
            "crf": str(crf),
            "x265-params": f"bframes={bframes}:keyint={gop}:min-keyint={gop}:scenecut=0:log-level=error",
        }


def video_frame(img, full_range, ten_bit=False):
    """A PIL image as an FFmpeg frame (YUV 4:2:0 in full range when asked; else the encoder
    converts it to video range; 10 bits a sample when asked)."""
    frame = av.VideoFrame.from_image(img.convert("RGB"))
    if full_range:
        frame = frame.reformat(format="yuv420p", dst_color_range=ColorRange.JPEG)
    if ten_bit:
        frame = frame.reformat(format="yuv420p10le")
    return frame


def encode(frames, codec, gop, bframes, rate, crf, profile=None, full_range=False, ten_bit=False):
    """The access units (bytes, presentation index, keyframe) of `frames` (PIL images of one size)."""
    ctx = av.CodecContext.create(CODECS[codec], "w")
    configure(ctx, frames[0].size, codec, gop, bframes, rate, crf, profile, full_range, ten_bit)
    units = []
    for i, img in enumerate(frames):
        frame = video_frame(img, full_range, ten_bit)
        frame.pts = i
        units.extend((bytes(p), p.pts, p.is_keyframe) for p in ctx.encode(frame))
    units.extend((bytes(p), p.pts, p.is_keyframe) for p in ctx.encode(None))
    return units


def encode_mp4(frames, path, codec, gop, bframes, rate, crf, fragmented=False, profile=None, full_range=False):
    """Encode `frames` with libx264 (libx265, libsvtav1) into the MP4 file `path` (FFmpeg's
    muxer: avcC parameter sets, length-prefixed samples; av1C for AV1), then read it back: the
    access units (bytes, presentation time in ns from 0, keyframe) in Annex B, as FFmpeg's
    h264_mp4toannexb (hevc_mp4toannexb) filter gives them; AV1 samples as they are."""
    options = {"movflags": "frag_keyframe+empty_moov"} if fragmented else {}
    with av.open(str(path), "w", format="mp4", options=options) as out:
        stream = out.add_stream(CODECS[codec], rate=rate)
        configure(stream.codec_context, frames[0].size, codec, gop, bframes, rate, crf, profile, full_range)
        for i, img in enumerate(frames):
            frame = video_frame(img, full_range)
            frame.pts = i
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
    units = []
    with av.open(str(path)) as inp:
        stream = inp.streams.video[0]
        packets = [p for p in inp.demux(stream) if p.size]
        if codec != "av1":
            # AV1 samples are already temporal units, as the schema carries them.
            bsf = BitStreamFilterContext({"h264": "h264_mp4toannexb", "h265": "hevc_mp4toannexb"}[codec], stream)
            packets = [q for p in packets for q in bsf.filter(p)] + list(bsf.filter(None))
        for p in packets:
            ns = p.pts * stream.time_base * 1_000_000_000
            assert ns.denominator == 1, "presentation time not a whole number of ns"
            units.append((bytes(p), int(ns), p.is_keyframe))
    return units


# The JSON form of foxglove.CompressedVideo (https://docs.foxglove.dev/docs/sdk/schemas/compressed-video).
JSON_SCHEMA = {
    "title": "foxglove.CompressedVideo",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}


def write_json(f, topic, codec, timed):
    """The access units `timed` ((log time, (sec, nsec), data)) as JSON messages."""
    w = JsonWriter(f)
    w.start()
    schema = w.register_schema("foxglove.CompressedVideo", "jsonschema", json.dumps(JSON_SCHEMA).encode())
    channel = w.register_channel(topic, "json", schema)
    for t, (sec, nsec), data in timed:
        msg = {
            "timestamp": {"sec": sec, "nsec": nsec},
            "frame_id": "camera",
            "data": base64.b64encode(data).decode(),
            "format": codec,
        }
        w.add_message(channel, log_time=t, data=json.dumps(msg).encode(), publish_time=t)
    w.finish()


def ffmpeg_frames(codec, units):
    """FFmpeg's decoding of `units` from the first keyframe, one thread: its frames in output
    order."""
    units = units[next(i for i, (_, _, key) in enumerate(units) if key) :]
    ctx = av.CodecContext.create(DECODERS[codec], "r")
    ctx.thread_type = "NONE"
    ctx.thread_count = 1
    for data in [d for d, _, _ in units] + [None]:
        yield from ctx.decode(av.Packet(data) if data is not None else None)


def write_luma(codec, units, out):
    """The luma planes of FFmpeg's frames, concatenated."""
    planes = []
    for frame in ffmpeg_frames(codec, units):
        y = frame.planes[0]
        raw = bytes(y)
        planes.append(b"".join(raw[r * y.line_size : r * y.line_size + frame.width] for r in range(frame.height)))
    out.write_bytes(b"".join(planes))


def write_rgb(codec, units, out):
    """FFmpeg's frames in RGB (its swscale conversion, BT.601 video range) as lossless PNGs
    `frame-00000.png`, ... in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(ffmpeg_frames(codec, units)):
        frame.to_image().save(out / f"frame-{k:05d}.png")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", type=pathlib.Path)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--codec", choices=sorted(CODECS), default="h264")
    ap.add_argument("--gop", type=int, default=30)
    ap.add_argument("--bframes", type=int, default=0)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--topic", default="/camera/video")
    ap.add_argument("--rate", type=int, default=10)
    ap.add_argument("--crf", type=int, default=23, help="quality (lower is better; 23: x264's default)")
    ap.add_argument("--luma", type=pathlib.Path)
    ap.add_argument("--rgb", type=pathlib.Path, help="also write FFmpeg's decoded frames as PNGs into this folder")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--size", help="resize the frames to WxH first (even numbers)")
    ap.add_argument("--full-range", action="store_true", help="encode in full range (luma 0..255, signalled in the SPS)")
    ap.add_argument("--ten-bit", action="store_true", help="encode 10 bits a sample (yuv420p10le)")
    ap.add_argument("--profile", help="H.264 profile (libx264's: baseline, main, high; default high)")
    ap.add_argument("--fragmented", action="store_true", help="--mp4: a fragmented MP4 (moof boxes, empty moov)")
    ap.add_argument("--mp4", type=pathlib.Path, help="encode into this MP4 and take the MCAP's stream from it")
    a = ap.parse_args()
    paths = sorted(p for p in a.images.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not paths:
        sys.exit(f"{a.images}: no frames")
    frames = [Image.open(p) for p in paths]
    if a.size:
        w, h = (int(v) for v in a.size.split("x"))
        frames = [f.convert("RGB").resize((w, h)) for f in frames]
    step = 1_000_000_000 // a.rate
    if a.mp4:
        units = encode_mp4(
            frames, a.mp4, a.codec, a.gop, a.bframes, a.rate, a.crf, a.fragmented, a.profile, a.full_range
        )
        # Log time and header stamp: the MP4's presentation time, from 1 s.
        timed = [
            (1_000_000_000 + ns, divmod(1_000_000_000 + ns, 1_000_000_000), data) for data, ns, _ in units[a.first :]
        ]
    else:
        units = encode(frames, a.codec, a.gop, a.bframes, a.rate, a.crf, a.profile, a.full_range, a.ten_bit)
        # Decode order is the order of the messages; the log time is the decode slot, the header
        # stamp the presentation time (they differ only with B-frames).
        timed = [
            (1_000_000_000 + k * step, divmod(1_000_000_000 + pts * step, 1_000_000_000), data)
            for k, (data, pts, _) in enumerate(units[a.first :], start=a.first)
        ]
    with open(a.out, "wb") as f:
        if a.json:
            write_json(f, a.topic, a.codec, timed)
        else:
            w = Writer(f)
            for t, (sec, nsec), data in timed:
                msg = CompressedVideo(frame_id="camera", data=data, format=a.codec)
                msg.timestamp.seconds, msg.timestamp.nanos = sec, nsec
                w.write_message(topic=a.topic, message=msg, log_time=t, publish_time=t)
            w.finish()
    if a.luma:
        write_luma(a.codec, units[a.first:], a.luma)
    if a.rgb:
        write_rgb(a.codec, units[a.first:], a.rgb)
    print(f"{a.out}: {len(units) - a.first} access units ({a.codec}, gop {a.gop}, {a.bframes} B-frames)")


if __name__ == "__main__":
    main()
