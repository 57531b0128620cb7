//! Putting finished outputs in place without ever losing a user's data.
//!
//! Every output (an OUT_DIR of `semseq run`, `semseq sweep`'s directory, the recording of
//! `semseq import -o` or `semseq attributes -o`) goes through a [`Target`]:
//!
//! 1. [`Target::prepare_dir`] / [`Target::prepare_file`] run before any heavy work. They clean up
//!    after semseq processes that no longer run ([`recover_leftovers`]), refuse an output path
//!    that is (or holds) one of the command's inputs, refuse a symbolic link, a file where a
//!    directory is expected and the reverse, and refuse an existing output unless `--force` was
//!    given *and* semseq wrote it: a directory whose [`MARKER`] lists every entry in it, or an
//!    MCAP file whose header names semseq as its writing library. They note the identity
//!    (device, inode) of what they allowed to be replaced.
//! 2. The output is written into a staging directory or file `.NAME.partial-PID` next to it.
//! 3. [`Target::commit`] writes the marker, fsyncs the staged files and their directory, takes
//!    an exclusive `flock` on the parent directory (so that two semseq processes commit one
//!    after the other) and then, on Linux, either renames with `RENAME_NOREPLACE` (the output did
//!    not exist at the start: if anything appeared there meanwhile, it is left alone and the run
//!    fails) or checks that the output is still the one allowed (same identity, still semseq's)
//!    and swaps it with the staged one in one `RENAME_EXCHANGE`, so that there is no moment
//!    without an output; what came back is checked again and removed file by file (only what
//!    the marker lists). The parent directory is fsynced last. Elsewhere the same checks are made
//!    under the lock and plain renames do the rest.

use std::fs::File;
use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::display::file_name;
use crate::error::{Error, Result};
use crate::msg;
use crate::output::staging::{sibling, Staging};
use crate::setting::{Message, Setting};

use crate::format::MARKER;

/// Files semseq writes into output directories: what a staging directory left behind by a
/// killed process may hold.
const KNOWN_FILES: [&str; 9] = [
    MARKER,
    crate::format::QUERY_SIDECAR,
    crate::format::REFERENCE_SIDECAR,
    crate::format::RRD_FILE,
    crate::format::SWEEP_JSON,
    crate::format::SWEEP_PNG,
    crate::format::EVAL_JSON,
    crate::format::PR_PNG,
    crate::format::PR_LAB_PNG,
];

/// The contents of [`MARKER`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Marker {
    /// Always `semseq`.
    pub written_by: String,
    /// The version of semseq that wrote the directory.
    pub semseq_version: String,
    /// The command that made the directory (`run`, `sweep`, `eval`).
    pub command: String,
    /// The names of the files semseq wrote into the directory (sorted; not the marker itself).
    pub files: Vec<String>,
}

impl Marker {
    /// The marker of a directory `command` wrote `files` into (sorted, without repeats).
    pub fn new(command: &str, files: &[String]) -> Self {
        let mut files = files.to_vec();
        files.sort();
        files.dedup();
        Marker {
            written_by: "semseq".into(),
            semseq_version: env!("CARGO_PKG_VERSION").into(),
            command: command.into(),
            files,
        }
    }

    /// The marker of `dir`: `Ok(None)` when there is none, `Err(reason)` when it is not semseq's.
    pub fn read(dir: &Path) -> std::result::Result<Option<Marker>, String> {
        let path = dir.join(MARKER);
        match std::fs::symlink_metadata(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read its {MARKER}: {e}")),
            Ok(m) if !m.file_type().is_file() => return Err(format!("its {MARKER} is not a regular file")),
            Ok(_) => {}
        }
        let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read its {MARKER}: {e}"))?;
        let m: Marker = serde_json::from_str(&text).map_err(|e| format!("its {MARKER} is not semseq's: {e}"))?;
        if m.written_by != "semseq" {
            return Err(format!("its {MARKER} says it was written by {:?}", m.written_by));
        }
        if m.files.iter().any(|f| f.is_empty() || f == MARKER || f.contains('/') || f == "." || f == "..") {
            return Err(format!("its {MARKER} lists a name that is not a plain file name"));
        }
        Ok(Some(m))
    }

    /// Write the marker into `dir` (via a temporary file and a rename).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(MARKER);
        let tmp = dir.join(format!("{MARKER}.tmp-{}", std::process::id()));
        let text = serde_json::to_string_pretty(self).expect("the marker serialises") + "\n";
        let werr = |source| Error::Write { path: path.clone(), source };
        std::fs::write(&tmp, text).map_err(werr)?;
        File::open(&tmp).and_then(|f| f.sync_all()).map_err(werr)?;
        std::fs::rename(&tmp, &path).map_err(werr)
    }
}

