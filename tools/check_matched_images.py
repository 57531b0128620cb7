#!/usr/bin/env python3
"""Independent check of `semseq run --matched-images` with Python `mcap`, `mcap-protobuf-support`
and Pillow (none of semseq's code).

    python3 tools/check_matched_images.py OUT_DIR REFERENCE.mcap QUERY.mcap --max-side N [--tolerance T]

For a run without --every, --skip-bad-frames or a cut-off input (frame k = the k-th message of
the image channel). Reads OUT_DIR/query.semseq.mcap (CRCs validated) and decodes every message
of /semseq/query_image and /semseq/<method>/matched_image from the file's own protobuf
descriptors (foxglove.CompressedImage), and checks:

- the query image of query k is logged at query frame k's log time (header stamp too), `jpeg`,
  frame_id `query`; each matched image at the log time of a /semseq/<method>/match message whose
  reference_index r is not null (one image per such match, none where it is null), frame_id
  `reference`;
- every JPEG decodes (Pillow) to the size of the downscale rule of docs/foxglove.md, re-derived
  here: the longer side becomes N when it exceeds N, the shorter round(short * N / long);
- its pixels are those of the frame it shows: the source frame decoded independently (Pillow for
  compressed images, the raw bytes for foxglove.RawImage mono8/rgb8/bgr8), resized with Pillow's
  bilinear filter, within a mean absolute error of T (default 3.0 levels of 255: JPEG loss), and
  the matched image is closer to reference frame r than to any reference frame more than 5 frames
  away (the image is the one the match names, not a neighbour's).

Prints the largest errors and the JPEG sizes; exits 1 on the first problem.
"""
import argparse
import base64
import io
import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
import numpy as np
from PIL import Image


def fail(msg):
    print(f"check_matched_images: FAIL: {msg}")
    sys.exit(1)


def messages(path):
    """{topic: [(schema, channel, message, decoded or None)]} in log-time order; protobuf decoded."""
    factory = DecoderFactory()
    decoders = {}
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            decoded = None
            if channel.message_encoding == "protobuf":
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for("protobuf", schema)
                decoded = decoders[schema.id](message.data)
            elif channel.message_encoding == "json":
                decoded = json.loads(message.data)
            out.setdefault(channel.topic, []).append((schema, channel, message, decoded))
    return out


def source_frames(path):
    """The RGB frames of the recording's one image channel, in log-time order: [(log_time, PIL image)]."""
    frames = []
    for topic, msgs in messages(path).items():
        name = msgs[0][0].name if msgs[0][0] else ""
        if name not in ("foxglove.CompressedImage", "foxglove.RawImage"):
            continue
        if frames:
            fail(f"{path}: more than one image channel")
        for schema, channel, message, m in msgs:
            if isinstance(m, dict):  # JSON form: data base64
                data = base64.b64decode(m["data"])
                get = m.get
            else:
                data = bytes(m.data)
                get = lambda k, d=None, m=m: getattr(m, k, d)
            if name == "foxglove.CompressedImage":
                img = Image.open(io.BytesIO(data)).convert("RGB")
            else:
                w, h, enc, step = int(get("width")), int(get("height")), get("encoding"), int(get("step") or 0)
                bpp = {"mono8": 1, "rgb8": 3, "bgr8": 3}.get(enc)
                if bpp is None:
                    fail(f"{path}: raw encoding {enc} is not supported by this checker")
                step = step or w * bpp
                rows = b"".join(data[y * step : y * step + w * bpp] for y in range(h))
                mode = {"mono8": "L", "rgb8": "RGB", "bgr8": "RGB"}[enc]
                img = Image.frombytes(mode, (w, h), rows)
                if enc == "bgr8":
                    b, g, r = img.split()
                    img = Image.merge("RGB", (r, g, b))
                img = img.convert("RGB")
            frames.append((message.log_time, img))
    if not frames:
        fail(f"{path}: no foxglove image channel")
    return frames


def thumbnail_size(w, h, n):
    long = max(w, h)
    if long <= n:
        return w, h
    return max(1, round_half_up(w * n, long)), max(1, round_half_up(h * n, long))


def round_half_up(num, den):
    return (2 * num + den) // (2 * den)


def pixels(img):
    return np.asarray(img, dtype=np.int16)


def mae(a, b):
    """Mean absolute difference of two RGB images (PIL) of the same size."""
    if a.size != b.size:
        fail(f"sizes differ: {a.size} against {b.size}")
    return float(np.abs(pixels(a) - pixels(b)).mean())


