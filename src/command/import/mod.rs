//! `semseq import`: an image folder or an MP4 video -> a traversal recording.
//!
//! A video file (H.264 or AV1 in MP4) is imported by [`import_video`] (module `video`): its access units
//! are copied into `foxglove.CompressedVideo` messages; what follows is about folders.
//!
//! OpenSeqSLAM, OpenSeqSLAM2 and the public place-recognition data sets ship a traversal as a
//! folder of numbered image files. [`import_folder`] packs such a folder into the MCAP recording
//! `semseq run` reads: one `foxglove.CompressedImage` (protobuf) message per image with the
//! encoded bytes copied as they are (never re-encoded: `semseq run` sees exactly the files'
//! pixels), optionally the scene attributes (`semseq.SceneAttributes` on `/scene_attributes`)
//! and the ground truth (`semseq.GroundTruth` on `/semseq/ground_truth`) alongside, and a
//! metadata record `semseq.import` saying how the file was made.
//!
//! Decisions (documented in docs/import.md):
//! - Files are taken in natural order (`Image2.jpg` before `Image10.jpg`, see [`natural_cmp`]);
//!   `--glob` selects by file name with `*`, `?` and `[...]` ([`Glob`]); hidden files only match a
//!   pattern that starts with a dot; sub-folders are not entered.
//! - The codec is read from the bytes (magic), not from the extension. Files that are not JPEG,
//!   PNG or WebP (a README, a CSV, `Thumbs.db`, a BMP) are skipped with a warning: data-set
//!   folders routinely hold such files. A file that looks like an image but whose header cannot
//!   be read, or whose size differs from the first image's, is an error (`semseq run` needs one
//!   size). Only headers are read: a file damaged further in fails later, in `semseq run`.
//! - "Per image" CSVs (`--times`, `--attributes`) have one row per selected image (after
//!   `--glob`, before `--every`) in natural file order; `--rate` is the folder's frame rate, so
//!   with `--every N` the kept frames are N / rate apart. The ground truth indexes the imported
//!   frames (after `--every`), exactly as `semseq run --ground-truth` reads it.
//! - `--crop` cannot be applied without re-encoding, so it is validated against the image size
//!   and recorded as image-channel metadata `semseq.crop`; the images are stored whole, and
//!   `semseq run` crops each decoded frame to it before the resize
//!   ([`crate::input::SourceCrop::Recorded`]).

mod csv;
mod folder;
mod glob;
mod mp4;
mod video;

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use crate::display::file_name;
use crate::display::{display_name, display_path};
use crate::error::{Error, Result};
use crate::evaluate::GroundTruth;
use crate::format::{CROP_METADATA, GROUND_TRUTH_TOPIC, IMPORT_METADATA};
use crate::input::ground_truth::GroundTruthRows;
use crate::output::commit::{Input, Target};
use crate::output::recording::{ImageEncoding, TraversalWriter};
use crate::setting::Setting;
pub use csv::parse_seconds;
use csv::AttributeTable;
use folder::ImageFile;
pub use glob::{natural_cmp, Glob};
pub use video::{import_video, VideoImportReport};

/// Default image topic (the one `tools/pack_images.py` writes too).
pub const DEFAULT_TOPIC: &str = "/camera/image/compressed";
/// Default topic of an imported video.
pub const DEFAULT_VIDEO_TOPIC: &str = "/camera/video";

/// Where the log times come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Timing {
    /// The folder's frame rate (Hz) and the log time of its first image (ns): image k of the
    /// selection is logged at `start_ns + round(k * 1e9 / hz)`.
    Rate {
        /// Images per second.
        hz: f64,
        /// Log time of the first selected image, ns since the Unix epoch.
        start_ns: u64,
    },
    /// A CSV with one time in seconds (decimal, to the nanosecond) per selected image (per
    /// frame of a video).
    Times(PathBuf),
    /// A video's own presentation times, frame 0 at `start_ns` (ns since the Unix epoch).
    Stamps {
        /// Log time of the first frame.
        start_ns: u64,
    },
}