/// Add `files` to the marker of `dir` (a directory semseq wrote), or write a new marker when
/// `dir` was created by this command (`created`). A directory without a marker that semseq did
/// not create (a user's) gets none: it is not semseq's to replace.
pub fn mark_written(dir: &Path, command: &str, files: &[String], created: bool) -> Result<()> {
    match Marker::read(dir) {
        Ok(Some(mut m)) => {
            m.files.extend(files.iter().cloned());
            Marker::new(&m.command, &m.files).write(dir)
        }
        Ok(None) if created => Marker::new(command, files).write(dir),
        _ => Ok(()),
    }
}

/// The identity of a file: (device, inode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FileId(u64, u64);

#[cfg(unix)]
fn id_of(m: &std::fs::Metadata) -> Option<FileId> {
    use std::os::unix::fs::MetadataExt;
    Some(FileId(m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn id_of(_: &std::fs::Metadata) -> Option<FileId> {
    None
}

/// An input of the command, which no output may replace or remove.
#[derive(Debug, Clone)]
pub struct Input {
    /// The setting that names it, e.g. [`Setting::Reference`] (the reference recording).
    pub setting: Setting,
    /// Whether this is the manifest next to the model [`Self::setting`] names, not the input
    /// itself.
    pub manifest: bool,
    /// Where it is.
    pub path: PathBuf,
}

impl Input {
    /// The input `setting` names, at `path`.
    pub fn new(setting: Setting, path: &Path) -> Self {
        Input { setting, manifest: false, path: path.to_path_buf() }
    }

    /// The manifest, at `path`, of the model `setting` names.
    pub fn manifest(setting: Setting, path: &Path) -> Self {
        Input { setting, manifest: true, path: path.to_path_buf() }
    }

    /// `the <setting> input <path>` (`the <setting> (manifest) input <path>`), for messages.
    fn named(&self) -> Message {
        let part = if self.manifest { " (manifest)" } else { "" };
        msg!["the ", self.setting, format!("{part} input {}", crate::display::display_path(&self.path))]
    }
}

/// Whether the output is a directory or a single file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// An output directory (`semseq run`, `semseq sweep`).
    Dir,
    /// An output file (the recording of `semseq import` or `semseq attributes`).
    File,
}

/// A checked output path, its staging place, and what it may replace.
#[derive(Debug)]
pub struct Target {
    /// The path as the user gave it (messages).
    out: PathBuf,
    /// `out` without `.` components: where the output goes.
    path: PathBuf,
    parent: PathBuf,
    kind: Kind,
    /// The setting that names it ([`Setting::OutDir`], [`Setting::OutFile`]).
    setting: Setting,
    command: &'static str,
    /// A `.npy` output ([`Target::prepare_npy_file`]): `--force` replaces a `.npy` array there.
    npy: bool,
    /// The identity of the existing output that `--force` may replace (checked to be semseq's).
    existing: Option<Option<FileId>>,
    inputs: Vec<Input>,
    staging: Staging,
}

fn refused(path: &Path, reason: impl Into<Message>) -> Error {
    Error::OutputRefused { path: path.to_path_buf(), reason: reason.into() }
}

/// `out` without `.` components (and `./` prefixes); an error for a path that names no new
/// entry (`.`, `..`, `/`, `x/..`).
fn normalise(out: &Path, setting: Setting) -> Result<(PathBuf, PathBuf)> {
    let mut path = PathBuf::new();
    for c in out.components() {
        match c {
            Component::CurDir => {}
            other => path.push(other.as_os_str()),
        }
    }
    match path.components().next_back() {
        Some(Component::Normal(_)) => {}
        _ => {
            let shown = crate::display::display_path(out).to_string();
            return Err(refused(
                out,
                msg![
                    setting,
                    format!(
                        " {shown:?} names no new entry (it is a directory's own or parent entry, or the root): \
                         give a name, such as "
                    ),
                    setting,
                    " results"
                ],
            ));
        }
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((path, parent))
}

/// One entry of a directory, as listed once for the ownership checks.
struct Entry {
    name: String,
    path: PathBuf,
    /// Its type, not following links (None: unknown).
    file_type: Option<std::fs::FileType>,
}

impl Entry {
    fn is_file(&self) -> bool {
        self.file_type.is_some_and(|t| t.is_file())
    }
}

/// The entries of `dir`; `Err(reason)` when it cannot be listed.
fn list_dir(dir: &Path) -> std::result::Result<Vec<Entry>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("cannot list it: {e}"))?;
    rd.map(|e| {
        let e = e.map_err(|_| "cannot list it".to_string())?;
        Ok(Entry { name: e.file_name().to_string_lossy().into_owned(), path: e.path(), file_type: e.file_type().ok() })
    })
    .collect()
}

/// The marker of `dir`, or, for an output directory written before semseq had markers (0.2.0
/// and earlier), the one it would have (see [`legacy_marker`]).
fn owned_marker(dir: &Path) -> std::result::Result<Option<Marker>, String> {
    if let Some(m) = Marker::read(dir)? {
        return Ok(Some(m));
    }
    Ok(list_dir(dir).ok().and_then(|entries| legacy_marker(&entries)))
}

/// The marker a directory without one would have had: it counts as semseq's when it holds
/// only plain files with the names semseq writes, at least one sidecar, and every `.mcap` in it
/// names semseq as its writing library.
fn legacy_marker(entries: &[Entry]) -> Option<Marker> {
    let mut names = Vec::new();
    for e in entries {
        let known = e.name != MARKER && KNOWN_FILES.contains(&e.name.as_str());
        if !known || !e.is_file() {
            return None;
        }
        if e.name.ends_with(".mcap") && !is_semseq_mcap(&e.path) {
            return None;
        }
        names.push(e.name.clone());
    }
    let sidecar = names.iter().any(|n| n == crate::format::QUERY_SIDECAR || n == crate::format::REFERENCE_SIDECAR);
    sidecar.then(|| Marker::new("run", &names))
}

/// Why `dir` may not be replaced by `force` (`None`: it is semseq's, and holds only what the
/// marker lists). The directory is listed once.
fn not_owned_dir(dir: &Path) -> Option<Message> {
    let marker = match Marker::read(dir) {
        Ok(m) => m,
        Err(reason) => return Some(reason.into()),
    };
    let entries = match list_dir(dir) {
        Ok(entries) => entries,
        Err(reason) => return Some(reason.into()),
    };
    let marker = marker.or_else(|| legacy_marker(&entries));
    let mut foreign: Vec<String> = entries
        .iter()
        .filter(|e| e.name != MARKER && (!e.is_file() || !marker.as_ref().is_some_and(|m| m.files.contains(&e.name))))
        .map(|e| {
            let kind = match e.file_type {
                Some(t) if t.is_dir() => "/",
                Some(t) if t.is_symlink() => " (a link)",
                _ => "",
            };
            format!("{}{kind}", e.name)
        })
        .collect();
    foreign.sort();
    let n = foreign.len();
    foreign.truncate(5);
    let listing = format!("{}{}", foreign.join(", "), if n > 5 { ", ..." } else { "" });
    match (&marker, n) {
        (Some(_), 0) => None,
        (None, 0) => Some(msg![
            format!("it is an empty directory semseq did not write (no {MARKER} in it); "),
            Setting::Force,
            " replaces only output directories of semseq"
        ]),
        (None, _) => Some(msg![
            format!("it is not a directory semseq wrote (no {MARKER} in it; it holds {listing}); "),
            Setting::Force,
            " replaces only output directories of semseq"
        ]),
        (Some(_), _) => Some(msg![
            format!("it holds {n} entr{} semseq did not write ({listing}); ", if n == 1 { "y" } else { "ies" }),
            Setting::Force,
            " replaces only what semseq wrote"
        ]),
    }
}

/// Whether `path` is an MCAP file whose header names semseq as the writing library.
pub fn is_semseq_mcap(path: &Path) -> bool {
    crate::input::header_library(path).is_some_and(|l| l == crate::format::LIBRARY)
}

/// Whether `file` is a `.npy` array: it starts with numpy's magic. The format names no writer,
/// so at a `.npy` output of `semseq descriptors` ([`Target::prepare_npy_file`]) `--force`
/// replaces any such file (and nothing else there; other commands' outputs are MCAP files).
pub fn is_npy_file(file: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0u8; 6];
    File::open(file).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && &magic == b"\x93NUMPY"
}

