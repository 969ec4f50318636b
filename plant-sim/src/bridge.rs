//! With a live camera (`PoseSource::Camera`) there is nothing to simulate: the robots are
//! real and `vision` publishes what the camera measured. `plant-sim` is then the robots' side
//! of the wire: per camera frame it collects the live agents' commands (within the deadline),
//! holds each robot's command in force, stops a robot whose agent has been silent for more
//! than 200 ms of sample time (wheels at zero), and publishes the record of the sample: the
//! measured pose (the only truth there is) with the command. The lab's link to the robots
//! reads the commands from `fm/commands`, or takes this module's place.

use crate::robot::{Robot, SILENCE_S};
use crate::side::Side;
use formation::sim::Plan;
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
) -> Result<(), Error> {
    let (n, run) = (plan.n, pw.run);
    let poses: Vec<_> = (1..=n)
        .map(|i| svc.pose(i)?.subscriber_builder().create().or_wire("pose"))
        .collect::<Result<_, _>>()?;
    let (bells, _) = Doorbells::open(domain)?;
    let mut side = Side::open(svc, &bells, pw, n)?;
    let mut robots: Vec<Robot> = (0..n).map(|i| Robot::new(plan, i)).collect();
    let silence_samples = (SILENCE_S * plan.rate_hz).floor() as usize;
    if !side.startup(node, &mut robots) {
        return Ok(());
    }

    // The frame being assembled: every robot's pose of sample `seq` (the camera publishes
    // them all, seen or not, one frame at a time).
    let mut frame: Vec<Option<PoseV1>> = vec![None; n];
    let mut seq: Option<u64> = None;
    let mut done: u64 = 0;
    // a frame far beyond the last one used is forged, not the camera's (see `wire::gate`)
    let mut gate = gate::FrameGate::new(Duration::from_secs_f64(plan.dt));
    let mut last_ready = Instant::now();
    while done < plan.samples as u64 {
        if termination_requested() || side.stop {
            break;
        }
        if side.drain(&mut robots, seq.map(|k| k as usize)) {
            break;
        }
        for (i, sub) in poses.iter().enumerate() {
            while let Some(s) = sub.receive().or_wire("pose")? {
                let p = *s;
                if p.validate(run, n, plan.samples as u64).is_err() || p.robot as usize != i + 1 {
                    side.malformed += 1;
                    continue;
                }
                if seq.is_none_or(|k| p.seq > k) {
                    if gate.judge(p.seq, Instant::now()) == gate::Verdict::Refused {
                        side.malformed += 1;
                        continue;
                    }
                    seq = Some(p.seq);
                    frame.iter_mut().for_each(|f| *f = None);
                }
                if seq == Some(p.seq) {
                    frame[i] = Some(p);
                }
            }
        }
        let (Some(k), true) = (seq, frame.iter().all(|f| f.is_some())) else {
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

        // The live agents' commands for this frame.
        let a = side.collect(plan, k as usize, &mut robots, now_ns(), || false, |_| {})?;
        let late = (0..n).filter(|&i| robots[i].live && !a.answered[i]).count() as u32;

        for i in 0..n {
            let r = &mut robots[i];
            r.settle(
                plan,
                k as usize,
                a.answered[i],
                a.new_cmd[i],
                silence_samples,
            );
            // What the camera measured is the robot's pose; unseen, the last one stands.
            let p = frame[i].expect("complete frame");
            if p.seen == 1 {
                r.state.pos = p.pos;
                r.state.th = p.theta;
                r.state.v = p.speed;
                let (sn, cs) = p.theta.sin_cos();
                r.state.vel = [p.speed * cs, p.speed * sn, 0.0, 0.0];
            }
            side.record(plan, k as usize, i, r, p.seen == 1, &a, late)?;
        }
        bells.ring(Who::Supervisor);
        gate.took(k, Instant::now());
        done = k + 1;
        frame.iter_mut().for_each(|f| *f = None);
        if k % 30 == 29 {
            side.status(k, false);
        }
    }
    side.status(done, true);
    Ok(())
}
