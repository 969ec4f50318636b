//! A system across hosts: two network namespaces joined by a veth pair, each with its own
//! /dev/shm and iceoryx2 folder (a private mount namespace), so that the only way from one
//! to the other is the gateways' Zenoh link over the pair's addresses. Needs root (CI runs
//! as root); without it each test says why and does nothing.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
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
        .arg(format!("mount -t tmpfs tmpfs /dev/shm && {script}"));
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

/// How host b's processes are started.
#[derive(Clone, Copy, PartialEq)]
enum HostB {
    /// its gateway as a service (restarted 0.1 s after it ends, as a service manager would),
    /// then, once it is up (its file of remote nodes written), the agents of robots 3 and 4
    Service,
    /// the agents of robots 3 and 4 at once, each with `--connect` (the first to get the
    /// host's gateway claim starts the gateway the other uses)
    ByHand,
}

fn start_host_b(h: &Hosts, d: &str, logs: &Path, how: HostB) -> Child {
    let a = format!("tcp/{}:7447", h.addr[0]);
    let gateway = format!("{} --domain {d} --host b --connect {a}", b("gateway"));
    let script = match how {
        HostB::Service => {
            let agent = |k| format!("{} --domain {d} --id {k}", b("agent"));
            let up = wire::remote_nodes_path(&wire::Domain::parse(d).unwrap().prefix());
            format!(
                "(while true; do {gateway}; sleep 0.1; done) & \
                 until [ -e {} ]; do sleep 0.02; done; {} & {} & wait",
                up.display(),
                agent(3),
                agent(4)
            )
        }
        HostB::ByHand => {
            let agent = |k| format!("{} --domain {d} --id {k} --connect {a}", b("agent"));
            format!("{} & {} & wait", agent(3), agent(4))
        }
    };
    use std::os::unix::process::CommandExt;
    h.command(1, &script)
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(logs.join("host-b.log")).unwrap())
        .spawn()
        .expect("host b starts")
}

fn stop_group(c: &mut Child) {
    let group = -(c.id() as i32);
    // SAFETY: kill(2) on the process group this test made (process_group(0)).
    unsafe { libc::kill(group, libc::SIGTERM) };
    let _ = c.wait();
    // Every process of the group, not only its shell: a gateway still closing its Zenoh
    // session holds the host's gateway claim (the abstract socket is per network namespace),
    // so the next test's gateway on this host would be refused and its agents would wait
    // at a gateway serving the old /dev/shm.
    // SAFETY: kill(2) with signal 0 only asks whether the group has a process left.
    let gone = eventually(
        Duration::from_secs(10),
        || unsafe { libc::kill(group, 0) } != 0,
    );
    if !gone {
        // SAFETY: as above.
        unsafe { libc::kill(group, libc::SIGKILL) };
    }
}

/// The pid of a process of binary `exe` whose arguments include `args` in a row (every
/// namespace shares the pid space).
fn pid_of(exe: &str, args: &[&str]) -> Option<u32> {
    let want = format!("\0{}\0", args.join("\0"));
    let exe = format!("/{exe}");
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let first = cmd.split(|&c| c == 0).next()?;
        let ok = first.ends_with(exe.as_bytes()) && String::from_utf8_lossy(&cmd).contains(&want);
        ok.then_some(pid)
    })
}

/// The pid of host `host`'s gateway of domain `d`.
fn gateway_pid(d: &str, host: &str) -> Option<u32> {
    pid_of("gateway", &["--domain", d, "--host", host])
}

/// `agent --domain d --id k` started by hand on the host of robot `beside`'s agent (in its
/// network and mount namespaces): its exit status and what it said.
fn agent_beside(d: &str, beside: usize, k: usize) -> (i32, String) {
    let pid = pid_of("agent", &["--domain", d, "--id", &beside.to_string()]).expect("agent runs");
    let o = Command::new("nsenter")
        .args(["-t", &pid.to_string(), "-m", "-n", "--"])
        .arg(bin("agent"))
        .args(["--domain", d, "--id", &k.to_string()])
        .output()
        .unwrap();
    (o.status.code().unwrap_or(-1), text(&o))
}