impl Target {
    /// Check an output directory ([`Setting::OutDir`] of `run` and `sweep`) and create its
    /// staging directory. The parent of `out` must exist.
    pub fn prepare_dir(
        out: &Path,
        setting: Setting,
        command: &'static str,
        force: bool,
        inputs: Vec<Input>,
    ) -> Result<Target> {
        let t = Target::check(out, setting, command, Kind::Dir, force, inputs, false)?;
        // A staging directory of this PID is a leftover of an earlier process with the same PID.
        let _ = std::fs::remove_dir_all(t.staging());
        std::fs::create_dir(t.staging()).map_err(|source| Error::Write { path: t.out.clone(), source })?;
        Ok(t)
    }

    /// Check an output file ([`Setting::OutFile`] of `import` and `attributes`); the staging
    /// file is not created. The directories above `out` are created.
    pub fn prepare_file(
        out: &Path,
        setting: Setting,
        command: &'static str,
        force: bool,
        inputs: Vec<Input>,
    ) -> Result<Target> {
        Target::check(out, setting, command, Kind::File, force, inputs, false)
    }

    /// [`Target::prepare_file`] for a `.npy` array (`semseq descriptors -o DESC.npy`): the format
    /// names no writer, so `--force` replaces an existing file there when it is a `.npy` array
    /// ([`is_npy_file`]), and nothing else.
    pub fn prepare_npy_file(
        out: &Path,
        setting: Setting,
        command: &'static str,
        force: bool,
        inputs: Vec<Input>,
    ) -> Result<Target> {
        Target::check(out, setting, command, Kind::File, force, inputs, true)
    }

