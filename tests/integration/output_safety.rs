#![cfg(target_os = "linux")]
//! Outputs never cost a user's data: `--force` replaces only what semseq wrote and never an
//! input, the final commit refuses what appeared or changed during the run (so of two concurrent
//! runs to one OUT_DIR exactly one succeeds), leftovers of killed runs are recovered by the next
//! run with a warning, and `sweep --out`, `import -o` and `attributes -o` follow the same rules.
//! Every case drives the real binary.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use semseq::format::MARKER;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> PathBuf {
    root().join("fixtures").join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// `semseq run` of the small fixtures (vanilla only, no .rrd: quick) into `out`.
fn run_cmd(reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_semseq"));
    c.args(["run", "--reference", s(reference), "--query", s(query), "--out", s(out)]);
    c.args(["--method", "vanilla", "--no-rrd"]).args(extra);
    c
}

fn run(out: &Path, extra: &[&str]) -> Output {
    run_cmd(&fixture("reference.mcap"), &fixture("query.mcap"), out, extra).output().unwrap()
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().unwrap()
}

fn refused(o: &Output, needles: &[&str]) -> String {
    let t = text(o);
    assert_eq!(o.status.code(), Some(2), "expected exit 2: {t}");
    for n in needles {
        assert!(t.contains(n), "{n:?} missing: {t}");
    }
    assert!(!t.contains("panicked"), "{t}");
    t
}

/// Names in `dir`, sorted (hidden ones too).
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

/// No staging or moved-aside directory left next to the outputs.
fn no_leftovers(dir: &Path) {
    let names = listing(dir);
    assert!(names.iter().all(|n| !n.contains(".partial-") && !n.contains(".old-")), "{names:?}");
}

/// A semseq OUT_DIR: what the run wrote, listed in its marker.
fn assert_semseq_out(out: &Path) {
    assert_eq!(
        listing(out),
        vec![MARKER.to_string(), "query.semseq.mcap".to_string(), "reference.semseq.mcap".to_string()]
    );
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join(MARKER)).unwrap()).unwrap();
    assert_eq!(m["written_by"], "semseq");
    assert_eq!(m["files"], serde_json::json!(["query.semseq.mcap", "reference.semseq.mcap"]));
}

/// Wait (bounded) until `cond` holds or `child` has exited; whether `cond` held.
fn wait_for(child: &mut Child, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return cond();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!("semseq did not finish in 120 s");
}

fn staging_of(out: &Path, child: &Child) -> PathBuf {
    out.with_file_name(format!(".{}.partial-{}", out.file_name().unwrap().to_string_lossy(), child.id()))
}

