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
