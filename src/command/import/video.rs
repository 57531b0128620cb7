//! `semseq import VIDEO.mp4`: an MP4 with H.264 or AV1 video -> a traversal recording of
//! `foxglove.CompressedVideo` messages, one access unit per frame, never re-encoded
//! ([`super::mp4`]).
//!
//! Decisions (documented in docs/import.md):
//! - Log times are the MP4's own presentation times from `--start` (frame 0 at `--start`), or
//!   `--times` (one per frame, decoding order); `--rate` is a folder's and is refused.
//! - `--every N` cannot drop access units (inter frames depend on earlier ones): every access
//!   unit is stored and N is recorded as image-channel metadata [`EVERY_METADATA`], which
//!   `semseq run` applies to the decoded frames. Attributes and ground truth go with the kept
//!   frames, as for folders.
//! - `--crop` is recorded as for folders; `--glob` selects files of a folder and is refused.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use super::mp4::Mp4Video;
use super::{check_crop, csv, read_ground_truth, Extras, ImportOptions, Timing};
use crate::display::{display_path, file_name};
use crate::error::{Error, Result};
use crate::format::{CROP_METADATA, EVERY_METADATA, IMPORT_METADATA};
use crate::output::recording::{ImageEncoding, TraversalWriter};
use crate::setting::Setting;

/// What a video import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoImportReport {
    /// The recording written.
    pub out: PathBuf,
    /// The MP4 file imported.
    pub video: PathBuf,
    /// Its track that was imported.
    pub track_id: u32,
    /// The track's codec.
    pub codec: crate::input::video::Codec,
    /// The image topic written.
    pub topic: String,
    /// Frames (access units) written: all of the track's.
    pub frames: usize,
    /// How many of them are keyframes (access units with an IDR slice, AV1 key frames: where
    /// decoding can start).
    pub keyframes: usize,
    /// The `--every` recorded: `semseq run` keeps `frames.div_ceil(every)` of them.
    pub every: usize,
    /// Coded size (width, height).
    pub frame_size: (u32, u32),
    /// Log time of the first frame (ns).
    pub first_time: u64,
    /// Log time of the last frame (ns).
    pub last_time: u64,
    /// The attributes, ground truth and crop written with the frames.
    pub extras: Extras,
}