    #[allow(clippy::too_many_arguments)]
    fn check(
        out: &Path,
        setting: Setting,
        command: &'static str,
        kind: Kind,
        force: bool,
        inputs: Vec<Input>,
        npy: bool,
    ) -> Result<Target> {
        // Every command writes below directories it may have to make.
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| Error::Write { path: parent.to_path_buf(), source })?;
        }
        let (path, parent) = normalise(out, setting)?;
        match std::fs::metadata(&parent) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => return Err(refused(out, format!("{} is not a directory", crate::display::display_path(&parent)))),
            Err(source) => return Err(Error::Write { path: parent.clone(), source }),
        }
        recover_leftovers(&path, kind, npy);
        let mut t = Target {
            out: out.to_path_buf(),
            staging: Staging::next_to(&path),
            path,
            parent,
            kind,
            setting,
            command,
            npy,
            existing: None,
            inputs,
        };
        t.check_inputs_by_path()?;
        t.check_existing(force)?;
        Ok(t)
    }

    /// What is at the output path already: nothing, or (with `force`) an output of the right
    /// kind that semseq wrote, whose identity is noted for [`Self::commit`].
    fn check_existing(&mut self, force: bool) -> Result<()> {
        let (out, setting) = (self.out.clone(), self.setting);
        let m = match std::fs::symlink_metadata(&self.path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(source) => return Err(Error::Write { path: out, source }),
            Ok(m) => m,
        };
        if m.file_type().is_symlink() {
            let to = std::fs::read_link(&self.path)
                .map_or_else(|_| "?".into(), |p| crate::display::display_path(&p).to_string());
            let state = if self.path.exists() { "" } else { ", which does not exist" };
            let what = match self.kind {
                Kind::Dir => "output directory",
                Kind::File => "output file",
            };
            return Err(refused(
                &out,
                format!("it is a symbolic link (to {to}{state}); semseq neither writes through nor replaces links: give the {what} itself"),
            ));
        }
        if self.kind == Kind::Dir && !m.is_dir() {
            return Err(refused(
                &out,
                msg![
                    "it is an existing file, not a directory; ",
                    setting,
                    " names the output directory, and semseq never replaces a file with one"
                ],
            ));
        }
        if self.kind == Kind::File && !m.is_file() {
            let what = if m.is_dir() { "directory" } else { "special file" };
            return Err(refused(
                &out,
                msg![format!("it is an existing {what}, not a file; "), setting, " names the output file"],
            ));
        }
        if !force {
            return Err(match self.kind {
                Kind::Dir => Error::OutputExists { path: out },
                Kind::File => Error::OutputFileExists { path: out },
            });
        }
        if let Some(reason) = self.not_replaceable() {
            return Err(refused(&out, reason.then(msg!["; remove it yourself or choose another ", setting])));
        }
        self.existing = Some(id_of(&m));
        Ok(())
    }

    /// Why the existing output may not be replaced: not semseq's, or one of the inputs is (in)
    /// it.
    fn not_replaceable(&self) -> Option<Message> {
        let owned = match self.kind {
            Kind::Dir => not_owned_dir(&self.path),
            Kind::File if is_semseq_mcap(&self.path) => None,
            Kind::File if self.npy && is_npy_file(&self.path) => None,
            Kind::File if self.npy => Some(msg![
                "it is not a .npy array (it does not start with numpy's magic); ",
                Setting::Force,
                " replaces only .npy files there"
            ]),
            Kind::File => Some(msg![
                format!(
                    "it is not a file semseq wrote (its MCAP header does not name {:?} as the writing library); ",
                    crate::format::LIBRARY
                ),
                Setting::Force,
                " replaces only semseq's own recordings"
            ]),
        };
        owned.or_else(|| self.input_by_identity())
    }

    /// An input that is the output, or inside the output directory, by canonical path.
    fn check_inputs_by_path(&self) -> Result<()> {
        let out_canon = match std::fs::canonicalize(&self.path) {
            Ok(p) => Some(p),
            Err(_) => std::fs::canonicalize(&self.parent).ok().and_then(|p| Some(p.join(self.path.file_name()?))),
        };
        let Some(out_canon) = out_canon else { return Ok(()) };
        for i in &self.inputs {
            let Ok(c) = std::fs::canonicalize(&i.path) else { continue };
            if c == out_canon {
                let reason = msg!["it is "].then(i.named()).then("; semseq never writes over its inputs".into());
                return Err(refused(&self.out, reason));
            }
            if self.kind == Kind::Dir && c.starts_with(&out_canon) {
                let reason = i.named().then(
                    " is inside it; semseq never replaces or removes its inputs: write the output elsewhere".into(),
                );
                return Err(refused(&self.out, reason));
            }
        }
        Ok(())
    }

    /// An input that is the output, or an entry of the output directory, by (device, inode):
    /// hard links and other mounts of the same file.
    fn input_by_identity(&self) -> Option<Message> {
        let ids: Vec<(FileId, &Input)> =
            self.inputs.iter().filter_map(|i| Some((id_of(&std::fs::metadata(&i.path).ok()?)?, i))).collect();
        if ids.is_empty() {
            return None;
        }
        let mut entries = vec![self.path.clone()];
        if self.kind == Kind::Dir {
            if let Ok(rd) = std::fs::read_dir(&self.path) {
                entries.extend(rd.flatten().map(|e| e.path()));
            }
        }
        for e in entries {
            let Some(id) = std::fs::symlink_metadata(&e).ok().and_then(|m| id_of(&m)) else { continue };
            if let Some((_, i)) = ids.iter().find(|(x, _)| *x == id) {
                let same = format!("{} is the same file as ", crate::display::display_path(&e));
                return Some(msg![same].then(i.named()).then("; semseq never replaces or removes its inputs".into()));
            }
        }
        None
    }

    /// Where to write the output: the staging directory or file.
    pub fn staging(&self) -> &Path {
        self.staging.path()
    }

    /// The output path as given.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Put the staged output in place. `files`: what was written into a staged directory (the
    /// marker lists them); ignored for a file.
    pub fn commit(mut self, files: &[String]) -> Result<()> {
        let staging = self.staging.path().to_path_buf();
        let werr = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::Write { path, source }
        };
        match self.kind {
            Kind::Dir => {
                Marker::new(self.command, files).write(&staging)?;
                for f in files.iter().map(String::as_str).chain([MARKER]) {
                    let p = staging.join(f);
                    File::open(&p).and_then(|h| h.sync_all()).map_err(werr(&p))?;
                }
            }
            Kind::File => File::open(&staging).and_then(|h| h.sync_all()).map_err(werr(&staging))?,
        }
        sync_dir(&staging, self.kind)?;
        let lock = lock_dir(&self.parent)?;
        match self.existing {
            None => self.commit_new()?,
            Some(id) => self.commit_replace(id)?,
        }
        sync_dir(&self.parent, Kind::Dir)?;
        drop(lock);
        Ok(())
    }

    /// Nothing was at the output path at the start: rename, failing if anything appeared.
    fn commit_new(&mut self) -> Result<()> {
        let staging = self.staging.path().to_path_buf();
        match rename_noreplace(&staging, &self.path, self.kind) {
            Ok(()) => {
                self.staging.keep();
                Ok(())
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::AlreadyExists | std::io::ErrorKind::DirectoryNotEmpty) => {
                Err(refused(
                    &self.out,
                    msg![
                        "it appeared while semseq was running (made by another program, or by another semseq \
                         writing the same ",
                        self.setting,
                        "); it was left as it is and this run's output was discarded"
                    ],
                ))
            }
            Err(source) => Err(Error::Write { path: self.out.clone(), source }),
        }
    }

    /// `--force` over an output allowed at the start: check it is still that one and still
    /// semseq's, swap, check what came back, remove it.
    fn commit_replace(&mut self, id: Option<FileId>) -> Result<()> {
        let changed = |reason: Message| {
            let reason = msg!["it changed while semseq was running ("]
                .then(reason)
                .then(msg!["); it was left as it is and this run's output was discarded"]);
            refused(&self.out, reason)
        };
        let now = std::fs::symlink_metadata(&self.path);
        let same = match &now {
            Ok(m) => {
                let kind_ok = if self.kind == Kind::Dir { m.is_dir() } else { m.is_file() };
                kind_ok && id_of(m) == id
            }
            Err(_) => false,
        };
        if !same {
            return Err(changed(match now {
                Err(_) => "it was removed or renamed".into(),
                Ok(_) => "it was replaced by another program, or by another semseq writing the same output".into(),
            }));
        }
        if let Some(reason) = self.not_replaceable() {
            return Err(changed(reason));
        }
        let staging = self.staging.path().to_path_buf();
        match exchange(&staging, &self.path) {
            Ok(()) => {
                let back = std::fs::symlink_metadata(&staging).ok().and_then(|m| id_of(&m));
                if id.is_some() && back != id {
                    // Something else was put there between the check and the swap: put it back.
                    exchange(&staging, &self.path).map_err(|source| Error::Write { path: self.out.clone(), source })?;
                    return Err(changed("it was replaced during the final swap".into()));
                }
                // `staging` now holds the old output: never remove it wholesale.
                self.staging.keep();
                remove_old(&staging, self.kind);
                Ok(())
            }
            Err(e) if e.raw_os_error() == Some(EXCHANGE_UNSUPPORTED) => {
                // No atomic exchange here: move the old output aside, move the new one in, remove
                // the old one. A kill in between leaves `.NAME.old-PID`, which the next run
                // restores ([`recover_leftovers`]).
                let old = sibling(&self.path, "old");
                std::fs::rename(&self.path, &old).map_err(|source| Error::Write { path: self.out.clone(), source })?;
                if let Err(source) = rename_noreplace(&staging, &self.path, self.kind) {
                    let _ = std::fs::rename(&old, &self.path);
                    return Err(Error::Write { path: self.out.clone(), source });
                }
                self.staging.keep();
                remove_old(&old, self.kind);
                Ok(())
            }
            Err(source) => Err(Error::Write { path: self.out.clone(), source }),
        }
    }
}

