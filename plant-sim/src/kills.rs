//! Lockstep: the plan's kills held for, so that a scripted kill lands at its sample.

use robot_side::robot::Robot;
use std::time::{Duration, Instant};
use wire::{process_gone, termination_requested, PlanWire};

/// The plan's kills not yet held for, in order, and per robot the agent process the last
/// kill took.
///
/// Where the plan has the supervisor kill an agent at sample k, the sample is held until that
/// agent's process is gone (the supervisor, whose recording can run far behind, kills it once
/// it has recorded the samples before k, and records it lost at k when it reaps it), for at
/// most the plant's deadline. The sample then waits for the robot's agent as for any live one
/// (up to the deadline), so that one restarted on failure answers it.
///
/// A kill of a robot whose agent the last kill took, or which is being restarted, waits: the
/// supervisor kills a restarted agent only once it has rejoined (two kills due at one sample
/// are a kill, a restart, and a kill of the new agent), so the hold comes at the first
/// sample after the new agent's first answer, not never.
pub struct KillHolds {
    pending: Vec<usize>,
    taken: Vec<Option<u32>>,
}

impl KillHolds {
    /// None pending, for `n` robots.
    pub fn new(n: usize) -> KillHolds {
        KillHolds {
            pending: Vec::new(),
            taken: vec![None; n],
        }
    }

    /// Before sample `k` (lockstep only): the kills due at k join those waiting, and each
    /// robot's first waiting kill whose agent is there is held for.
    pub fn hold(&mut self, pw: &PlanWire, k: usize, robots: &[Robot]) {
        if !pw.lockstep {
            return;
        }
        let due = pw.kills.iter().filter(|e| e.1 == k as u64);
        let valid = due.filter_map(|&(robot, _)| (robot as usize).checked_sub(1));
        self.pending.extend(valid.filter(|&i| i < robots.len()));
        let until = Instant::now() + Duration::from_micros(pw.deadline_us);
        let mut seen = Vec::new();
        let mut left = Vec::new();
        for i in std::mem::take(&mut self.pending) {
            let r = &robots[i];
            let waits = seen.contains(&i)
                || r.expecting
                || r.agent_pid.is_none_or(|p| self.taken[i] == Some(p));
            seen.push(i);
            if waits {
                left.push(i);
                continue;
            }
            let pid = r.agent_pid.expect("looked");
            while !process_gone(pid) && Instant::now() < until && !termination_requested() {
                std::thread::sleep(Duration::from_millis(1));
            }
            self.taken[i] = Some(pid);
        }
        self.pending = left;
    }
}
