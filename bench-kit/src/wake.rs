//! The wake-ups compared, in the same run: the doorbells the runtime uses against
//! iceoryx2's event service with its socket-based default and with its semaphore-based
//! implementation. Two threads, each with its own endpoint (as two processes have), bounce
//! a wake-up after a pause asleep (as an agent sleeps between messages): half a round trip
//! is one wake-up; and a ring at a side that is not waiting, what a publisher pays for each
//! listener it wakes that is busy.

use std::time::{Duration, Instant};
use wire::wake::{node_of, DoorbellWake, EventWake, SemaphoreIpc, Wake};
use wire::{Domain, Doorbells, Who};

use crate::Error;

/// One implementation's figures.
pub struct WakeFigures {
    pub name: &'static str,
    /// one wake-up of a waiting thread after 200 us asleep, p50 and p99, us
    pub hop_us: (f64, f64),
    /// a ring at a side that is not waiting, ns
    pub idle_ring_ns: f64,
}

const ROUNDS: usize = 2000;
const PAUSE: Duration = Duration::from_micros(200);

/// A side's endpoint, made in the thread that uses it (iceoryx2's ports stay in theirs).
type Make<'a> = &'a (dyn Fn(usize) -> Result<Box<dyn Wake>, Error> + Sync);

/// Half round trips between side 0 and side 1, and the cost of idle rings, for `make`.
fn measure(name: &'static str, make: Make) -> Result<WakeFigures, Error> {
    // Both sides have their endpoints before the first ring (a ring before a listener
    // exists reaches nobody, with either implementation).
    let ready = std::sync::Barrier::new(2);
    let hops = std::thread::scope(|s| -> Result<Vec<u64>, String> {
        let echo = s.spawn(|| -> Result<(), String> {
            let b = make(1).map_err(|e| e.to_string());
            ready.wait();
            let mut b = b?;
            for _ in 0..ROUNDS {
                if !b.wait(Duration::from_secs(2)) {
                    return Err("no ring within 2 s".into());
                }
                b.ring();
            }
            Ok(())
        });
        let a = make(0).map_err(|e| e.to_string());
        ready.wait();
        let mut a = a?;
        let mut rt = Vec::with_capacity(ROUNDS);
        for _ in 0..ROUNDS {
            std::thread::sleep(PAUSE); // the echo side is asleep when the ring comes
            let t = Instant::now();
            a.ring();
            if !a.wait(Duration::from_secs(2)) {
                return Err("no answer within 2 s".into());
            }
            rt.push(t.elapsed().as_nanos() as u64);
        }
        echo.join().map_err(|_| "echo thread panicked")??;
        Ok(rt)
    })?;
    let mut hops = hops;
    hops.sort_unstable();
    let a = make(0)?;
    let _b = make(1)?; // the side rung, not waiting
    let k = 20_000;
    let t = Instant::now();
    for _ in 0..k {
        a.ring();
    }
    let idle_ring_ns = t.elapsed().as_nanos() as f64 / k as f64;
    Ok(WakeFigures {
        name,
        hop_us: (
            hops[ROUNDS / 2] as f64 / 2e3,
            hops[ROUNDS * 99 / 100] as f64 / 2e3,
        ),
        idle_ring_ns,
    })
}

/// The three implementations, in a domain of their own.
pub fn compare() -> Result<Vec<WakeFigures>, Error> {
    let d = Domain(format!("benchwake-{}", std::process::id()));
    let bells = Doorbells::create(&d, 2)?;
    let who = |side: usize| (Who::Agent(side + 1), Who::Agent(2 - side));
    let names = |side: usize| match side {
        0 => ("fm/wake/0", "fm/wake/1"),
        _ => ("fm/wake/1", "fm/wake/0"),
    };
    let doorbell = |side: usize| -> Result<Box<dyn Wake>, Error> {
        let (mine, other) = who(side);
        Ok(Box::new(DoorbellWake::new(&bells, mine, other)))
    };
    let socket = |side: usize| -> Result<Box<dyn Wake>, Error> {
        let node = node_of::<iceoryx2::prelude::ipc::Service>(&d, &format!("wake{side}"))?;
        let (mine, other) = names(side);
        Ok(Box::new(Owned(EventWake::open(&node, mine, other)?, node)))
    };
    let semaphore = |side: usize| -> Result<Box<dyn Wake>, Error> {
        let node = node_of::<SemaphoreIpc>(&d, &format!("wake{side}"))?;
        let (mine, other) = names(side);
        Ok(Box::new(Owned(EventWake::open(&node, mine, other)?, node)))
    };
    let figures = [
        measure("doorbell (futex)", &doorbell),
        measure("iceoryx2 event, socket", &socket),
        measure("iceoryx2 event, semaphore", &semaphore),
    ];
    drop(bells);
    wire::remove_domain_leftovers(&d);
    let _ = std::fs::remove_file(wire::doorbell_path(&d));
    figures.into_iter().collect()
}

/// An endpoint with the node it lives on (dropped after it).
struct Owned<W, N>(W, N);

impl<W: Wake, N> Wake for Owned<W, N> {
    fn ring(&self) {
        self.0.ring()
    }
    fn wait(&mut self, timeout: Duration) -> bool {
        self.0.wait(timeout)
    }
}