/// Remove an old output that was swapped out: a file, or a directory's marker-listed files, the
/// marker and the directory itself (if then empty; otherwise it is left, with a warning).
fn remove_old(old: &Path, kind: Kind) {
    if kind == Kind::File {
        let _ = std::fs::remove_file(old);
        return;
    }
    if let Ok(Some(m)) = owned_marker(old) {
        for f in &m.files {
            let _ = std::fs::remove_file(old.join(f));
        }
    }
    let _ = std::fs::remove_file(old.join(MARKER));
    if std::fs::remove_dir(old).is_err() {
        log::warn!(
            "left {}: the replaced output directory holds files semseq did not write; look at them and remove it",
            crate::display::display_path(old)
        );
    }
}

fn sync_dir(path: &Path, kind: Kind) -> Result<()> {
    if kind != Kind::Dir {
        return Ok(());
    }
    #[cfg(unix)]
    {
        File::open(path).and_then(|f| f.sync_all()).map_err(|source| Error::Write { path: path.to_path_buf(), source })
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        Ok(())
    }
}

/// An exclusive `flock` on `dir`, held until dropped. Where `flock` is not supported (some
/// network file systems) the commit goes on without it.
fn lock_dir(dir: &Path) -> Result<Option<File>> {
    #[cfg(unix)]
    {
        use std::os::unix::io::AsRawFd;
        let f = File::open(dir).map_err(|source| Error::Write { path: dir.to_path_buf(), source })?;
        loop {
            // SAFETY: flock on a file descriptor we own.
            let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
            if r == 0 {
                return Ok(Some(f));
            }
            let e = std::io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::ENOLCK) | Some(libc::EOPNOTSUPP) => {
                    log::debug!("no lock on {}: {e}", crate::display::display_path(dir));
                    return Ok(None);
                }
                _ => return Err(Error::Write { path: dir.to_path_buf(), source: e }),
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(None)
    }
}

