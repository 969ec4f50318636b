//! The simulated camera: every sample, a frame per robot from the robots' past states (the
//! sensing model's latency, noise, drops and velocity estimate, all `formation::sim::observe`'s), or, with
//! `vision` rendering them, the ground truth it draws.

use formation::sensing::CameraVelocity;
use formation::sim::{initial_velocity, observe, sample_time, Plan, PlantRobot};
use iceoryx2::port::publisher::Publisher;
use robot_side::robot::Robot;
use wire::{
    zero_pose, CommandV3, Doorbells, Error, FramePublisher, Ipc, OrWire, PlanWire, PoseV1,
    Services, TruthV1, Who, WIRE_VERSION,
};

pub struct Camera {
    n: usize,
    run: u64,
    /// the robots' states of the last `latency + 1` samples, sample-major
    history: Vec<PlantRobot<f64>>,
    ring: usize,
    /// the camera's velocity estimate of each robot
    velocity: Vec<CameraVelocity<f64>>,
    /// the scene and every robot's frame, in the agents' order
    out: FramePublisher,
    /// this sample's frames
    frames: Vec<PoseV1>,
    /// `vision` is the camera: it gets the truth and publishes the poses
    truth: Option<Publisher<Ipc, TruthV1, ()>>,
    bells: Doorbells,
}

impl Camera {
    pub fn open(
        svc: &Services<'_>,
        pw: &PlanWire,
        plan: &Plan,
        robots: &[Robot],
        bells: &Doorbells,
    ) -> Result<Camera, Error> {
        let truth = match pw.poses.renders_truth() {
            true => Some(svc.truth()?.publisher_builder().create().or_wire("truth")?),
            false => None,
        };
        let ring = plan.latency + 1;
        Ok(Camera {
            n: plan.n,
            run: pw.run,
            history: robots
                .iter()
                .map(|r| r.state)
                .cycle()
                .take(plan.n * ring)
                .collect(),
            ring,
            velocity: (0..plan.n).map(|i| initial_velocity(plan, i)).collect(),
            out: FramePublisher::create(svc, bells, pw.run)?,
            frames: vec![zero_pose(); plan.n],
            truth,
            bells: bells.clone(),
        })
    }

    /// Captures sample k and publishes its frames (or the truth `vision` renders), then
    /// rings whoever reads them, once.
    /// `sent`: each robot's newest command, for the hint (None: the one in force).
    pub fn publish(
        &mut self,
        plan: &Plan,
        k: usize,
        robots: &[Robot],
        sent: &[Option<CommandV3>],
    ) -> Result<(), Error> {
        let (n, ring) = (self.n, self.ring);
        self.history[(k % ring) * n..(k % ring + 1) * n]
            .iter_mut()
            .zip(robots)
            .for_each(|(h, r)| *h = r.state);
        if let Some(tp) = &self.truth {
            for (i, r) in robots.iter().enumerate() {
                let t = TruthV1 {
                    version: WIRE_VERSION,
                    robot: (i + 1) as u32,
                    run: self.run,
                    seq: k as u64,
                    x: r.state.pos[0],
                    y: r.state.pos[1],
                    theta: r.state.th,
                };
                tp.send_copy(t).or_wire("truth send")?;
            }
            self.bells.ring(Who::Vision);
            return Ok(());
        }
        for (i, r) in robots.iter().enumerate() {
            let mut p = self.frame(plan, k, i, r);
            if let Some(c) = &sent[i] {
                p.hint_v_cmd = c.v_cmd;
                p.hint_u = c.u;
            }
            self.frames[i] = p;
        }
        self.out.publish(&self.frames)
    }

    /// Robot i's frame of sample k: what the camera saw `latency` samples ago, or unseen.
    fn frame(&mut self, plan: &Plan, k: usize, i: usize, r: &Robot) -> PoseV1 {
        let (n, ring) = (self.n, self.ring);
        let kc = k.wrapping_sub(plan.latency);
        let mut p = zero_pose();
        p.robot = (i + 1) as u32;
        p.run = self.run;
        p.seq = k as u64;
        p.hint_v_cmd = r.state.cmd.v_cmd;
        p.hint_u = r.state.cmd.u;
        if plan.seen(k, i) {
            let truth = &self.history[(kc % ring) * n + i];
            let m = observe(plan, kc, i, truth, &mut self.velocity[i]);
            p.seen = 1;
            p.capture_seq = kc as u64;
            p.t = sample_time(kc, plan.rate_hz);
            p.pos = m.pos;
            p.theta = m.th;
            p.speed = m.v;
            p.vel = m.vel;
        } else {
            p.capture_seq = k.saturating_sub(plan.latency) as u64;
            p.t = sample_time(p.capture_seq as usize, plan.rate_hz);
        }
        p
    }

    /// Hands robot i's last frame again to an agent that subscribed after it went out (a new
    /// subscriber gets it from the publisher's history when the publisher looks at its
    /// connections; `vision` does the same for its own).
    pub fn offer_again(&self, i: usize) {
        if self.truth.is_none() {
            self.out.offer_again(Some(i));
        }
    }

    /// Looks at every publisher's connections (for agents that came back).
    pub fn refresh(&self) {
        self.out.refresh();
    }
}