/// A `semseq import` request.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// The image folder, or the video file ([`import_video`]).
    pub folder: PathBuf,
    /// The recording to write.
    pub out: PathBuf,
    /// File-name pattern (`--glob`); `None`: every file.
    pub glob: Option<String>,
    /// Where the log times come from.
    pub timing: Timing,
    /// Keep every N-th image (1: all).
    pub every: usize,
    /// Image topic.
    pub topic: String,
    /// Scene-attribute CSV: one row of D numbers in [0, 1] per selected image, optional header.
    pub attributes: Option<PathBuf>,
    /// Ground-truth CSV (the forms `semseq run --ground-truth` reads), indexing the imported frames.
    pub ground_truth: Option<PathBuf>,
    /// `x0,y0,x1,y1` (0-based, inclusive, source pixels), recorded as channel metadata only.
    pub crop: Option<[usize; 4]>,
    /// Replace `out` if it exists.
    pub force: bool,
    /// `--max-frame-pixels`: images whose header declares more pixels are refused (what
    /// `semseq run` would refuse to decode).
    pub max_frame_pixels: u64,
}

impl ImportOptions {
    /// All images of `folder`, at 1 Hz from log time 0, on [`DEFAULT_TOPIC`].
    pub fn new(folder: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        ImportOptions {
            folder: folder.into(),
            out: out.into(),
            glob: None,
            timing: Timing::Rate { hz: 1.0, start_ns: 0 },
            every: 1,
            topic: DEFAULT_TOPIC.to_string(),
            attributes: None,
            ground_truth: None,
            crop: None,
            force: false,
            max_frame_pixels: crate::input::image::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
}

impl ImportOptions {
    /// The whole video `video`, its own times from log time 0, on [`DEFAULT_VIDEO_TOPIC`]
    /// ([`import_video`]).
    pub fn video(video: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        ImportOptions {
            timing: Timing::Stamps { start_ns: 0 },
            topic: DEFAULT_VIDEO_TOPIC.to_string(),
            ..ImportOptions::new(video, out)
        }
    }
}

/// What [`import`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub enum Imported {
    /// An image folder.
    Folder(ImportReport),
    /// A video file.
    Video(VideoImportReport),
}

impl fmt::Display for Imported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Imported::Folder(r) => r.fmt(f),
            Imported::Video(r) => r.fmt(f),
        }
    }
}

/// Import `opts.folder`: an MP4 video file ([`import_video`]) when it is a file, else an image
/// folder ([`import_folder`]). A file that is not an MP4 is refused.
pub fn import(opts: &ImportOptions) -> Result<Imported> {
    if !opts.folder.is_file() {
        return import_folder(opts).map(Imported::Folder);
    }
    if !mp4::looks_like_mp4(&opts.folder)? {
        return Err(Error::VideoFile {
            path: opts.folder.clone(),
            reason: "is neither a folder of images nor an MP4 video (it does not start with an ftyp box)".into(),
        });
    }
    import_video(opts).map(Imported::Video)
}

/// A file that matched `--glob` but was not imported.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedFile {
    /// The file's name in the folder.
    pub name: String,
    /// Why it was skipped.
    pub reason: String,
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The recording written.
    pub out: PathBuf,
    /// The folder imported.
    pub folder: PathBuf,
    /// The image topic written.
    pub topic: String,
    /// Images selected (matching `--glob`, JPEG/PNG/WebP), before `--every`.
    pub images: usize,
    /// Frames written (after `--every`).
    pub frames: usize,
    /// The first file written.
    pub first_file: String,
    /// The last file written.
    pub last_file: String,
    /// Entries matching `--glob` that are not JPEG, PNG or WebP files: other files, and devices,
    /// FIFOs, sockets, links to directories and broken links (never opened).
    pub skipped: Vec<SkippedFile>,
    /// Frames per codec (`jpeg`, `png`, `webp`).
    pub formats: BTreeMap<String, usize>,
    /// Size of every frame (width, height).
    pub frame_size: (u32, u32),
    /// Log time of the first frame (ns).
    pub first_time: u64,
    /// Log time of the last frame (ns).
    pub last_time: u64,
    /// The attributes, ground truth and crop written with the frames.
    pub extras: Extras,
}

fn validate(opts: &ImportOptions) -> Result<()> {
    let invalid = |m: crate::setting::Message| Err(Error::InvalidSetting(m));
    if opts.every == 0 {
        return invalid(crate::msg![Setting::Every, " must be at least 1"]);
    }
    if let Timing::Rate { hz, .. } = opts.timing {
        if !(hz.is_finite() && hz > 0.0) {
            return invalid(crate::msg![
                Setting::ImportRate,
                format!(" must be a positive number of images per second, not {hz}")
            ]);
        }
    }
    if opts.topic.is_empty() {
        return invalid(crate::msg![Setting::ImportTopic, " must not be empty"]);
    }
    if let Some([x0, y0, x1, y1]) = opts.crop {
        if x1 < x0 || y1 < y0 {
            return invalid(crate::msg![
                Setting::ImportCrop,
                format!(" {x0},{y0},{x1},{y1}: expected x0 <= x1 and y0 <= y1 (inclusive corners)")
            ]);
        }
    }
    Ok(())
}

