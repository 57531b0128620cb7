//! `semseq layout -o FILE.json`: write the Foxglove layout of a run's sidecars
//! ([`crate::output::layout`], docs/foxglove.md). Reads nothing.
//!
//! An existing FILE is refused; with `force` it is replaced only when it is a layout this
//! semseq writes (byte for byte one of the layouts of `vanilla`, `semantic` or both), so that a
//! layout a user edited or any other file is never overwritten.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::output::layout::layout_json;
use crate::setting::Setting;
use crate::types::Method;

/// What `semseq layout` writes.
#[derive(Debug, Clone)]
pub struct LayoutConfig {
    /// The layout file.
    pub out: PathBuf,
    /// The methods of the run the layout is for (their topics).
    pub methods: Vec<Method>,
    /// Replace `out` when it is a layout semseq wrote.
    pub force: bool,
}

/// Whether `file` holds one of the layouts this semseq writes.
fn is_semseq_layout(file: &Path) -> bool {
    let Ok(bytes) = std::fs::read(file) else { return false };
    let sets: [&[Method]; 3] = [&[Method::Vanilla], &[Method::Semantic], &[Method::Vanilla, Method::Semantic]];
    sets.iter().any(|m| layout_json(m).as_bytes() == bytes.as_slice())
}

/// Write the layout (to a temporary file beside `out`, renamed into place when complete).
pub fn write_layout(cfg: &LayoutConfig) -> Result<()> {
    let out = &cfg.out;
    let refused = |reason: crate::setting::Message| Error::OutputRefused { path: out.clone(), reason };
    match std::fs::symlink_metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => return Err(Error::Write { path: out.clone(), source }),
        Ok(m) if !m.is_file() => {
            return Err(refused(crate::msg![
                "it is not a regular file (a directory, a link or a special file); ",
                Setting::OutFile,
                " names the layout file"
            ]))
        }
        Ok(_) if !cfg.force => return Err(Error::OutputFileExists { path: out.clone() }),
        Ok(_) if !is_semseq_layout(out) => {
            return Err(refused(crate::msg![
                "it is not a layout semseq wrote (its content differs from every layout `semseq layout` writes); ",
                Setting::Force,
                " replaces only those: remove it yourself or choose another ",
                Setting::OutFile
            ]))
        }
        Ok(_) => {}
    }
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = out.file_name().ok_or_else(|| {
        Error::InvalidSetting(crate::msg![
            Setting::OutFile,
            format!(" {}: names no file", crate::display::display_path(out))
        ])
    })?;
    let staging = parent.join(format!(".{}.semseq-{}.tmp", name.to_string_lossy(), std::process::id()));
    let werr = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Write { path, source }
    };
    if let Err(e) = std::fs::write(&staging, layout_json(&cfg.methods)) {
        let _ = std::fs::remove_file(&staging);
        return Err(werr(&staging)(e));
    }
    std::fs::rename(&staging, out).map_err(|e| {
        let _ = std::fs::remove_file(&staging);
        Error::Write { path: out.clone(), source: e }
    })
}