#[test]
fn force_refuses_a_directory_of_the_users_own_files() {
    let dir = common::temp_dir("safety-canary");
    let out = dir.join("mine");
    std::fs::create_dir_all(out.join("sub")).unwrap();
    std::fs::write(out.join("canary.txt"), "canary").unwrap();
    std::fs::write(out.join("sub/deep.txt"), "deep").unwrap();
    refused(&run(&out, &["--force"]), &["refusing to write", "not a directory semseq wrote", "canary.txt", "sub/"]);
    assert_eq!(std::fs::read_to_string(out.join("canary.txt")).unwrap(), "canary");
    assert_eq!(std::fs::read_to_string(out.join("sub/deep.txt")).unwrap(), "deep");
    no_leftovers(&dir);
    // A semseq OUT_DIR to which the user added a file is refused too, and keeps everything.
    let ours = dir.join("ours");
    assert!(run(&ours, &[]).status.success());
    std::fs::write(ours.join("notes.txt"), "notes").unwrap();
    refused(&run(&ours, &["--force"]), &["1 entry semseq did not write (notes.txt)"]);
    assert_eq!(std::fs::read_to_string(ours.join("notes.txt")).unwrap(), "notes");
    std::fs::remove_file(ours.join("notes.txt")).unwrap();
    // What semseq wrote is replaced.
    let o = run(&ours, &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_semseq_out(&ours);
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn force_replaces_an_out_dir_of_semseq_before_markers_but_nothing_that_only_looks_like_one() {
    let dir = common::temp_dir("safety-legacy");
    let ours = dir.join("old");
    assert!(run(&ours, &[]).status.success());
    // What semseq 0.2.0 wrote: the same files, no marker.
    std::fs::remove_file(ours.join(".semseq-outputs.json")).unwrap();
    let o = run(&ours, &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_semseq_out(&ours);
    // A file named like a sidecar that semseq did not write makes it the user's.
    std::fs::remove_file(ours.join(".semseq-outputs.json")).unwrap();
    std::fs::write(ours.join("query.semseq.mcap"), "my notes").unwrap();
    refused(&run(&ours, &["--force"]), &["not a directory semseq wrote"]);
    assert_eq!(std::fs::read_to_string(ours.join("query.semseq.mcap")).unwrap(), "my notes");
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn inputs_inside_the_output_directory_are_refused_and_untouched() {
    let dir = common::temp_dir("safety-inside");
    let out = dir.join("data");
    std::fs::create_dir(&out).unwrap();
    let (r, q) = (out.join("reference.mcap"), out.join("query.mcap"));
    std::fs::copy(fixture("reference.mcap"), &r).unwrap();
    std::fs::copy(fixture("query.mcap"), &q).unwrap();
    let o = run_cmd(&r, &q, &out, &["--force"]).output().unwrap();
    refused(&o, &["the --reference input", "is inside it", "never replaces or removes its inputs"]);
    assert!(!text(&o).contains("wrote"), "{}", text(&o));
    assert_eq!(std::fs::read(&r).unwrap(), std::fs::read(fixture("reference.mcap")).unwrap());
    assert_eq!(std::fs::read(&q).unwrap(), std::fs::read(fixture("query.mcap")).unwrap());
    assert_eq!(listing(&out), vec!["query.mcap".to_string(), "reference.mcap".to_string()]);
    // A semseq OUT_DIR whose (embedded) sidecar is this run's input: refused as well.
    let ours = dir.join("ours");
    assert!(run(&ours, &[]).status.success());
    let sidecar = ours.join("query.semseq.mcap");
    let before = std::fs::read(&sidecar).unwrap();
    let o = run_cmd(&fixture("reference.mcap"), &sidecar, &ours, &["--force"]).output().unwrap();
    refused(&o, &["the --query input", "is inside it"]);
    assert_eq!(std::fs::read(&sidecar).unwrap(), before);
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_input_file_or_a_plain_file_as_out_is_refused() {
    let dir = common::temp_dir("safety-file-out");
    let q = dir.join("query.mcap");
    std::fs::copy(fixture("query.mcap"), &q).unwrap();
    let o = run_cmd(&fixture("reference.mcap"), &q, &q, &["--force"]).output().unwrap();
    refused(&o, &["it is the --query input", "never writes over its inputs"]);
    assert!(q.is_file());
    assert_eq!(std::fs::read(&q).unwrap(), std::fs::read(fixture("query.mcap")).unwrap());
    // A plain file that is no input: called a file, not an output directory, and kept.
    let notes = dir.join("notes.txt");
    std::fs::write(&notes, "notes").unwrap();
    refused(&run(&notes, &["--force"]), &["is an existing file, not a directory"]);
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "notes");
    assert_eq!(listing(&dir), vec!["notes.txt".to_string(), "query.mcap".to_string()]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dot_and_a_dangling_link_are_refused_before_the_inputs_are_read() {
    let dir = common::temp_dir("safety-early");
    // Not an MCAP: a check after reading the inputs would report this file instead.
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, "not an mcap").unwrap();
    let o = run_cmd(&bad, &bad, Path::new("."), &[]).current_dir(&dir).output().unwrap();
    let t = refused(&o, &["--out \".\" names no new entry"]);
    assert!(!t.contains("not an MCAP"), "{t}");
    let link = dir.join("link");
    std::os::unix::fs::symlink(dir.join("nowhere"), &link).unwrap();
    let t = refused(&run_cmd(&bad, &bad, &link, &[]).output().unwrap(), &["symbolic link", "does not exist"]);
    assert!(!t.contains("not an MCAP"), "{t}");
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert!(!dir.join("nowhere").exists());
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_directory_that_appears_during_the_run_is_refused_at_commit() {
    let dir = common::temp_dir("safety-appears");
    for force in [false, true] {
        let out = dir.join(format!("out-{force}"));
        let mut extra = vec![];
        if force {
            assert!(run(&out, &[]).status.success());
            extra.push("--force");
        }
        // The run's staging directory appears once its output checks have passed: then a user's
        // file is put where the output goes. (Bounded: the run may commit first; then try again.)
        let mut won = false;
        for _ in 0..5 {
            let mut child = run_cmd(&fixture("reference.mcap"), &fixture("query.mcap"), &out, &extra)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let staging = staging_of(&out, &child);
            let started = wait_for(&mut child, || staging.exists());
            let mut placed = false;
            if started && child.try_wait().unwrap().is_none() {
                // Without --force: a new directory (fails if the run committed already).
                placed = force || std::fs::create_dir(&out).is_ok();
                if placed {
                    std::fs::write(out.join("mine.txt"), "mine").unwrap();
                }
            }
            let o = child.wait_with_output().unwrap();
            if o.status.code() == Some(2) {
                assert!(placed, "{}", text(&o));
                let needle =
                    if force { "changed while semseq was running" } else { "appeared while semseq was running" };
                refused(&o, &[needle]);
                if force {
                    assert!(text(&o).contains("mine.txt"), "{}", text(&o));
                    // The earlier output is still there too.
                    assert!(out.join("query.semseq.mcap").exists() && out.join(MARKER).exists());
                }
                assert_eq!(std::fs::read_to_string(out.join("mine.txt")).unwrap(), "mine");
                won = true;
                break;
            }
            // The run committed first: the file went into (or next to) its output; start over.
            assert!(o.status.success(), "{}", text(&o));
            if force {
                let _ = std::fs::remove_file(out.join("mine.txt"));
                for n in listing(&dir).iter().filter(|n| n.contains(".partial-")) {
                    std::fs::remove_dir_all(dir.join(n)).unwrap();
                }
            } else {
                std::fs::remove_dir_all(&out).unwrap();
            }
        }
        assert!(won, "the file never landed while the run was running (force {force})");
        no_leftovers(&dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn of_two_concurrent_runs_to_one_out_dir_exactly_one_succeeds() {
    let dir = common::temp_dir("safety-concurrent");
    for force in [false, true] {
        let out = dir.join(format!("out-{force}"));
        let extra: &[&str] = if force { &["--force"] } else { &[] };
        if force {
            assert!(run(&out, &[]).status.success());
        }
        let spawn = || {
            run_cmd(&fixture("reference.mcap"), &fixture("query.mcap"), &out, extra)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (mut a, b) = (spawn(), spawn());
        let (sa, sb) = (staging_of(&out, &a), staging_of(&out, &b));
        // Both past their start checks at once (bounded: seen unless one finished first).
        let both = wait_for(&mut a, || sa.exists() && sb.exists());
        let (oa, ob) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let ok = [&oa, &ob].iter().filter(|o| o.status.success()).count();
        assert_eq!(ok, 1, "force {force}:\n{}\n{}", text(&oa), text(&ob));
        let loser = if oa.status.success() { &ob } else { &oa };
        let needle = match (force, both) {
            (false, true) => "appeared while semseq was running",
            (true, true) => "changed while semseq was running",
            (false, false) => "already exists",
            (true, false) => "",
        };
        let t = refused(loser, &[needle]);
        println!("force {force}, both staged at once {both}: {}", t.trim());
        assert_semseq_out(&out);
        no_leftovers(&dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two PIDs that no process has.
fn dead_pids() -> (u32, u32) {
    let mut free = (900_000..=999_999u32).rev().filter(|p| !Path::new(&format!("/proc/{p}")).exists());
    (free.next().unwrap(), free.next().unwrap())
}

#[test]
fn leftovers_of_a_killed_run_are_restored_or_removed_with_a_warning() {
    let dir = common::temp_dir("safety-leftovers");
    let out = dir.join("out");
    let (pid, other_pid) = dead_pids();
    // Killed between the two renames of a --force swap: only `.out.old-PID` holds the output.
    assert!(run(&out, &[]).status.success());
    let old = dir.join(format!(".out.old-{pid}"));
    std::fs::rename(&out, &old).unwrap();
    // Killed while writing: an unfinished staging directory.
    let partial = dir.join(format!(".out.partial-{pid}"));
    std::fs::create_dir(&partial).unwrap();
    std::fs::write(partial.join("query.semseq.mcap"), "half written").unwrap();
    // Something that is not semseq's under such a name is left alone.
    let foreign = dir.join(format!(".out.partial-{other_pid}"));
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("mine.txt"), "mine").unwrap();
    // Without --force: restored, then refused as existing.
    let t = refused(&run(&out, &[]), &["already exists"]);
    assert!(t.contains(&format!("restored {} from {}", out.display(), old.display())), "{t}");
    assert!(t.contains(&format!("removed {}", partial.display())), "{t}");
    assert!(t.contains(&format!("left {}", foreign.display())), "{t}");
    assert_semseq_out(&out);
    assert!(!old.exists() && !partial.exists());
    assert_eq!(std::fs::read_to_string(foreign.join("mine.txt")).unwrap(), "mine");
    std::fs::remove_dir_all(&foreign).unwrap();
    // Killed after an atomic swap, before removing the old output: removed, the run goes on.
    let swapped = dir.join(format!(".out.partial-{pid}"));
    std::fs::create_dir(&swapped).unwrap();
    for f in listing(&out) {
        std::fs::copy(out.join(&f), swapped.join(&f)).unwrap();
    }
    let o = run(&out, &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains(&format!("removed {}", swapped.display())), "{}", text(&o));
    assert_semseq_out(&out);
    assert_eq!(listing(&dir), vec!["out".to_string()]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_reports_count_as_semseqs_outputs() {
    let dir = common::temp_dir("safety-eval");
    let out = dir.join("out");
    assert!(run(&out, &[]).status.success());
    let gt = fixture("ground_truth.csv");
    let o = semseq(&["eval", s(&out), "--ground-truth", s(&gt)]);
    assert!(o.status.success(), "{}", text(&o));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join(MARKER)).unwrap()).unwrap();
    assert_eq!(
        m["files"],
        serde_json::json!([
            "eval.json",
            "pr.png",
            "pr_lab.png",
            "query.semseq.mcap",
            "recall_at_k.png",
            "reference.semseq.mcap"
        ])
    );
    let o = run(&out, &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_semseq_out(&out);
    // A new --report directory gets a marker; an existing directory of the user's gets none.
    let report = dir.join("report");
    assert!(semseq(&["eval", s(&out), "--ground-truth", s(&gt), "--report", s(&report)]).status.success());
    assert!(report.join(MARKER).exists());
    let user = dir.join("user");
    std::fs::create_dir(&user).unwrap();
    assert!(semseq(&["eval", s(&out), "--ground-truth", s(&gt), "--report", s(&user)]).status.success());
    assert!(!user.join(MARKER).exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_out_is_refused_without_force_and_replaced_only_if_semseqs() {
    let dir = common::temp_dir("safety-sweep");
    let out = dir.join("sweep");
    let sweep = |extra: &[&str]| {
        let mut args = vec!["sweep", "--reference", "fixtures/reference.mcap", "--query", "fixtures/query.mcap"];
        args.extend(["--ground-truth", "fixtures/ground_truth.csv", "--method", "vanilla"]);
        args.extend(["--r-values", "10", "--p-values", "4", "--out", s(&out)]);
        args.extend(extra);
        Command::new(env!("CARGO_BIN_EXE_semseq")).current_dir(root()).args(&args).output().unwrap()
    };
    let o = sweep(&[]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(listing(&out), vec![MARKER.to_string(), "sweep.json".to_string(), "sweep.png".to_string()]);
    let before = std::fs::read(out.join("sweep.json")).unwrap();
    refused(&sweep(&[]), &["already exists (give --force to replace it)"]);
    assert_eq!(std::fs::read(out.join("sweep.json")).unwrap(), before);
    let o = sweep(&["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(out.join("mine.txt"), "mine").unwrap();
    refused(&sweep(&["--force"]), &["mine.txt"]);
    assert_eq!(std::fs::read_to_string(out.join("mine.txt")).unwrap(), "mine");
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A folder of three tiny PNGs.
fn image_folder(dir: &Path) -> PathBuf {
    let folder = dir.join("imgs");
    std::fs::create_dir(&folder).unwrap();
    for k in 0..3u8 {
        let img = image::GrayImage::from_fn(8, 8, |x, y| image::Luma([k * 40 + (x * y) as u8]));
        img.save(folder.join(format!("{k}.png"))).unwrap();
    }
    folder
}

#[test]
fn import_and_attributes_outputs_replace_only_semseq_recordings_and_never_an_input() {
    let dir = common::temp_dir("safety-files");
    let folder = image_folder(&dir);
    let out = dir.join("t.mcap");
    let import = |extra: &[&str]| {
        let mut args = vec!["import", s(&folder), "-o", s(&out)];
        args.extend(extra);
        semseq(&args)
    };
    // A file semseq did not write: refused even with --force, and kept.
    std::fs::write(&out, "not semseq's").unwrap();
    refused(&import(&["--force"]), &["not a file semseq wrote"]);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "not semseq's");
    std::fs::remove_file(&out).unwrap();
    // New, then refused without --force, then replaced with it.
    assert!(import(&[]).status.success());
    refused(&import(&[]), &["already exists (give --force to replace it)"]);
    let o = import(&["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    // A directory or a link is not an output file.
    let sub = dir.join("sub");
    std::fs::create_dir(&sub).unwrap();
    refused(&semseq(&["import", s(&folder), "-o", s(&sub), "--force"]), &["existing directory, not a file"]);
    // An input (the --times CSV) as the output: refused, kept.
    let times = dir.join("times.csv");
    std::fs::write(&times, "0\n1\n2\n").unwrap();
    refused(&semseq(&["import", s(&folder), "--times", s(&times), "-o", s(&times), "--force"]), &["the --times input"]);
    assert_eq!(std::fs::read_to_string(&times).unwrap(), "0\n1\n2\n");

    // attributes -o: the recording it reads (semseq's own) is never replaced.
    let model = fixture("models/tiny.onnx");
    let rec_before = std::fs::read(&out).unwrap();
    let attrs = |o: &Path, extra: &[&str]| {
        let mut args = vec!["attributes", s(&out), "--model", s(&model), "-o", s(o)];
        args.extend(extra);
        semseq(&args)
    };
    refused(&attrs(&out, &["--force"]), &["it is the REC.mcap input"]);
    assert_eq!(std::fs::read(&out).unwrap(), rec_before);
    // Checked before the model is loaded: a missing model is not what is reported.
    let other = dir.join("other.mcap");
    std::fs::write(&other, "not semseq's").unwrap();
    let mut args = vec!["attributes", s(&out), "--model", "missing.onnx", "-o", s(&other), "--force"];
    let t = refused(&semseq(&args), &["not a file semseq wrote"]);
    assert!(!t.contains("missing.onnx"), "{t}");
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "not semseq's");
    // A new output, refused without --force, replaced with it (it is semseq's).
    let a = dir.join("attrs.mcap");
    let o = attrs(&a, &[]);
    assert!(o.status.success(), "{}", text(&o));
    refused(&attrs(&a, &[]), &["already exists"]);
    args = vec!["attributes", s(&out), "--model", s(&model), "-o", s(&a), "--force"];
    let o = semseq(&args);
    assert!(o.status.success(), "{}", text(&o));
    no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}
