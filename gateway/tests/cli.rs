//! The `gateway` binary as a user calls it: bad input is a clear error naming the option,
//! exit status 2, before anything joins a domain or the network. (Its work across hosts is
//! `tests/tests/hosts.rs`'s.)

use std::process::Command;

fn gateway(args: &[&str]) -> (i32, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args(args)
        .output()
        .expect("gateway runs");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn bad_options_are_clear_errors_with_status_2() {
    let cases: [(&[&str], &str); 5] = [
        (&["--domain", "d"], "give --listen or --connect"),
        (
            &["--connect", "udp/10.0.0.1:7447"],
            "--connect `udp/10.0.0.1:7447`: expected tcp/ADDRESS:PORT",
        ),
        (&["--listen", "tcp/10.0.0.1:0"], "--listen `tcp/10.0.0.1:0`"),
        (
            &["--host", "a b", "--listen", "tcp/127.0.0.1:7447"],
            "--host `a b`",
        ),
        (
            &["--domain", "no/slash", "--listen", "tcp/127.0.0.1:7447"],
            "--domain: domain `no/slash`",
        ),
    ];
    for (args, why) in cases {
        let (code, err) = gateway(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(why), "{args:?}: `{why}` not in: {err}");
    }
}
