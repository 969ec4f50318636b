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
}
