//! The library's typed errors. Messages speak in terms of the user's files and the library's
//! settings ([`Setting`]): [`Display`](std::fmt::Display) names a setting by its field, and
//! [`Error::render`] lets a front end word it (the `semseq` binary names the flag). Whether an
//! error is the input's fault or the run's is [`Error::kind`]; exit codes are the binary's.

use std::path::PathBuf;

use crate::display::display_path;
use crate::setting::{Message, Setting};

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Every way a semseq request can fail. Each variant says when it happens and what the user can
/// do; [`Error::kind`] says whose fault it is.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An input file or directory cannot be opened or read (missing, no permission, an I/O error).
    /// Check the path.
    #[error("cannot read {path}: {source}", path = display_path(.path))]
    Io {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An input path is a directory, FIFO, socket or device, not a regular file. Give a file.
    #[error("{path} is a {kind}, not a file", path = display_path(.path))]
    NotAFile {
        /// The file or directory the error is about.
        path: PathBuf,
        /// What the path is instead.
        kind: String,
    },
    /// An input does not start with the MCAP magic bytes: not an MCAP recording (convert it, or
    /// pack an image folder with `semseq import`).
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)", path = display_path(.path))]
    NotMcap {
        /// The file or directory the error is about.
        path: PathBuf,
    },
    /// An MCAP file whose records declare impossible sizes (e.g. a chunk whose uncompressed size
    /// cannot come from its compressed bytes), found before decompressing. Re-record or re-export it.
    #[error("{path}: damaged MCAP: {reason}", path = display_path(.path))]
    Damaged {
        /// The file or directory the error is about.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// An input file of 0 bytes.
    #[error("{path} is empty (0 bytes), not an MCAP recording", path = display_path(.path))]
    EmptyFile {
        /// The file or directory the error is about.
        path: PathBuf,
    },
    /// The MCAP reader rejects the file (a malformed record, a bad CRC, a cut-off file it cannot
    /// recover from); the message names the cause ([`mcap_reason`]).
    #[error("{path}: invalid MCAP: {}", mcap_reason(.source), path = display_path(.path))]
    Mcap {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: mcap::McapError,
    },
    /// The recording has no channel in an image schema semseq reads: record the camera in one of
    /// the schemas the message lists.
    #[error("{path}: no image channel (schemas read: foxglove.CompressedImage and foxglove.RawImage in protobuf or JSON, sensor_msgs Image and CompressedImage of ROS 2 and ROS 1); channels present: {}", list(.available), path = display_path(.path))]
    NoImageChannel {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The channels present, for the message.
        available: Vec<String>,
    },
    /// The recording has several image channels and none was named: pick one with `setting`.
    #[error("{}", self.render(&Setting::field_words))]
    AmbiguousImageChannel {
        /// The file or directory the error is about.
        path: PathBuf,
        /// How many image channels the recording has.
        count: usize,
        /// The setting that names the image topic.
        setting: Setting,
        /// The channels present, for the message.
        available: Vec<String>,
    },
    /// A topic named by a setting is not in the recording: give one of `available`.
    #[error("{}", self.render(&Setting::field_words))]
    TopicNotFound {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The setting that named the topic.
        setting: Setting,
        /// What the topic was to carry (`image`, `attribute`).
        kind: String,
        /// The channels present, for the message.
        available: Vec<String>,
    },
    /// The named topic is in a schema semseq cannot read as `kind`: name another topic.
    #[error(
        "{path}: topic {topic:?} has schema {schema:?} (encoding {encoding:?}), which semseq cannot read as {kind}",
        path = display_path(.path)
    )]
    UnsupportedSchema {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The channel's schema name.
        schema: String,
        /// The channel's message encoding.
        encoding: String,
        /// What the topic was to carry (`image`, `attribute`).
        kind: String,
    },
    /// The image channel has no messages.
    #[error("{path}: image channel {topic:?} has no messages", path = display_path(.path))]
    NoFrames {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
    },
    /// A frame cannot be decoded (corrupt image bytes, a size that does not match its data, too
    /// many pixels). Repair the recording, or skip such frames ([`ReadOptions::skip_bad_frames`](crate::input::ReadOptions::skip_bad_frames)).
    #[error("{path}: frame {index} on {topic:?} (log time {log_time} ns): {reason}", path = display_path(.path))]
    BadFrame {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The 0-based index of the message (frame) on its channel.
        index: usize,
        /// Its MCAP log time, nanoseconds.
        log_time: u64,
        /// Why the frame cannot be decoded.
        reason: String,
    },
    /// The frames of one traversal differ in size; SeqSLAM compares images of one size.
    #[error("{path}: frames differ in size: frame 0 is {first:?}, frame {index} is {other:?} (width, height)", path = display_path(.path))]
    FrameSizeMismatch {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The first frame whose size differs from frame 0's.
        index: usize,
        /// Frame 0's (width, height).
        first: (usize, usize),
        /// That frame's (width, height).
        other: (usize, usize),
    },
    /// The semantic method (Garg et al. 2017, Section III-B) needs the scene attributes of the
    /// reference and its recording has no `semseq.SceneAttributes` channel: name one with the
    /// attribute topic setting, give attributes from elsewhere, or run the vanilla method only.
    #[error("{}", self.render(&Setting::field_words))]
    NoAttributeChannel {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The method that needs them (`semantic`).
        method: String,
    },
    /// An attribute message cannot be used: not `semseq.SceneAttributes` JSON, a length unlike
    /// the first message's, values that are not finite, outside [0, 1] after the transform, or all
    /// zero ([`check_probabilities`](crate::model::check_probabilities)). The message may name the
    /// attribute transform setting.
    #[error("{path}: attribute message {index} on {topic:?}: {reason}", path = display_path(.path))]
    BadAttributes {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The 0-based index of the message on its channel.
        index: usize,
        /// What is wrong with the message (settings in it worded by the installed wording).
        reason: String,
    },
    /// Kept frames without an attribute vector of the same log time or header time: record one
    /// vector per frame.
    #[error("{path}: {missing} of {total} frames have no {what} vector (neither the same log time nor the same header time), e.g. log times {examples:?} ns", path = display_path(.path))]
    MissingAttributes {
        /// The file or directory the error is about.
        path: PathBuf,
        /// Frames without a vector.
        missing: usize,
        /// What the vectors are: `attribute` or `descriptor`.
        what: &'static str,
        /// Frames kept.
        total: usize,
        /// The log times of a few of them.
        examples: Vec<u64>,
    },
    /// Neither log times nor header stamps tell the attribute vectors and frames apart, so they
    /// cannot be paired: record distinct log times, or a distinct `timestamp` per vector and header
    /// stamp per frame.
    #[error("{path}: {what}s on {topic:?}: log times do not tell the messages apart ({vectors} {what} vectors and {frames} frames share their log time with another) and header stamps cannot stand in (a vector without `timestamp`, a frame without a header stamp, or a stamp used twice): cannot tell which vector belongs to which frame", path = display_path(.path))]
    AmbiguousAttributes {
        /// The file or directory the error is about.
        path: PathBuf,
        /// The attribute channel's topic.
        topic: String,
        /// What the vectors are: `attribute` or `descriptor`.
        what: &'static str,
        /// Attribute vectors that share their log time with another.
        vectors: usize,
        /// Frames that share their log time with another.
        frames: usize,
    },
    /// A traversal keeps fewer frames than the sequence length ds, so no sequence of
    /// OpenSeqSLAM's search fits (`doFindMatches.m`): lower `search.ds` or use a longer traversal.
    #[error("{}", self.render(&Setting::field_words))]
    TooFewFrames {
        /// The traversal's recording.
        path: PathBuf,
        /// Frames kept.
        frames: usize,
        /// The sequence length ds after OpenSeqSLAM's rounding up to even (`doFindMatches.m`).
        ds: usize,
    },
    /// A recording cut off before its first complete chunk: nothing to read.
    #[error("{path} is cut off before its first complete chunk (no end magic, no summary): no message to recover", path = display_path(.path))]
    NothingRecovered {
        /// The file or directory the error is about.
        path: PathBuf,
    },
    /// A ROS bag or a folder of recordings that cannot be read as one: a bag directory without
    /// `metadata.yaml` or with a listed split file missing, a damaged sqlite3 file, a ROS 1 bag
    /// with a malformed record (see docs/inputs.md). The message names the file.
    #[error("{path}: {reason}", path = display_path(.path))]
    Bag {
        /// The file or directory the error is about.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// An invalid parameter or request whose message names no setting (e.g. the semantic method
    /// without the reference attributes, images of two sizes).
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// An invalid parameter whose message names settings (worded by [`Error::render`]).
    #[error("invalid parameter: {0}")]
    InvalidSetting(Message),
    /// The ground-truth file cannot be read as ground truth, or does not fit the traversals.
    #[error("ground truth {path}: {reason}", path = display_path(.path))]
    GroundTruth {
        /// The ground-truth file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// The given segmentation file (`segments`) is refused: a gap, an overlap, a row out of
    /// order, a frame past the last ([`SegmentsError`](crate::segment::file::SegmentsError)).
    #[error("{}", self.render(&Setting::field_words))]
    SegmentsFile {
        /// The segmentation file.
        path: PathBuf,
        /// What is wrong, and where in the file.
        #[source]
        source: crate::segment::file::SegmentsError,
    },
    /// The Gaussian-HMM segmentation of the reference failed (paper Section III-B; too few frames
    /// for N states, non-finite attributes or log-likelihood): [`HmmError`](crate::segment::hmm::HmmError).
    #[error("segmentation failed: {0}")]
    Hmm(#[from] crate::segment::hmm::HmmError),
    /// The output directory exists and replacing it was not asked for (`force`).
    #[error("{}", self.render(&Setting::field_words))]
    OutputExists {
        /// The output directory.
        path: PathBuf,
    },
    /// An output semseq will not write, even with `force` (e.g. a path whose parent is not a
    /// directory, or one that would replace something that is not semseq's output): choose another.
    #[error("{}", self.render(&Setting::field_words))]
    OutputRefused {
        /// The output refused.
        path: PathBuf,
        /// Why it is refused (it may name settings).
        reason: Message,
    },
    /// Writing an output file failed (disk full, no permission): the run failed.
    #[error("cannot write {path}: {source}", path = display_path(.path))]
    Write {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Writing an MCAP output failed in the MCAP writer (its cause chain is in the message).
    #[error("cannot write MCAP {path}: {}", chain(.source), path = display_path(.path))]
    McapWrite {
        /// The MCAP file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: mcap::McapError,
    },
    /// Writing the Rerun recording failed (or this build has no Rerun support).
    #[error("cannot write the Rerun recording {path}: {reason}", path = display_path(.path))]
    Rerun {
        /// The `.rrd` file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// An output file exists and replacing it was not asked for (`force`).
    #[error("{}", self.render(&Setting::field_words))]
    OutputFileExists {
        /// The output file.
        path: PathBuf,
    },
    /// The file-name pattern of an import (`glob`) is not a valid pattern.
    #[error("{}", self.render(&Setting::field_words))]
    BadGlob {
        /// The pattern as given.
        pattern: String,
        /// Why the pattern is invalid.
        reason: String,
    },
    /// An import found no JPEG, PNG or WebP image to pack: check the folder and `glob`.
    #[error("{}", self.render(&Setting::field_words))]
    NoImages {
        /// The folder searched.
        folder: PathBuf,
        /// The file-name pattern.
        glob: String,
        /// Files the pattern matched.
        matched: usize,
        /// Names of matched files that are not images.
        skipped: Vec<String>,
    },
    /// An image of an import cannot be used (an unreadable header, a size unlike the first
    /// image's).
    #[error("{path}: {reason}", path = display_path(.path))]
    ImageFile {
        /// The image file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// The video file of an import cannot be used (not an MP4, no H.264 track, B-frames, a
    /// damaged sample).
    #[error("{path}: {reason}", path = display_path(.path))]
    VideoFile {
        /// The video file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// A CSV of an import (log times, scene attributes) cannot be used.
    #[error("{}", self.render(&Setting::field_words))]
    ImportCsv {
        /// The setting that named the CSV.
        setting: Setting,
        /// The CSV file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// Drawing a plot failed: the run failed.
    #[error("cannot draw the plot {path}: {reason}", path = display_path(.path))]
    Plot {
        /// The plot file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// An attribute model cannot be loaded or run: not an ONNX model tract reads, an input or
    /// output the manifest must name, an unsupported shape, no ONNX Runtime library, a failed
    /// inference. The message may name settings (the model backend, its library).
    #[error("model {path}: {reason}", path = display_path(.path))]
    Model {
        /// The ONNX file.
        path: PathBuf,
        /// What is wrong (settings in it worded by the installed wording).
        reason: String,
    },
    /// The model's manifest `MODEL.json` is invalid ([`Manifest::parse`](crate::model::Manifest::parse)), or its labels do not
    /// match the model's D outputs.
    #[error("model manifest {path}: {reason}", path = display_path(.path))]
    ModelManifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// An attribute model's outputs for a frame cannot be used: a count unlike the first frame's,
    /// or values that are not in [0, 1] after the transform
    /// ([`finish_outputs`](crate::model::finish_outputs)).
    #[error("{path}: frame {index} (log time {log_time} ns): {reason}", path = display_path(.path))]
    BadModelOutput {
        /// The recording whose frame it is.
        path: PathBuf,
        /// The 0-based index of the frame.
        index: usize,
        /// Its MCAP log time, nanoseconds.
        log_time: u64,
        /// What is wrong, naming the model (settings in it worded by the installed wording).
        reason: String,
    },
    /// Per-frame descriptors (`--descriptor`, `semseq descriptors`) that cannot be used: a
    /// file of another kind or shape, a count that is not the frame count, vectors of mixed
    /// lengths, NaN or (for the cosine) all-zero vectors.
    #[error("descriptors {path}: {reason}", path = display_path(.path))]
    Descriptors {
        /// The file the descriptors come from (a `.npy`, an MCAP, a model or the recording).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A directory given as a finished run lacks what `semseq run` writes (e.g. the query
    /// sidecar, or its summary).
    #[error("{path} is not a finished semseq run directory: {reason}", path = display_path(.path))]
    NotARun {
        /// The directory.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// A partial output of a sharded run (`semseq run --query-shard K/N`) that `semseq merge`
    /// cannot use: not a part, cut off, from another run, a shard missing or given twice.
    #[error("shard part {path}: {reason}", path = display_path(.path))]
    Part {
        /// The part's directory.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// Two runs given to `semseq diff` cannot be compared (e.g. different traversals or methods).
    #[error("{golden} and {actual} are not comparable: {reason}", golden = display_path(.golden), actual = display_path(.actual))]
    NotComparable {
        /// The run compared against (the golden output).
        golden: PathBuf,
        /// The run compared.
        actual: PathBuf,
        /// Why they cannot be compared.
        reason: String,
    },
}

/// ", e.g. a.txt (not an image), ..." for [`Error::NoImages`].
fn skipped_note(skipped: &[String]) -> String {
    if skipped.is_empty() {
        String::new()
    } else {
        format!("; skipped, e.g. {}", skipped.iter().take(3).cloned().collect::<Vec<_>>().join(", "))
    }
}

/// An error and its causes, "a: b: c" (the mcap crate's I/O errors hide the cause, e.g. "File
/// too large", one level down).
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let s = c.to_string();
        if !out.contains(&s) {
            out.push_str(": ");
            out.push_str(&s);
        }
        cur = c.source();
    }
    out
}

/// What is wrong with an MCAP file, in words: the mcap crate's record parse errors say only
/// "Record parse failed" (the binrw cause is often empty), so the cause is named here.
pub fn mcap_reason(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Parse(b) => {
            let root = b.root_cause();
            let cause = if root.is_eof() {
                "a field runs past the end of its record".to_string()
            } else {
                root.to_string().trim().to_string()
            };
            // The field, from binrw's backtrace text (its types are not ours to name): the
            // outermost "While parsing field 'topic' in Channel".
            let field = b
                .to_string()
                .lines()
                .rev()
                .find_map(|l| {
                    let l = strip_ansi(l);
                    let at = l.find("While parsing field ")?;
                    Some(l[at + "While parsing ".len()..].trim().to_string())
                })
                .map_or(String::new(), |f| format!(" ({f})"));
            // The root cause's own text, without binrw's position suffix.
            let cause = cause.split(" at 0x").next().unwrap_or("").trim().to_string();
            if cause.is_empty() {
                format!("a record's fields are malformed{field}")
            } else {
                format!("a record's fields are malformed: {cause}{field}")
            }
        }
        e => chain(e),
    }
}

/// `s` without ANSI escape sequences (ESC [ ... letter).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

fn list(items: &[String]) -> String {
    if items.is_empty() {
        "(none)".to_string()
    } else {
        items.join(", ")
    }
}

/// Whose fault an [`Error`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A problem with the caller's input or settings: a file that cannot be read, a recording
    /// semseq cannot use, an invalid parameter, an output that may not be replaced.
    Input,
    /// The request was valid but the run failed: writing the outputs, or the numerics.
    Failed,
}

impl Error {
    /// Whose fault the error is: [`ErrorKind::Failed`] for a run that failed on valid input
    /// (writing, numerics), [`ErrorKind::Input`] for everything else.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::Hmm(_)
            | Error::Write { .. }
            | Error::McapWrite { .. }
            | Error::Rerun { .. }
            | Error::Plot { .. } => ErrorKind::Failed,
            _ => ErrorKind::Input,
        }
    }

    /// The message with each [`Setting`] it names worded by `word` (its `Display` words them
    /// with [`Setting::field`]). A front end passes its own names, e.g. the flags.
    pub fn render(&self, word: &dyn Fn(Setting) -> String) -> String {
        match self {
            Error::AmbiguousImageChannel { path, count, setting, available } => format!(
                "{}: {count} image channels, pick one with {}: {}",
                display_path(path),
                word(*setting),
                list(available)
            ),
            Error::TopicNotFound { path, topic, setting, kind, available } => format!(
                "{}: topic {topic:?} ({}) does not exist; {kind} channels present: {}",
                display_path(path),
                word(*setting),
                list(available)
            ),
            Error::NoAttributeChannel { path, method } => format!(
                "{}: no attribute channel (schema semseq.SceneAttributes) but {} {method} needs attributes of the reference; give {} or use {} vanilla",
                display_path(path),
                word(Setting::Method),
                word(Setting::AttributeTopic),
                word(Setting::Method)
            ),
            Error::TooFewFrames { path, frames, ds } => format!(
                "{}: {frames} frame{} kept, fewer than the sequence length ds = {ds} ({}): no sequence fits; lower {} or use a longer traversal",
                display_path(path),
                if *frames == 1 { "" } else { "s" },
                word(Setting::Ds),
                word(Setting::Ds)
            ),
            Error::InvalidSetting(m) => format!("invalid parameter: {}", m.render(word)),
            Error::OutputExists { path } => format!(
                "output directory {} already exists (give {} to replace it)",
                display_path(path),
                word(Setting::Force)
            ),
            Error::OutputRefused { path, reason } => {
                format!("refusing to write {}: {}", display_path(path), reason.render(word))
            }
            Error::OutputFileExists { path } => {
                format!("{} already exists (give {} to replace it)", display_path(path), word(Setting::Force))
            }
            Error::SegmentsFile { path, source } => {
                format!("{} {}: {source}", word(Setting::Segments), display_path(path))
            }
            Error::BadGlob { pattern, reason } => format!("{} {pattern:?}: {reason}", word(Setting::Glob)),
            Error::NoImages { folder, glob, matched, skipped } => format!(
                "{}: no JPEG, PNG or WebP image to import ({matched} files match {} {glob:?}{})",
                display_path(folder),
                word(Setting::Glob),
                skipped_note(skipped)
            ),
            Error::ImportCsv { setting, path, reason } => {
                format!("{} {}: {reason}", word(*setting), display_path(path))
            }
            e => e.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_parse_error_names_its_cause_and_field() {
        // A Channel record whose topic length runs past the record.
        let mut body = vec![1, 0, 1, 0];
        body.extend_from_slice(&0xffff_fff0u32.to_le_bytes());
        body.extend_from_slice(b"/cam");
        let e = mcap::parse_record(0x04, &body).unwrap_err();
        let m = mcap_reason(&e);
        assert_eq!(
            m,
            "a record's fields are malformed: a field runs past the end of its record (field 'topic' in Channel)"
        );
        let shown = Error::Mcap { path: "x.mcap".into(), source: e }.to_string();
        assert!(!shown.contains("Record parse failed") && !shown.contains('\n'), "{shown}");
    }

    #[test]
    fn settings_are_named_by_field_unless_the_caller_words_them() {
        let e = Error::TooFewFrames { path: "r.mcap".into(), frames: 1, ds: 16 };
        assert_eq!(
            e.to_string(),
            "r.mcap: 1 frame kept, fewer than the sequence length ds = 16 (search.ds): no sequence fits; lower search.ds or use a longer traversal"
        );
        let flagged = e.render(&|s| format!("--{}", s.field()));
        assert!(flagged.contains("(--search.ds)") && flagged.contains("lower --search.ds or"), "{flagged}");
        let e = Error::InvalidSetting(crate::msg![Setting::Window, " must be at least 2"]);
        assert_eq!(e.to_string(), "invalid parameter: enhance.window must be at least 2");
        assert_eq!(e.render(&|_| "R".into()), "invalid parameter: R must be at least 2");
        assert_eq!(e.kind(), ErrorKind::Input);
    }

    /// Every variant whose Display goes through `render` is rendered there (no recursion), and
    /// names its setting by the field unless worded otherwise.
    #[test]
    fn every_rendered_variant_renders() {
        let p = PathBuf::from("f");
        let errors = [
            Error::AmbiguousImageChannel { path: p.clone(), count: 2, setting: Setting::ImageTopic, available: vec![] },
            Error::TopicNotFound {
                path: p.clone(),
                topic: "/t".into(),
                setting: Setting::AttributeTopic,
                kind: "".into(),
                available: vec![],
            },
            Error::NoAttributeChannel { path: p.clone(), method: "semantic".into() },
            Error::OutputExists { path: p.clone() },
            Error::OutputFileExists { path: p.clone() },
            Error::OutputRefused { path: p.clone(), reason: crate::msg!["give ", Setting::Force] },
            Error::BadGlob { pattern: "[".into(), reason: "unclosed".into() },
            Error::NoImages { folder: p.clone(), glob: "*".into(), matched: 0, skipped: vec![] },
            Error::ImportCsv { setting: Setting::Times, path: p.clone(), reason: "r".into() },
        ];
        for e in errors {
            let shown = e.to_string();
            let worded = e.render(&|s| format!("<{}>", s.field()));
            assert!(
                !shown.contains("--") && worded.contains('<') && worded.replace(['<', '>'], "") == shown,
                "{shown} / {worded}"
            );
        }
    }
}