/// Import the H.264 or AV1 track of the MP4 file `opts.folder`; see the module documentation.
pub fn import_video(opts: &ImportOptions) -> Result<VideoImportReport> {
    validate(opts)?;
    let target = super::prepare_output(opts)?;
    let mut video = Mp4Video::open(&opts.folder)?;
    let n = video.frames();
    if let Some(reason) =
        crate::input::image::over_budget(video.size.0.into(), video.size.1.into(), opts.max_frame_pixels)
    {
        return Err(Error::VideoFile { path: opts.folder.clone(), reason });
    }
    check_crop(opts.crop, video.size)?;
    let times = match &opts.timing {
        Timing::Stamps { start_ns } => shifted(video.times_ns(), *start_ns)?,
        Timing::Times(p) => csv::read_times(p, n)?,
        Timing::Rate { .. } => unreachable!("refused above"),
    };
    let attributes = opts.attributes.as_deref().map(|p| csv::read_attribute_csv(p, n)).transpose()?;
    let kept = n.div_ceil(opts.every);
    let truth = read_ground_truth(opts, kept)?;
    let channel_meta = channel_metadata(opts);
    let labels: Option<Vec<String>> = attributes.as_ref().map(|a| a.labels.clone().unwrap_or_default());
    let mut w = TraversalWriter::create_with_metadata(
        target.staging(),
        &opts.topic,
        ImageEncoding::VideoProtobuf,
        &channel_meta,
        labels.as_deref(),
    )?;
    if truth.is_some() {
        w.add_ground_truth_channel()?;
    }
    let progress = crate::progress::bar(n as u64, &format!("importing {}", display_path(&opts.folder)));
    let (mut truth_rows, mut keyframes) = (0, 0);
    for (i, &t) in times.iter().enumerate() {
        let unit = video.sample(i)?;
        // Keyframes as the decoder sees them: IDR slices, AV1 key frames (not the MP4's
        // sync-sample marks).
        let key = crate::input::video::is_keyframe(video.codec(), &unit);
        keyframes += usize::from(key);
        if i == 0 && !key {
            log::warn!(
                "{}: frame 0 is not a keyframe: semseq run skips the frames before the first one",
                display_path(&opts.folder)
            );
        }
        w.compressed_video(t, &unit, video.codec().name())?;
        if i % opts.every == 0 {
            let j = i / opts.every;
            if let Some(a) = &attributes {
                w.attributes(t, &a.rows[i])?;
            }
            if let Some(refs) = truth.as_ref().and_then(|gt| gt.correct.get(j)).filter(|r| !r.is_empty()) {
                w.ground_truth(t, j, refs)?;
                truth_rows += 1;
            }
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    w.metadata(IMPORT_METADATA, &import_metadata(opts, &video, kept))?;
    w.finish()?;
    target.commit(&[])?;
    Ok(VideoImportReport {
        out: opts.out.clone(),
        video: opts.folder.clone(),
        track_id: video.track_id,
        codec: video.codec(),
        topic: opts.topic.clone(),
        frames: n,
        keyframes,
        every: opts.every,
        frame_size: video.size,
        first_time: times[0],
        last_time: times[n - 1],
        extras: Extras::new(attributes, truth.map(|_| truth_rows), opts.crop),
    })
}

/// The settings of a folder import checked, and those only a folder has refused.
fn validate(opts: &ImportOptions) -> Result<()> {
    super::validate(opts)?;
    let invalid = |m: crate::setting::Message| Err(Error::InvalidSetting(m));
    if opts.glob.is_some() {
        return invalid(crate::msg![Setting::Glob, " selects the files of a folder; a video file is imported whole"]);
    }
    if let Timing::Rate { .. } = opts.timing {
        return invalid(crate::msg![
            Setting::ImportRate,
            " is a folder's frame rate; a video has its frames' own times (replace them with ",
            Setting::Times,
            ")"
        ]);
    }
    Ok(())
}

/// The image channel's metadata: the crop and the `--every` that `semseq run` applies.
fn channel_metadata(opts: &ImportOptions) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::new();
    if let Some([x0, y0, x1, y1]) = opts.crop {
        meta.insert(CROP_METADATA.to_string(), format!("{x0},{y0},{x1},{y1}"));
    }
    if opts.every > 1 {
        meta.insert(EVERY_METADATA.to_string(), opts.every.to_string());
    }
    meta
}

/// The video's times (ns after its first frame) from `start_ns`.
fn shifted(times: Vec<u64>, start_ns: u64) -> Result<Vec<u64>> {
    times.into_iter().map(|t| start_ns.checked_add(t)).collect::<Option<_>>().ok_or_else(|| {
        Error::InvalidSetting(crate::msg![Setting::ImportStart, " and the video's times give log times beyond 2^64 ns"])
    })
}

/// The `semseq.import` metadata record of a video import.
fn import_metadata(opts: &ImportOptions, video: &Mp4Video, kept: usize) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        meta.insert(k.to_string(), v);
    };
    put("semseq_version", env!("CARGO_PKG_VERSION").into());
    put("video", file_name(&opts.folder));
    put("track", video.track_id.to_string());
    put("every", opts.every.to_string());
    put("frames", video.frames().to_string());
    put("kept_frames", kept.to_string());
    match &opts.timing {
        Timing::Stamps { start_ns } => put("start", crate::display::format_time(*start_ns)),
        Timing::Times(p) => put("times_file", file_name(p)),
        Timing::Rate { .. } => {}
    }
    super::input_metadata(opts, &mut meta);
    meta
}

impl fmt::Display for VideoImportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "video:       {}: {} track {}, {}x{}, {} frames ({} keyframes)",
            display_path(&self.video),
            match self.codec {
                crate::input::video::Codec::Av1 => "AV1",
                _ => "H.264",
            },
            self.track_id,
            self.frame_size.0,
            self.frame_size.1,
            self.frames,
            self.keyframes
        )?;
        writeln!(
            f,
            "frames:      {} access units on {} (foxglove.CompressedVideo, protobuf; as in the file, not re-encoded)",
            self.frames, self.topic
        )?;
        if self.every > 1 {
            writeln!(
                f,
                "every:       {} recorded as channel metadata {EVERY_METADATA}: semseq run decodes every access unit \
                 and keeps {} frames",
                self.every,
                self.frames.div_ceil(self.every)
            )?;
        }
        writeln!(
            f,
            "log times:   {} .. {} s",
            crate::display::format_time(self.first_time),
            crate::display::format_time(self.last_time)
        )?;
        self.extras.fmt(f)?;
        write!(f, "wrote {}", display_path(&self.out))
    }
}
