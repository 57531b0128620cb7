//! MCAP bytes -> frames -> preprocessed images -> attributes (recorded and image-statistics),
//! as `semseq run` reads a traversal. Any outcome but a panic or an abort is fine.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use semseq::attributes::SourceKind;
use semseq::input::{read_recording, ReadOptions, Recording};
use semseq::params::{Params, Preset};

fuzz_target!(|data: &[u8]| {
    let pre = Params::preset(Preset::Paper).preprocess;
    let Ok(rec) = Recording::from_bytes(Path::new("fuzz.mcap"), data.to_vec()) else { return };
    for need_attributes in [true, false] {
        // The second pass also takes the other decoding paths: skipping bad frames, DCT-scaled JPEG.
        let opts = ReadOptions {
            need_attributes,
            every: 1,
            skip_bad_frames: !need_attributes,
            jpeg_scaled_decode: !need_attributes,
            ..Default::default()
        };
        if let Ok(t) = read_recording(&rec, &opts, &pre) {
            assert_eq!(t.images.len(), t.log_times.len());
            let _ = SourceKind::ImageStatistics.source(None, None, &Default::default()).map(|s| s.compute(&t));
        }
    }
});
