//! The file-format chapter's bounds table is the code's own list of bounds.
//!
//! Truth: `formation::limits::ALL`, the one list every experiment file is checked against.
//! The documentation states each bound once; this test fails (printing the table as it
//! should read) when a bound is added, changed or dropped without the chapter saying so.

use formation::limits::{Bound, ALL};

/// A bound's number as the chapter writes it: plain between 0.01 and 10,000, else in
/// exponent form (`1e-9`, `1e6`).
fn shown(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1e4 || x.abs() < 1e-2 {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn row(b: &Bound) -> String {
    format!(
        "| `{}` | {} | {} | {} |",
        b.key,
        shown(b.lo),
        shown(b.hi),
        b.unit
    )
}

#[test]
fn the_bounds_table_is_limits_all() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/file-formats.md");
    let doc = std::fs::read_to_string(path).unwrap();
    let start = doc
        .find("| key | from | to | unit |")
        .expect("the bounds table");
    let table: Vec<&str> = doc[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    let want: Vec<String> = ALL.iter().map(row).collect();
    assert_eq!(
        table,
        want,
        "docs/file-formats.md's bounds table should read:\n{}",
        want.join("\n")
    );
}

#[test]
fn numbers_are_shown_as_the_table_writes_them() {
    assert_eq!(shown(1e-9), "1e-9");
    assert_eq!(shown(1e6), "1e6");
    assert_eq!(shown(-1e4), "-1e4");
    assert_eq!(shown(0.999), "0.999");
    assert_eq!(shown(1000.0), "1000");
    assert_eq!(shown(0.0), "0");
}
