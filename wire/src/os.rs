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
