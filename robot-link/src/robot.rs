//! The plant's view of one robot: its state, what it knows of its agent, the rule that stops
//! a robot whose agent fell silent, and the record of a sample.

use formation::experiment::PlantKind;
use formation::safety::Outcome;
use formation::sim::{record_sample, Command, Plan, PlantRobot};
use wire::{record_flag, CommandV2, RecordV2, WIRE_VERSION};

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
    /// the pid of its agent's last hello
    pub agent_pid: Option<u32>,
    /// a new agent said hello since the robot was last answered: its first answer is a rejoin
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
    /// answer is a rejoin whether or not its hello got here first: a new agent's status
    /// publisher may not be connected to the plant by then (or ever), and a rejoin told by
    /// the pid alone was lost so (two restarts, one rejoin). The pid is forgotten, so that
    /// the new agent's hello, when it comes, is not a second reincarnation.
    pub fn expect(&mut self) {
        self.live = true;
        self.expecting = true;
        self.hello = true;
        self.reincarnated = true;
        self.agent_pid = None;
    }

    /// The answers of sample k: a robot that answered is heard (and rejoins if it was
    /// stopped); a live one that did not is not waited for again until it speaks (returns
    /// true: late); a new command is held; a robot silent for more than `silence` samples is
    /// stopped, wheels at zero, never left driving.
    pub fn settle(
        &mut self,
        plan: &Plan,
        k: usize,
        answered: bool,
        new_cmd: Option<CommandV2>,
        silence: usize,
    ) -> bool {
        let mut late = false;
        if answered {
            self.expecting = false;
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

    /// Truth: a robot whose agent is restarted (the supervisor's expect) rejoins at that
    /// agent's first answer, once, though no hello of the new agent ever arrived; an answer
    /// without a restart is no rejoin.
    #[test]
    fn a_restarted_agent_rejoins_at_its_first_answer_without_its_hello() {
        let (plan, mut r) = robot();
        r.agent_pid = Some(100); // the first agent's hello
        r.settle(&plan, 0, true, None, 6);
        assert!(!r.rejoined, "a first agent's answer is no rejoin");
        r.expect();
        r.settle(&plan, 1, true, None, 6);
        assert!(r.rejoined, "the restarted agent's first answer is a rejoin");
        assert!(r.rejoined_new, "of a new agent");
        r.rejoined = false; // the record of sample 1 took it
                            // the new agent's hello, late: not a second incarnation
        r.agent_pid.get_or_insert(200);
        r.settle(&plan, 2, true, None, 6);
        assert!(!r.rejoined && !r.reincarnated);
    }

    /// Truth: an agent silent past the deadline has its robot stopped; its own next answer is
    /// a rejoin of the same agent (no NEW_AGENT in the record), a new agent's after a stop is
    /// a rejoin with NEW_AGENT. (The supervisor tells them apart when the records come in after
    /// it saw the agent exit.)
    #[test]
    fn a_rejoin_says_whether_a_new_agent_answered() {
        let (plan, mut r) = robot();
        let flags_of = |r: &mut Robot, k: usize| {
            r.settle(&plan, k, true, None, 2);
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
            let f = r.record(&plan, k, 0, true, a, l).flags;
            (f & record_flag::REJOINED, f & record_flag::NEW_AGENT)
        };
        r.agent_pid = Some(100);
        assert_eq!(flags_of(&mut r, 0), (0, 0));
        for k in 1..=4 {
            r.settle(&plan, k, false, None, 2);
        }
        assert!(r.stopped, "silent for 4 samples, 2 allowed");
        assert_eq!(flags_of(&mut r, 5), (record_flag::REJOINED, 0));
        for k in 6..=9 {
            r.settle(&plan, k, false, None, 2);
        }
        r.agent_pid = Some(200);
        r.reincarnated = true; // the new agent's hello (side.rs)
        let new = (record_flag::REJOINED, record_flag::NEW_AGENT);
        assert_eq!(flags_of(&mut r, 10), new);
        assert_eq!(flags_of(&mut r, 11), (0, 0));
    }
}
