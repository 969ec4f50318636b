//! The plant-sim binary on its own (this also makes cargo build it for the system tests).

use std::process::Command;

#[test]
fn no_plan_times_out_with_a_clear_error() {
    let exe = env!("CARGO_BIN_EXE_plant-sim");
    let o = Command::new(exe)
        .args(["--domain", "plant-cli-test-nobody", "--plan-timeout", "0.2"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no plan"));
}