def jpeg_of(m, topic, t):
    if m.format != "jpeg":
        fail(f"{topic} at {t}: format {m.format!r}, expected jpeg")
    stamp = m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos
    if stamp != t:
        fail(f"{topic}: header stamp {stamp} at log time {t}")
    data = bytes(m.data)
    if not data.startswith(b"\xff\xd8"):
        fail(f"{topic} at {t}: not a JPEG")
    return Image.open(io.BytesIO(data)).convert("RGB"), len(data)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("query", type=Path)
    ap.add_argument("--max-side", type=int, required=True)
    ap.add_argument("--tolerance", type=float, default=3.0)
    a = ap.parse_args()

    side = a.max_side
    thumb = lambda img: img.resize(thumbnail_size(*img.size, side), Image.BILINEAR)
    refs = [(t, thumb(img)) for t, img in source_frames(a.reference)]
    queries = [(t, thumb(img)) for t, img in source_frames(a.query)]
    out = messages(a.out_dir / "query.semseq.mcap")

    # Every reference thumbnail in one array when they have one size (for the nearest-frame check).
    stack = np.stack([pixels(img) for _, img in refs]) if len({img.size for _, img in refs}) == 1 else None
    worst, sizes = {"query": 0.0}, []
    qimgs = out.get("/semseq/query_image")
    if qimgs is None or len(qimgs) != len(queries):
        fail(f"/semseq/query_image: {0 if qimgs is None else len(qimgs)} messages for {len(queries)} query frames")
    for k, ((_, ch, msg, m), (t, want)) in enumerate(zip(qimgs, queries)):
        if msg.log_time != t:
            fail(f"/semseq/query_image message {k} at {msg.log_time}, query frame {k} at {t}")
        if m.frame_id != "query":
            fail(f"/semseq/query_image: frame_id {m.frame_id!r}")
        img, n = jpeg_of(m, ch.topic, t)
        sizes.append(n)
        e = mae(img, want)
        if e > a.tolerance:
            fail(f"/semseq/query_image {k}: mean error {e:.2f} against the query frame (tolerance {a.tolerance})")
        worst["query"] = max(worst["query"], e)

    methods = sorted(t.split("/")[2] for t in out if t.startswith("/semseq/") and t.endswith("/match"))
    if not methods:
        fail("no /semseq/<method>/match channel")
    for method in methods:
        topic = f"/semseq/{method}/matched_image"
        named = {msg.log_time: m["reference_index"] for _, _, msg, m in out[f"/semseq/{method}/match"]}
        defined = {t: r for t, r in named.items() if r is not None}
        got = out.get(topic, [])
        if len(got) != len(defined):
            fail(f"{topic}: {len(got)} messages for {len(defined)} matches with a reference_index")
        worst[method] = 0.0
        for _, ch, msg, m in got:
            t = msg.log_time
            if t not in defined:
                fail(f"{topic}: a message at {t}, where /semseq/{method}/match names no reference frame")
            if m.frame_id != "reference":
                fail(f"{topic}: frame_id {m.frame_id!r}")
            r = defined[t]
            img, n = jpeg_of(m, topic, t)
            sizes.append(n)
            e = mae(img, refs[r][1])
            if e > a.tolerance:
                fail(f"{topic} at {t}: mean error {e:.2f} against reference frame {r} (tolerance {a.tolerance})")
            far = [i for i in range(len(refs)) if abs(i - r) > 5]
            if far and stack is not None and img.size == refs[r][1].size:
                errors = np.abs(stack[far] - pixels(img)[None]).mean(axis=(1, 2, 3))
                if errors.min() <= e:
                    i = far[int(errors.argmin())]
                    fail(f"{topic} at {t}: closer to reference frame {i} than to {r} ({errors.min():.2f} <= {e:.2f})")
            worst[method] = max(worst[method], e)

    w, h = queries[0][1].size
    print(
        f"check_matched_images: OK: {len(qimgs)} query and "
        + ", ".join(f"{len(out.get(f'/semseq/{m}/matched_image', []))} {m}" for m in methods)
        + f" matched images; first query {w}x{h}; largest mean error "
        + ", ".join(f"{k} {v:.2f}" for k, v in worst.items())
        + f"; JPEG {min(sizes)}..{max(sizes)} bytes, mean {sum(sizes) / len(sizes):.0f}"
    )


if __name__ == "__main__":
    main()