/// The error [`exchange`] gives where there is no atomic exchange.
const EXCHANGE_UNSUPPORTED: i32 = -1_000_001;

#[cfg(target_os = "linux")]
fn renameat2(from: &Path, to: &Path, flags: libc::c_uint) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))
    };
    let (a, b) = (c(from)?, c(to)?);
    // SAFETY: two NUL-terminated paths that outlive the call.
    let r =
        unsafe { libc::syscall(libc::SYS_renameat2, libc::AT_FDCWD, a.as_ptr(), libc::AT_FDCWD, b.as_ptr(), flags) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(target_os = "linux")]
fn unsupported(e: &std::io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::EOPNOTSUPP))
}

/// Rename `from` to `to`, failing with `AlreadyExists` if `to` exists.
fn rename_noreplace(from: &Path, to: &Path, kind: Kind) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        match renameat2(from, to, libc::RENAME_NOREPLACE) {
            Err(e) if unsupported(&e) => {}
            other => return other,
        }
    }
    match kind {
        // A hard link fails atomically if `to` exists.
        Kind::File => {
            std::fs::hard_link(from, to)?;
            let _ = std::fs::remove_file(from);
            Ok(())
        }
        // Under the lock: only a program other than semseq can race this check.
        Kind::Dir => {
            if std::fs::symlink_metadata(to).is_ok() {
                return Err(std::io::Error::from(std::io::ErrorKind::AlreadyExists));
            }
            std::fs::rename(from, to)
        }
    }
}

/// Swap `a` and `b` in one step; [`EXCHANGE_UNSUPPORTED`] where that cannot be done.
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        match renameat2(a, b, libc::RENAME_EXCHANGE) {
            Err(e) if unsupported(&e) => {}
            other => return other,
        }
    }
    let _ = (a, b);
    Err(std::io::Error::from_raw_os_error(EXCHANGE_UNSUPPORTED))
}

/// Whether the process `pid` runs (or may run: anything but a clear "no such process").
fn alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(p) = libc::pid_t::try_from(pid) else { return true };
        if p <= 0 {
            return true;
        }
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(p, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// Whether `dir` holds only regular files with names semseq writes into output directories.
fn only_semseq_files(dir: &Path) -> bool {
    let Ok(rd) = std::fs::read_dir(dir) else { return false };
    rd.into_iter().all(|e| {
        e.is_ok_and(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let known = KNOWN_FILES.contains(&name.as_str()) || name.starts_with(&format!("{MARKER}.tmp-"));
            known && e.file_type().is_ok_and(|t| t.is_file())
        })
    })
}

