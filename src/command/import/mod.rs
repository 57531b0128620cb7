//! `semseq import`: an image folder -> a traversal recording.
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
//!   and recorded as image-channel metadata `semseq.crop`; the images are stored whole.

use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::display::{display_name, display_path};
use crate::error::{Error, Result};
use crate::format::{CROP_METADATA, GROUND_TRUTH_TOPIC, IMPORT_METADATA};
use crate::input::ground_truth::GroundTruthRows;
use crate::output::commit::{Input, Target};
use crate::output::recording::{ImageEncoding, TraversalWriter};
use crate::output::staging::file_name;

/// Default image topic (the one `tools/pack_images.py` writes too).
pub const DEFAULT_TOPIC: &str = "/camera/image/compressed";

/// Where the log times come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Timing {
    /// The folder's frame rate (Hz) and the log time of its first image (ns): image k of the
    /// selection is logged at `start_ns + round(k * 1e9 / hz)`.
    Rate { hz: f64, start_ns: u64 },
    /// A CSV with one time in seconds (decimal, to the nanosecond) per selected image.
    Times(PathBuf),
}

/// A `semseq import` request.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// The image folder.
    pub folder: PathBuf,
    /// The recording to write.
    pub out: PathBuf,
    /// File-name pattern (`--glob`); `None`: every file.
    pub glob: Option<String>,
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
            max_frame_pixels: crate::input::image_msg::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
}

/// A file that matched `--glob` but was not imported.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedFile {
    pub name: String,
    pub reason: String,
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    pub out: PathBuf,
    pub folder: PathBuf,
    pub topic: String,
    /// Images selected (matching `--glob`, JPEG/PNG/WebP), before `--every`.
    pub images: usize,
    /// Frames written (after `--every`).
    pub frames: usize,
    /// First and last file written.
    pub first_file: String,
    pub last_file: String,
    /// Entries matching `--glob` that are not JPEG, PNG or WebP files: other files, and devices,
    /// FIFOs, sockets, links to directories and broken links (never opened).
    pub skipped: Vec<SkippedFile>,
    /// Frames per codec (`jpeg`, `png`, `webp`).
    pub formats: BTreeMap<String, usize>,
    /// Size of every frame (width, height).
    pub frame_size: (u32, u32),
    /// Log times of the first and last frame (ns).
    pub first_time: u64,
    pub last_time: u64,
    /// D and the attribute names, when `--attributes` was given.
    pub attribute_dims: Option<usize>,
    pub attribute_labels: Option<Vec<String>>,
    /// Query frames with ground truth, when `--ground-truth` was given.
    pub ground_truth_rows: Option<usize>,
    pub crop: Option<[usize; 4]>,
}

// ---------------------------------------------------------------------------------------------
// File names: natural order and glob patterns.

/// Natural order of file names: runs of digits compare as numbers (`Image2` < `Image10`), the
/// rest byte-wise; names equal as numbers (`01` and `1`) fall back to byte order.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let split = |s: &[u8]| s.iter().position(|b| !b.is_ascii_digit()).unwrap_or(s.len());
                let (nx, ny) = (split(x), split(y));
                let trim = |s: &[u8]| {
                    let z = s.iter().position(|&b| b != b'0').unwrap_or(s.len());
                    s[z..].to_vec()
                };
                let (tx, ty) = (trim(&x[..nx]), trim(&y[..ny]));
                let ord = tx.len().cmp(&ty.len()).then_with(|| tx.cmp(&ty));
                if ord != Ordering::Equal {
                    return ord;
                }
                x = &x[nx..];
                y = &y[ny..];
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(d);
                }
                x = &x[1..];
                y = &y[1..];
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Token {
    Literal(char),
    AnyChar,
    Star,
    Class { negated: bool, ranges: Vec<(char, char)> },
}

/// A shell-style file-name pattern: `*` any run of characters, `?` one character, `[abc]`,
/// `[a-z]`, `[!0-9]` (or `[^0-9]`) one character of a set, `\` escapes the next character.
/// Matching is case-sensitive and on the whole name; a name starting with `.` only matches a
/// pattern starting with `.` (as in the shell).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Glob {
    pattern: String,
    tokens: Vec<Token>,
}

