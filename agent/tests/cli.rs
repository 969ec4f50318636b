//! The agent binary on its own (this also makes cargo build it for the system tests).

use std::process::{Command, Output};

fn agent(args: &[&str]) -> (Option<i32>, String) {
    let o: Output = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args(args)
        .output()
        .unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

#[test]
fn bad_domain_is_an_error_and_no_plan_times_out() {
    let (code, err) = agent(&["--id", "1", "--domain", "a/b"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("domain"), "{err}");
    // Robots are numbered from 1: refused at once, not after waiting for a plan.
    let (code, err) = agent(&["--id", "0", "--domain", "agent-cli-test-nobody"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--id 0"), "{err}");
    let (code, err) = agent(&[
        "--id",
        "1",
        "--domain",
        "agent-cli-test-nobody",
        "--plan-timeout",
        "0.2",
    ]);
    assert_eq!(code, Some(1));
    assert!(err.contains("no plan"), "{err}");
}
