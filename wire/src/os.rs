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