impl Glob {
    pub fn new(pattern: &str) -> Result<Self> {
        let bad = |reason: &str| Error::BadGlob { pattern: pattern.to_string(), reason: reason.to_string() };
        if pattern.is_empty() {
            return Err(bad("the pattern is empty"));
        }
        if pattern.contains('/') || pattern.contains(std::path::MAIN_SEPARATOR) {
            return Err(bad("it matches file names inside FOLDER, not paths; put the directory in FOLDER"));
        }
        let mut tokens = Vec::new();
        let mut chars = pattern.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '*' => {
                    if tokens.last() != Some(&Token::Star) {
                        tokens.push(Token::Star);
                    }
                }
                '?' => tokens.push(Token::AnyChar),
                '\\' => tokens.push(Token::Literal(chars.next().ok_or_else(|| bad("it ends with a lone \\"))?)),
                '[' => {
                    let negated = matches!(chars.peek(), Some('!') | Some('^'));
                    if negated {
                        chars.next();
                    }
                    let mut ranges = Vec::new();
                    let mut first = true;
                    loop {
                        let c = chars.next().ok_or_else(|| bad("a [ is not closed by ]"))?;
                        if c == ']' && !first {
                            break;
                        }
                        first = false;
                        let lo =
                            if c == '\\' { chars.next().ok_or_else(|| bad("a [ is not closed by ]"))? } else { c };
                        let mut hi = lo;
                        if chars.peek() == Some(&'-') {
                            let mut ahead = chars.clone();
                            ahead.next();
                            if let Some(&h) = ahead.peek().filter(|&&h| h != ']') {
                                chars.next();
                                chars.next();
                                hi = h;
                            }
                        }
                        if hi < lo {
                            return Err(bad(&format!("the range {lo}-{hi} is reversed")));
                        }
                        ranges.push((lo, hi));
                    }
                    tokens.push(Token::Class { negated, ranges });
                }
                c => tokens.push(Token::Literal(c)),
            }
        }
        Ok(Glob { pattern: pattern.to_string(), tokens })
    }

    pub fn as_str(&self) -> &str {
        &self.pattern
    }

    /// Whether a file name matches.
    pub fn matches(&self, name: &str) -> bool {
        let s: Vec<char> = name.chars().collect();
        if s.first() == Some(&'.') && self.tokens.first() != Some(&Token::Literal('.')) {
            return false;
        }
        let one = |t: &Token, c: char| match t {
            Token::Literal(l) => *l == c,
            Token::AnyChar => true,
            Token::Class { negated, ranges } => ranges.iter().any(|&(lo, hi)| lo <= c && c <= hi) != *negated,
            Token::Star => false,
        };
        // Two pointers with one backtrack point: the last star and where its run ends.
        let (mut p, mut i) = (0, 0);
        let mut star: Option<(usize, usize)> = None;
        while i < s.len() {
            if p < self.tokens.len() && self.tokens[p] == Token::Star {
                star = Some((p, i));
                p += 1;
            } else if p < self.tokens.len() && one(&self.tokens[p], s[i]) {
                p += 1;
                i += 1;
            } else if let Some((sp, si)) = star {
                p = sp + 1;
                i = si + 1;
                star = Some((sp, si + 1));
            } else {
                return false;
            }
        }
        self.tokens[p..].iter().all(|t| *t == Token::Star)
    }
}

// ---------------------------------------------------------------------------------------------
// The per-image CSVs.

/// The fields of a CSV line: split at `,`, `;` or tab when it has one, else at whitespace.
fn fields(line: &str) -> Vec<&str> {
    if line.contains([',', ';', '\t']) {
        line.split([',', ';', '\t']).map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// The non-empty, non-comment lines of a CSV, with their 1-based line numbers.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(k, l)| (k + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Decimal seconds (`1403636579.763555`, `12`, `0.5`) to nanoseconds, exactly (digits beyond
/// the ninth decimal are dropped). `None` for anything else (signs, exponents, empty).
pub fn parse_seconds(s: &str) -> Option<u64> {
    let s = s.trim();
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if (int.is_empty() && frac.is_empty()) || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()) {
        return None;
    }
    let secs: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    let nanos = frac.bytes().take(9).enumerate().map(|(i, b)| (b - b'0') as u64 * 10u64.pow(8 - i as u32)).sum::<u64>();
    secs.checked_mul(1_000_000_000)?.checked_add(nanos)
}

fn read_text(path: &Path) -> Result<String> {
    crate::input::check_regular_file(path)?;
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })
}