/// A run of `exp` with robots 3 and 4 on host b (started `how`): `during` is called once
/// host b's agents hold the plan and the samples have run 1.5 s. Returns host a's output,
/// whether host b's agents both ended, and host b's log.
fn run_across(
    h: &Hosts,
    d: &str,
    dir: &Path,
    exp: &[&str],
    how: HostB,
    during: impl FnOnce(),
) -> (String, bool, String) {
    let hosts = dir.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "host = \"a\"\nlisten = \"tcp/{}:7447\"\n[[remote]]\nname = \"b\"\nrobots = [3, 4]\n",
            h.addr[0]
        ),
    )
    .unwrap();
    let mut remote = start_host_b(h, d, dir, how);
    let run = format!(
        "cd {} && {} run {} --domain {d} --out run --hosts {}",
        dir.display(),
        b("supervisor"),
        exp.join(" "),
        hosts.display()
    );
    // (the gateways log each message they refuse at debug)
    let a = h
        .command(0, &run)
        .env("RUST_LOG", "info,gateway=debug")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("host a runs");
    let log = || std::fs::read_to_string(dir.join("host-b.log")).unwrap_or_default();
    let joined = eventually(Duration::from_secs(20), || {
        log().matches("plan received").count() == 2
    });
    if joined {
        std::thread::sleep(Duration::from_millis(1500));
        during();
    }
    let o = a.wait_with_output().unwrap();
    // host b's agents end on the run's stop, which crossed before host a's gateway stopped
    let ended = eventually(Duration::from_secs(5), || {
        log().matches("agent exiting").count() == 2
    });
    stop_group(&mut remote);
    assert!(
        joined && o.status.success(),
        "run failed:\n{}\nhost b:\n{}",
        text(&o),
        log()
    );
    (text(&o), ended, log())
}

/// `run/samples.csv` and `sim/samples.csv` under `dir` are the same bytes.
fn assert_run_is_simulate(dir: &Path, what: &str) {
    let a = std::fs::read(dir.join("sim/samples.csv")).unwrap();
    let r = std::fs::read(dir.join("run/samples.csv")).unwrap();
    assert!(a == r, "{what}: samples.csv differs from simulate's");
}

/// Truth: the in-process simulator, as for one host (`runtime.rs`): the gateways carry every
/// message unchanged, so a lockstep run with robots 3 and 4 on another host records the same
/// samples.csv, byte for byte.
#[test]
fn lockstep_across_two_hosts_reproduces_simulate_exactly() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(1) else { return };
    let dir = tempfile::tempdir().unwrap();
    let exp = ["-e", "set1", "--duration", "10"];
    let mut sim = vec!["simulate", "--out", "sim", "--no-mcap"];
    sim.extend(exp);
    run_ok(&sim, dir.path());
    // host b run as a service, then by hand with `agent --connect`, each in a domain of its
    // own: nothing the first left on host b (its /dev/shm, a gateway still closing) is in
    // the second's way, as for any two tests
    for (how, name) in [
        (HostB::Service, "hosts-service"),
        (HostB::ByHand, "hosts-hand"),
    ] {
        let d = domain(name);
        let (out, ended, log) = run_across(&h, &d, dir.path(), &exp, how, || {});
        assert!(out.contains("host b: agent --domain"), "{out}");
        assert!(ended && log.matches("ok=true").count() == 2, "{log}");
        assert_run_is_simulate(dir.path(), "the two-host run");
        std::fs::remove_dir_all(dir.path().join("run")).unwrap();
    }
}

/// (robot, sample time) of events.
type Timed = Vec<(u64, f64)>;

/// (robot, t) of each event of `kind`, by robot and time.
fn timed(s: &serde_json::Value, kind: &str) -> Timed {
    let mut v: Timed = events(s, kind)
        .iter()
        .map(|e| (e["robot"].as_u64().unwrap(), e["t"].as_f64().unwrap()))
        .collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v
}

/// The robots stopped and rejoined.
fn stops_and_rejoins(s: &serde_json::Value) -> (Timed, Timed) {
    (timed(s, "robot-stopped"), timed(s, "agent-rejoined"))
}

