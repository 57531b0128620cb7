//! The library's typed errors. Messages speak in terms of the user's files and the library's
//! settings ([`Setting`]): [`Display`](std::fmt::Display) names a setting by its field, and
//! [`Error::render`] lets a front end word it (the `semseq` binary names the flag). Whether an
//! error is the input's fault or the run's is [`Error::kind`]; exit codes are the binary's.

use std::path::PathBuf;

use crate::display::display_path;
use crate::setting::{Message, Setting};

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot read {path}: {source}", path = display_path(.path))]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is a {kind}, not a file", path = display_path(.path))]
    NotAFile { path: PathBuf, kind: String },
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)", path = display_path(.path))]
    NotMcap { path: PathBuf },
    #[error("{path}: damaged MCAP: {reason}", path = display_path(.path))]
    Damaged { path: PathBuf, reason: String },
    #[error("{path} is empty (0 bytes), not an MCAP recording", path = display_path(.path))]
    EmptyFile { path: PathBuf },
    #[error("{path}: invalid MCAP: {}", mcap_reason(.source), path = display_path(.path))]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("{path}: no image channel (schemas read: foxglove.CompressedImage and foxglove.RawImage in protobuf or JSON, sensor_msgs Image and CompressedImage of ROS 2 and ROS 1); channels present: {}", list(.available), path = display_path(.path))]
    NoImageChannel { path: PathBuf, available: Vec<String> },
    #[error("{}", self.render(&Setting::field_words))]
    AmbiguousImageChannel { path: PathBuf, count: usize, setting: Setting, available: Vec<String> },
    #[error("{}", self.render(&Setting::field_words))]
    TopicNotFound { path: PathBuf, topic: String, setting: Setting, kind: String, available: Vec<String> },
    #[error(
        "{path}: topic {topic:?} has schema {schema:?} (encoding {encoding:?}), which semseq cannot read as {kind}",
        path = display_path(.path)
    )]
    UnsupportedSchema { path: PathBuf, topic: String, schema: String, encoding: String, kind: String },
    #[error("{path}: image channel {topic:?} has no messages", path = display_path(.path))]
    NoFrames { path: PathBuf, topic: String },
    #[error("{path}: frame {index} on {topic:?} (log time {log_time} ns): {reason}", path = display_path(.path))]
    BadFrame { path: PathBuf, topic: String, index: usize, log_time: u64, reason: String },
    #[error("{path}: frames differ in size: frame 0 is {first:?}, frame {index} is {other:?} (width, height)", path = display_path(.path))]
    FrameSizeMismatch { path: PathBuf, index: usize, first: (usize, usize), other: (usize, usize) },
    #[error("{}", self.render(&Setting::field_words))]
    NoAttributeChannel { path: PathBuf, method: String },
    #[error("{path}: attribute message {index} on {topic:?}: {reason}", path = display_path(.path))]
    BadAttributes { path: PathBuf, topic: String, index: usize, reason: String },
    #[error("{path}: {missing} of {total} frames have no attribute vector (neither the same log time nor the same header time), e.g. log times {examples:?} ns", path = display_path(.path))]
    MissingAttributes { path: PathBuf, missing: usize, total: usize, examples: Vec<u64> },
    #[error("{path}: attributes on {topic:?}: log times do not tell the messages apart ({vectors} attribute vectors and {frames} frames share their log time with another) and header stamps cannot stand in (a vector without `timestamp`, a frame without a header stamp, or a stamp used twice): cannot tell which vector belongs to which frame", path = display_path(.path))]
    AmbiguousAttributes { path: PathBuf, topic: String, vectors: usize, frames: usize },
    #[error("{}", self.render(&Setting::field_words))]
    TooFewFrames { path: PathBuf, frames: usize, ds: usize },
    #[error("{path} is cut off before its first complete chunk (no end magic, no summary): no message to recover", path = display_path(.path))]
    NothingRecovered { path: PathBuf },
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// An invalid parameter whose message names settings (worded by [`Error::render`]).
    #[error("invalid parameter: {0}")]
    InvalidSetting(Message),
    #[error("ground truth {path}: {reason}", path = display_path(.path))]
    GroundTruth { path: PathBuf, reason: String },
    #[error("{}", self.render(&Setting::field_words))]
    SegmentsFile {
        path: PathBuf,
        #[source]
        source: crate::segment::file::SegmentsError,
    },
    #[error("segmentation failed: {0}")]
    Hmm(#[from] crate::segment::hmm::HmmError),
    #[error("{}", self.render(&Setting::field_words))]
    OutputExists { path: PathBuf },
    #[error("{}", self.render(&Setting::field_words))]
    OutputRefused { path: PathBuf, reason: Message },
    #[error("cannot write {path}: {source}", path = display_path(.path))]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write MCAP {path}: {}", chain(.source), path = display_path(.path))]
    McapWrite {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("cannot write the Rerun recording {path}: {reason}", path = display_path(.path))]
    Rerun { path: PathBuf, reason: String },
    #[error("{}", self.render(&Setting::field_words))]
    OutputFileExists { path: PathBuf },
    #[error("{}", self.render(&Setting::field_words))]
    BadGlob { pattern: String, reason: String },
    #[error("{}", self.render(&Setting::field_words))]
    NoImages { folder: PathBuf, glob: String, matched: usize, skipped: Vec<String> },
    #[error("{path}: {reason}", path = display_path(.path))]
    ImageFile { path: PathBuf, reason: String },
    #[error("{}", self.render(&Setting::field_words))]
    ImportCsv { setting: Setting, path: PathBuf, reason: String },
    #[error("cannot draw the plot {path}: {reason}", path = display_path(.path))]
    Plot { path: PathBuf, reason: String },
    #[error("model {path}: {reason}", path = display_path(.path))]
    Model { path: PathBuf, reason: String },
    #[error("model manifest {path}: {reason}", path = display_path(.path))]
    ModelManifest { path: PathBuf, reason: String },
    #[error("{path}: frame {index} (log time {log_time} ns): {reason}", path = display_path(.path))]
    BadModelOutput { path: PathBuf, index: usize, log_time: u64, reason: String },
    #[error("{path} is not a finished semseq run directory: {reason}", path = display_path(.path))]
    NotARun { path: PathBuf, reason: String },
    #[error("{golden} and {actual} are not comparable: {reason}", golden = display_path(.golden), actual = display_path(.actual))]
    NotComparable { golden: PathBuf, actual: PathBuf, reason: String },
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
