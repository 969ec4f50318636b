//! The robots' side of the wire, as both the simulated plant and `robot-link` run it: the
//! ports, the start-up wait for every agent, control and status, and the collection of one
//! sample's commands.

use crate::robot::{Answer, Loop, Robot};
use formation::sim::Plan;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::BackpressureStrategy;
use std::time::{Duration, Instant};

use wire::{
    command_kind, control_op, cpu_ns, now_ns, status_kind, termination_requested, topology_control,
    zero_status, Bell, CommandV3, Control, ControlReader, ControlV1, Doorbells, Error, Ipc, OrWire,
    PlanWire, RecordV2, Services, StatusV3, Who,
};

/// How long to wait at start for every agent's hello, and for a restarting agent.
const STARTUP: Duration = Duration::from_secs(20);

pub struct Side {
    pub run: u64,
    pub n: usize,
    /// how long a live agent's command is waited for
    deadline: Duration,
    commands: Subscriber<Ipc, CommandV3, ()>,
    status_pub: Publisher<Ipc, StatusV3, ()>,
    status_sub: Subscriber<Ipc, StatusV3, ()>,
    pub record: Publisher<Ipc, RecordV2, ()>,
    control: ControlReader,
    control_pub: Publisher<Ipc, ControlV1, ()>,
    /// the plant's bell (commands, status, control), and everyone's
    pub wake: Bell,
    pub bells: Doorbells,
    /// messages dropped so far (wrong version, run, robot, non-finite values)
    pub malformed: u64,
    /// the synthetic camera said hello (or none is expected)
    pub vision_ready: bool,
    /// `robot-link` beside the plant said it is up (or none is expected)
    pub link_ready: bool,
    /// a stop was asked for
    pub stop: bool,
    /// what its status says it is: the plant (the pose source's robots' side, which
    /// sequences topology requests), or a link beside a simulated plant (which does not)
    kind: u32,
}

/// What the agents answered in one sample.
pub struct Answers {
    /// per robot: the pid of the agent that answered this sample, None if none did
    pub answered_by: Vec<Option<u32>>,
    pub missing_neighbours: Vec<u32>,
    pub new_cmd: Vec<Option<CommandV3>>,
    /// wall time from the poses out to the last answer (or the give-up), ns
    pub loop_ns: u64,
    /// per robot: wall time from the poses out to its agent having the frame, having sent
    /// its state, having sent its command (from the command's times), ns
    pub hop_ns: Vec<[u64; 3]>,
}

impl Answers {
    /// Whether robot i's agent answered this sample.
    pub fn answered(&self, i: usize) -> bool {
        self.answered_by[i].is_some()
    }
}

impl Side {
    /// Records block in lockstep (the recording never loses a sample) and are dropped on a
    /// full buffer in real time.
    pub fn open(
        svc: &Services<'_>,
        bells: &Doorbells,
        pw: &PlanWire,
        n: usize,
    ) -> Result<Side, Error> {
        let status = svc.status()?;
        let control = svc.control()?;
        Ok(Side {
            run: pw.run,
            n,
            deadline: Duration::from_micros(pw.deadline_us),
            commands: svc
                .commands()?
                .subscriber_builder()
                .create()
                .or_wire("commands")?,
            status_pub: status.publisher_builder().create().or_wire("status")?,
            status_sub: status.subscriber_builder().create().or_wire("status")?,
            record: svc
                .record()?
                .publisher_builder()
                .backpressure_strategy(if pw.lockstep {
                    BackpressureStrategy::RetryUntilDelivered
                } else {
                    BackpressureStrategy::DiscardData
                })
                .create()
                .or_wire("record")?,
            control: ControlReader {
                sub: control.subscriber_builder().create().or_wire("control")?,
                run: pw.run,
                n,
            },
            control_pub: control.publisher_builder().create().or_wire("control")?,
            wake: bells.bell(Who::Plant),
            bells: bells.clone(),
            malformed: 0,
            vision_ready: !pw.poses.renders_truth(),
            link_ready: pw.robots.is_none() || pw.poses.live_camera(),
            stop: false,
            kind: status_kind::PLANT,
        })
    }

