//! An agent's neighbours: a subscription to each current in-neighbour's state, moved when
//! the topology switches, and the collection of their states for one sample within the
//! deadline (a silent neighbour is a missing link for that sample, a_ij = 0). A neighbour
//! sends its state for sample k just before its command of sample k - 1, so it is
//! normally in before my frame of sample k comes.

use iceoryx2::port::subscriber::Subscriber;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use wire::{Bell, Error, Ipc, Services, StateV1, StatusV3};

/// How many samples' states of one neighbour are kept: its state for my next sample may
/// come while I am still on this one.
const KEPT: usize = 4;

struct Neighbour {
    sub: Subscriber<Ipc, StateV1, ()>,
    /// the valid messages of the last few samples, sample k's at `k % KEPT`
    recent: [Option<StateV1>; KEPT],
    /// the newest sample it sent a state for
    newest: Option<u64>,
    /// false after it missed a deadline: not waited for until it speaks again
    live: bool,
}

impl Neighbour {
    /// Its state for sample k, if it came.
    fn of(&self, k: u64) -> Option<&StateV1> {
        self.recent[k as usize % KEPT]
            .as_ref()
            .filter(|s| s.seq == k)
    }

    /// Whether its state for sample k is in, or one for a later sample (k's will not come).
    fn has(&self, k: u64) -> bool {
        self.of(k).is_some() || self.newest.is_some_and(|l| l > k)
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
                    recent: [None; KEPT],
                    newest: None,
                    live: true,
                });
            }
        }
        Ok(())
    }

    /// Takes every state the neighbours published (valid ones kept, by sample; the rest
    /// counted as malformed), or, with `missing_for: Some(k)`, those of the neighbours whose
    /// state for sample k is not in yet (the others' queues wait for the next call). A
    /// neighbour that speaks is live again.
    pub fn take(&mut self, missing_for: Option<u64>, checks: Checks, stats: &mut StatusV3) {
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
                nb.recent[st.seq as usize % KEPT] = Some(st);
                nb.newest = nb.newest.max(Some(st.seq));
            }
        }
    }

    /// Waits for the states for sample k of the live ones among `in_nb` until they are all
    /// in or it is `until`; those still silent then are not waited for again until they
    /// speak.
    pub fn collect(
        &mut self,
        k: u64,
        in_nb: &[(usize, f64)],
        until: Instant,
        wake: &mut Bell,
        checks: Checks,
        stats: &mut StatusV3,
    ) {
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

    /// Neighbour j's state for sample k, if it came.
    pub fn state(&self, j: usize, k: u64) -> Option<&StateV1> {
        self.by_robot.get(&j)?.of(k)
    }
}
