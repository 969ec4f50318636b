//! The topology in force at each sample, as one agent knows it: the plan's schedule, then
//! the switches the pose source assigned (each replaces the schedule from its sample on).

use formation::experiment::Experiment;
use formation::topology::Topology;
use std::collections::BTreeMap;
use wire::PlanWire;

/// The most topology switches one run takes (a `ctl` switch is a person's command; the plan
/// carries fewer).
const MAX_SWITCHES: usize = 4096;

/// Robot i's in-neighbours (j, a_ij), ascending, and the robots that listen to it.
pub type Links = (Vec<(usize, f64)>, Vec<usize>);

/// Which topology is in force at a sample: the schedule's segment (`usize::MAX` once a
/// switch replaced the schedule) and the number of switches in force.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct InForce {
    segment: usize,
    switches: usize,
}

/// What a set of subscriptions is for: the switches known and the topologies of a sample
/// and the next. Equal pairs need the same neighbours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pair {
    known: usize,
    now: InForce,
    next: InForce,
}

pub struct Topologies<'a> {
    exp: &'a Experiment,
    /// (from_seq, topology), in order of from_seq
    switches: Vec<(u64, Topology)>,
    cache: BTreeMap<InForce, Links>,
}

impl<'a> Topologies<'a> {
    pub fn new(exp: &'a Experiment) -> Self {
        Topologies {
            exp,
            switches: Vec::new(),
            cache: BTreeMap::new(),
        }
    }

    /// Takes a switch in force from sample `from` on (from a control message or the plan; the
    /// same switch may come by both): kept in order of `from`, once.
    /// Returns false for a switch no real system sends: past the plan's end, or one too many.
    pub fn learn(&mut self, from: u64, t: Topology) -> bool {
        if from >= self.exp.samples as u64 || self.switches.len() >= MAX_SWITCHES {
            return false;
        }
        if self.switches.iter().any(|(s, _)| *s == from) {
            return true;
        }
        self.switches.push((from, t));
        self.switches.sort_by_key(|s| s.0);
        self.cache.clear();
        true
    }

    /// Takes the topology switches a plan carries (see [`PlanWire::switches`]); returns how
    /// many were malformed.
    pub fn learn_plan(&mut self, pw: &PlanWire) -> u64 {
        let mut malformed = 0;
        for sw in &pw.switches {
            match sw.topology() {
                Ok(t) if sw.n as usize == self.exp.n => {
                    malformed += !self.learn(sw.from_seq, t) as u64;
                }
                _ => malformed += 1,
            }
        }
        malformed
    }

    /// The topology in force at sample k.
    fn in_force(&self, k: u64) -> InForce {
        let switches = self.switches.iter().filter(|(s, _)| *s <= k).count();
        let segment = if switches > 0 {
            usize::MAX
        } else {
            self.exp
                .schedule
                .segment_at_sample(k as usize, self.exp.rate_hz)
        };
        InForce { segment, switches }
    }

    /// The topologies of samples k and k + 1 (and the switches known so far).
    pub fn pair(&self, k: u64) -> Pair {
        Pair {
            known: self.switches.len(),
            now: self.in_force(k),
            next: self.in_force(k + 1),
        }
    }

    /// In-neighbours (j, a_ij) of robot i, ascending, and the robots that listen to i.
    pub fn at(&mut self, k: u64, i: usize) -> &Links {
        let key = self.in_force(k);
        let n = self.exp.n;
        let (exp, switches) = (self.exp, &self.switches);
        self.cache.entry(key).or_insert_with(|| {
            let topo = if key.switches > 0 {
                &switches[key.switches - 1].1
            } else {
                &exp.schedule.segments[key.segment].topology
            };
            let nb = topo.neighbours(n);
            let listeners = (0..n)
                .filter(|&j| nb[j].iter().any(|&(src, _)| src == i))
                .collect();
            (nb[i].clone(), listeners)
        })
    }

    /// Robot i's in-neighbours of samples k and k + 1: whom to be subscribed to.
    pub fn upcoming(&mut self, k: u64, i: usize) -> Vec<(usize, f64)> {
        let mut v = self.at(k, i).0.clone();
        v.extend(self.at(k + 1, i).0.iter().copied());
        v
    }
}
