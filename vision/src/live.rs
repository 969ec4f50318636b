//! `vision run --synthetic`: the camera in the loop. Per sample, takes the plant's ground
//! truth, renders the frame the overhead camera would see, detects the markers and publishes
//! what it measured as the agents' poses (the same messages `plant-sim` publishes otherwise).
//!
//! Velocity comes from the position track, as in the paper: the speed along the measured
//! heading from a central difference over the last three frames, which lags one frame
//! (33 ms at 30 Hz). Before three frames exist it uses the difference it has, and at the first
//! frame the plan's initial speed. A robot not detected is published as not seen.

use crate::{
    invert, pose_from_corners, render, Detector, FloorCamera, Imperfections, MarkerMount, Pose,
};
use std::time::Duration;
use wire::*;

/// The mount of robot i's marker: id i (from 1), 0.10 m, 2 cm ahead of the wheel axis.
pub fn mount(robot: usize) -> MarkerMount {
    MarkerMount {
        id: robot as i32,
        side_m: 0.10,
        offset: (0.02, 0.0),
    }
}

/// Pose error of the measurements against the ground truth they were rendered from.
#[derive(Default)]
struct Errors {
    pos_sq: f64,
    head_sq: f64,
    found: u64,
    missed: u64,
}

impl Errors {
    fn json(&self) -> String {
        let n = self.found.max(1) as f64;
        format!(
            "{{\"position_rms_m\": {}, \"heading_rms_deg\": {}, \"found\": {}, \"missed\": {}}}\n",
            (self.pos_sq / n).sqrt(),
            (self.head_sq / n).sqrt().to_degrees(),
            self.found,
            self.missed
        )
    }
}

/// Runs the camera in the loop; with `report`, writes the pose error against ground truth
/// there (JSON) when the run ends.
pub fn run(domain: &str, imp: Imperfections, report: Option<&std::path::Path>) -> Result<(), Err> {
    let mut errors = Errors::default();
    let r = run_loop(domain, imp, &mut errors);
    if let Some(p) = report {
        std::fs::write(p, errors.json()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    r
}

fn run_loop(domain: &str, imp: Imperfections, errors: &mut Errors) -> Result<(), Err> {
    let domain = Domain::parse(domain)?;
    let node = domain.node("vision")?;
    let Some(pw) = wait_for_plan(&node, Duration::from_secs(30))? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let (n, run) = (exp.n, pw.run);
    let svc = Services::new(&node, n);
    let truth = svc
        .truth()?
        .subscriber_builder()
        .create()
        .or_wire("truth")?;
    let wake = svc
        .wake_vision()?
        .listener_builder()
        .create()
        .or_wire("wake")?;
    let control = svc
        .control()?
        .subscriber_builder()
        .create()
        .or_wire("control")?;
    let pose_pubs = svc.pose_publishers()?;
    let wake_agents = svc.agent_notifiers()?;
    // Hello: the plant sends no truth before the camera listens.
    let status = svc
        .status()?
        .publisher_builder()
        .create()
        .or_wire("status")?;
    let mut hello = zero_status();
    hello.kind = status_kind::VISION;
    hello.run = run;
    hello.agents = n as u32;
    status.send_copy(hello).or_wire("status send")?;
    let cam = FloorCamera::paper_lab(0.0);
    let inv = invert(&cam.floor_to_image);
    let det = Detector::new("DICT_4X4_50")?;
    let dt = 1.0 / exp.rate_hz;
    let mut frame: Vec<Option<TruthV1>> = vec![None; n];
    let mut track: Vec<Vec<(u64, Pose)>> = vec![Vec::new(); n];
    let mut seq: Option<u64> = None;
    let mut listening = false;
    loop {
        if node.wait(Duration::ZERO).is_err() {
            return Ok(());
        }
        while let Some(c) = control.receive().or_wire("control")? {
            if c.version == WIRE_VERSION && c.op == control_op::STOP && (c.run == run || c.run == 0)
            {
                return Ok(());
            }
        }
        while let Some(s) = truth.receive().or_wire("truth")? {
            let t = *s;
            if t.version != WIRE_VERSION || t.run != run || t.robot < 1 || t.robot as usize > n {
                continue;
            }
            if seq != Some(t.seq) {
                seq = Some(t.seq);
                frame.iter_mut().for_each(|f| *f = None);
            }
            frame[t.robot as usize - 1] = Some(t);
            listening = true;
        }
        let (Some(k), true) = (seq, frame.iter().all(|f| f.is_some())) else {
            if !listening {
                // Until the first truth arrives, repeat the hello (the plant may have
                // subscribed after the first one).
                let _ = status.send_copy(hello);
            }
            let _ = wake.timed_wait(|_| {}, Duration::from_millis(50));
            continue;
        };
        let robots: Vec<(Pose, MarkerMount)> = frame
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let t = t.expect("complete frame");
                (
                    Pose {
                        x: t.x,
                        y: t.y,
                        theta: t.theta,
                    },
                    mount(i + 1),
                )
            })
            .collect();
        let img = render(&cam, det.dictionary(), &robots, &imp, k as i32)?;
        let dets = det.detect(&img)?;
        for i in 0..n {
            let m = mount(i + 1);
            let mut p = zero_pose();
            p.robot = (i + 1) as u32;
            p.run = run;
            p.seq = k;
            p.capture_seq = k;
            p.t = k as f64 * dt;
            if let Some(d) = dets.iter().find(|d| d.id == m.id) {
                let pose = pose_from_corners(&inv, &d.corners, &m);
                let truth = &robots[i].0;
                errors.found += 1;
                errors.pos_sq += (pose.x - truth.x).powi(2) + (pose.y - truth.y).powi(2);
                errors.head_sq += crate::wrap(pose.theta - truth.theta).powi(2);
                let tr = &mut track[i];
                tr.push((k, pose));
                if tr.len() > 3 {
                    tr.remove(0);
                }
                let speed = match tr.as_slice() {
                    [.., (k0, a), _, (k2, c)] if k2 - k0 == 2 => {
                        along(a, c, pose.theta) / (2.0 * dt)
                    }
                    [.., (k1, b), (k2, c)] if k2 - k1 == 1 => along(b, c, pose.theta) / dt,
                    _ => exp.initial[i].speed,
                };
                p.seen = 1;
                p.pos[0] = pose.x;
                p.pos[1] = pose.y;
                p.theta = pose.theta;
                p.speed = speed;
            }
            if p.seen == 0 {
                errors.missed += 1;
            }
            let _ = pose_pubs[i].send_copy(p);
            let _ = wake_agents[i].notify();
        }
        frame.iter_mut().for_each(|f| *f = None);
        seq = None;
    }
}

/// The displacement from `a` to `b` along the heading `theta`.
fn along(a: &Pose, b: &Pose, theta: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    (b.x - a.x) * c + (b.y - a.y) * s
}
