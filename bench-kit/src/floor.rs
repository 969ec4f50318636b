//! The floor of the runtime's shape, in the same run: rounds in which one ring at the agents'
//! shared doorbell wakes n waiters, each of which rings the plant's bell back once, and
//! nothing else. The waiters are n threads of this process (the UDP peer's shape: one thread
//! per agent) and then n processes (the runtime's: one per robot). What the processes take
//! more is what one process per robot costs before any message or arithmetic: a switch of
//! address space at each wake-up, and each process's own page tables and caches.

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use wire::{Bell, Domain, Doorbells, Who};

use crate::Error;

/// Rounds measured per shape, and the pause before each: asleep as an agent is between
/// its samples, long enough that its caches are no longer its own.
pub const ROUNDS: usize = 200;
pub const PAUSE: Duration = Duration::from_millis(5);
/// A waiter that hears nothing for this long ends (the bench has ended or failed).
const SILENCE: Duration = Duration::from_secs(5);

/// One shape's rounds.
pub struct Floor {
    pub shape: &'static str,
    /// each round's wall time, from the ring to the last answer held, ns
    pub round_ns: Vec<u64>,
    /// the kernel's count of each waiter's blocking waits over the whole measurement
    /// (voluntary context switches), per round: ~1 when each round woke each waiter once
    pub waits_per_round: f64,
    /// the waiters' process ids
    pub pids: Vec<u32>,
}

/// Both shapes with `n` waiters: threads first, then processes.
pub fn measure(n: usize) -> Result<Vec<Floor>, Error> {
    let d = Domain(format!("benchfloor-{}", std::process::id()));
    let bells = Doorbells::create(&d, n)?;
    let out = threads(&bells, n).and_then(|t| Ok(vec![t, processes(&d, &bells, n)?]));
    let _ = std::fs::remove_file(wire::doorbell_path(&d));
    out
}

/// A waiter: says it is here, then answers each ring of the agents' bell with one ring of
/// the plant's, until `stop` or a silence.
fn answer(bells: &Doorbells, stop: Option<&AtomicBool>) {
    let mut bell = bells.bell(Who::Agents);
    bells.ring(Who::Plant);
    while bell.wait(SILENCE) {
        if stop.is_some_and(|s| s.load(Ordering::SeqCst)) {
            return;
        }
        bells.ring(Who::Plant);
    }
}

/// `supervisor bench-waiter`: one waiter as its own process.
pub fn waiter_process(domain: &str) -> Result<(), Error> {
    wire::die_with_parent();
    let (bells, _) = Doorbells::open(&Domain(domain.to_string()))?;
    answer(&bells, None);
    Ok(())
}

/// The ringer: waits until the n waiters are here (`back`, the plant's bell, taken before
/// they started), then times each round.
fn rounds(bells: &Doorbells, mut back: Bell, n: usize) -> Result<Vec<u64>, Error> {
    collect(&mut back, n)?;
    let mut ns = Vec::with_capacity(ROUNDS);
    for _ in 0..ROUNDS {
        std::thread::sleep(PAUSE);
        let t = Instant::now();
        bells.ring(Who::Agents);
        collect(&mut back, n)?;
        ns.push(t.elapsed().as_nanos() as u64);
    }
    Ok(ns)
}

/// Waits until `back` has rung n more times.
fn collect(back: &mut Bell, n: usize) -> Result<(), Error> {
    let start = back.count();
    loop {
        let got = back.count().wrapping_sub(start) as usize;
        if got >= n {
            return Ok(());
        }
        if !back.wait_for((n - got) as u32, SILENCE) {
            return Err(format!("bench floor: {} of {n} waiters answered", got).into());
        }
    }
}

/// The waiters as threads of this process.
fn threads(bells: &Doorbells, n: usize) -> Result<Floor, Error> {
    let stop = Arc::new(AtomicBool::new(false));
    let back = bells.bell(Who::Plant);
    let handles: Vec<_> = (0..n)
        .map(|_| {
            let (bells, stop) = (bells.clone(), stop.clone());
            std::thread::spawn(move || {
                answer(&bells, Some(&stop));
                // SAFETY: a zeroed rusage filled by getrusage for the calling thread.
                let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
                unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
                (std::process::id(), ru.ru_nvcsw as f64)
            })
        })
        .collect();
    let ns = rounds(bells, back, n);
    stop.store(true, Ordering::SeqCst);
    bells.ring(Who::Agents);
    // (each waiter's process id as the waiter saw it, and its count of blocking waits)
    let (pids, waits): (Vec<u32>, Vec<f64>) =
        handles.into_iter().filter_map(|h| h.join().ok()).unzip();
    Ok(Floor {
        shape: "threads",
        round_ns: ns?,
        waits_per_round: per_round(&waits, n)?,
        pids,
    })
}

/// The waiters as processes, each `supervisor bench-waiter`.
fn processes(d: &Domain, bells: &Doorbells, n: usize) -> Result<Floor, Error> {
    let exe = std::env::current_exe()?;
    let back = bells.bell(Who::Plant);
    let mut kids = Vec::with_capacity(n);
    for _ in 0..n {
        let kid = Command::new(&exe)
            .args(["bench-waiter", "--domain", &d.0])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn();
        match kid {
            Ok(k) => kids.push(k),
            Err(e) => {
                reap(&mut kids);
                return Err(e.into());
            }
        }
    }
    let ns = rounds(bells, back, n);
    let pids = kids.iter().map(|k| k.id()).collect();
    let waits = reap(&mut kids);
    Ok(Floor {
        shape: "processes",
        round_ns: ns?,
        waits_per_round: per_round(&waits, n)?,
        pids,
    })
}

/// Ends the waiter processes; the kernel's count of each one's blocking waits.
fn reap(kids: &mut Vec<std::process::Child>) -> Vec<f64> {
    kids.iter_mut().for_each(|k| drop(k.kill()));
    kids.drain(..)
        .filter_map(|k| {
            let (mut status, pid) = (0, k.id() as libc::pid_t);
            // SAFETY: a zeroed rusage filled by wait4 for our own child.
            let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
            (unsafe { libc::wait4(pid, &mut status, 0, &mut ru) } == pid)
                .then_some(ru.ru_nvcsw as f64)
        })
        .collect()
}

/// The waiters' mean count of blocking waits per round; an error if one is missing.
fn per_round(waits: &[f64], n: usize) -> Result<f64, Error> {
    if waits.len() != n {
        return Err(format!("bench floor: {} of {n} waiters accounted for", waits.len()).into());
    }
    Ok(waits.iter().sum::<f64>() / n as f64 / ROUNDS as f64)
}
