//! The agent binary on its own (this also makes cargo build it for the system tests).

use std::process::Command;

#[test]
fn bad_domain_is_an_error_and_no_plan_times_out() {
    let exe = env!("CARGO_BIN_EXE_agent");
    let o = Command::new(exe)
        .args(["--id", "1", "--domain", "a/b"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("domain"));
    let o = Command::new(exe)
        .args([
            "--id",
            "1",
            "--domain",
            "agent-cli-test-nobody",
            "--plan-timeout",
            "0.2",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no plan"));
}