/// Import an image folder into a traversal recording; see the module documentation for the rules.
/// The recording is written next to `opts.out` and renamed into place when complete.
pub fn import_folder(opts: &ImportOptions) -> Result<ImportReport> {
    validate(opts)?;
    // The output is checked first: a new file, or with force one semseq wrote; never an input.
    let target = prepare_output(opts)?;
    let glob = Glob::new(opts.glob.as_deref().unwrap_or("*"))?;
    let (images, skipped) = folder::select_images(&opts.folder, &glob)?;
    // Times, attributes and ground truth, all checked before anything is written.
    let times = log_times(&opts.timing, images.len())?;
    let attributes = opts.attributes.as_deref().map(|p| csv::read_attribute_csv(p, images.len())).transpose()?;
    let kept: Vec<usize> = (0..images.len()).step_by(opts.every).collect();
    let truth = read_ground_truth(opts, kept.len())?;
    // Write into a staging file next to the output, then rename it into place.
    let mut w = start_recording(opts, &target, attributes.as_ref(), truth.is_some())?;
    let frames = Frames { images: &images, kept: &kept, times: &times, attributes: attributes.as_ref() };
    let written = write_frames(&mut w, opts, &frames, truth.as_ref())?;
    w.metadata(IMPORT_METADATA, &import_metadata(opts, &glob, images.len(), kept.len()))?;
    w.finish()?;
    target.commit(&[])?;
    let (first, last) = (kept[0], *kept.last().expect("at least one frame"));
    Ok(ImportReport {
        out: opts.out.clone(),
        folder: opts.folder.clone(),
        topic: opts.topic.clone(),
        images: images.len(),
        frames: kept.len(),
        first_file: images[first].name.clone(),
        last_file: images[last].name.clone(),
        skipped,
        formats: written.formats,
        frame_size: written.frame_size,
        first_time: times[first],
        last_time: times[last],
        extras: Extras::new(attributes, truth.map(|_| written.truth_rows), opts.crop),
    })
}

/// The output file checked and staged: a new file, or (with `force`) one semseq wrote, and
/// never one of the import's inputs (the folder or video, the CSVs).
fn prepare_output(opts: &ImportOptions) -> Result<Target> {
    let mut inputs = vec![Input::new(Setting::Folder, &opts.folder)];
    if let Timing::Times(p) = &opts.timing {
        inputs.push(Input::new(Setting::Times, p));
    }
    for (setting, p) in [(Setting::ImportAttributes, &opts.attributes), (Setting::GroundTruth, &opts.ground_truth)] {
        if let Some(p) = p {
            inputs.push(Input::new(setting, p));
        }
    }
    Target::prepare_file(&opts.out, Setting::OutFile, "import", opts.force, inputs)
}

/// The log time of each of the `n` selected images (ns).
fn log_times(timing: &Timing, n: usize) -> Result<Vec<u64>> {
    match timing {
        Timing::Rate { hz, start_ns } => (0..n)
            .map(|k| start_ns.checked_add((k as f64 * 1e9 / hz).round() as u64))
            .collect::<Option<_>>()
            .ok_or_else(|| {
                Error::InvalidSetting(crate::msg![
                    Setting::ImportStart,
                    " and ",
                    Setting::ImportRate,
                    " give log times beyond 2^64 ns"
                ])
            }),
        Timing::Times(path) => csv::read_times(path, n),
        Timing::Stamps { .. } => Err(Error::InvalidSetting(crate::msg![
            "a folder's images have no times of their own: give ",
            Setting::ImportRate,
            " or ",
            Setting::Times
        ])),
    }
}

/// The ground truth of the `kept` imported frames; its query indices count them (the reference
/// is not known here).
fn read_ground_truth(opts: &ImportOptions, kept: usize) -> Result<Option<GroundTruth>> {
    let Some(path) = &opts.ground_truth else { return Ok(None) };
    let gt = GroundTruthRows::read(path)?.within(kept, None).map_err(|e| match e {
        Error::GroundTruth { path, reason } if opts.every > 1 => Error::GroundTruth {
            path,
            reason: format!(
                "{reason} imported; with {}, its query indices count the kept frames",
                crate::msg![Setting::Every].worded()
            ),
        },
        e => e,
    })?;
    Ok(Some(gt))
}