/// Truth: what the cut must do by the runtime's rules. (Before the cut, a second agent for
/// a robot whose agent runs on the other host is refused, on either host.) The link down
/// for 2 s (longer than Zenoh's 1 s lease, so that each host hears the other's nodes gone, and an agent must tell
/// a partition from the run's end): host b's commands stop arriving, so the plant stops
/// robots 3 and 4 (and no other) at its silence threshold; the neighbours on host a miss
/// their states (links dropped); host b's agents do not take the unreachable plant for
/// gone, and when the link is back their commands arrive again: each stopped robot rejoins,
/// the 2 s of cut after it stopped, minus the silence threshold, plus Zenoh's reconnection
/// (at most 0.5 s) and slack.
#[test]
fn a_real_time_run_survives_a_cut_link() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(2) else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain("cut");
    let exp = ["-e", "set1", "--duration", "13", "--realtime"];
    let veth = format!("v{}a2", std::process::id() % 10000);
    let (_, ended, log) = run_across(&h, &d, dir.path(), &exp, HostB::Service, || {
        // one robot, one controller across hosts too: a second agent for robot 3 (whose
        // agent runs on b) started on a is refused, and one for robot 1 (on a) on b
        for (beside, k) in [(1, 3), (3, 1)] {
            let (code, said) = agent_beside(&d, beside, k);
            assert_eq!(code, 2, "a second agent for robot {k}: {said}");
            assert!(
                said.contains(&format!("robot {k} already has an agent")),
                "{said}"
            );
        }
        ip(&["-n", &h.ns[0], "link", "set", &veth, "down"]).unwrap();
        std::thread::sleep(Duration::from_secs(2));
        ip(&["-n", &h.ns[0], "link", "set", &veth, "up"]).unwrap();
    });
    assert!(ended && log.matches("ok=true").count() == 2, "{log}");
    let s = summary(&dir.path().join("run"));
    let (stopped, rejoined) = stops_and_rejoins(&s);
    let robots = |v: &[(u64, f64)]| v.iter().map(|e| e.0).collect::<Vec<_>>();
    assert_eq!(robots(&stopped), [3, 4], "{stopped:?}");
    // lost (their host's gateway heard them gone) at their first unanswered sample, which
    // is before their robots were stopped
    let lost = timed(&s, "agent-lost");
    assert_eq!(robots(&lost), [3, 4], "{lost:?}");
    for (l, st) in lost.iter().zip(&stopped) {
        assert!(l.1 < st.1 && st.1 - l.1 < 0.3, "lost {l:?}, stopped {st:?}");
    }
    assert_eq!(robots(&rejoined), [3, 4], "{rejoined:?}");
    for (st, rj) in stopped.iter().zip(&rejoined) {
        let gap = rj.1 - st.1;
        assert!((1.5..=3.5).contains(&gap), "robot {} out {gap} s", st.0);
    }
    let missing: Vec<u64> = s["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["samples_missing_neighbours"].as_u64().unwrap())
        .collect();
    assert!(
        missing[0] > 0 && missing[1] > 0,
        "no link dropped on host a: {missing:?}"
    );
}

/// A gateway SIGKILLed mid-run (host b's, restarted by its service loop; host a's, by the
/// supervisor) is survived: every robot stopped meanwhile rejoins, host b's agents carry on
/// to the run's end. Truth: the runtime's rules, as for the cut link.
#[test]
fn a_killed_gateway_on_either_host_is_survived() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(3) else { return };
    for host in ["b", "a"] {
        let dir = tempfile::tempdir().unwrap();
        let d = domain(&format!("gk{host}"));
        let exp = ["-e", "set1", "--duration", "6", "--realtime"];
        let (out, ended, log) = run_across(&h, &d, dir.path(), &exp, HostB::Service, || {
            let pid = gateway_pid(&d, host).expect("the gateway runs");
            sigkill(pid);
        });
        assert!(
            ended && log.matches("ok=true").count() == 2,
            "{host}: {log}"
        );
        let s = summary(&dir.path().join("run"));
        let (stopped, rejoined) = stops_and_rejoins(&s);
        for (k, t) in &stopped {
            assert!(
                rejoined.iter().any(|(j, u)| j == k && u > t),
                "{host}: robot {k} stopped at {t} s and never rejoined: {rejoined:?}"
            );
        }
        if host == "a" {
            assert!(
                out.contains("gateway exited") && !events(&s, "gateway-restarted").is_empty(),
                "{out}"
            );
        } else {
            assert_eq!(log.matches("gateway up").count(), 2, "{log}");
        }
    }
}

