//! `robot-link run`: per frame of poses, the live agents' commands (within the deadline),
//! each robot's command in force (held; zero once its agent has been silent for more than
//! 200 ms of sample time), sent to every robot over its serial link, and the record of what
//! was sent (`fm/link`). With a live camera (`PoseSource::Camera`) the robots are real and
//! this is the robots' side of the wire: it also publishes the sample's record (the
//! measured pose, the only truth there is, with the command). Beside a simulated plant
//! (`--poses plant --robots`), the plant records its truth and hosts emulated robots at
//! the far end of the lines.

use crate::links::Links;
use formation::sim::Plan;
use robot_link::config::RobotsFile;
use robot_side::robot::{Robot, SILENCE_S};
use robot_side::side::Side;
use std::time::{Duration, Instant};
use wire::{
    gate, now_ns, termination_requested, Domain, Doorbells, Error, Ipc, OrWire, PlanWire, PoseV1,
    Services, Who,
};

type Node = iceoryx2::node::Node<Ipc>;

pub fn run(
    node: &Node,
    domain: &Domain,
    pw: &PlanWire,
    plan: &Plan,
    svc: &Services<'_>,
    file: Option<&RobotsFile>,
) -> Result<(), Error> {
    let n = plan.n;
    let poses: Vec<_> = (1..=n)
        .map(|i| svc.pose(i)?.subscriber_builder().create().or_wire("pose"))
        .collect::<Result<_, _>>()?;
    let (bells, _) = Doorbells::open(domain)?;
    let mut side = Side::open(svc, &bells, pw, n)?;
    let camera = pw.poses.live_camera();
    if !camera {
        side = side.beside_plant();
    }
    let mut links = Links::open(svc, pw.run, file)?;
    let mut robots: Vec<Robot> = (0..n).map(|i| Robot::new(plan, i)).collect();
    if !side.startup(node, &mut robots) {
        links.stop_all();
        return Ok(());
    }
    let mut frame = Frame::new(n, plan);
    let mut done: u64 = 0;
    let mut last_ready = Instant::now();
    while done < plan.samples as u64 {
        if termination_requested() || side.stop {
            break;
        }
        if side.drain(&mut robots, frame.seq.map(|k| k as usize)) {
            break;
        }
        links.tend();
        for (i, sub) in poses.iter().enumerate() {
            while let Some(s) = sub.receive().or_wire("pose")? {
                side.malformed += !frame.take(i, &s, pw.run, plan.samples as u64) as u64;
            }
        }
        let Some(k) = frame.complete() else {
            // Between frames; until the first, say that the robots' side is ready (the
            // camera starts a file when it hears it).
            if done == 0 && last_ready.elapsed() > Duration::from_millis(100) {
                side.status(0, false);
                last_ready = Instant::now();
            }
            side.wake.wait(Duration::from_millis(5));
            continue;
        };
        if k >= plan.samples as u64 {
            break;
        }
        sample(plan, k, &frame, &mut side, &mut robots, camera)?;
        links.send(plan, k, &robots)?;
        frame.took(k);
        done = k + 1;
        if k % 30 == 29 {
            side.status(k, false);
        }
    }
    links.stop_all();
    side.status(done, true);
    Ok(())
}

/// Sample k's frame: the live agents' commands, the command in force of each robot; with a
/// live camera, the robots' measured poses and the records.
fn sample(
    plan: &Plan,
    k: u64,
    frame: &Frame,
    side: &mut Side,
    robots: &mut [Robot],
    camera: bool,
) -> Result<(), Error> {
    let n = plan.n;
    let silence = (SILENCE_S * plan.rate_hz).floor() as usize;
    let a = side.collect(plan, k as usize, robots, now_ns(), || false, |_| {})?;
    let late = (0..n).filter(|&i| robots[i].live && !a.answered(i)).count() as u32;
    for (i, r) in robots.iter_mut().enumerate() {
        r.settle(plan, k as usize, a.answered_by[i], a.new_cmd[i], silence);
        if !camera {
            continue; // the plant records its truth
        }
        // What the camera measured is the robot's pose; unseen, the last one stands.
        let p = frame.poses[i].expect("complete frame");
        if p.seen == 1 {
            r.state.pos = p.pos;
            r.state.th = p.theta;
            r.state.v = p.speed;
            let (sn, cs) = p.theta.sin_cos();
            r.state.vel = [p.speed * cs, p.speed * sn, 0.0, 0.0];
        }
        side.record(plan, k as usize, i, r, p.seen == 1, &a, late)?;
    }
    if camera {
        side.bells.ring(Who::Supervisor);
    }
    Ok(())
}

/// The frame being assembled: every robot's pose of sample `seq` (the camera publishes
/// them all, seen or not, one frame at a time).
struct Frame {
    poses: Vec<Option<PoseV1>>,
    seq: Option<u64>,
    n: usize,
    /// a frame far beyond the last one used is forged, not the camera's (see `wire::gate`)
    gate: gate::FrameGate,
}

impl Frame {
    fn new(n: usize, plan: &Plan) -> Frame {
        Frame {
            poses: vec![None; n],
            seq: None,
            n,
            gate: gate::FrameGate::new(Duration::from_secs_f64(plan.dt)),
        }
    }

    /// Takes robot i's pose (a newer sample starts a new frame); false: malformed or forged.
    fn take(&mut self, i: usize, p: &PoseV1, run: u64, samples: u64) -> bool {
        if p.validate(run, self.n, samples).is_err() || p.robot as usize != i + 1 {
            return false;
        }
        if self.seq.is_none_or(|k| p.seq > k) {
            if self.gate.judge(p.seq, Instant::now()) == gate::Verdict::Refused {
                return false;
            }
            self.seq = Some(p.seq);
            self.poses.iter_mut().for_each(|f| *f = None);
        }
        if self.seq == Some(p.seq) {
            self.poses[i] = Some(*p);
        }
        true
    }

    /// The frame's sample, once every robot's pose is in.
    fn complete(&self) -> Option<u64> {
        self.seq.filter(|_| self.poses.iter().all(|f| f.is_some()))
    }

    /// Sample k's frame was used.
    fn took(&mut self, k: u64) {
        self.gate.took(k, Instant::now());
        self.poses.iter_mut().for_each(|f| *f = None);
    }
}