/// The staging recording with its image channel (the crop as channel metadata), and the
/// attribute and ground-truth channels when there are such.
fn start_recording(
    opts: &ImportOptions,
    target: &Target,
    attributes: Option<&AttributeTable>,
    truth: bool,
) -> Result<TraversalWriter> {
    let mut channel_meta = BTreeMap::new();
    if let Some([x0, y0, x1, y1]) = opts.crop {
        channel_meta.insert(CROP_METADATA.to_string(), format!("{x0},{y0},{x1},{y1}"));
    }
    let labels: Option<Vec<String>> = attributes.map(|a| a.labels.clone().unwrap_or_default());
    let mut w = TraversalWriter::create_with_metadata(
        target.staging(),
        &opts.topic,
        ImageEncoding::CompressedProtobuf,
        &channel_meta,
        labels.as_deref(),
    )?;
    if truth {
        w.add_ground_truth_channel()?;
    }
    Ok(w)
}

/// The selected images and what goes with each: `kept[j]` is the image of frame j.
struct Frames<'a> {
    images: &'a [ImageFile],
    kept: &'a [usize],
    times: &'a [u64],
    attributes: Option<&'a AttributeTable>,
}

/// What [`write_frames`] wrote.
struct Written {
    formats: BTreeMap<String, usize>,
    frame_size: (u32, u32),
    truth_rows: usize,
}

/// One image message per kept frame, its bytes as they are, with its attributes and ground
/// truth; every frame checked against the first one's size (and the crop) first.
fn write_frames(
    w: &mut TraversalWriter,
    opts: &ImportOptions,
    frames: &Frames,
    truth: Option<&GroundTruth>,
) -> Result<Written> {
    let progress = crate::progress::bar(frames.kept.len() as u64, &format!("importing {}", display_path(&opts.folder)));
    let mut formats: BTreeMap<String, usize> = BTreeMap::new();
    let mut first: Option<(u32, u32, usize)> = None;
    let mut truth_rows = 0;
    for (j, &k) in frames.kept.iter().enumerate() {
        let img = &frames.images[k];
        let bytes = std::fs::read(&img.path).map_err(|source| Error::Io { path: img.path.clone(), source })?;
        let size = folder::frame_size(img, &bytes, opts.max_frame_pixels)?;
        match first {
            None => {
                check_crop(opts.crop, size)?;
                first = Some((size.0, size.1, k));
            }
            Some(f) => same_size(img, size, f, frames.images)?,
        }
        let t = frames.times[k];
        let codec = folder::codec_name(img.format);
        w.compressed_image(t, &bytes, codec)?;
        *formats.entry(codec.to_string()).or_insert(0) += 1;
        if let Some(a) = frames.attributes {
            w.attributes(t, &a.rows[k])?;
        }
        if let Some(refs) = truth.and_then(|gt| gt.correct.get(j)).filter(|r| !r.is_empty()) {
            w.ground_truth(t, j, refs)?;
            truth_rows += 1;
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    let (fw, fh, _) = first.expect("at least one frame");
    Ok(Written { formats, frame_size: (fw, fh), truth_rows })
}

/// The crop must fit the images (checked on the first one; all have its size).
fn check_crop(crop: Option<[usize; 4]>, size: (u32, u32)) -> Result<()> {
    let Some([x0, y0, x1, y1]) = crop else { return Ok(()) };
    if x1 >= size.0 as usize || y1 >= size.1 as usize {
        return Err(Error::InvalidSetting(crate::msg![
            Setting::ImportCrop,
            format!(
                " {x0},{y0},{x1},{y1} does not fit the {}x{} images (x1 <= {}, y1 <= {})",
                size.0,
                size.1,
                size.0 - 1,
                size.1 - 1
            )
        ]));
    }
    Ok(())
}

/// Every frame has the size of the first, image `k0`: `semseq run` needs one size.
fn same_size(img: &ImageFile, size: (u32, u32), (w0, h0, k0): (u32, u32, usize), images: &[ImageFile]) -> Result<()> {
    if (w0, h0) == size {
        return Ok(());
    }
    Err(Error::ImageFile {
        path: img.path.clone(),
        reason: format!(
            "is {}x{} but {} is {w0}x{h0}; semseq run needs frames of one size (select files with {})",
            size.0,
            size.1,
            display_name(&images[k0].name),
            crate::msg![Setting::Glob].worded()
        ),
    })
}

/// The `semseq.import` metadata record: how the recording was made.
fn import_metadata(opts: &ImportOptions, glob: &Glob, images: usize, frames: usize) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        meta.insert(k.to_string(), v);
    };
    put("semseq_version", env!("CARGO_PKG_VERSION").into());
    put("folder", file_name(&opts.folder));
    put("glob", glob.as_str().into());
    put("every", opts.every.to_string());
    put("images", images.to_string());
    put("frames", frames.to_string());
    match &opts.timing {
        Timing::Rate { hz, start_ns } => {
            put("rate_hz", hz.to_string());
            put("start", crate::display::format_time(*start_ns));
        }
        Timing::Times(p) => put("times_file", file_name(p)),
        Timing::Stamps { .. } => {}
    }
    input_metadata(opts, &mut meta);
    meta
}

