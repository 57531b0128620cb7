//! What the user named as a recording, and the one opener for it ([`open_input`]).
//!
//! A side (`--reference`, `--query`, `semseq info`'s file) is one or more paths
//! ([`InputSpec`]), each an MCAP file, a ROS 2 bag directory (`metadata.yaml`, storage `mcap` or
//! `sqlite3`: [`ros2_bag`], [`sqlite`]), a directory of `.mcap` files or a ROS 1 `.bag`
//! ([`ros1_bag`]), and optionally a time window ([`TimeWindow`]). One plain MCAP file without a
//! window is memory-mapped as before ([`Recording::open`]); anything else is transcoded into ONE
//! in-memory MCAP ([`merge`]): channels unified by (topic, schema name, schema encoding, message
//! encoding), messages of all files merged stably by log time, then handed to
//! [`Recording::from_bytes`], so every stage after the container is unchanged. ROS 1 messages
//! stay ROS 1 serialized (schema encoding `ros1msg`, message encoding `ros1`), as `mcap convert`
//! writes them; header stamps are not touched.

pub mod merge;
pub mod ros1_bag;
pub mod ros2_bag;
pub mod sqlite;
pub mod window;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::input::recording::Recording;
use crate::setting::Setting;

pub use window::TimeWindow;

/// One side's input as the user named it: one or more paths read as one traversal, and an
/// optional time window.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputSpec {
    /// The paths, in the order given (each an MCAP file, a bag directory, a directory of `.mcap`
    /// files or a ROS 1 `.bag`). Never empty.
    pub paths: Vec<PathBuf>,
    /// The time window (`--reference-range` / `--query-range`), when given.
    pub window: Option<TimeWindow>,
}

impl InputSpec {
    /// One path, no window.
    pub fn file(path: impl Into<PathBuf>) -> Self {
        InputSpec { paths: vec![path.into()], window: None }
    }

    /// The first path (what messages and the run metadata's `*_file` entry name).
    pub fn first(&self) -> &Path {
        &self.paths[0]
    }

    /// The name that stands for the input in messages: its path, or its paths joined by ` + `.
    pub fn display_name(&self) -> PathBuf {
        if self.paths.len() == 1 {
            return self.paths[0].clone();
        }
        let names: Vec<String> = self.paths.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        PathBuf::from(names.join(" + "))
    }

    /// Whether the input is exactly what semseq read before bags: one path and no window (the
    /// run metadata records `*_files` and `*_range` only otherwise).
    pub fn is_single(&self) -> bool {
        self.paths.len() == 1 && self.window.is_none()
    }

    /// Whether the input is one MCAP file read as it is (no bag, no window): what `--embed`
    /// can copy.
    pub fn is_plain_mcap(&self) -> bool {
        self.is_single() && matches!(expand(self.first()).as_deref(), Ok([Source::Mcap(p)]) if p == self.first())
    }
}

impl From<PathBuf> for InputSpec {
    fn from(p: PathBuf) -> Self {
        InputSpec::file(p)
    }
}

impl From<&Path> for InputSpec {
    fn from(p: &Path) -> Self {
        InputSpec::file(p)
    }
}

impl From<&PathBuf> for InputSpec {
    fn from(p: &PathBuf) -> Self {
        InputSpec::file(p)
    }
}

impl From<&InputSpec> for InputSpec {
    fn from(s: &InputSpec) -> Self {
        s.clone()
    }
}

/// One file to read, after the paths are expanded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// An MCAP file (also a split file of a ROS 2 bag with `mcap` storage).
    Mcap(PathBuf),
    /// A ROS 2 sqlite3 file (`.db3`).
    Sqlite(PathBuf),
    /// A ROS 1 bag (format 2.0).
    Ros1(PathBuf),
}

impl Source {
    /// The file.
    pub fn path(&self) -> &Path {
        match self {
            Source::Mcap(p) | Source::Sqlite(p) | Source::Ros1(p) => p,
        }
    }
}

