//! Bytes through semseq's video decoders, as the access units of one stream: H.264 (OpenH264)
//! and AV1 (rav1d), to luma and to colour, and the header readers `semseq info` counts
//! keyframes with. The input is split into access units at each `0xA5 0x5A` pair (an arbitrary
//! separator, so a corpus entry is a whole stream). Any outcome but a panic or an abort is
//! fine. Seeds: the access units of `tools/write_video.py` streams, joined by the separator.
#![no_main]

use libfuzzer_sys::fuzz_target;
use semseq::input::video::{is_keyframe, Codec, VideoDecoder};

fuzz_target!(|data: &[u8]| {
    let mut units = Vec::new();
    let mut start = 0;
    for i in 0..data.len().saturating_sub(1) {
        if data[i] == 0xA5 && data[i + 1] == 0x5A && i >= start {
            units.push(&data[start..i]);
            start = i + 2;
        }
    }
    units.push(&data[start.min(data.len())..]);
    for codec in [Codec::H264, Codec::Av1] {
        let Ok(mut grey) = VideoDecoder::new(codec) else { return };
        let Ok(mut colour) = VideoDecoder::new(codec) else { return };
        for unit in &units {
            let _ = is_keyframe(codec, unit);
            let _ = grey.decode(unit);
            let _ = colour.decode_rgb(unit);
        }
    }
});
