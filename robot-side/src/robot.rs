//! The plant's view of one robot: its state, what it knows of its agent, the rule that stops
//! a robot whose agent fell silent, and the record of a sample.

use formation::experiment::PlantKind;
use formation::safety::Outcome;
use formation::sim::{record_sample, Command, Plan, PlantRobot};
use wire::{record_flag, CommandV3, RecordV2, WIRE_VERSION};

/// An agent silent for longer than this (sample time) gets its robot stopped.
pub const SILENCE_S: f64 = 0.2;

/// The plant's view of one robot: its state and what it knows of its agent.
pub struct Robot {
    pub state: PlantRobot<f64>,
    /// sample of the last message (command or hold) from its agent
    pub last_heard: Option<usize>,
    /// waited for in this sample (lockstep barrier)
    pub live: bool,
    pub stopped: bool,
    pub rejoined: bool,
    /// the rejoin is a new agent's (record_flag::NEW_AGENT)
    pub rejoined_new: bool,
    pub hello: bool,
    /// the pid its agent's last answer carried
    pub agent_pid: Option<u32>,
    /// a new agent is being started (the supervisor's expect): its first answer is a rejoin
    pub reincarnated: bool,
    /// being (re)started: waited for with the start-up patience
    pub expecting: bool,
}

/// What an agent did in a sample.
pub struct Answer {
    pub answered: bool,
    pub new_command: bool,
    pub missing_neighbours: u32,
    pub hop_ns: [u64; 3],
}

/// What the plant measured of a sample, for the records.
pub struct Loop {
    pub run: u64,
    pub loop_ns: u64,
    pub late: u32,
    pub malformed: u64,
}

impl Robot {
    pub fn new(plan: &Plan, i: usize) -> Robot {
        Robot {
            state: PlantRobot::initial(plan, i),
            last_heard: None,
            live: true,
            stopped: false,
            rejoined: false,
            rejoined_new: false,
            hello: false,
            agent_pid: None,
            reincarnated: false,
            expecting: false,
        }
    }

    /// Its agent is being (re)started: wait for it, with the start-up patience. Its first
    /// answer is a rejoin of a new agent, whatever pid it carries.
    pub fn expect(&mut self) {
        self.live = true;
        self.expecting = true;
        self.hello = true;
        self.reincarnated = true;
    }

    /// The answers of sample k (`answered_by`: the pid of the agent that answered): a robot
    /// that answered is heard (and rejoins if it was stopped); a live one that did not is not
    /// waited for again until it speaks (returns true: late); a new command is held; a robot
    /// silent for more than `silence` samples is stopped, wheels at zero, never left driving.
    pub fn settle(
        &mut self,
        plan: &Plan,
        k: usize,
        answered_by: Option<u32>,
        new_cmd: Option<CommandV3>,
        silence: usize,
    ) -> bool {
        let mut late = false;
        if let Some(pid) = answered_by {
            self.expecting = false;
            // An answer from another process than the last one's is a new agent's (restarted,
            // or started by hand), whether or not its hello came first.
            if self.agent_pid.is_some_and(|p| p != pid) {
                self.reincarnated = true;
            }
            self.agent_pid = Some(pid);
            // back after a stop, or a new agent (one that came back before its robot was
            // stopped is a rejoin too)
            if self.stopped || self.reincarnated {
                self.rejoined_new = self.reincarnated;
                self.stopped = false;
                self.reincarnated = false;
                self.rejoined = true;
            }
            self.last_heard = Some(k);
        } else if self.live {
            late = true;
            self.live = false; // not waited for again until it speaks
        }
        if let Some(c) = new_cmd {
            self.state.cmd = Command {
                u: c.u,
                v_cmd: c.v_cmd,
                omega: c.omega,
                wl: c.wl,
                wr: c.wr,
                saturated: c.saturated != 0,
                filtered: false,
                stopped: false,
            };
            self.state.cmd.set_safety(Outcome::of_code(c.safety));
        }
        let silent = match self.last_heard {
            Some(h) => k - h > silence,
            None => k > silence,
        };
        if silent {
            self.stopped = true;
        }
        if self.stopped {
            self.state.cmd.wl = 0.0;
            self.state.cmd.wr = 0.0;
            self.state.cmd.v_cmd = 0.0;
            self.state.cmd.u = [0.0; formation::reference::MAX_DIMS];
            self.state.cmd.saturated = false;
            self.state.cmd.set_safety(Outcome::Pass);
            if plan.plant == PlantKind::DoubleIntegrator {
                self.state.vel = [0.0; formation::reference::MAX_DIMS];
            }
        }
        late
    }

