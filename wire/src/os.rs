//! The operating system's part: clocks, the parent's death, the termination request.

/// Makes the kernel kill this process when its parent dies (used for the children of a
/// lockstep run, so that a SIGKILLed supervisor leaves no orphans).
pub fn die_with_parent() {
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number and has no memory effects.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    // The parent may have died before the call: then we were re-parented already.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        std::process::exit(1);
    }
}

/// Pins the calling thread to one of the processors it may run on: the `index`th of them,
/// modulo their number, so that agents pinned by their robot's index spread evenly over the
/// cores. Returns that processor's number.
///
/// Why: a frame wakes every agent at once, and the kernel queues most of them on the core of
/// the process that woke them; the other core, once its few are done, does not take queued
/// ones that ran there a moment ago (they count as cache-hot), and idles while the first
/// still has a queue (`perf sched` with 64 agents on 2 cores: docs/performance-notes.md).
pub fn pin_to_one_cpu(index: usize) -> std::io::Result<usize> {
    let size = std::mem::size_of::<libc::cpu_set_t>();
    let allowed = allowed_cpus()?;
    let Some(&cpu) = allowed.get(index % allowed.len().max(1)) else {
        return Err(std::io::Error::other("no processor is allowed"));
    };
    // SAFETY: as above; CPU_SET writes a bit below CPU_SETSIZE of a valid set, and
    // sched_setaffinity reads `size` bytes of it.
    let mut one: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut one) };
    if unsafe { libc::sched_setaffinity(0, size, &one) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(cpu)
}

/// The processors the calling thread may run on, as the kernel has them now, ascending.
pub fn allowed_cpus() -> std::io::Result<Vec<usize>> {
    let size = std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: an all-zero cpu_set_t is the empty set; sched_getaffinity writes at most
    // `size` bytes into it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, size, &mut set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: CPU_ISSET reads a bit of a valid set, below CPU_SETSIZE.
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// The machine's monotonic clock (`CLOCK_MONOTONIC`), ns: the same clock in every process,
/// so that times taken by two processes subtract. Only for latency figures and deadlines,
/// never for the control law, whose time comes from the samples.
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// Whether this process was asked to end (SIGINT or SIGTERM, caught by the handler its
/// iceoryx2 node installed): what `Node::wait` checks, without the `nanosleep` system call
/// that `Node::wait(Duration::ZERO)` makes. For loops that check it at every wake-up.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// Whether process `pid` is gone. A killed child its parent has not reaped yet (a zombie)
/// is not: `supervisor run` records an agent lost when it reaps it.
pub fn process_gone(pid: u32) -> bool {
    // SAFETY: kill(2) with signal 0 sends nothing; it only looks whether the process exists.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH)
}

/// CPU time of this process so far, ns.
pub fn cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// CPU time of the calling thread so far, ns.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// Clock `id` now, ns.
fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec we pass it.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The text of a configuration file (an experiment, robots.toml): a regular file of at most
/// `max` bytes (a device such as /dev/zero or a fifo would be read forever or block). The
/// error says why, without the path (the caller names it); `what` names the kind of file.
pub fn read_config_file(path: &std::path::Path, max: u64, what: &str) -> Result<String, String> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > max {
        return Err(format!(
            "{} bytes: {what} is at most {max} bytes",
            meta.len()
        ));
    }
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(max + 1).read_to_string(&mut text))
        .map_err(|e| format!("cannot read: {e}"))?;
    Ok(text)
}

/// A binary of the workspace: beside this process's own executable, else on the PATH.
pub fn find_binary(name: &str) -> Option<std::path::PathBuf> {
    let beside = std::env::current_exe()
        .ok()
        .and_then(|me| me.parent().map(|d| d.join(name)));
    let on_path = std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|d| d.join(name));
    beside.into_iter().chain(on_path).find(|p| p.is_file())
}

/// The interpreters a benchmark's Python peer is tried with, in order: the PATH's `python3`,
/// then Debian's, where `scripts/setup.sh` installs the peers' modules (a `python3` of pyenv
/// or a virtualenv earlier on the PATH may not have them).
pub const PYTHONS: [&str; 2] = ["python3", "/usr/bin/python3"];

/// The first of [`PYTHONS`] that imports `module` (`numpy`, `cv2`), or None.
pub fn python_with(module: &str) -> Option<&'static str> {
    PYTHONS.into_iter().find(|py| imports(py, module))
}

/// Whether the interpreter `python` runs and imports `module`.
fn imports(python: &str, module: &str) -> bool {
    std::process::Command::new(python)
        .args(["-c", &format!("import {module}")])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: what the interpreters themselves say (`imports`: their exit status): the one
    /// chosen imports the module and none before it in the list does; a module no Python
    /// has is found in none, nor is any module in an interpreter that does not exist.
    #[test]
    fn a_peer_gets_the_first_python_that_has_its_module() {
        assert!(!imports("/nonexistent/python3", "sys"));
        assert_eq!(python_with("no_such_module_of_formation"), None);
        // scripts/setup.sh installs Debian's python3 (with python3-numpy)
        assert!(python_with("sys").is_some(), "no Python found");
        for m in ["sys", "numpy"] {
            let Some(py) = python_with(m) else {
                assert!(PYTHONS.iter().all(|p| !imports(p, m)), "{m}");
                continue;
            };
            assert!(imports(py, m), "{py} {m}");
            let at = PYTHONS.iter().position(|p| *p == py).unwrap();
            assert!(PYTHONS[..at].iter().all(|p| !imports(p, m)), "{py} {m}");
        }
    }

    /// Truth: the kernel's account of the thread after the call (its affinity read back).
    /// A thread pinned with index k may run on the (k mod m)th of the m processors it was
    /// allowed, and only there; indices past m wrap around. (`tests/runtime.rs` reads the
    /// agents' through /proc.)
    #[test]
    fn a_pinned_thread_runs_on_its_one_processor() {
        let allowed = allowed_cpus().unwrap();
        for k in [0, 1, allowed.len(), 2 * allowed.len() + 1] {
            let (cpu, now) =
                std::thread::spawn(move || (pin_to_one_cpu(k).unwrap(), allowed_cpus().unwrap()))
                    .join()
                    .unwrap();
            assert_eq!(cpu, allowed[k % allowed.len()], "index {k}");
            assert_eq!(now, vec![cpu], "index {k}");
        }
    }
}
