//! A system across hosts: two network namespaces joined by a veth pair, each with its own
//! /dev/shm and iceoryx2 folder (a private mount namespace), so that the only way from one
//! to the other is the gateways' Zenoh link over the pair's addresses. Needs root (CI runs
//! as root); without it each test says why and does nothing.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use system_tests::*;

/// Two hosts: network namespaces `a` and `b`, 10.77.<k>.1 and .2 on the pair.
struct Hosts {
    ns: [String; 2],
    addr: [String; 2],
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

impl Hosts {
    fn new(tag: u8) -> Result<Hosts, String> {
        let id = std::process::id() % 10000;
        let ns = [format!("fm{id}a{tag}"), format!("fm{id}b{tag}")];
        let veth = [format!("v{id}a{tag}"), format!("v{id}b{tag}")];
        let addr = [format!("10.77.{tag}.1"), format!("10.77.{tag}.2")];
        let h = Hosts { ns, addr };
        for n in &h.ns {
            ip(&["netns", "add", n])?;
        }
        ip(&[
            "link", "add", &veth[0], "type", "veth", "peer", "name", &veth[1],
        ])?;
        for ((v, ns), addr) in veth.iter().zip(&h.ns).zip(&h.addr) {
            ip(&["link", "set", v, "netns", ns])?;
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", v])?;
            ip(&["-n", ns, "link", "set", v, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(h)
    }

    /// `program args` on host k: in its network namespace, with a /dev/shm and an iceoryx2
    /// folder of its own (the processes of one call share them; two calls on one host do
    /// not, so each host's processes are started by one call).
    fn command(&self, k: usize, script: &str) -> Command {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns[k],
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args(["sh", "-c"])
        .arg(format!(
            "mount -t tmpfs tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && \
                 mount -t tmpfs tmpfs /tmp/iceoryx2 && {script}"
        ));
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for n in &self.ns {
            let _ = ip(&["netns", "del", n]);
        }
    }
}

fn hosts_or_skip(tag: u8) -> Option<Hosts> {
    match Hosts::new(tag) {
        Ok(h) => Some(h),
        Err(e) => {
            eprintln!("SKIPPED: cannot make network namespaces here ({e}); run as root");
            None
        }
    }
}

fn b(name: &str) -> String {
    bin(name).display().to_string()
}

/// Host b's processes: its gateway, connected to host a's, and the agents of `robots`.
fn start_host_b(h: &Hosts, d: &str, robots: &[usize], logs: &Path) -> Child {
    let mut script = format!(
        "{} --domain {d} --host b --connect tcp/{}:7447 & ",
        b("gateway"),
        h.addr[0]
    );
    for k in robots {
        script.push_str(&format!("{} --domain {d} --id {k} & ", b("agent")));
    }
    script.push_str("wait");
    use std::os::unix::process::CommandExt;
    h.command(1, &script)
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(logs.join("host-b.log")).unwrap())
        .spawn()
        .expect("host b starts")
}

fn stop_group(c: &mut Child) {
    // SAFETY: kill(2) on the process group this test made (process_group(0)).
    unsafe { libc::kill(-(c.id() as i32), libc::SIGTERM) };
    let _ = c.wait();
}

/// Truth: the in-process simulator, as for one host (`runtime.rs`): the gateways carry every
/// message unchanged, so a lockstep run with robots 3 and 4 on another host records the same
/// samples.csv, byte for byte.
#[test]
fn lockstep_across_two_hosts_reproduces_simulate_exactly() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(1) else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain("hosts");
    let exp = ["-e", "set1", "--duration", "10"];
    let mut sim = vec!["simulate", "--out", "sim", "--no-mcap"];
    sim.extend(exp);
    run_ok(&sim, dir.path());
    let hosts = dir.path().join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "host = \"a\"\nlisten = \"tcp/{}:7447\"\n[[remote]]\nname = \"b\"\nrobots = [3, 4]\n",
            h.addr[0]
        ),
    )
    .unwrap();
    let mut remote = start_host_b(&h, &d, &[3, 4], dir.path());
    let run = format!(
        "cd {} && {} run {} --domain {d} --out run --hosts {}",
        dir.path().display(),
        b("supervisor"),
        exp.join(" "),
        hosts.display()
    );
    let o = h.command(0, &run).output().expect("host a runs");
    stop_group(&mut remote);
    let log = std::fs::read_to_string(dir.path().join("host-b.log")).unwrap_or_default();
    assert!(
        o.status.success(),
        "run failed:\n{}\nhost b:\n{log}",
        text(&o)
    );
    assert!(text(&o).contains("host b: agent --domain"), "{}", text(&o));
    let a = std::fs::read(dir.path().join("sim/samples.csv")).unwrap();
    let r = std::fs::read(dir.path().join("run/samples.csv")).unwrap();
    assert!(
        a == r,
        "samples.csv differs between the two-host run and simulate"
    );
}
