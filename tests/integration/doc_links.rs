//! The README, the changelog and the pages of `docs/` link only to files of the repository that
//! exist, and every `#anchor` names a heading of its target page (as GitHub renders it); no
//! markdown link leaves the repository by a relative path (`../shared` is not part of it).

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The markdown files checked: README.md, CHANGELOG.md and docs/*.md.
fn pages() -> Vec<PathBuf> {
    let mut pages = vec![root().join("README.md"), root().join("CHANGELOG.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// The text outside fenced code blocks, line by line.
fn prose(text: &str) -> Vec<&str> {
    let mut inside = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            inside = !inside;
        } else if !inside {
            out.push(line);
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, spaces to hyphens, punctuation other than `-` and
/// `_` dropped; a repeated anchor gets `-1`, `-2`, ...
fn anchors(text: &str) -> HashSet<String> {
    let mut seen: HashSet<String> = HashSet::new();
    let mut out = HashSet::new();
    for line in prose(text) {
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if hashes == 0 || hashes > 6 || !line[hashes..].starts_with(' ') {
            continue;
        }
        let slug: String = line[hashes..]
            .trim()
            .to_lowercase()
            .chars()
            .filter_map(|c| match c {
                ' ' => Some('-'),
                c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
                _ => None,
            })
            .collect();
        let mut name = slug.clone();
        let mut n = 0;
        while seen.contains(&name) {
            n += 1;
            name = format!("{slug}-{n}");
        }
        seen.insert(name.clone());
        out.insert(name);
    }
    out
}

/// The targets of the inline links `[text](target)` of a page (outside code blocks).
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose(text) {
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            match after.find(')') {
                Some(j) => {
                    out.push(after[..j].to_string());
                    rest = &after[j..];
                }
                None => break,
            }
        }
    }
    out
}

/// `base/rel` with `.` and `..` resolved lexically; None if it climbs above the filesystem root.
fn join(base: &Path, rel: &str) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in base.join(rel).components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    Some(out)
}

fn problems() -> Vec<String> {
    let root = root();
    let mut bad = Vec::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap_or_else(|e| panic!("{}: {e}", page.display()));
        let name = page.strip_prefix(&root).unwrap().display().to_string();
        for link in links(&text) {
            if link.contains("://") || link.starts_with("mailto:") {
                continue;
            }
            let (path, anchor) = link.split_once('#').unwrap_or((&link, ""));
            let target = if path.is_empty() {
                page.clone()
            } else {
                match join(page.parent().unwrap(), path) {
                    Some(t) => t,
                    None => {
                        bad.push(format!("{name}: {link} climbs above the filesystem root"));
                        continue;
                    }
                }
            };
            if !target.starts_with(&root) {
                bad.push(format!("{name}: {link} leaves the repository"));
            } else if !target.exists() {
                bad.push(format!("{name}: {link}: no such file"));
            } else if !anchor.is_empty() && target.extension().is_some_and(|x| x == "md") {
                let t = std::fs::read_to_string(&target).unwrap();
                if !anchors(&t).contains(anchor) {
                    bad.push(format!("{name}: {link}: no heading with that anchor"));
                }
            }
        }
    }
    bad
}

#[test]
fn every_relative_link_and_anchor_resolves_inside_the_repository() {
    let bad = problems();
    assert!(bad.is_empty(), "broken links:\n{}", bad.join("\n"));
}

#[test]
fn anchors_follow_githubs_rules() {
    let a = anchors("# Output safety: what `--force` replaces\n## The sidecars in Rerun's MCAP importer\n## X\n## X\n```\n# not a heading\n```\n#no\n");
    assert!(a.contains("output-safety-what---force-replaces"), "{a:?}");
    assert!(a.contains("the-sidecars-in-reruns-mcap-importer"), "{a:?}");
    assert!(a.contains("x") && a.contains("x-1"), "{a:?}");
    assert!(!a.contains("not-a-heading") && !a.contains("no"), "{a:?}");
}

#[test]
fn links_are_found_outside_code_blocks_only() {
    let l = links("see [a](docs/a.md) and [b](#b).\n```\n[c](c.md)\n```\n");
    assert_eq!(l, ["docs/a.md", "#b"]);
}
