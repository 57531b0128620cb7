//! Outputs are written under a temporary name next to their destination and renamed into place
//! only when complete, so a failed run leaves nothing half-written behind.

use std::path::{Path, PathBuf};

use crate::display::file_name;

/// `.NAME.TAG-PID` next to `out`.
pub fn sibling(out: &Path, tag: &str) -> PathBuf {
    out.with_file_name(format!(".{}.{tag}-{}", file_name(out), std::process::id()))
}

/// A staging file or directory that is removed again when dropped, unless [`Staging::keep`]
/// was called after it was renamed into place.
#[derive(Debug)]
pub struct Staging {
    path: PathBuf,
    keep: bool,
}

impl Staging {
    /// Stage `out` under `.NAME.partial-PID` next to it.
    pub fn next_to(out: &Path) -> Self {
        Staging { path: sibling(out, "partial"), keep: false }
    }

    /// Where the output is staged: `.NAME.partial-PID` next to the output.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The staged output has been moved into place: nothing to clean up.
    pub fn keep(&mut self) {
        self.keep = true;
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.keep {
            let _ =
                if self.path.is_dir() { std::fs::remove_dir_all(&self.path) } else { std::fs::remove_file(&self.path) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staged_files_and_directories_are_removed_unless_kept() {
        let base = std::env::temp_dir().join(format!("semseq-staging-{}", std::process::id()));
        std::fs::create_dir_all(&base).unwrap();
        let out = base.join("out");
        {
            let s = Staging::next_to(&out);
            assert_eq!(file_name(s.path()), format!(".out.partial-{}", std::process::id()));
            std::fs::create_dir(s.path()).unwrap();
            std::fs::write(s.path().join("x"), "1").unwrap();
        }
        {
            let s = Staging::next_to(&out.with_extension("mcap"));
            std::fs::write(s.path(), "1").unwrap();
        }
        assert_eq!(std::fs::read_dir(&base).unwrap().count(), 0);
        let mut s = Staging::next_to(&out);
        std::fs::write(s.path(), "1").unwrap();
        std::fs::rename(s.path(), &out).unwrap();
        s.keep();
        drop(s);
        assert!(out.exists());
        std::fs::remove_dir_all(&base).unwrap();
    }
}