/// The `semseq.import` entries of the attribute and ground-truth files and the crop.
fn input_metadata(opts: &ImportOptions, meta: &mut BTreeMap<String, String>) {
    if let Some(p) = &opts.attributes {
        meta.insert("attributes_file".into(), file_name(p));
    }
    if let Some(p) = &opts.ground_truth {
        meta.insert("ground_truth_file".into(), file_name(p));
    }
    if let Some([x0, y0, x1, y1]) = opts.crop {
        meta.insert("crop".into(), format!("{x0},{y0},{x1},{y1}"));
    }
}

impl fmt::Display for ImportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let formats: Vec<String> = self.formats.iter().map(|(k, n)| format!("{n} {k}")).collect();
        writeln!(
            f,
            "images:      {} in {} (natural order), {} imported: {} .. {}",
            self.images,
            display_path(&self.folder),
            self.frames,
            display_name(&self.first_file),
            display_name(&self.last_file)
        )?;
        writeln!(
            f,
            "frames:      {} x {}x{} ({}) on {} (foxglove.CompressedImage, protobuf; bytes as in the files)",
            self.frames,
            self.frame_size.0,
            self.frame_size.1,
            formats.join(", "),
            self.topic
        )?;
        writeln!(
            f,
            "log times:   {} .. {} s",
            crate::display::format_time(self.first_time),
            crate::display::format_time(self.last_time)
        )?;
        self.extras.fmt(f)?;
        if !self.skipped.is_empty() {
            let names: Vec<String> = self.skipped.iter().take(5).map(|s| display_name(&s.name)).collect();
            let more = if self.skipped.len() > 5 { ", ..." } else { "" };
            let n = self.skipped.len();
            writeln!(
                f,
                "skipped:     {n} {} not JPEG, PNG or WebP files: {}{more}",
                if n == 1 { "entry that is" } else { "entries that are" },
                names.join(", ")
            )?;
        }
        write!(f, "wrote {}", display_path(&self.out))
    }
}

/// What an import (folder or video) wrote besides the frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Extras {
    /// D, when an attribute CSV was given.
    pub attribute_dims: Option<usize>,
    /// The attribute names of the CSV's header, when it has one.
    pub attribute_labels: Option<Vec<String>>,
    /// Query frames with ground truth, when `--ground-truth` was given.
    pub ground_truth_rows: Option<usize>,
    /// The crop recorded as channel metadata, if any.
    pub crop: Option<[usize; 4]>,
}

impl Extras {
    fn new(attributes: Option<AttributeTable>, ground_truth_rows: Option<usize>, crop: Option<[usize; 4]>) -> Self {
        Extras {
            attribute_dims: attributes.as_ref().map(|a| a.rows[0].len()),
            attribute_labels: attributes.and_then(|a| a.labels),
            ground_truth_rows,
            crop,
        }
    }
}

/// The report lines of the attributes, ground truth and crop.
impl fmt::Display for Extras {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(d) = self.attribute_dims {
            let labels = self.attribute_labels.as_ref().map_or("no names".to_string(), |l| {
                let mut s = l.iter().take(6).cloned().collect::<Vec<_>>().join(", ");
                if l.len() > 6 {
                    s.push_str(", ...");
                }
                format!("names {s}")
            });
            writeln!(f, "attributes:  D = {d} on /scene_attributes ({labels})")?;
        }
        if let Some(n) = self.ground_truth_rows {
            writeln!(f, "ground truth: {n} query frames on {GROUND_TRUTH_TOPIC}")?;
        }
        if let Some([x0, y0, x1, y1]) = self.crop {
            writeln!(
                f,
                "crop:        {x0},{y0},{x1},{y1} recorded as channel metadata {CROP_METADATA} (the bytes are copied \
                 whole; semseq run crops each decoded frame to it before the resize)"
            )?;
        }
        Ok(())
    }
}
