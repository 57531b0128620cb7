//! Input files opened safely: whatever reads a file the user names (a recording, a model, a
//! CSV, a segmentation) first checks it is a regular file ([`check_regular_file`]).

use std::path::Path;

use crate::error::{Error, Result};

/// Refuse anything but a regular file (or a link to one) before it is opened: opening a FIFO
/// blocks until a writer comes (forever, or it reads as empty), and mapping a directory fails
/// with "No such device".
pub fn check_regular_file(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let ft = meta.file_type();
    if ft.is_file() {
        return Ok(());
    }
    let kind = if ft.is_dir() { "directory" } else { special_kind(&ft) };
    Err(Error::NotAFile { path: path.to_path_buf(), kind: kind.into() })
}

#[cfg(unix)]
fn special_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_fifo() {
        "FIFO"
    } else if ft.is_socket() {
        "socket"
    } else if ft.is_char_device() {
        "character device"
    } else if ft.is_block_device() {
        "block device"
    } else {
        "special file"
    }
}

#[cfg(not(unix))]
fn special_kind(_: &std::fs::FileType) -> &'static str {
    "special file"
}
