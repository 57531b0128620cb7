//! The MCAP conformance suite (foxglove/mcap `tests/conformance`): its 416 files, regenerated here
//! by `tools/conformance_gen.rs` (not committed), checked byte for byte against the sha256 of the
//! upstream files (`tests/data/mcap_conformance.sha256`), then described by `semseq info`: every
//! file must show the channels, schemas, message counts, time range, attachments and metadata its
//! records hold, as the generator wrote them (not as any reader reads them).

use crate::common;

#[path = "../../tools/conformance_gen.rs"]
mod conformance_gen;

use std::collections::BTreeMap;

use conformance_gen::{expected, generate, variants};
use sha2::{Digest, Sha256};

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn the_generator_writes_the_upstream_files_byte_for_byte() {
    let all = variants();
    assert_eq!(all.len(), 416, "the suite has 416 files");
    let by_name: BTreeMap<String, _> = all.iter().map(|v| (format!("{}.mcap", v.name), v)).collect();
    let manifest =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/mcap_conformance.sha256")).unwrap();
    let mut checked = 0;
    for line in manifest.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let (hash, name) = line.split_once("  ").unwrap_or_else(|| panic!("bad manifest line {line:?}"));
        let v = by_name.get(name).unwrap_or_else(|| panic!("{name}: not a file of the suite"));
        assert_eq!(sha256(&generate(v)), hash, "{name} differs from the upstream file");
        checked += 1;
    }
    assert!(checked >= 80, "only {checked} files in the manifest");
}

#[test]
fn info_describes_every_conformance_file() {
    let dir = common::temp_dir("conformance");
    let mut failures = Vec::new();
    for v in variants() {
        let path = dir.join(format!("{}.mcap", v.name));
        std::fs::write(&path, generate(&v)).unwrap();
        let want = expected(&v.input);
        let info = match semseq::command::info::describe(&path) {
            Ok(i) => i,
            Err(e) => {
                failures.push(format!("{}: {e}", v.name));
                continue;
            }
        };
        let channels: Vec<_> = info
            .channels
            .iter()
            .map(|c| {
                let schema = c.schema.clone().zip(c.schema_encoding.clone());
                let metadata: Vec<(String, String)> = c.metadata.clone().into_iter().collect();
                (c.id, c.topic.clone(), schema, c.message_encoding.clone(), c.messages, metadata)
            })
            .collect();
        let time = |t: &Option<semseq::format::Time>| t.as_ref().map(|t| t.sec * 1_000_000_000 + t.nsec as u64);
        let got = conformance_gen::Expected {
            channels,
            messages: info.messages,
            time_range: time(&info.start_time).zip(time(&info.end_time)),
            attachments: info.attachments,
            metadata: info.metadata.iter().map(|m| (m.name.clone(), m.entries.clone().into_iter().collect())).collect(),
        };
        if got != want {
            failures.push(format!("{}:\n  got  {got:?}\n  want {want:?}", v.name));
        }
        // Counts come from the summary only when it holds all they need; a summary is there when
        // any of its parts was written.
        let on = |f: &str| v.features.contains(f);
        let has = |kind: &str| v.input.records.iter().any(|r| format!("{r:?}").starts_with(kind));
        let complete = on("st")
            && (on("rch") || !has("Channel"))
            && (on("rsh") || !on("rch") || !has("Schema"))
            && (on("ax") || !has("Attachment"))
            && (on("mdx") || !has("Metadata"));
        let present = ["st", "rsh", "rch", "ax", "mdx", "chx"].iter().any(|f| on(f));
        let summary = (info.summary.present, info.summary.counted_by.as_str());
        if summary != (present, if complete { "summary" } else { "stream" }) {
            failures.push(format!("{}: summary (present, counted by) {summary:?}", v.name));
        }
        if !info.warnings.is_empty() {
            failures.push(format!("{}: warnings on a valid file: {:?}", v.name, info.warnings));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{} of 416 files described wrongly:\n{}", failures.len(), failures.join("\n"));
}
