//! The tree speaks of itself only: no tracked file names the history of its making
//! (numbered work items or work periods), team roles, branch names, or files that live
//! outside the repository (the paper's extra numbers are in `docs/paper-facts.md`).
//!
//! Files: `git ls-files` from the workspace root; without git (or outside a checkout) the
//! tree is walked instead, skipping build and run outputs, and the test says so on stderr.
//! This file holds the pattern list and is not scanned itself. Binary (non-UTF-8) files are
//! skipped. A failure prints `file:line: [rule] line` for every match.
//!
//! Allowed: API terms ("a Zenoh session", "session" with no number after it and no "this",
//! "last", "earlier", "previous" or "next" before it), "issue" or
//! "item" without a number, an issue in a URL (`.../issues/7`), `path = "../shared"` in a
//! Cargo manifest (no slash after it).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root (this crate lives in `tests/`).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// This file, relative to the root: it spells every pattern, so it is not scanned.
const SELF: &str = "tests/tests/tree_hygiene.rs";

/// Tracked files (relative paths), or `None` when git cannot list them.
fn git_files(root: &Path) -> Option<Vec<String>> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let list = String::from_utf8(out.stdout).ok()?;
    Some(
        list.split('\0')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect(),
    )
}

/// Directories that hold build or run outputs, never sources.
const SKIP_DIRS: &[&str] = &[
    ".git",
    "target",
    ".venv",
    "runs",
    "experiments",
    "node_modules",
    "artifacts",
    "corpus",
];

/// Every file under `root` outside [`SKIP_DIRS`] (the fallback without git).
fn walk(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            let Ok(ft) = e.file_type() else { continue };
            if ft.is_dir() {
                if !SKIP_DIRS.contains(&name.as_str()) {
                    stack.push(p);
                }
            } else if ft.is_file() {
                if let Ok(rel) = p.strip_prefix(root) {
                    out.push(rel.to_string_lossy().replace('\\', "/"));
                }
            }
        }
    }
    out.sort();
    out
}

fn is_word(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// True when `word` starts at `i` of `s` on a word boundary.
fn word_at(s: &[u8], i: usize, word: &str) -> bool {
    s[i..].starts_with(word.as_bytes()) && (i == 0 || !is_word(s[i - 1]))
}

/// True when, after `j`, at most two separators from `seps` and then a digit follow.
fn number_follows(s: &[u8], mut j: usize, seps: &[u8]) -> bool {
    let mut n = 0;
    while j < s.len() && seps.contains(&s[j]) && n < 2 {
        j += 1;
        n += 1;
    }
    j < s.len() && s[j].is_ascii_digit()
}

/// The rules a line breaks (names), on its ASCII-lowercased text.
fn violations(line: &str) -> Vec<&'static str> {
    let l = line.to_ascii_lowercase();
    let s = l.as_bytes();
    let mut found = Vec::new();
    let mut hit = |rule: &'static str| {
        if !found.contains(&rule) {
            found.push(rule);
        }
    };
    // The patterns are split so that this file does not match them itself.
    if l.contains(concat!("reference", "-facts")) {
        hit("file outside the repository");
    }
    if l.contains(concat!("..", "/shared/")) {
        hit("path outside the repository");
    }
    // A checkout's own absolute location: a reader's clone lives elsewhere.
    if l.contains(concat!("/wo", "rk/")) {
        hit("path outside the repository");
    }
    for i in 0..s.len() {
        // "issue" or "issues", then a number (after a space, "#", "-" or "_"): a numbered work item.
        for w in ["issues", "issue"] {
            if word_at(s, i, w) && number_follows(s, i + w.len(), b" #-_") {
                hit("numbered work item");
            }
        }
        // "item 3", "item #3".
        if word_at(s, i, "item") && number_follows(s, i + 4, b" #") {
            hit("numbered work item");
        }
        // "session" or "sessions", then a number (directly or after a space, "#", "-" or "_"): a
        // work period.
        for w in ["sessions", "session"] {
            if word_at(s, i, w) && number_follows(s, i + w.len(), b" #-_") {
                hit("numbered work period");
            }
        }
        // "this session", "earlier sessions": a work period without a number.
        for w in ["this ", "last ", "earlier ", "previous ", "next "] {
            if word_at(s, i, w) && s[i + w.len()..].starts_with(b"session") {
                hit("work period");
            }
        }
        // Team roles.
        if word_at(s, i, "engineer") {
            hit("team role");
        }
        if word_at(s, i, "lead's") {
            hit("team role");
        }
        for w in ["the lead", "project lead"] {
            // "the lead" and "the leads", not "the leading".
            if word_at(s, i, w) {
                let rest = &s[i + w.len()..];
                let rest = rest.strip_prefix(b"s").unwrap_or(rest);
                if rest.first().is_none_or(|&c| !c.is_ascii_alphabetic()) {
                    hit("team role");
                }
            }
        }
        // A branch name in backticks, or the main branch as a point in time ("main at 3f87c95",
        // "main d673691", "main at 12:45").
        if word_at(s, i, "branch `") {
            hit("branch name");
        }
        if word_at(s, i, "main ") {
            let rest = &s[i + 5..];
            let rest = rest.strip_prefix(b"at ").unwrap_or(rest);
            let hex = rest.iter().take_while(|c| c.is_ascii_hexdigit()).count();
            let digit_first = rest.first().is_some_and(u8::is_ascii_digit);
            if hex >= 7 || digit_first {
                hit("branch name");
            }
        }
    }
    found
}