    /// A robots' side beside a simulated plant (`robot-link` with `--poses plant`): its
    /// status is a link's, and the plant sequences the topology requests.
    pub fn beside_plant(mut self) -> Side {
        self.kind = status_kind::LINK;
        self.link_ready = true;
        self
    }

    /// The plant's status (for the supervisor and, once up, for a free-running camera).
    pub fn status(&self, seq: u64, exiting: bool) {
        let mut s = zero_status();
        s.kind = self.kind;
        s.run = self.run;
        s.agents = self.n as u32;
        s.seq = seq;
        s.exiting = exiting as u32;
        s.malformed = self.malformed;
        s.cpu_ns = cpu_ns();
        let _ = self.status_pub.send_copy(s);
        self.bells.ring(Who::Supervisor);
    }

    /// Status and control so far; true when asked to stop. `k`: the sample a topology
    /// request gets assigned from (two on).
    pub fn drain(&mut self, robots: &mut [Robot], k: Option<usize>) -> bool {
        self.drain_status(robots);
        self.drain_control(robots, k);
        self.stop
    }

    /// Hellos and status: who is up, and who speaks again after it was given up on. (A new
    /// incarnation is told by the pid its commands carry, not by its hello: see `Robot`.)
    fn drain_status(&mut self, robots: &mut [Robot]) {
        let (run, n) = (self.run, self.n);
        while let Ok(Some(s)) = self.status_sub.receive() {
            let st = *s;
            if st.validate(run).is_err() {
                self.malformed += 1;
                continue;
            }
            if st.kind == status_kind::VISION {
                self.vision_ready = true;
            }
            if st.kind == status_kind::LINK {
                self.link_ready = true;
            }
            if st.kind == status_kind::AGENT && st.robot >= 1 && st.robot as usize <= n {
                let r = &mut robots[st.robot as usize - 1];
                r.hello = true;
                if st.exiting == 1 && r.agent_pid == Some(st.pid) {
                    // its agent's final status (it stops as asked): not waited for again
                    r.live = false;
                } else if st.exiting == 0 && !r.live && r.last_heard.is_some() {
                    r.live = true;
                }
            }
        }
    }

