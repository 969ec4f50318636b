//! A command of this binary timed as a child process: its wall time and what `wait4` reports
//! of it and of every descendant it reaped (Linux gives the child's own figures summed with
//! its waited-for children's).

use super::Error;
use std::process::{Command, Stdio};
use std::time::Instant;

/// What one child run cost.
#[derive(Clone, Copy, Debug, Default)]
pub struct Usage {
    pub wall_s: f64,
    /// user + system CPU, s
    pub cpu_s: f64,
    /// the largest resident set of the child or of a descendant, bytes
    pub peak_bytes: f64,
    /// voluntary context switches: the times a process blocked (waited for a message, a
    /// wake-up, the disk)
    pub waits: f64,
}

/// Runs `supervisor ARGS` with stdout discarded; an error if it fails.
pub fn run_self(args: &[&str]) -> Result<Usage, Error> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    let t = Instant::now();
    let child = cmd.spawn()?;
    let mut status = 0;
    // SAFETY: a zeroed rusage filled by wait4 for our own child.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = child.id() as libc::pid_t;
    if unsafe { libc::wait4(pid, &mut status, 0, &mut ru) } != pid || status != 0 {
        return Err(format!("`supervisor {}` failed (status {status})", args.join(" ")).into());
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Ok(Usage {
        wall_s: t.elapsed().as_secs_f64(),
        cpu_s: secs(ru.ru_utime) + secs(ru.ru_stime),
        peak_bytes: ru.ru_maxrss as f64 * 1024.0,
        waits: ru.ru_nvcsw as f64,
    })
}