/// `--times`: one time in seconds per selected image (first field of each row), strictly
/// increasing; a first line whose first field does not parse as a number is a header. A
/// number that is not a non-negative decimal (`-1`, `1e9`) is refused, on the first line too:
/// log times count nanoseconds from the Unix epoch and cannot be negative.
fn read_times(path: &Path, n_images: usize) -> Result<Vec<u64>> {
    let err =
        |reason: String| Error::ImportCsv { setting: crate::setting::Setting::Times, path: path.to_path_buf(), reason };
    let text = read_text(path)?;
    let mut times: Vec<u64> = Vec::new();
    for (k, (line_no, line)) in data_lines(&text).enumerate() {
        let first = fields(line).first().copied().unwrap_or("");
        let Some(t) = parse_seconds(first) else {
            let number = first.parse::<f64>().ok();
            if k == 0 && number.is_none() {
                continue; // header
            }
            if number.is_some_and(|v| v < 0.0) {
                return Err(err(format!(
                    "line {line_no}: time {first} is negative; log times count from the Unix epoch and cannot be \
                     before it (shift every time by the same offset)"
                )));
            }
            return Err(err(format!(
                "line {line_no}: {first:?} is not a time in seconds (a non-negative decimal number such as 1403636579.763555)"
            )));
        };
        if let Some(&prev) = times.last() {
            if t <= prev {
                return Err(err(format!(
                    "line {line_no}: time {first} is not after the previous one; times must increase strictly"
                )));
            }
        }
        times.push(t);
    }
    if times.len() != n_images {
        return Err(err(format!(
            "has {} times but {n_images} images are selected (one time per image, in natural file order, before --every)",
            times.len()
        )));
    }
    Ok(times)
}

/// The rows of an attribute CSV and the names from its header.
struct AttributeTable {
    labels: Option<Vec<String>>,
    rows: Vec<Vec<f64>>,
}

/// `--attributes`: rows of D numbers in [0, 1], one per selected image; a first line with a
/// field that is not a number is a header holding the D attribute names.
fn read_attribute_csv(path: &Path, n_images: usize) -> Result<AttributeTable> {
    let err = |reason: String| Error::ImportCsv {
        setting: crate::setting::Setting::ImportAttributes,
        path: path.to_path_buf(),
        reason,
    };
    let text = read_text(path)?;
    let mut labels: Option<Vec<String>> = None;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (k, (line_no, line)) in data_lines(&text).enumerate() {
        let f = fields(line);
        let parsed: Option<Vec<f64>> = f.iter().map(|x| x.parse::<f64>().ok()).collect();
        let Some(row) = parsed else {
            if k == 0 {
                let names: Vec<String> = f.iter().map(|s| s.trim_matches('"').to_string()).collect();
                if names.iter().any(String::is_empty) {
                    return Err(err(format!("line {line_no}: the header has an empty attribute name")));
                }
                labels = Some(names);
                continue;
            }
            let bad = f.iter().find(|x| x.parse::<f64>().is_err()).copied().unwrap_or("");
            return Err(err(format!("line {line_no}: {bad:?} is not a number")));
        };
        if let Some((j, v)) = row.iter().enumerate().find(|(_, v)| !(v.is_finite() && (0.0..=1.0).contains(*v))) {
            return Err(err(format!(
                "line {line_no}: value {} ({v}) is not a probability in [0, 1] (schema semseq.SceneAttributes)",
                j + 1
            )));
        }
        let expected = labels.as_ref().map(Vec::len).or(rows.first().map(Vec::len));
        if let Some(d) = expected.filter(|&d| d != row.len()) {
            return Err(err(format!("line {line_no}: {} values, expected {d} like the first line", row.len())));
        }
        rows.push(row);
    }
    if rows.len() != n_images {
        return Err(err(format!(
            "has {} rows of attributes but {n_images} images are selected (one row per image, in natural file order, before --every)",
            rows.len()
        )));
    }
    Ok(AttributeTable { labels, rows })
}

