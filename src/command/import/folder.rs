//! The images of an imported folder: which entries are image files (by their bytes, never by
//! their extension), in natural order, and the size every frame must share.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::glob::{natural_cmp, Glob};
use super::SkippedFile;
use crate::display::{display_name, display_path};
use crate::error::{Error, Result};

/// A selected image file and its codec.
pub(super) struct ImageFile {
    pub(super) path: PathBuf,
    pub(super) name: String,
    pub(super) format: image::ImageFormat,
}

pub(super) fn codec_name(f: image::ImageFormat) -> &'static str {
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

/// The images of `folder` that `glob` selects, in natural order, and the entries it matched
/// but skipped (each logged as a warning). No image at all is an error that lists the skipped.
pub(super) fn select_images(folder: &Path, glob: &Glob) -> Result<(Vec<ImageFile>, Vec<SkippedFile>)> {
    let (candidates, mut skipped) = list_folder(folder, glob)?;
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
        log::warn!("skipping {}: {}", display_path(&folder.join(&s.name)), s.reason);
    }
    if images.is_empty() {
        return Err(Error::NoImages {
            folder: folder.to_path_buf(),
            glob: glob.as_str().to_string(),
            matched,
            skipped: skipped.iter().map(|s| format!("{} ({})", display_name(&s.name), s.reason)).collect(),
        });
    }
    Ok((images, skipped))
}

/// The size (width, height) `img` declares in its header (the pixels are not decoded), refused
/// above `max_frame_pixels`: what `semseq run` would refuse to decode.
pub(super) fn frame_size(img: &ImageFile, bytes: &[u8], max_frame_pixels: u64) -> Result<(u32, u32)> {
    let size =
        image::ImageReader::with_format(std::io::Cursor::new(bytes), img.format).into_dimensions().map_err(|e| {
            Error::ImageFile {
                path: img.path.clone(),
                reason: format!("looks like {} but its header cannot be read: {e}", codec_name(img.format)),
            }
        })?;
    if let Some(reason) = crate::input::image::over_budget(size.0.into(), size.1.into(), max_frame_pixels) {
        return Err(Error::ImageFile { path: img.path.clone(), reason });
    }
    Ok(size)
}