/// Clean up after semseq processes that were stopped (killed, power loss) while writing `out`:
/// `.NAME.partial-PID` (an unfinished output) is removed, and `.NAME.old-PID` (a replaced output
/// moved aside during a `--force` swap) is moved back to `out` when `out` is missing, or removed
/// when `out` is there. Only for PIDs of processes that no longer run, and only what holds
/// nothing but semseq's files; everything done is said as a warning.
/// `npy`: `out` is a `.npy` output ([`Target::prepare_npy_file`]).
pub fn recover_leftovers(out: &Path, kind: Kind, npy: bool) {
    let name = file_name(out);
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Ok(rd) = std::fs::read_dir(&parent) else { return };
    let mut found: Vec<(String, PathBuf, u32)> = Vec::new();
    for e in rd.flatten() {
        let entry = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = entry.strip_prefix(&format!(".{name}.")) else { continue };
        let Some((tag, pid)) = rest.rsplit_once('-') else { continue };
        if tag != "partial" && tag != "old" {
            continue;
        }
        let Ok(pid) = pid.parse::<u32>() else { continue };
        if pid == std::process::id() || alive(pid) {
            continue;
        }
        found.push((tag.to_string(), e.path(), pid));
    }
    // Restore before removing, in a fixed order.
    found.sort_by(|a, b| (a.0 != "old", &a.1).cmp(&(b.0 != "old", &b.1)));
    for (tag, path, pid) in found {
        let Ok(m) = std::fs::symlink_metadata(&path) else { continue };
        let is_kind = match kind {
            Kind::Dir => m.is_dir(),
            Kind::File => m.is_file(),
        };
        let semseq = is_kind
            && match kind {
                Kind::Dir => only_semseq_files(&path),
                Kind::File => tag == "partial" || is_semseq_mcap(&path) || (npy && is_npy_file(&path)),
            };
        if !semseq {
            log::warn!(
                "left {}: it looks like the leftover of semseq process {pid}, which no longer runs, but it holds \
                 something semseq does not write",
                crate::display::display_path(&path)
            );
            continue;
        }
        if tag == "old" && std::fs::symlink_metadata(out).is_err() {
            match std::fs::rename(&path, out) {
                Ok(()) => log::warn!(
                    "restored {} from {}: semseq process {pid} was stopped while replacing it",
                    crate::display::display_path(out),
                    crate::display::display_path(&path)
                ),
                Err(e) => log::warn!(
                    "cannot restore {} from {}: {e}",
                    crate::display::display_path(out),
                    crate::display::display_path(&path)
                ),
            }
            continue;
        }
        let r = if m.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
        let what = if tag == "old" { "an output it had replaced" } else { "its unfinished output" };
        match r {
            Ok(()) => {
                log::warn!(
                    "removed {}, {what} left by semseq process {pid}, which no longer runs",
                    crate::display::display_path(&path)
                )
            }
            Err(e) => {
                log::warn!("cannot remove {} (left by semseq process {pid}): {e}", crate::display::display_path(&path))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("semseq-commit-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn stage(t: &Target, files: &[&str]) -> Vec<String> {
        for f in files {
            std::fs::write(t.staging().join(f), f).unwrap();
        }
        files.iter().map(|f| f.to_string()).collect()
    }

    #[test]
    fn paths_that_name_no_entry_are_refused() {
        for p in [".", "..", "/", "a/..", "./."] {
            assert!(normalise(Path::new(p), Setting::OutDir).is_err(), "{p}");
        }
        let (p, parent) = normalise(Path::new("./a/./b/."), Setting::OutDir).unwrap();
        assert_eq!((p, parent), (PathBuf::from("a/b"), PathBuf::from("a")));
        let (p, parent) = normalise(Path::new("out"), Setting::OutDir).unwrap();
        assert_eq!((p, parent), (PathBuf::from("out"), PathBuf::from(".")));
    }

    #[test]
    fn the_mcap_header_library_is_read() {
        let d = temp("library");
        let f = d.join("x.mcap");
        let w = crate::output::recording::TraversalWriter::create(
            &f,
            "/cam",
            crate::output::recording::ImageEncoding::CompressedProtobuf,
            None,
        )
        .unwrap();
        w.finish().unwrap();
        assert!(is_semseq_mcap(&f));
        let mut other = std::fs::read(&f).unwrap();
        let at = other.windows(6).position(|w| w == b"semseq").unwrap();
        other[at] = b'x';
        std::fs::write(&f, other).unwrap();
        assert!(!is_semseq_mcap(&f));
        std::fs::write(&f, b"\x89MCAP0\r\n\x01").unwrap();
        assert!(!is_semseq_mcap(&f));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_new_directory_is_committed_with_its_marker_and_refused_if_something_appeared() {
        let d = temp("new");
        let out = d.join("out");
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", false, vec![]).unwrap();
        let files = stage(&t, &["a.json"]);
        t.commit(&files).unwrap();
        assert_eq!(Marker::read(&out).unwrap().unwrap().files, vec!["a.json".to_string()]);
        // Appeared between prepare and commit: left alone.
        let out2 = d.join("out2");
        let t = Target::prepare_dir(&out2, Setting::OutDir, "run", false, vec![]).unwrap();
        let files = stage(&t, &["a.json"]);
        std::fs::create_dir(&out2).unwrap();
        std::fs::write(out2.join("mine.txt"), "user").unwrap();
        let e = t.commit(&files).unwrap_err();
        assert!(e.to_string().contains("appeared while semseq was running"), "{e}");
        assert_eq!(e.kind(), crate::error::ErrorKind::Input);
        assert_eq!(std::fs::read_to_string(out2.join("mine.txt")).unwrap(), "user");
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 2, "{names:?}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn force_replaces_only_what_semseq_wrote_and_checks_again_at_commit() {
        let d = temp("force");
        let out = d.join("out");
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", false, vec![]).unwrap();
        let files = stage(&t, &["a.json"]);
        t.commit(&files).unwrap();
        // Replaced with --force: the new contents, no old directory left.
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", true, vec![]).unwrap();
        let files = stage(&t, &["b.json"]);
        t.commit(&files).unwrap();
        assert!(out.join("b.json").exists() && !out.join("a.json").exists());
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        // A user's file added during the run: refused at commit.
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", true, vec![]).unwrap();
        let files = stage(&t, &["c.json"]);
        std::fs::write(out.join("notes.txt"), "user").unwrap();
        let e = t.commit(&files).unwrap_err().to_string();
        assert!(e.contains("changed while semseq was running") && e.contains("notes.txt"), "{e}");
        // ... and refused at the start.
        let e = Target::prepare_dir(&out, Setting::OutDir, "run", true, vec![]).unwrap_err().to_string();
        assert!(e.contains("1 entry semseq did not write (notes.txt)"), "{e}");
        assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "user");
        // Replaced by another directory during the run (another semseq committing): refused.
        std::fs::remove_file(out.join("notes.txt")).unwrap();
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", true, vec![]).unwrap();
        let files = stage(&t, &["d.json"]);
        std::fs::rename(&out, d.join("moved")).unwrap();
        std::fs::create_dir(&out).unwrap();
        Marker::new("run", &[]).write(&out).unwrap();
        let e = t.commit(&files).unwrap_err().to_string();
        assert!(e.contains("replaced by another program"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn inputs_are_never_the_output_nor_inside_it() {
        let d = temp("inputs");
        let out = d.join("out");
        let t = Target::prepare_dir(&out, Setting::OutDir, "run", false, vec![]).unwrap();
        let files = stage(&t, &["a.json"]);
        t.commit(&files).unwrap();
        let inside = vec![Input::new(Setting::Reference, &out.join("a.json"))];
        let e = Target::prepare_dir(&out, Setting::OutDir, "run", true, inside).unwrap_err().to_string();
        assert!(e.contains("the reference input") && e.contains("is inside it"), "{e}");
        // A hard link of an input, listed in the marker.
        std::fs::write(d.join("input.mcap"), "x").unwrap();
        std::fs::remove_file(out.join("a.json")).unwrap();
        std::fs::hard_link(d.join("input.mcap"), out.join("a.json")).unwrap();
        let linked = vec![Input::new(Setting::Query, &d.join("input.mcap"))];
        let e = Target::prepare_dir(&out, Setting::OutDir, "run", true, linked).unwrap_err().to_string();
        assert!(e.contains("same file as the query input"), "{e}");
        let file = vec![Input::new(Setting::Query, &d.join("input.mcap"))];
        let e = Target::prepare_dir(&d.join("input.mcap"), Setting::OutDir, "run", true, file).unwrap_err().to_string();
        assert!(e.contains("it is the query input"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn leftovers_of_dead_processes_are_restored_or_removed() {
        let d = temp("leftovers");
        let out = d.join("out");
        let old = d.join(".out.old-999999");
        std::fs::create_dir(&old).unwrap();
        std::fs::write(old.join(crate::format::QUERY_SIDECAR), "old").unwrap();
        let partial = d.join(".out.partial-999998");
        std::fs::create_dir(&partial).unwrap();
        std::fs::write(partial.join(crate::format::REFERENCE_SIDECAR), "half").unwrap();
        let foreign = d.join(".out.partial-999997");
        std::fs::create_dir(&foreign).unwrap();
        std::fs::write(foreign.join("mine.txt"), "user").unwrap();
        let alive_one = d.join(format!(".out.partial-{}", std::process::id()));
        std::fs::create_dir(&alive_one).unwrap();
        recover_leftovers(&out, Kind::Dir, false);
        assert_eq!(std::fs::read_to_string(out.join(crate::format::QUERY_SIDECAR)).unwrap(), "old");
        assert!(!old.exists() && !partial.exists());
        assert!(foreign.join("mine.txt").exists() && alive_one.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