/// The first bytes of an sqlite3 database file (sqlite.org, "Database File Format", 1.3).
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";
/// The first line of a ROS 1 bag (ROS wiki, "Bags/Format/2.0").
pub const ROSBAG_MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// The files one path stands for: a directory with `metadata.yaml` is a ROS 2 bag (its files in
/// the listed order), another directory its `.mcap` files in name order; a regular file by its
/// first bytes (MCAP, a ROS 1 bag, an sqlite3 file) or its `.bag` extension, else MCAP (whose
/// reader names what is wrong); anything else (a FIFO, a device) is left to the MCAP reader,
/// which refuses it without opening it.
pub fn expand(path: &Path) -> Result<Vec<Source>> {
    let meta = std::fs::metadata(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    if meta.is_dir() {
        if path.join(ros2_bag::METADATA).exists() {
            return ros2_bag::sources(path);
        }
        return mcap_directory(path);
    }
    if !meta.is_file() {
        // A FIFO, socket or device: never opened here; the MCAP reader refuses it by its kind.
        return Ok(vec![Source::Mcap(path.to_path_buf())]);
    }
    let head = read_head(path);
    if head.starts_with(crate::input::MCAP_MAGIC) {
        return Ok(vec![Source::Mcap(path.to_path_buf())]);
    }
    if head.starts_with(ROSBAG_MAGIC) || path.extension().is_some_and(|e| e == "bag") {
        return Ok(vec![Source::Ros1(path.to_path_buf())]);
    }
    if head.starts_with(SQLITE_MAGIC) {
        return Ok(vec![Source::Sqlite(path.to_path_buf())]);
    }
    Ok(vec![Source::Mcap(path.to_path_buf())])
}

fn read_head(path: &Path) -> Vec<u8> {
    use std::io::Read;
    let mut head = Vec::with_capacity(16);
    if let Ok(f) = std::fs::File::open(path) {
        let _ = f.take(16).read_to_end(&mut head);
    }
    head
}

/// A directory without `metadata.yaml`: its `.mcap` files in name order, read as one traversal.
/// One with `.db3` files (a ROS 2 sqlite3 bag that lost its metadata) or without `.mcap` files
/// is refused.
fn mcap_directory(dir: &Path) -> Result<Vec<Source>> {
    let io = |source| Error::Io { path: dir.to_path_buf(), source };
    let mut mcaps = Vec::new();
    let mut db3 = false;
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let p = entry.map_err(io)?.path();
        match p.extension().and_then(|e| e.to_str()) {
            Some("mcap") if p.is_file() => mcaps.push(p),
            Some("db3") => db3 = true,
            _ => {}
        }
    }
    mcaps.sort();
    if db3 || mcaps.is_empty() {
        let what = if db3 { "holds .db3 files" } else { "holds no .mcap file" };
        return Err(Error::Bag {
            path: dir.to_path_buf(),
            reason: format!(
                "a directory without {} {what}: not a ROS 2 bag (restore its metadata.yaml, e.g. with `ros2 bag reindex`) nor a folder of MCAP files",
                ros2_bag::METADATA
            ),
        });
    }
    Ok(mcaps.into_iter().map(Source::Mcap).collect())
}

/// Open what `spec` names as one recording: one plain MCAP file without a window is mapped
/// ([`Recording::open`]); everything else is transcoded into one in-memory MCAP
/// ([`merge::transcode`]), named by [`InputSpec::display_name`].
pub fn open_input(spec: &InputSpec) -> Result<Recording> {
    if spec.paths.is_empty() {
        return Err(Error::InvalidSetting(crate::msg!["no input file given (", Setting::Reference, ")"]));
    }
    for (i, p) in spec.paths.iter().enumerate() {
        let same = |q: &PathBuf| {
            q == p || std::fs::canonicalize(q).ok().is_some_and(|c| Some(c) == std::fs::canonicalize(p).ok())
        };
        if spec.paths[..i].iter().any(same) {
            return Err(Error::Bag {
                path: p.clone(),
                reason: "given twice for one side: each file of a traversal is read once".into(),
            });
        }
    }
    let mut sources = Vec::new();
    let mut kinds = Vec::new();
    for p in &spec.paths {
        let s = expand(p)?;
        kinds.push(describe(p, &s));
        sources.extend(s);
    }
    if let ([Source::Mcap(p)], None) = (&sources[..], &spec.window) {
        if p == spec.first() {
            return Recording::open(p);
        }
    }
    let name = spec.display_name();
    let bytes = merge::transcode(&sources, spec.window.as_ref(), &name)?;
    let mut rec = Recording::from_bytes(&name, bytes)?;
    let mut what = kinds.join(" + ");
    if let Some(w) = &spec.window {
        what.push_str(&format!(", time window {}", w.text));
    }
    rec.set_container(what);
    Ok(rec)
}

/// What `path` is, in words, for `semseq info` (`sources`: its files).
fn describe(path: &Path, sources: &[Source]) -> String {
    let files = |n: usize| if n == 1 { "1 file".to_string() } else { format!("{n} files") };
    match sources {
        [Source::Mcap(p)] if p == path => "MCAP file".into(),
        [Source::Ros1(_)] => "ROS 1 bag".into(),
        [Source::Sqlite(p)] if p == path => "ROS 2 sqlite3 file".into(),
        [Source::Sqlite(_), ..] => format!("ROS 2 bag directory (sqlite3 storage, {})", files(sources.len())),
        _ if path.join(ros2_bag::METADATA).exists() => {
            format!("ROS 2 bag directory (mcap storage, {})", files(sources.len()))
        }
        _ => format!("directory of {} MCAP files", sources.len()),
    }
}

/// [`open_input`] of one path.
pub fn open_path(path: &Path) -> Result<Recording> {
    open_input(&InputSpec::file(path))
}
