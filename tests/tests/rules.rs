//! The code's own rules that a grep can check (ARCHITECTURE.md, Invariants): loops check
//! the termination flag, not `Node::wait(0)` (a `nanosleep` per wake-up); imports name what
//! they take from `wire`; nothing points outside the repository.

use std::path::{Path, PathBuf};

/// Every Rust source and Markdown document of the repository (not `target/`).
fn sources() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() && !name.starts_with('.') && name != "target" {
                stack.push(p);
            } else if name.ends_with(".rs") || name.ends_with(".md") {
                out.push(p);
            }
        }
    }
    assert!(out.len() > 50, "found the sources: {}", out.len());
    out
}

/// Truth: the rules as ARCHITECTURE.md states them; a line breaking one is named.
#[test]
fn the_code_keeps_its_grep_rules() {
    // (each pattern written in two parts, so that this file does not itself break the rule)
    let rules = [
        (
            concat!(".wait(", "Duration::ZERO)"),
            "check wire::termination_requested instead",
        ),
        (
            concat!(".wait(", "std::time::Duration::ZERO)"),
            "check wire::termination_requested instead",
        ),
        (
            concat!("use wire", "::*"),
            "name what the file takes from wire",
        ),
        (concat!("SPEC", ".md"), "no pointer outside the repository"),
        (
            concat!("..", "/shared"),
            "no pointer outside the repository",
        ),
    ];
    let mut broken = Vec::new();
    for f in sources() {
        let text = std::fs::read_to_string(&f).unwrap();
        let markdown = f.extension().is_some_and(|e| e == "md");
        for (k, line) in text.lines().enumerate() {
            for (pattern, why) in rules {
                let code_rule = !why.starts_with("no pointer");
                if line.contains(pattern) && !(markdown && code_rule) {
                    broken.push(format!("{}:{}: {pattern}: {why}", f.display(), k + 1));
                }
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

/// GitHub's anchor of a Markdown heading: lower case, spaces as `-`, punctuation other than
/// `-` and `_` dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The relative links `](target)` of a Markdown text (not web addresses).
fn relative_links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices("](") {
        let rest = &text[i + 2..];
        let Some(end) = rest.find(')') else { continue };
        let target = &rest[..end];
        if !target.contains("://") && !target.starts_with("mailto:") && !target.is_empty() {
            out.push(target.to_string());
        }
    }
    out
}

/// Truth: the files of the repository. Every relative link of README.md, ARCHITECTURE.md,
/// CHANGELOG.md and docs/ names a file that exists, and a `#part` names one of its headings.
#[test]
fn every_link_of_the_docs_resolves() {
    let mut broken = Vec::new();
    for f in sources().into_iter().filter(|f| {
        f.extension().is_some_and(|e| e == "md")
            && !f.components().any(|c| c.as_os_str() == "target")
    }) {
        let text = std::fs::read_to_string(&f).unwrap();
        for link in relative_links(&text) {
            let (path, part) = link.split_once('#').unwrap_or((&link, ""));
            let file = if path.is_empty() {
                f.clone()
            } else {
                f.parent().unwrap().join(path)
            };
            if !file.exists() {
                broken.push(format!("{}: {link}: no such file", f.display()));
                continue;
            }
            if part.is_empty() || file.is_dir() {
                continue;
            }
            let target = std::fs::read_to_string(&file).unwrap_or_default();
            let headings: Vec<String> = target
                .lines()
                .filter(|l| l.starts_with('#'))
                .map(|l| anchor(l.trim_start_matches('#')))
                .collect();
            if !headings.iter().any(|h| h == part) {
                broken.push(format!("{}: {link}: no heading #{part}", f.display()));
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

/// The anchors as GitHub makes them (the truth: GitHub's rendering of these headings).
#[test]
fn anchors_are_githubs() {
    assert_eq!(anchor(" robots.toml"), "robotstoml");
    assert_eq!(anchor(" The gain search"), "the-gain-search");
    assert_eq!(
        anchor(" Where the control loop's time goes"),
        "where-the-control-loops-time-goes"
    );
}