#[test]
fn tracked_files_speak_of_the_project_only() {
    let root = root();
    let files = match git_files(&root) {
        Some(f) => f,
        None => {
            eprintln!(
                "tree_hygiene: git cannot list tracked files here; walking {} instead \
                 (skipping {SKIP_DIRS:?})",
                root.display()
            );
            walk(&root)
        }
    };
    assert!(!files.is_empty(), "no files found under {}", root.display());
    let mut report = Vec::new();
    let mut scanned = 0usize;
    for rel in &files {
        if rel == SELF {
            continue;
        }
        let Ok(bytes) = std::fs::read(root.join(rel)) else {
            continue; // listed but absent (deleted in the work tree)
        };
        let Ok(text) = String::from_utf8(bytes) else {
            continue; // binary: figures, fuzz seeds
        };
        scanned += 1;
        for (n, line) in text.lines().enumerate() {
            for rule in violations(line) {
                let text: String = line.trim().chars().take(200).collect();
                report.push(format!("{rel}:{}: [{rule}] {text}", n + 1));
            }
        }
    }
    assert!(scanned > 0, "no text file was scanned");
    assert!(
        report.is_empty(),
        "{} line(s) name the history of the tree, a team role or a file outside it; say what \
         is and why instead (facts from outside: docs/paper-facts.md):\n{}",
        report.len(),
        report.join("\n")
    );
}

#[test]
fn the_rules_catch_what_they_should_and_allow_api_terms() {
    for bad in [
        concat!("as in issue", " 7"),
        concat!("Issue", " #7's goals"),
        concat!("see issue", "-12"),
        concat!("(issues", " 5 and 6)"),
        concat!("item", " 3 of the list"),
        concat!("Session", " 3 measured"),
        concat!("the session", "-4 table"),
        "not resolved this session",
        "the seed of earlier sessions",
        concat!("session", "3 results"),
        "the other engineers' builds",
        "quiet but for the lead's builds",
        "ask the lead",
        "on branch `mcu-blob-layout`",
        "built on main at 3f87c95",
        "on main d673691",
        "observations of main at 12:45 UTC",
        concat!("see reference", "-facts.md"),
        concat!("read ..", "/shared/design.md"),
        concat!("export LIBTORCH=/wo", "rk/main/.venv/torch"),
    ] {
        assert!(!violations(bad).is_empty(), "not caught: {bad:?}");
    }
    for good in [
        "a Zenoh session opens",
        "the session is closed; an iceoryx2 node",
        "an issue of the crate: https://github.com/o/r/issues/7",
        "shared = { path = \"../shared\" }",
        "the parent chain does not lead to `start`",
        "along a leading axis",
        "test helpers shared by the tests",
        "branch-free inner loop",
        "one item per line",
        "the main table, 8 min",
        "main at the end of the run",
        "the network's work/step ratio",
    ] {
        assert!(
            violations(good).is_empty(),
            "flagged: {good:?} {:?}",
            violations(good)
        );
    }
}
