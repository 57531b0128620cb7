//! Small hostile inputs through the binary: control characters in file names.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).env_remove("RUST_LOG").output().expect("run semseq")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn png(k: usize) -> Vec<u8> {
    let img = image::GrayImage::from_fn(8, 6, |x, y| image::Luma([(k * 23 + x as usize * 3 + y as usize * 7) as u8]));
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

/// A folder with `n` 8x6 PNGs `img0.png` ...
fn image_folder(dir: &Path, n: usize) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    for k in 0..n {
        std::fs::write(dir.join(format!("img{k}.png")), png(k)).unwrap();
    }
    dir.to_path_buf()
}

#[test]
fn control_characters_in_file_names_are_escaped_on_one_line() {
    let dir = common::temp_dir("hostile-names");
    // A recording whose name holds a newline and an escape sequence, that is not MCAP.
    let bad = dir.join("a\nb\u{1b}[2J.mcap");
    std::fs::write(&bad, b"not an MCAP file at all").unwrap();
    for args in [
        vec!["info", s(&bad)],
        vec!["run", "--reference", s(&bad), "--query", s(&bad), "--out", s(&dir.join("out")), "--no-rrd"],
    ] {
        let o = semseq(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "one line: {err:?}");
        assert!(!err.contains('\u{1b}'), "{err:?}");
        let shown = format!("{}/a\\nb\\u{{1b}}[2J.mcap is not an MCAP file", s(&dir));
        assert!(err.contains(&shown), "{err:?}");
    }

    // import: a skipped file with a newline in its name warns on one line, and the report lists
    // it escaped; an image with one is imported and named escaped.
    let folder = image_folder(&dir.join("images"), 2);
    std::fs::write(folder.join("notes\nREADME.txt"), "hello").unwrap();
    std::fs::write(folder.join("img2\r.png"), png(2)).unwrap();
    let o = semseq(&["import", s(&folder), "-o", s(&dir.join("x.mcap"))]);
    let (err, rep) = (stderr(&o), stdout(&o));
    assert!(o.status.success(), "{err}");
    let warning = format!("skipping {}/notes\\nREADME.txt: not a JPEG, PNG or WebP image", s(&folder));
    assert_eq!(err.lines().filter(|l| l.contains(&warning)).count(), 1, "{err:?}");
    assert!(!err.contains("notes\n") && !rep.contains("notes\n") && !rep.contains('\r'), "{err:?} {rep:?}");
    assert!(rep.contains("3 imported: img0.png .. img2\\r.png"), "{rep:?}");
    assert!(rep.contains(": notes\\nREADME.txt\n"), "{rep:?}");
}
