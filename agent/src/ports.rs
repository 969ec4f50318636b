//! An agent's ports: its robot's frames, its state for its neighbours, its commands for the
//! plant, its status, control and the plan, and the doorbells it waits at and rings.

use crate::topologies::Topologies;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Instant;
use wire::{
    cpu_ns, gate, Bell, CommandV3, ControlReader, Domain, Doorbells, Error, Ipc, OrWire, PlanV1,
    PlanWire, PoseV1, Services, StateV1, StatusV3, Who,
};

pub struct Ports {
    pub pose: Subscriber<Ipc, PoseV1, ()>,
    pub state: Publisher<Ipc, StateV1, ()>,
    pub command: Publisher<Ipc, CommandV3, ()>,
    status: Publisher<Ipc, StatusV3, ()>,
    pub control: ControlReader,
    plan: Subscriber<Ipc, PlanV1, ()>,
    pub bells: Doorbells,
    /// the agents' bell: a sample's frames are out; control
    pub frames: Bell,
    /// my own: my neighbours' states; control
    pub wake: Bell,
    /// the last plan message looked at (version, run, body)
    plan_learned: Option<(u32, u64, Vec<u8>)>,
    /// the count of control messages at my last look at control (`Doorbells::control_news`);
    /// None: look at the next chance whatever the count
    control_seen: Option<u32>,
}

impl Ports {
    pub fn open(svc: &Services<'_>, domain: &Domain, me: usize, run: u64) -> Result<Ports, Error> {
        let (bells, _) = Doorbells::open(domain)?;
        Ok(Ports {
            pose: svc
                .pose(me)?
                .subscriber_builder()
                .create()
                .or_wire("pose")?,
            state: svc
                .state(me)?
                .publisher_builder()
                .create()
                .or_wire("state")?,
            command: svc
                .commands()?
                .publisher_builder()
                .create()
                .or_wire("commands")?,
            status: svc
                .status()?
                .publisher_builder()
                .create()
                .or_wire("status")?,
            control: ControlReader::open(svc, run)?,
            plan: Services::plan(svc.node)?
                .subscriber_builder()
                .create()
                .or_wire("plan")?,
            frames: bells.bell(Who::Agents),
            wake: bells.bell(Who::Agent(me)),
            bells,
            plan_learned: None,
            control_seen: None,
        })
    }

    /// The newest valid frame of my robot within reach of the last (`wire::gate`); the
    /// others are counted as malformed.
    pub fn newest_frame(
        &self,
        gate: &gate::FrameGate,
        (run, n, samples): (u64, usize, u64),
        stats: &mut StatusV3,
    ) -> Result<Option<PoseV1>, Error> {
        let me = stats.robot as usize;
        let mut frame: Option<PoseV1> = None;
        while let Some(s) = self.pose.receive().or_wire("pose")? {
            let p = *s;
            if p.validate(run, n, samples).is_err() || p.robot as usize != me {
                stats.malformed += 1;
                continue;
            }
            match gate.judge(p.seq, Instant::now()) {
                gate::Verdict::Take if frame.is_none_or(|f| p.seq > f.seq) => frame = Some(p),
                gate::Verdict::Refused => stats.malformed += 1,
                _ => {}
            }
        }
        Ok(frame)
    }

    /// The plan (republished every `wire::PLAN_REPUBLISH`): it brings a switch I missed on
    /// control, which happens only to an agent subscribing during a switch.
    /// A republished plan is the last one learned again, byte for byte, until something
    /// changed: only a new one is decoded.
    pub fn drain_plan(
        &mut self,
        topo: &mut Topologies<'_>,
        stats: &mut StatusV3,
    ) -> Result<(), Error> {
        while let Some(m) = self.plan.receive().or_wire("plan")? {
            let body = m.bytes.get(..m.len as usize).unwrap_or(&m.bytes);
            let seen = (m.version, m.run, body);
            if self
                .plan_learned
                .as_ref()
                .is_some_and(|l| seen == (l.0, l.1, &l.2[..]))
            {
                continue;
            }
            self.plan_learned = Some((m.version, m.run, body.to_vec()));
            match PlanWire::decode(&m) {
                Ok(p) if p.run == stats.run => stats.malformed += topo.learn_plan(&p),
                Ok(_) => {} // another run's plan: not for me
                Err(_) => stats.malformed += 1,
            }
        }
        Ok(())
    }

    /// Whether control may have news for me: its count moved since my last look (then this
    /// is that look), or a look is due whatever the count ([`Ports::look_at_control_anyway`]).
    pub fn control_news(&mut self) -> bool {
        let now = self.bells.control_news();
        let news = self.control_seen != Some(now);
        self.control_seen = Some(now);
        news
    }

    /// The next chance looks at control even if its count did not move: for a message whose
    /// sender did not count it (not one of this system's processes).
    pub fn look_at_control_anyway(&mut self) {
        self.control_seen = None;
    }

    /// Touches the publishers a frame will need, so that it finds them in the caches.
    pub fn warm_up(&self) {
        let _ = self.state.update_connections();
        let _ = self.command.update_connections();
    }

    /// Sends my status. The hello and the goodbye (`ring`) wake the plant and the supervisor
    /// (the plant waits for the one and stops waiting for this agent at the other); the
    /// periodic ones are read when they next look, so that they never wake a process in the
    /// middle of a sample. CPU time is counted from `cpu0` (the first frame) on.
    pub fn send_status(&self, stats: &mut StatusV3, cpu0: Option<u64>, exiting: bool, ring: bool) {
        stats.exiting = exiting as u32;
        stats.cpu_ns = cpu0.map_or(0, |c| cpu_ns() - c);
        let _ = self.status.send_copy(*stats);
        if ring {
            self.bells.ring(Who::Supervisor);
            self.bells.ring(Who::Plant);
        }
    }
}
