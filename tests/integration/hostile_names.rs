//! Small hostile inputs through the binary: folder entries that are not files (`semseq import`),
//! a `--times` file starting with a negative number, control characters in file names, and
//! `semseq diff` of sidecars that are not comparable.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).env_remove("RUST_LOG").output().expect("run semseq")
}

/// Like [`semseq`], but killed (and the test failed) if it has not finished after 60 s: an
/// import that opens a FIFO blocks forever.
fn semseq_bounded(args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_semseq"))
        .args(args)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run semseq");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("semseq {args:?} did not finish in 60 s (blocked on a FIFO?)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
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

#[cfg(unix)]
#[test]
fn import_warns_about_each_entry_that_is_not_a_file_and_never_opens_a_fifo() {
    let dir = common::temp_dir("hostile-entries");
    let folder = image_folder(&dir.join("images"), 3);
    let fifo = folder.join("pipe");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    std::os::unix::fs::symlink("/dev/null", folder.join("device")).unwrap();
    std::os::unix::fs::symlink(dir.join("elsewhere"), folder.join("dangling")).unwrap();
    std::fs::create_dir_all(dir.join("other")).unwrap();
    std::os::unix::fs::symlink(dir.join("other"), folder.join("linked-dir")).unwrap();
    let _socket = std::os::unix::net::UnixListener::bind(folder.join("socket")).unwrap();
    std::fs::create_dir_all(folder.join("real-sub-folder")).unwrap();

    let out = dir.join("out.mcap");
    let o = semseq_bounded(&["import", s(&folder), "-o", s(&out)]);
    let (err, rep) = (stderr(&o), stdout(&o));
    assert!(o.status.success(), "{err}");
    for (name, why) in [
        ("pipe", "a FIFO (named pipe), not a file; it is not opened"),
        ("device", "a device, not a file"),
        ("dangling", "a broken symbolic link"),
        ("linked-dir", "a symbolic link to a directory"),
        ("socket", "a socket, not a file"),
    ] {
        let line = format!("skipping {}: {why}", s(&folder.join(name)));
        assert_eq!(err.lines().filter(|l| l.contains(&line)).count(), 1, "one warning for {name}:\n{err}");
    }
    assert_eq!(err.lines().filter(|l| l.contains("skipping")).count(), 5, "no warning for the real sub-folder:\n{err}");
    assert!(rep.contains("3 imported: img0.png .. img2.png"), "{rep}");
    assert!(
        rep.contains(
            "skipped:     5 entries that are not JPEG, PNG or WebP files: dangling, device, linked-dir, pipe, socket"
        ),
        "{rep}"
    );

    // Nothing but such entries: the error counts them and says why.
    let only = dir.join("only");
    std::fs::create_dir_all(&only).unwrap();
    assert!(Command::new("mkfifo").arg(only.join("pipe")).status().unwrap().success());
    let o = semseq_bounded(&["import", s(&only), "-o", s(&dir.join("only.mcap"))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 files match") && stderr(&o).contains("pipe (a FIFO"), "{}", stderr(&o));
}

#[test]
fn a_leading_negative_time_is_a_value_refused_with_its_line_not_a_header() {
    let dir = common::temp_dir("hostile-times");
    let folder = image_folder(&dir.join("images"), 3);
    let times = dir.join("times.csv");
    let out = dir.join("out.mcap");
    let import = |content: &str| {
        std::fs::write(&times, content).unwrap();
        semseq(&["import", s(&folder), "-o", s(&out), "--times", s(&times), "--force"])
    };

    let o = import("-1\n0\n1\n");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--times") && stderr(&o).contains("line 1: time -1 is negative"),
        "names the line and the value: {}",
        stderr(&o)
    );
    let o = import("# comment\n\n-0.5, a\n0\n1\n");
    assert!(stderr(&o).contains("line 3: time -0.5 is negative"), "{}", stderr(&o));
    // A number in another form is a value too, and refused as such.
    let o = import("1e9\n2e9\n3e9\n");
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("line 1: \"1e9\" is not a time in seconds"), "{}", stderr(&o));
    // A first line that is not a number is still a header.
    let o = import("time\n0\n1\n2.5\n");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("log times:   0.000000000 .. 2.500000000 s"), "{}", stdout(&o));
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

#[test]
fn diff_of_sidecars_of_different_roles_is_not_comparable() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/golden");
    let (query, reference) = (golden.join("query.semseq.mcap"), golden.join("reference.semseq.mcap"));

    let o = semseq(&["diff", s(&query), s(&reference)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "not comparable: GOLDEN is a query sidecar (matches and difference rows), ACTUAL is a reference sidecar"
        ),
        "{}",
        stderr(&o)
    );
    let o = semseq(&["diff", s(&reference), s(&query)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("GOLDEN is a reference sidecar") && stderr(&o).contains("ACTUAL is a query sidecar"));
    let o = semseq(&["diff", s(&golden), s(&query)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("GOLDEN is an OUT_DIR (both sidecars), ACTUAL is a query sidecar"), "{}", stderr(&o));

    // An OUT_DIR whose two files are swapped.
    let dir = common::temp_dir("hostile-diff");
    let swapped = dir.join("swapped");
    std::fs::create_dir_all(&swapped).unwrap();
    std::fs::copy(&query, swapped.join("reference.semseq.mcap")).unwrap();
    std::fs::copy(&reference, swapped.join("query.semseq.mcap")).unwrap();
    let o = semseq(&["diff", s(&golden), s(&swapped)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o)
            .contains("reference.semseq.mcap is a query sidecar (matches and difference rows), not what its name says"),
        "{}",
        stderr(&o)
    );

    // Same roles still compare.
    for (a, b) in [(&query, &query), (&reference, &reference), (&golden, &golden)] {
        let o = semseq(&["diff", s(a), s(b)]);
        assert_eq!(o.status.code(), Some(0), "{} {}", stdout(&o), stderr(&o));
    }
}