/// Host b by hand (two agents with `--connect`, one of which started the host's gateway):
/// the agent that started it SIGKILLed mid-run, the gateway serves on for the other, whose
/// robot is never stopped and whose agent ends with the run. Truth: the runtime's rules (a
/// robot is stopped only when its own agent falls silent); the killed agent's robot is.
#[test]
fn a_hand_started_gateway_outlives_the_agent_that_started_it() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(5) else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain("starter");
    let exp = ["-e", "set1", "--duration", "6", "--realtime"];
    let mut killed = 0;
    let (_, _, log) = run_across(&h, &d, dir.path(), &exp, HostB::ByHand, || {
        let gw = pid_of("gateway", &["--domain", &d, "--connect"]).expect("b's gateway runs");
        let stat = std::fs::read_to_string(format!("/proc/{gw}/stat")).unwrap();
        // (pid (comm) state ppid ...: the comm is "gateway", no spaces)
        let ppid: u32 = stat.split(' ').nth(3).unwrap().parse().unwrap();
        let cmd = std::fs::read(format!("/proc/{ppid}/cmdline")).unwrap();
        let words: Vec<String> = cmd
            .split(|&c| c == 0)
            .map(|w| String::from_utf8_lossy(w).into_owned())
            .collect();
        let id = words
            .iter()
            .position(|w| w == "--id")
            .expect("an agent started it");
        killed = words[id + 1].parse().unwrap();
        sigkill(ppid);
    });
    assert!([3, 4].contains(&killed), "{killed}");
    let other = 7 - killed;
    assert_eq!(log.matches("ok=true").count(), 1, "{log}");
    let s = summary(&dir.path().join("run"));
    let (stopped, _) = stops_and_rejoins(&s);
    let robots: Vec<u64> = stopped.iter().map(|e| e.0).collect();
    assert_eq!(
        robots,
        [killed],
        "robot {other} was stopped too: {stopped:?}\n{log}"
    );
    // The SIGKILLed agent's node is stale and the others ended together: whoever looks next
    // removes it all (its host's processes share this /dev/shm).
    assert!(cleanup(&d), "left in /dev/shm: {:?}", shm_files(&d));
}

/// Truth: the checks a local reader makes, which a gateway makes on everything from another
/// host. A hostile peer on host b's side of the link (`forge`: plain Zenoh, in the domain's
/// key space) publishes, all through the run, bytes longer than their payload, another
/// run's pose, robot 4's pose on robot 3's service, a state past the plan's samples, a
/// command beyond any wheel limit and a message of no service: host a's gateway refuses each
/// kind (its log names why), and the lockstep run still equals `simulate` byte for byte.
#[test]
fn forged_messages_from_another_host_are_refused() {
    let _serial = serial();
    let Some(h) = hosts_or_skip(4) else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain("forged");
    let exp = ["-e", "set1"];
    run_ok(
        &["simulate", "-e", "set1", "--out", "sim", "--no-mcap"],
        dir.path(),
    );
    let forger = h
        .command(1, &format!("{} {d} tcp/{}:7447 6", b("forge"), h.addr[0]))
        .stdout(Stdio::piped())
        .spawn()
        .expect("forge starts");
    let (_, ended, log) = run_across(&h, &d, dir.path(), &exp, HostB::Service, || {});
    let rounds = String::from_utf8(forger.wait_with_output().unwrap().stdout).unwrap();
    assert!(rounds.trim().parse::<u64>().unwrap() > 0, "nothing forged");
    assert!(ended && log.matches("ok=true").count() == 2, "{log}");
    let gw = std::fs::read_to_string(dir.path().join("run/logs/gateway.log")).unwrap();
    for why in [
        "bytes for a payload of",
        "is not this run",
        "pose/3: another robot's",
        "past the plan's",
        "wheel speed beyond the robot's limit",
        "no service nothing/here",
    ] {
        assert!(
            gw.contains(why),
            "host a's gateway did not refuse `{why}`:\n{gw}"
        );
    }
    assert_run_is_simulate(dir.path(), "with the forged messages, the run");
}