// ---------------------------------------------------------------------------------------------
// The import.

/// A selected image file and its codec.
struct ImageFile {
    path: PathBuf,
    name: String,
    format: image::ImageFormat,
}

fn codec_name(f: image::ImageFormat) -> &'static str {
    match f {
        image::ImageFormat::Jpeg => "jpeg",
        image::ImageFormat::Png => "png",
        _ => "webp",
    }
}

/// The codec of a file from its first bytes: JPEG, PNG or WebP, else why not.
fn sniff(path: &Path) -> Result<std::result::Result<image::ImageFormat, String>> {
    let mut head = [0u8; 32];
    let mut file = std::fs::File::open(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let mut n = 0;
    while n < head.len() {
        match file.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(source) => return Err(Error::Io { path: path.to_path_buf(), source }),
        }
    }
    Ok(match image::guess_format(&head[..n]) {
        Ok(f @ (image::ImageFormat::Jpeg | image::ImageFormat::Png | image::ImageFormat::WebP)) => Ok(f),
        Ok(other) => {
            Err(format!("a {other:?} image; semseq stores JPEG, PNG or WebP bytes as they are, convert it first"))
        }
        Err(_) => Err("not a JPEG, PNG or WebP image".to_string()),
    })
}

/// A file of the folder to read: its path and (lossy) name.
type FolderFile = (PathBuf, String);

/// What an entry of the folder is.
enum EntryKind {
    /// A regular file or a symbolic link to one: read it.
    File,
    /// A real sub-folder: not entered, silently (documented).
    SubFolder,
    /// Anything else, and why it is skipped.
    Other(&'static str),
}

/// The kind of a folder entry from its metadata only: a FIFO is never opened (opening one
/// blocks until a writer comes).
fn entry_kind(entry: &std::fs::DirEntry) -> std::io::Result<EntryKind> {
    let own = entry.file_type()?;
    if own.is_dir() {
        return Ok(EntryKind::SubFolder);
    }
    let target = match std::fs::metadata(entry.path()) {
        Ok(m) => m.file_type(),
        Err(e) if own.is_symlink() && e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(EntryKind::Other("a broken symbolic link"));
        }
        Err(_) if own.is_symlink() => return Ok(EntryKind::Other("a symbolic link that cannot be followed")),
        Err(e) => return Err(e),
    };
    if target.is_file() {
        return Ok(EntryKind::File);
    }
    if target.is_dir() {
        return Ok(EntryKind::Other("a symbolic link to a directory; sub-folders are not entered"));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if target.is_fifo() {
            return Ok(EntryKind::Other("a FIFO (named pipe), not a file; it is not opened"));
        }
        if target.is_socket() {
            return Ok(EntryKind::Other("a socket, not a file"));
        }
        if target.is_block_device() || target.is_char_device() {
            return Ok(EntryKind::Other("a device, not a file"));
        }
    }
    Ok(EntryKind::Other("not a regular file"))
}

/// Files of `folder` matching `glob`, in natural order, and the entries matching `glob` that
/// are neither files nor sub-folders (devices, FIFOs, sockets, links to directories, broken
/// links), with the reason.
fn list_folder(folder: &Path, glob: &Glob) -> Result<(Vec<FolderFile>, Vec<SkippedFile>)> {
    let io = |source| Error::Io { path: folder.to_path_buf(), source };
    let mut files = Vec::new();
    let mut others = Vec::new();
    for entry in std::fs::read_dir(folder).map_err(io)? {
        let entry = entry.map_err(io)?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if !glob.matches(&name) {
            continue;
        }
        match entry_kind(&entry).map_err(|source| Error::Io { path: path.clone(), source })? {
            EntryKind::File => files.push((path, name)),
            EntryKind::SubFolder => {}
            EntryKind::Other(reason) => others.push(SkippedFile { name, reason: reason.to_string() }),
        }
    }
    files.sort_by(|a, b| natural_cmp(&a.1, &b.1));
    Ok((files, others))
}

