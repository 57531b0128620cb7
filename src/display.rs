//! Paths and file names as semseq prints them: on one line, whatever bytes the name holds.
//!
//! A file name may contain a newline, a carriage return, an escape sequence or a Unicode
//! direction override; printed raw, it splits a message over lines or rewrites the terminal.
//! [`display_path`] and [`display_name`] escape every control character (`\n`, `\r`, `\t`, `\0`,
//! and `\x1b`-style `\u{1b}` for the others) and the Unicode bidirectional controls, and
//! replace invalid UTF-8 lossily (U+FFFD). Every message and report line that prints a path or a
//! file name goes through them. Backslashes are left alone, so ordinary paths print unchanged.

use std::fmt;
use std::path::Path;

/// A path for a message or report line: one line, control characters escaped.
pub fn display_path(p: &Path) -> String {
    display_name(&p.to_string_lossy())
}

/// A file name, topic or other user-supplied text for a message: one line, control characters
/// escaped.
pub fn display_name(s: &str) -> String {
    Escaped(s).to_string()
}

/// A [`fmt::Display`] of `s` with its control characters escaped (see the module docs).
pub struct Escaped<'a>(pub &'a str);

impl fmt::Display for Escaped<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use fmt::Write;
        for c in self.0.chars() {
            match c {
                '\n' => f.write_str("\\n")?,
                '\r' => f.write_str("\\r")?,
                '\t' => f.write_str("\\t")?,
                '\0' => f.write_str("\\0")?,
                c if needs_escape(c) => write!(f, "\\u{{{:x}}}", c as u32)?,
                c => f.write_char(c)?,
            }
        }
        Ok(())
    }
}

/// Control characters (C0, DEL, C1) and the Unicode bidirectional formatting characters.
fn needs_escape(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{061c}' | '\u{200e}' | '\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}

/// The file name only (no directories): what metadata and recording ids may name.
pub fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// `sec.nnnnnnnnn`, the way semseq prints log times (ns since the Unix epoch).
pub fn format_time(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped() {
        assert_eq!(display_name("a\nb.mcap"), "a\\nb.mcap");
        assert_eq!(display_name("x\r\t\0y"), "x\\r\\t\\0y");
        assert_eq!(display_name("\u{1b}[31mred"), "\\u{1b}[31mred");
        assert_eq!(display_name("\u{7f}\u{85}"), "\\u{7f}\\u{85}");
        assert_eq!(display_name("evil\u{202e}gpj.exe"), "evil\\u{202e}gpj.exe");
        assert_eq!(display_name("ordinary/path with spaces/é.mcap"), "ordinary/path with spaces/é.mcap");
        assert_eq!(display_name(r"back\slash"), r"back\slash");
        assert_eq!(display_path(Path::new("dir/a\nb.mcap")), "dir/a\\nb.mcap");
    }

    #[cfg(unix)]
    #[test]
    fn invalid_utf8_is_replaced() {
        use std::os::unix::ffi::OsStrExt;
        let p = Path::new(std::ffi::OsStr::from_bytes(b"a\xffb\n.mcap"));
        assert_eq!(display_path(p), "a\u{fffd}b\\n.mcap");
    }
}