    /// The record of robot i at sample k (what `samples.csv` holds); clears `rejoined`.
    pub fn record(
        &mut self,
        plan: &Plan,
        k: usize,
        i: usize,
        seen: bool,
        a: Answer,
        l: Loop,
    ) -> RecordV2 {
        let s = record_sample(plan, k, i, &self.state, seen);
        let mut flags = 0;
        for (on, f) in [
            (s.seen, record_flag::SEEN),
            (a.new_command, record_flag::NEW_COMMAND),
            (a.answered, record_flag::ANSWERED),
            (self.stopped, record_flag::STOPPED),
            (self.rejoined, record_flag::REJOINED),
            (self.rejoined && self.rejoined_new, record_flag::NEW_AGENT),
        ] {
            if on {
                flags |= f;
            }
        }
        (self.rejoined, self.rejoined_new) = (false, false);
        RecordV2 {
            version: WIRE_VERSION,
            robot: (i + 1) as u32,
            run: l.run,
            seq: k as u64,
            flags,
            saturated: (s.saturated != 0.0) as u32,
            safety: s.safety as u32,
            pos: s.pos,
            vel: s.vel,
            theta: s.th,
            v: s.v,
            err: s.err,
            derr: s.derr,
            err_norm: s.err_norm,
            u: s.u,
            omega: s.omega,
            wl: s.wl,
            wr: s.wr,
            loop_ns: l.loop_ns,
            late_agents: l.late,
            malformed: l.malformed as u32,
            missing_neighbours: a.missing_neighbours,
            hop_ns: a.hop_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> (Plan, Robot) {
        let exp = formation::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        let plan = Plan::new(&exp);
        let r = Robot::new(&plan, 0);
        (plan, r)
    }

    /// Robot 1's record flags (REJOINED, NEW_AGENT) at sample k after an answer by `pid`.
    fn flags_of(plan: &Plan, r: &mut Robot, k: usize, pid: u32) -> (u32, u32) {
        r.settle(plan, k, Some(pid), None, 2);
        let a = Answer {
            answered: true,
            new_command: false,
            missing_neighbours: 0,
            hop_ns: [0; 3],
        };
        let l = Loop {
            run: 1,
            loop_ns: 0,
            late: 0,
            malformed: 0,
        };
        let f = r.record(plan, k, 0, true, a, l).flags;
        (f & record_flag::REJOINED, f & record_flag::NEW_AGENT)
    }

    const NEW: (u32, u32) = (record_flag::REJOINED, record_flag::NEW_AGENT);

    /// Truth: a robot whose agent is restarted (the supervisor's expect) rejoins at that
    /// agent's first answer, once, as a new agent's, though no hello of it ever arrived; an
    /// answer without a restart is no rejoin.
    #[test]
    fn a_restarted_agent_rejoins_at_its_first_answer_without_its_hello() {
        let (plan, mut r) = robot();
        assert_eq!(flags_of(&plan, &mut r, 0, 100), (0, 0), "a first answer");
        r.expect();
        assert_eq!(flags_of(&plan, &mut r, 1, 200), NEW);
        assert_eq!(flags_of(&plan, &mut r, 2, 200), (0, 0));
        assert!(!r.reincarnated);
    }

    /// Truth: an agent silent past the deadline has its robot stopped; its own next answer is
    /// a rejoin of the same agent (no NEW_AGENT in the record); another process's answer after
    /// a stop is one rejoin with NEW_AGENT, told by the pid its command carries, with no
    /// hello and no expect (an agent started by hand whose hello comes late or never is not
    /// the old agent's rejoin, and its late hello is not a second one). (The supervisor tells
    /// the two kinds apart when the records come in after it saw the agent exit.)
    #[test]
    fn a_rejoin_says_whether_a_new_agent_answered() {
        let (plan, mut r) = robot();
        assert_eq!(flags_of(&plan, &mut r, 0, 100), (0, 0));
        for k in 1..=4 {
            r.settle(&plan, k, None, None, 2);
        }
        assert!(r.stopped, "silent for 4 samples, 2 allowed");
        assert_eq!(flags_of(&plan, &mut r, 5, 100), (record_flag::REJOINED, 0));
        for k in 6..=9 {
            r.settle(&plan, k, None, None, 2);
        }
        assert_eq!(flags_of(&plan, &mut r, 10, 200), NEW);
        assert_eq!(flags_of(&plan, &mut r, 11, 200), (0, 0));
        // a new agent before the old one's robot was stopped is a rejoin too
        assert_eq!(flags_of(&plan, &mut r, 12, 300), NEW);
    }
}
