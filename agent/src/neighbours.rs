//! An agent's neighbours: a subscription to each current in-neighbour's state, moved when
//! the topology switches, and the collection of their states of one sample within the
//! deadline (a silent neighbour is a missing link for that sample, a_ij = 0).

use iceoryx2::port::subscriber::Subscriber;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use wire::{Bell, Error, Ipc, Services, StateV1, StatusV2};

struct Neighbour {
    sub: Subscriber<Ipc, StateV1, ()>,
    /// the latest valid message, by sequence number
    latest: Option<StateV1>,
    /// false after it missed a deadline: not waited for until it speaks again
    live: bool,
}

impl Neighbour {
    /// Whether its state of sample k (or a later one) is in.
    fn has(&self, k: u64) -> bool {
        self.latest.is_some_and(|l| l.seq >= k)
    }
}

/// What the states of a sample are checked against: (run, n, the plan's samples).
pub type Checks = (u64, usize, u64);

#[derive(Default)]
pub struct Neighbours {
    by_robot: BTreeMap<usize, Neighbour>,
}

impl Neighbours {
    /// Subscribes to exactly these robots (0-based, with their weights; before anyone
    /// publishes for the sample they are for).
    pub fn subscribe(&mut self, svc: &Services<'_>, want: &[(usize, f64)]) -> Result<(), Error> {
        self.by_robot
            .retain(|j, _| want.iter().any(|&(w, _)| w == *j));
        for &(j, _) in want {
            if let std::collections::btree_map::Entry::Vacant(v) = self.by_robot.entry(j) {
                let sub = svc
                    .state(j + 1)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| format!("state {}: {e:?}", j + 1))?;
                v.insert(Neighbour {
                    sub,
                    latest: None,
                    live: true,
                });
            }
        }
        Ok(())
    }

    /// Takes every state the neighbours published (valid ones kept, by sequence number; the
    /// rest counted as malformed), or, with `missing_for: Some(k)`, those of the neighbours
    /// whose state of sample k is not in yet (the others' queues wait for the next call). A
    /// neighbour that speaks is live again.
    pub fn take(&mut self, missing_for: Option<u64>, checks: Checks, stats: &mut StatusV2) {
        let (run, n, samples) = checks;
        for (j, nb) in self.by_robot.iter_mut() {
            if missing_for.is_some_and(|k| nb.has(k)) {
                continue;
            }
            while let Ok(Some(s)) = nb.sub.receive() {
                let st = *s;
                if st.validate(run, n, samples).is_err() || st.robot as usize != j + 1 {
                    stats.malformed += 1;
                    continue;
                }
                nb.live = true;
                if nb.latest.is_none_or(|l| st.seq >= l.seq) {
                    nb.latest = Some(st);
                }
            }
        }
    }

    /// Waits for the states of sample k of the live ones among `in_nb` until they are all in
    /// or `deadline` passed; those still silent then are not waited for again until they
    /// speak.
    pub fn collect(
        &mut self,
        k: u64,
        in_nb: &[(usize, f64)],
        deadline: Duration,
        wake: &mut Bell,
        checks: Checks,
        stats: &mut StatusV2,
    ) {
        let until = Instant::now() + deadline;
        loop {
            self.take(Some(k), checks, stats);
            let waiting = in_nb
                .iter()
                .filter(|(j, _)| self.by_robot.get(j).is_some_and(|nb| nb.live && !nb.has(k)))
                .count();
            if waiting == 0 {
                break;
            }
            let now = Instant::now();
            if now >= until {
                for (j, _) in in_nb {
                    if let Some(nb) = self.by_robot.get_mut(j) {
                        if !nb.has(k) {
                            nb.live = false;
                        }
                    }
                }
                break;
            }
            // Woken once, by the last of them to ring (or by anything else that rings).
            wake.wait_for(waiting as u32, (until - now).min(Duration::from_millis(5)));
            stats.wakes += 1;
        }
    }

    /// The states of sample k of `in_nb` with their weights, and how many are missing (a
    /// state of sample k without a frame of its own is a missing link, not a fault).
    pub fn heard(&self, k: u64, in_nb: &[(usize, f64)]) -> (Vec<(f64, &StateV1)>, u32) {
        let mut missing = 0u32;
        let mut heard = Vec::with_capacity(in_nb.len());
        for &(j, w) in in_nb {
            match self.by_robot.get(&j).and_then(|nb| nb.latest.as_ref()) {
                Some(st) if st.seq == k && st.valid == 1 => heard.push((w, st)),
                Some(st) if st.seq == k => {}
                _ => missing += 1,
            }
        }
        (heard, missing)
    }
}
