//! Helpers of the multi-process tests: where the binaries are, unique domains, reading outputs.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The directory of the workspace's binaries (target/<profile>), found from this test's own
/// executable (target/<profile>/deps/<test>).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf();
    for b in ["supervisor", "agent", "plant-sim", "robot-link", "gateway"] {
        assert!(
            dir.join(b).exists(),
            "{} missing: build the workspace (cargo test --workspace builds it)",
            b
        );
    }
    dir
}

pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// Runs the system tests one at a time: each starts several processes, and on two cores the
/// real-time ones must not be starved by the others.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A domain no other test uses.
pub fn domain(tag: &str) -> String {
    format!("t{}-{}", std::process::id(), tag)
}

pub fn supervisor(args: &[&str], cwd: &Path) -> Output {
    Command::new(bin("supervisor"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("supervisor runs")
}

pub fn spawn_supervisor(args: &[&str], cwd: &Path) -> Child {
    Command::new(bin("supervisor"))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts")
}

/// The arguments of `supervisor run -e EXP --domain DOMAIN --out OUT EXTRA...`.
pub fn run_args<'a>(
    exp: &'a str,
    domain: &'a str,
    out: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut v = vec!["run", "-e", exp, "--domain", domain, "--out", out];
    v.extend_from_slice(extra);
    v
}

/// Runs `supervisor args` in `cwd`, which must succeed; its output.
pub fn run_ok(args: &[&str], cwd: &Path) -> String {
    let o = supervisor(args, cwd);
    let t = text(&o);
    assert!(o.status.success(), "supervisor {args:?} failed:\n{t}");
    t
}

pub fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

pub fn summary(dir: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).expect("summary.json"))
        .expect("json")
}

pub fn events(s: &Value, kind: &str) -> Vec<Value> {
    s["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == kind)
        .cloned()
        .collect()
}

/// The files of a domain in /dev/shm.
pub fn shm_files(domain: &str) -> Vec<String> {
    let prefix = format!("fm_{domain}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Removes what a test's processes left in the domain (after SIGKILLs, stale resources).
/// A process that is being torn down after a SIGKILL still holds its node for a moment (its
/// command line is already gone): tries again for up to 3 s; true if nothing is left.
#[must_use = "a test asserts what it waited for"]
pub fn cleanup(domain: &str) -> bool {
    let Ok(d) = wire::Domain::parse(domain) else {
        return false;
    };
    eventually(Duration::from_secs(3), || {
        wire::remove_domain_leftovers(&d) && shm_files(domain).is_empty()
    })
}

/// Pids of live processes whose command line mentions `needle`.
pub fn pids_with(needle: &str) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(d) = std::fs::read_dir("/proc") {
        for e in d.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
                let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
                let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
                let zombie = stat.split(") ").nth(1).is_some_and(|s| s.starts_with('Z'));
                if cmd.contains(needle) && !zombie && pid != std::process::id() {
                    out.push(pid);
                }
            }
        }
    }
    out
}

/// Waits until `f` holds or `timeout` passes; returns whether it held.
#[must_use = "a test asserts what it waited for"]
pub fn eventually(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    f()
}

/// The latest sample time in a run's samples.csv (0 before its first flush; a run flushes
/// it every 0.5 s).
pub fn recorded_to(csv: &Path) -> f64 {
    let t = std::fs::read_to_string(csv).unwrap_or_default();
    t.lines()
        .filter_map(|l| l.split(',').next()?.parse::<f64>().ok())
        .fold(0.0, f64::max)
}

/// Waits (up to 30 s) until a run has recorded past sample time `t`: the system is up and
/// driving, whatever a loaded machine made its start-up cost.
#[must_use = "a test asserts what it waited for"]
pub fn wait_recorded(csv: &Path, t: f64) -> bool {
    eventually(Duration::from_secs(30), || recorded_to(csv) > t)
}

/// Waits (up to 5 s) until process `pid` is gone and reaped (no /proc entry, not even a
/// zombie's), so that whoever checks it for liveness sees it dead.
pub fn reaped(pid: u32) -> bool {
    eventually(Duration::from_secs(5), || {
        !Path::new(&format!("/proc/{pid}")).exists()
    })
}

/// Waits until the supervisor, the plant and `agents` agents of domain `d` are running.
#[must_use = "a test asserts what it waited for"]
pub fn all_up(d: &str, agents: usize) -> bool {
    let needle = format!("--domain {d}");
    eventually(Duration::from_secs(10), || {
        pids_with(&needle).len() == 2 + agents
    })
}

pub fn sigkill(pid: u32) {
    // SAFETY: kill(2) with a pid and a signal number.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

pub fn sigint(pid: u32) {
    // SAFETY: kill(2) with a pid and a signal number.
    unsafe {
        libc::kill(pid as i32, libc::SIGINT);
    }
}

/// The processors listed in a `Cpus_allowed_list` line of /proc/<pid>/status ("0-3,6").
pub fn allowed_cpus(status: &str) -> Vec<usize> {
    let list = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .expect("a Cpus_allowed_list line")
        .trim();
    let mut out = Vec::new();
    for part in list.split(',') {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        out.extend(a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap());
    }
    out
}

/// A child's output read line by line as it comes (on a thread of its own), each line with
/// when it was read: what a test waits on while the system runs.
pub struct LiveLines {
    lines: std::sync::Arc<std::sync::Mutex<Vec<(Instant, String)>>>,
    thread: std::thread::JoinHandle<()>,
}

impl LiveLines {
    /// Reads `out` (a child's stdout or stderr) until it closes.
    pub fn read(out: impl std::io::Read + Send + 'static) -> LiveLines {
        use std::io::BufRead;
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let into = lines.clone();
        let thread = std::thread::spawn(move || {
            for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                into.lock().unwrap().push((Instant::now(), l));
            }
        });
        LiveLines { lines, thread }
    }

    /// The lines read so far.
    pub fn now(&self) -> Vec<String> {
        let lines = self.lines.lock().unwrap();
        lines.iter().map(|(_, l)| l.clone()).collect()
    }

    /// Every line, once the output closed (the child exited or closed it).
    pub fn finish(self) -> Vec<(Instant, String)> {
        self.thread.join().unwrap();
        std::mem::take(&mut *self.lines.lock().unwrap())
    }
}

/// Asserts that run `run_out`'s samples.csv (under `dir`) is, byte for byte, what
/// `simulate -e set1 EXTRA...` writes (into `dir/sim`); else names the first line that differs.
pub fn same_as_simulate(dir: &Path, run_out: &str, extra: &[&str]) {
    let mut args = vec!["simulate", "-e", "set1", "--out", "sim"];
    args.extend_from_slice(extra);
    let o = supervisor(&args, dir);
    assert!(o.status.success(), "{}", text(&o));
    let a = std::fs::read(dir.join(run_out).join("samples.csv")).unwrap();
    let b = std::fs::read(dir.join("sim/samples.csv")).unwrap();
    if a != b {
        let (a, b) = (String::from_utf8_lossy(&a), String::from_utf8_lossy(&b));
        let first = a.lines().zip(b.lines()).position(|(x, y)| x != y);
        let at = first.unwrap_or(a.lines().count().min(b.lines().count()));
        panic!(
            "the run differs from the in-process simulation at line {at} ({} vs {} lines):\n{}\n{}",
            a.lines().count(),
            b.lines().count(),
            a.lines().nth(at).unwrap_or(""),
            b.lines().nth(at).unwrap_or("")
        );
    }
}