    /// Control: a stop, an agent being (re)started; as the pose source, the plant sequences
    /// topology requests: it assigns each a sample and republishes it as the switch.
    fn drain_control(&mut self, robots: &mut [Robot], k: Option<usize>) {
        loop {
            let c = match self.control.next() {
                Ok(Some(c)) => c,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = %e, "control: receive failed");
                    break;
                }
            };
            tracing::debug!(?c, "control");
            match c {
                Ok(Control::Stop) => self.stop = true,
                Ok(Control::Expect { robot }) => robots[robot - 1].expect(),
                Ok(Control::TopologyRequest { request, topology })
                    if self.kind == status_kind::PLANT =>
                {
                    let mut a = topology_control(&topology, self.n);
                    a.op = control_op::TOPOLOGY;
                    a.run = self.run;
                    a.request = request;
                    // Two samples ahead: every agent learns of it with this sample's frame
                    // and subscribes to its new neighbours a sample before it needs them.
                    a.from_seq = k.map_or(0, |k| k as u64 + 2);
                    let _ = self.control_pub.send_copy(a);
                    self.bells.ring_all_agents(self.n);
                }
                Ok(_) | Err(_) => {}
            }
        }
    }

    /// Start-up: every agent says hello once it is subscribed (and the synthetic camera,
    /// and the robots' link, if any); until then no sample is sent. Returns false if the
    /// node was told to end.
    pub fn startup(&mut self, node: &iceoryx2::node::Node<Ipc>, robots: &mut [Robot]) -> bool {
        let t_start = Instant::now();
        let ready = |s: &Side, robots: &[Robot]| {
            robots.iter().all(|r| r.hello) && s.vision_ready && s.link_ready
        };
        while !ready(self, robots) && t_start.elapsed() < STARTUP {
            if node.wait(Duration::from_millis(2)).is_err() {
                return false;
            }
            if self.drain(robots, None) {
                break;
            }
        }
        for r in robots.iter_mut() {
            r.live = r.hello;
        }
        self.status(0, false);
        true
    }

    /// Publishes robot i's record of sample k (what `samples.csv` holds).
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        plan: &Plan,
        k: usize,
        i: usize,
        robot: &mut Robot,
        seen: bool,
        a: &Answers,
        late: u32,
    ) -> Result<(), Error> {
        let rec = robot.record(
            plan,
            k,
            i,
            seen,
            Answer {
                answered: a.answered(i),
                new_command: a.new_cmd[i].is_some(),
                missing_neighbours: a.missing_neighbours[i],
                hop_ns: a.hop_ns[i],
            },
            Loop {
                run: self.run,
                loop_ns: a.loop_ns,
                late,
                malformed: self.malformed,
            },
        );
        self.record.send_copy(rec).or_wire("record send")?;
        Ok(())
    }

    /// The live agents' commands for sample k: until every live agent answered, the
    /// deadline (the start-up patience while an agent is being restarted) passed, or
    /// `give_up` says so (real time: the next sample is due). While a restarted agent has
    /// not answered, `offer_again(i)` hands robot i's frame to it again every few ms (it may
    /// have subscribed after the frame went out).
    pub fn collect(
        &mut self,
        plan: &Plan,
        k: usize,
        robots: &mut [Robot],
        t_pub: u64,
        give_up: impl Fn() -> bool,
        offer_again: impl Fn(usize),
    ) -> Result<Answers, Error> {
        let (run, n) = (self.run, self.n);
        let mut a = Answers {
            answered_by: vec![None; n],
            missing_neighbours: vec![0; n],
            new_cmd: vec![None; n],
            loop_ns: 0,
            hop_ns: vec![[0; 3]; n],
        };
        let patience = if robots.iter().any(|r| r.expecting) {
            STARTUP
        } else {
            self.deadline
        };
        let until = Instant::now() + patience;
        loop {
            while let Some(s) = self.commands.receive().or_wire("commands")? {
                let c = *s;
                if c.validate(run, n, plan.robot.max_wheel_speed).is_err() || c.seq > k as u64 {
                    self.malformed += 1;
                    continue;
                }
                let i = c.robot as usize - 1;
                robots[i].live = true; // it speaks again: wait for it from now on
                if c.seq == k as u64 {
                    a.answered_by[i] = Some(c.pid);
                    a.missing_neighbours[i] = c.missing_neighbours;
                    // (times from another process: one before the poses went out or a
                    // minute after is not a time of this sample, and counts as unknown)
                    a.hop_ns[i] = c.t_ns.map(|t| {
                        t.checked_sub(t_pub)
                            .filter(|&d| d < 60_000_000_000)
                            .unwrap_or(0)
                    });
                    if c.kind == command_kind::NEW {
                        a.new_cmd[i] = Some(c);
                    }
                }
            }
            let pending = (0..n).filter(|&i| robots[i].live && !a.answered(i)).count();
            let now = Instant::now();
            if pending == 0 || now >= until || give_up() {
                break;
            }
            // Woken once, by the last of the answers (or by anything else that rings).
            self.wake
                .wait_for(pending as u32, (until - now).min(Duration::from_millis(5)));
            if termination_requested() {
                self.stop = true;
                break;
            }
            // an agent that says it is exiting is not waited out (a `ctl stop`: every agent
            // stops at once, and the plant goes on to take the stop)
            self.drain_status(robots);
            for (i, r) in robots.iter().enumerate() {
                if r.expecting && !a.answered(i) {
                    offer_again(i);
                }
            }
        }
        a.loop_ns = now_ns().saturating_sub(t_pub);
        Ok(a)
    }
}