fn validate(opts: &ImportOptions) -> Result<()> {
    let invalid = |s: String| Err(Error::InvalidParameter(s));
    if opts.every == 0 {
        return invalid("--every must be at least 1".into());
    }
    if let Timing::Rate { hz, .. } = opts.timing {
        if !(hz.is_finite() && hz > 0.0) {
            return invalid(format!("--rate must be a positive number of images per second, not {hz}"));
        }
    }
    if opts.topic.is_empty() {
        return invalid("--topic must not be empty".into());
    }
    if let Some([x0, y0, x1, y1]) = opts.crop {
        if x1 < x0 || y1 < y0 {
            return invalid(format!("--crop {x0},{y0},{x1},{y1}: expected x0 <= x1 and y0 <= y1 (inclusive corners)"));
        }
    }
    Ok(())
}

/// Import an image folder into a traversal recording; see the module documentation for the rules.
/// The recording is written next to `opts.out` and renamed into place when complete.
pub fn import_folder(opts: &ImportOptions) -> Result<ImportReport> {
    validate(opts)?;
    // The output is checked first: a new file, or with --force one semseq wrote; never an input.
    if let Some(parent) = opts.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| Error::Write { path: parent.to_path_buf(), source })?;
    }
    let mut inputs = vec![Input::new("FOLDER", &opts.folder)];
    if let Timing::Times(p) = &opts.timing {
        inputs.push(Input::new("--times", p));
    }
    for (flag, p) in [("--attributes", &opts.attributes), ("--ground-truth", &opts.ground_truth)] {
        if let Some(p) = p {
            inputs.push(Input::new(flag, p));
        }
    }
    let target = Target::prepare_file(&opts.out, "-o", "import", opts.force, inputs)?;
    let glob = Glob::new(opts.glob.as_deref().unwrap_or("*"))?;

    // Select the images.
    let (candidates, mut skipped) = list_folder(&opts.folder, &glob)?;
    let matched = candidates.len() + skipped.len();
    let mut images = Vec::new();
    for (path, name) in &candidates {
        match sniff(path)? {
            Ok(format) => images.push(ImageFile { path: path.clone(), name: name.clone(), format }),
            Err(reason) => skipped.push(SkippedFile { name: name.clone(), reason }),
        }
    }
    skipped.sort_by(|a, b| natural_cmp(&a.name, &b.name));
    for s in &skipped {
        log::warn!("skipping {}: {}", display_path(&opts.folder.join(&s.name)), s.reason);
    }
    if images.is_empty() {
        return Err(Error::NoImages {
            folder: opts.folder.clone(),
            glob: glob.as_str().to_string(),
            matched,
            skipped: skipped.iter().map(|s| format!("{} ({})", display_name(&s.name), s.reason)).collect(),
        });
    }

    // Times, attributes and ground truth, all checked before anything is written.
    let times: Vec<u64> = match &opts.timing {
        Timing::Rate { hz, start_ns } => (0..images.len())
            .map(|k| start_ns.checked_add((k as f64 * 1e9 / hz).round() as u64))
            .collect::<Option<_>>()
            .ok_or_else(|| Error::InvalidParameter("--start and --rate give log times beyond 2^64 ns".into()))?,
        Timing::Times(path) => read_times(path, images.len())?,
    };
    let attributes = opts.attributes.as_deref().map(|p| read_attribute_csv(p, images.len())).transpose()?;
    let kept: Vec<usize> = (0..images.len()).step_by(opts.every).collect();
    let truth = match &opts.ground_truth {
        None => None,
        Some(path) => {
            // Query indices count the imported frames; the reference is not known here.
            let gt = GroundTruthRows::read(path)?.within(kept.len(), None).map_err(|e| match e {
                Error::GroundTruth { path, reason } if opts.every > 1 => Error::GroundTruth {
                    path,
                    reason: format!("{reason} imported; with --every, its query indices count the kept frames"),
                },
                e => e,
            })?;
            Some(gt)
        }
    };

    // Write into a staging file next to the output.
    let mut channel_meta = BTreeMap::new();
    if let Some([x0, y0, x1, y1]) = opts.crop {
        channel_meta.insert(CROP_METADATA.to_string(), format!("{x0},{y0},{x1},{y1}"));
    }
    let labels: Option<Vec<String>> = attributes.as_ref().map(|a| a.labels.clone().unwrap_or_default());
    let mut w = TraversalWriter::create_with_metadata(
        target.staging(),
        &opts.topic,
        ImageEncoding::CompressedProtobuf,
        &channel_meta,
        labels.as_deref(),
    )?;
    if truth.is_some() {
        w.add_ground_truth_channel()?;
    }

    let progress = crate::progress::bar(kept.len() as u64, &format!("importing {}", display_path(&opts.folder)));
    let mut formats: BTreeMap<String, usize> = BTreeMap::new();
    let mut frame_size: Option<(u32, u32, usize)> = None;
    let mut truth_rows = 0;
    for (j, &k) in kept.iter().enumerate() {
        let img = &images[k];
        let bytes = std::fs::read(&img.path).map_err(|source| Error::Io { path: img.path.clone(), source })?;
        let size = image::ImageReader::with_format(std::io::Cursor::new(&bytes), img.format)
            .into_dimensions()
            .map_err(|e| Error::ImageFile {
                path: img.path.clone(),
                reason: format!("looks like {} but its header cannot be read: {e}", codec_name(img.format)),
            })?;
        if let Some(reason) = crate::input::image_msg::over_budget(size.0.into(), size.1.into(), opts.max_frame_pixels)
        {
            return Err(Error::ImageFile { path: img.path.clone(), reason });
        }
        match frame_size {
            None => {
                if let Some([x0, y0, x1, y1]) = opts.crop {
                    if x1 >= size.0 as usize || y1 >= size.1 as usize {
                        return Err(Error::InvalidParameter(format!(
                            "--crop {x0},{y0},{x1},{y1} does not fit the {}x{} images (x1 <= {}, y1 <= {})",
                            size.0,
                            size.1,
                            size.0 - 1,
                            size.1 - 1
                        )));
                    }
                }
                frame_size = Some((size.0, size.1, k));
            }
            Some((w0, h0, k0)) if (w0, h0) != size => {
                return Err(Error::ImageFile {
                    path: img.path.clone(),
                    reason: format!(
                        "is {}x{} but {} is {w0}x{h0}; semseq run needs frames of one size (select files with --glob)",
                        size.0,
                        size.1,
                        display_name(&images[k0].name)
                    ),
                });
            }
            Some(_) => {}
        }
        let t = times[k];
        let codec = codec_name(img.format);
        w.compressed_image(t, &bytes, codec)?;
        *formats.entry(codec.to_string()).or_insert(0) += 1;
        if let Some(a) = &attributes {
            w.attributes(t, &a.rows[k])?;
        }
        if let Some(refs) = truth.as_ref().and_then(|gt| gt.correct.get(j)).filter(|r| !r.is_empty()) {
            w.ground_truth(t, j, refs)?;
            truth_rows += 1;
        }
        progress.inc(1);
    }
    progress.finish_and_clear();

    let mut meta = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        meta.insert(k.to_string(), v);
    };
    put("semseq_version", env!("CARGO_PKG_VERSION").into());
    put("folder", file_name(&opts.folder));
    put("glob", glob.as_str().into());
    put("every", opts.every.to_string());
    put("images", images.len().to_string());
    put("frames", kept.len().to_string());
    match &opts.timing {
        Timing::Rate { hz, start_ns } => {
            put("rate_hz", hz.to_string());
            put("start", crate::command::info::format_time(*start_ns));
        }
        Timing::Times(p) => put("times_file", file_name(p)),
    }
    if let Some(p) = &opts.attributes {
        put("attributes_file", file_name(p));
    }
    if let Some(p) = &opts.ground_truth {
        put("ground_truth_file", file_name(p));
    }
    if let Some([x0, y0, x1, y1]) = opts.crop {
        put("crop", format!("{x0},{y0},{x1},{y1}"));
    }
    w.metadata(IMPORT_METADATA, &meta)?;
    w.finish()?;
    target.commit(&[])?;

    let (fw, fh, _) = frame_size.expect("at least one frame");
    Ok(ImportReport {
        out: opts.out.clone(),
        folder: opts.folder.clone(),
        topic: opts.topic.clone(),
        images: images.len(),
        frames: kept.len(),
        first_file: images[kept[0]].name.clone(),
        last_file: images[*kept.last().expect("non-empty")].name.clone(),
        skipped,
        formats,
        frame_size: (fw, fh),
        first_time: times[kept[0]],
        last_time: times[*kept.last().expect("non-empty")],
        attribute_dims: attributes.as_ref().map(|a| a.rows[0].len()),
        attribute_labels: attributes.and_then(|a| a.labels),
        ground_truth_rows: truth.map(|_| truth_rows),
        crop: opts.crop,
    })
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
            crate::command::info::format_time(self.first_time),
            crate::command::info::format_time(self.last_time)
        )?;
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
                "crop:        {x0},{y0},{x1},{y1} recorded as channel metadata {CROP_METADATA}, not applied (the bytes are \
                 copied; semseq run's --crop works on the resized image)"
            )?;
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["Image10.jpg", "Image2.jpg", "Image1.jpg", "image0.jpg", "Image02.jpg", "a", "Image2b.jpg"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, vec!["Image1.jpg", "Image02.jpg", "Image2.jpg", "Image2b.jpg", "Image10.jpg", "a", "image0.jpg"]);
        assert_eq!(natural_cmp("images-00010.png", "images-00100.png"), Ordering::Less);
        assert_eq!(natural_cmp("x99999999999999999999999", "x100000000000000000000000"), Ordering::Less);
    }

    #[test]
    fn glob_patterns() {
        let g = |p: &str| Glob::new(p).unwrap();
        assert!(g("*.png").matches("a.png"));
        assert!(!g("*.png").matches(".png.png"));
        assert!(!g("*.png").matches("a.jpg"));
        assert!(!g("*.png").matches("a.png.txt"));
        assert!(g("*").matches("anything"));
        assert!(!g("*").matches(".hidden"));
        assert!(g(".*").matches(".hidden"));
        assert!(g("img?.jp*g").matches("img1.jpeg"));
        assert!(g("img?.jp*g").matches("img1.jpg"));
        assert!(!g("img?.jp*g").matches("img10.jpg"));
        assert!(g("[0-9]*.png").matches("0001.png"));
        assert!(!g("[!0-9]*.png").matches("0001.png"));
        assert!(g("[^0-9]*.png").matches("x1.png"));
        assert!(g("[]a]").matches("]"));
        assert!(g("a[-x]").matches("a-"));
        assert!(g(r"\*.png").matches("*.png"));
        assert!(!g(r"\*.png").matches("a.png"));
        assert!(g("*a*b*c").matches("xxaxxbxxbxc"));
        assert!(!g("*a*b*c").matches("xxaxxbxxbx"));
        assert!(Glob::new("[abc").is_err());
        assert!(Glob::new("dir/*.png").is_err());
        assert!(Glob::new("[z-a]").is_err());
        assert!(Glob::new("").is_err());
    }

    #[test]
    fn seconds() {
        assert_eq!(parse_seconds("12"), Some(12_000_000_000));
        assert_eq!(parse_seconds("0.5"), Some(500_000_000));
        assert_eq!(parse_seconds(".25"), Some(250_000_000));
        assert_eq!(parse_seconds("1403636579.763555"), Some(1_403_636_579_763_555_000));
        assert_eq!(parse_seconds("1.0000000019"), Some(1_000_000_001));
        for bad in ["", ".", "-1", "1e9", "abc", "1.2.3", "+1"] {
            assert_eq!(parse_seconds(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn csv_fields() {
        assert_eq!(fields("a, b ,c"), vec!["a", "b", "c"]);
        assert_eq!(fields("0.1  0.2"), vec!["0.1", "0.2"]);
        assert_eq!(fields("1;2"), vec!["1", "2"]);
    }
}
