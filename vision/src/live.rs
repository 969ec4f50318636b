//! `vision run`: the camera as the system's pose source. It publishes the same pose messages
//! `plant-sim` publishes otherwise, so the agents cannot tell the two apart.
//!
//! Two ways to run:
//! - In step with the plant (`--synthetic`, `--replay`): `plant-sim` publishes each sample's
//!   ground truth instead of poses; per sample, the camera renders that truth as the overhead
//!   camera would see it (synthetic) or takes the recorded frame of that sample (replay),
//!   detects the markers and publishes what it measured. The pose error against the ground
//!   truth goes into the report. A synthetic run can record its frames (`--record`) with the
//!   exact calibration of its camera beside them; replaying them gives the same run again.
//! - Free running (`--camera`, `--video`, `--input`): no plant; every frame of the source is
//!   measured and published as the next sample, a camera at its own pace, a file at the plan's
//!   rate.
//!
//! Velocity comes from the position track, as in the paper: the speed along the measured
//! heading from a central difference over the last three frames, which lags one frame
//! (33 ms at 30 Hz). Before three frames exist it uses the difference it has, and at the first
//! frame the plan's initial speed. A robot not detected is published as not seen.

use crate::calib::Calibration;
use crate::capture::{calibration_beside, BackgroundRecorder, Capture, Recorder};
use crate::detect::Detector;
use crate::geometry::{wrap, FloorMap, MarkerMount, Pose};
use crate::synthetic::{render, FloorCamera, Imperfections};
use formation::sensing::CameraVelocity;
use formation::sim::start_velocity;
use opencv::prelude::*;
use std::time::{Duration, Instant};
use wire::{
    claim, role, status_kind, termination_requested, wait_for_plan, zero_pose, zero_status,
    Control, ControlReader, Domain, Doorbells, Error, FramePublisher, OrWire, PoseV1, Refused,
    Services, TruthV1, Who,
};

/// The mount of robot i's marker in the synthetic camera: id i (from 1), 0.10 m, 2 cm ahead
/// of the wheel axis.
pub fn mount(robot: usize) -> MarkerMount {
    MarkerMount {
        id: robot as i32,
        side_m: 0.10,
        offset: (0.02, 0.0),
    }
}

/// Where the frames come from.
pub enum Source {
    /// Render the plant's ground truth with this camera.
    Synthetic {
        camera: FloorCamera,
        imperfections: Imperfections,
        /// Record the rendered frames here (video or image-sequence pattern)
        record: Option<String>,
    },
    /// The recorded frames of a run, frame k for sample k, in step with the plant.
    Replay(Capture, Calibration),
    /// A camera or a file, free running.
    Live(Capture, Calibration),
}

/// Pose error of the measurements against the ground truth they were rendered from.
#[derive(Default)]
struct Errors {
    pos_sq: f64,
    head_sq: f64,
    found: u64,
    missed: u64,
    /// false when free running: no ground truth, so no error (null in the report)
    against_truth: bool,
    /// frames at which the camera waited for its recorder
    recorder_waits: u64,
}

impl Errors {
    /// Adds a sample's measured poses against the truth they were rendered from.
    fn add(&mut self, poses: &[PoseV1], truths: &[Pose]) {
        for (p, truth) in poses.iter().zip(truths) {
            if p.seen == 1 {
                self.found += 1;
                self.pos_sq += (p.pos[0] - truth.x).powi(2) + (p.pos[1] - truth.y).powi(2);
                self.head_sq += wrap(p.theta - truth.theta).powi(2);
            } else {
                self.missed += 1;
            }
        }
    }

    fn json(&self) -> String {
        let n = self.found.max(1) as f64;
        let rms = |sq: f64, f: fn(f64) -> f64| match self.against_truth {
            true => format!("{}", f((sq / n).sqrt())),
            false => "null".into(),
        };
        format!(
            "{{\"position_rms_m\": {}, \"heading_rms_deg\": {}, \"found\": {}, \"missed\": {}, \"recorder_waits\": {}}}\n",
            rms(self.pos_sq, |x| x),
            rms(self.head_sq, f64::to_degrees),
            self.found,
            self.missed,
            self.recorder_waits
        )
    }
}

/// Frame -> per-robot pose messages: detection, the floor map, the velocity filter.
struct Measurer {
    det: Detector,
    map: FloorMap,
    /// (robot index from 0, its marker)
    mounts: Vec<(usize, MarkerMount)>,
    track: Vec<Vec<(u64, Pose)>>,
    initial_speed: Vec<f64>,
    /// the camera's velocity estimate of each robot (`[noise] velocity = "camera"`)
    velocity: Vec<CameraVelocity<f64>>,
    velocity_filter_s: f64,
    dt: f64,
}

impl Measurer {
    fn new(
        dictionary: &str,
        map: FloorMap,
        mounts: Vec<(usize, MarkerMount)>,
        exp: &formation::experiment::Experiment,
    ) -> Result<Measurer, Error> {
        let n = exp.n;
        Ok(Measurer {
            det: Detector::new(dictionary)?,
            map,
            mounts,
            track: vec![Vec::new(); n],
            initial_speed: exp.initial.iter().map(|s| s.speed).collect(),
            velocity: exp
                .initial
                .iter()
                .map(|ini| CameraVelocity::new(start_velocity(ini, exp.plant, exp.dims)))
                .collect(),
            velocity_filter_s: exp.noise.velocity_filter_s,
            dt: 1.0 / exp.rate_hz,
        })
    }

    /// Every robot unseen at sample `k` (no frame for it).
    fn unseen(&self, k: u64, t: f64, run: u64) -> Vec<PoseV1> {
        (0..self.track.len())
            .map(|i| unseen_pose(i, k, t, run))
            .collect()
    }

    /// One pose message per robot for sample `k` captured at `t` (unseen where no marker).
    fn measure(&mut self, img: &Mat, k: u64, t: f64, run: u64) -> Result<Vec<PoseV1>, Error> {
        let n = self.track.len();
        let dets = self.det.detect(img)?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let mut p = unseen_pose(i, k, t, run);
            let m = self.mounts.iter().find(|(r, _)| *r == i).map(|(_, m)| *m);
            if let Some((m, d)) = m.and_then(|m| dets.iter().find(|d| d.id == m.id).map(|d| (m, d)))
            {
                let pose = self.map.pose(&d.corners, &m)?;
                let tr = &mut self.track[i];
                tr.push((k, pose));
                if tr.len() > 3 {
                    tr.remove(0);
                }
                let dt = self.dt;
                let speed = match tr.as_slice() {
                    [.., (k0, a), _, (k2, c)] if k2 - k0 == 2 => {
                        along(a, c, pose.theta) / (2.0 * dt)
                    }
                    [.., (k1, b), (k2, c)] if k2 - k1 == 1 => along(b, c, pose.theta) / dt,
                    _ => self.initial_speed[i],
                };
                p.seen = 1;
                p.pos[0] = pose.x;
                p.pos[1] = pose.y;
                p.theta = pose.theta;
                p.speed = speed;
                let at = [pose.x, pose.y, 0.0, 0.0];
                p.vel =
                    self.velocity[i].update(k as usize, &at, 2, self.dt, self.velocity_filter_s);
            }
            out.push(p);
        }
        Ok(out)
    }
}

/// Runs the camera; with `report`, writes the pose error against ground truth there (JSON)
/// when the run ends (in step with the plant only: free running has no truth).
pub fn run(
    domain: &Domain,
    source: Source,
    plan_timeout: Duration,
    report: Option<&std::path::Path>,
) -> Result<(), Error> {
    let mut errors = Errors::default();
    let r = run_loop(domain, source, plan_timeout, &mut errors);
    if let Some(p) = report {
        std::fs::write(p, errors.json()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    r
}

/// The ports every mode uses.
struct Ports {
    control: ControlReader,
    /// the scene (every robot's frame in one message: the agents compute their neighbours'
    /// errors from it, and the safety filter avoids every robot in it) and each robot's frame
    out: FramePublisher,
    bells: Doorbells,
    run: u64,
    /// the plan's number of samples
    samples: u64,
}

impl Ports {
    /// Whether the system asked us to stop (or the node was told to end).
    fn stopped(&self) -> Result<bool, Error> {
        if termination_requested() {
            return Ok(true);
        }
        while let Some(c) = self.control.next()? {
            if c == Ok(Control::Stop) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Hands the last frame again to agents that subscribed after it went out (a restarted
    /// agent the plant waits for): a publisher gives its history to a new subscriber when it
    /// looks at its connections.
    fn offer_again(&self) {
        self.out.offer_again(None);
    }

    /// The scene first (an agent that has its frame finds the scene of its sample there),
    /// then each robot's frame, then one ring. A send that fails is not retried: the
    /// agents take the next frame.
    fn publish(&self, poses: &[PoseV1]) {
        let _ = self.out.publish(poses);
    }
}

fn run_loop(
    domain: &Domain,
    source: Source,
    plan_timeout: Duration,
    errors: &mut Errors,
) -> Result<(), Error> {
    // One camera per domain (atomic, held for the process's life).
    let _claim =
        claim(domain, role::CAMERA).map_err(|e| Refused(format!("{e}: one camera per domain")))?;
    let node = domain.node("vision")?;
    let Some(pw) = wait_for_plan(&node, plan_timeout)? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let (n, run) = (exp.n, pw.run);
    tracing::info!(run = %format!("{run:x}"), n, experiment = %exp.name, "vision: plan received");
    let in_step = !matches!(source, Source::Live(..));
    if in_step && !pw.poses.renders_truth() {
        return Err("the plan does not take the poses from a camera following the plant (run the supervisor with --poses vision-synthetic or vision-replay)".into());
    }
    if !in_step && !pw.poses.live_camera() {
        return Err("the plan does not take the poses from a live camera (run the supervisor with --realtime --poses camera)".into());
    }
    let svc = Services::new(&node, n);
    let bells = Doorbells::open(domain)?.0;
    let ports = Ports {
        control: ControlReader::open(&svc, run)?,
        out: FramePublisher::create(&svc, &bells, run)?,
        bells,
        run,
        samples: exp.samples as u64,
    };
    let mut measurer = measurer_for(&source, n, &exp)?;
    match source {
        Source::Live(cap, _) => {
            if !robots_side_up(&svc, &ports, run)? {
                return Ok(());
            }
            free_run(&ports, cap, &mut measurer, exp.rate_hz, errors)
        }
        source => {
            errors.against_truth = true;
            in_step_with_plant(&svc, &ports, source, &mut measurer, errors, n)
        }
    }
}

/// The measurer of the source's frames: its dictionary, floor map and markers' mounts (the
/// synthetic camera's own; a calibration's for replay and live, for robots 1 to n).
fn measurer_for(
    source: &Source,
    n: usize,
    exp: &formation::experiment::Experiment,
) -> Result<Measurer, Error> {
    Ok(match source {
        Source::Synthetic { camera, .. } => Measurer::new(
            "DICT_4X4_50",
            camera.floor_map(),
            (0..n).map(|i| (i, mount(i + 1))).collect(),
            exp,
        )?,
        Source::Replay(_, cal) | Source::Live(_, cal) => Measurer::new(
            &cal.dictionary,
            cal.floor_map(),
            cal.mounts()
                .into_iter()
                .filter(|(r, _)| (1..=n).contains(r))
                .map(|(r, m)| (r - 1, m))
                .collect(),
            exp,
        )?,
    })
}

/// Waits (up to 30 s) until the robots' side is up; false if the system was stopped first.
fn robots_side_up(svc: &Services, ports: &Ports, run: u64) -> Result<bool, Error> {
    // Start when the robots' side is up (agents subscribed): a file's first frames
    // would go to nobody otherwise. A camera would lose them as well.
    let status = svc
        .status()?
        .subscriber_builder()
        .create()
        .or_wire("status")?;
    let t0 = Instant::now();
    loop {
        if ports.stopped()? {
            return Ok(false);
        }
        while let Some(s) = status.receive().or_wire("status")? {
            if s.validate(run).is_ok() && s.kind == status_kind::PLANT {
                return Ok(true);
            }
        }
        if t0.elapsed() > Duration::from_secs(30) {
            return Err("the robots' side (plant-sim) did not come up in 30 s".into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Free running: every frame of the source is the next sample.
fn free_run(
    ports: &Ports,
    mut cap: Capture,
    measurer: &mut Measurer,
    rate_hz: f64,
    errors: &mut Errors,
) -> Result<(), Error> {
    let start = Instant::now();
    while !ports.stopped()? {
        let Some(f) = cap.next_frame()? else {
            eprintln!("vision: {}: end of the file after its frames", cap.name());
            return Ok(());
        };
        // A camera stamps its frames; a file's frame k is at k over its rate (the plan's,
        // if the file states none: an image sequence).
        let t =
            f.t.unwrap_or_else(|| f.index as f64 / cap.fps().unwrap_or(rate_hz));
        let poses = measurer.measure(&f.image, f.index, t, ports.run)?;
        for p in &poses {
            match p.seen {
                1 => errors.found += 1,
                _ => errors.missed += 1,
            }
        }
        ports.publish(&poses);
        // The robots' side (plant-sim as the bridge) records what was measured.
        ports.bells.ring(Who::Plant);
        if !cap.is_live() {
            // A file plays at the plan's rate, as the camera would have given it.
            let due = start + Duration::from_secs_f64((f.index + 1) as f64 / rate_hz);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
    }
    Ok(())
}

/// In step with the plant: per sample of ground truth, one frame measured and published.
fn in_step_with_plant(
    svc: &Services<'_>,
    ports: &Ports,
    source: Source,
    measurer: &mut Measurer,
    errors: &mut Errors,
    n: usize,
) -> Result<(), Error> {
    let run = ports.run;
    let truth = svc
        .truth()?
        .subscriber_builder()
        .create()
        .or_wire("truth")?;
    let mut wake = ports.bells.bell(Who::Vision);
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
    let mut frames = Frames::open(source, measurer, n)?;
    let mut truths = TruthFrame::new(n);
    let result = (|| -> Result<(), Error> {
        while !ports.stopped()? {
            while let Some(s) = truth.receive().or_wire("truth")? {
                truths.take(&s, run, ports.samples);
            }
            let Some((k, poses_true)) = truths.complete() else {
                if !truths.listening {
                    // Until the first truth arrives, repeat the hello (the plant may have
                    // subscribed after the first one).
                    let _ = status.send_copy(hello);
                }
                if !wake.wait(Duration::from_millis(50)) && truths.listening {
                    // 50 ms without a truth: the plant may be waiting for a restarted agent
                    // that missed its frame.
                    ports.offer_again();
                }
                continue;
            };
            let poses = frames.measure(measurer, k, &poses_true, run)?;
            errors.add(&poses, &poses_true);
            ports.publish(&poses);
        }
        Ok(())
    })();
    frames.finish(errors)?;
    result
}

/// One sample's ground truth as it arrives, robot by robot.
struct TruthFrame {
    frame: Vec<Option<TruthV1>>,
    seq: Option<u64>,
    /// a truth has arrived: the plant hears us
    listening: bool,
}

impl TruthFrame {
    fn new(n: usize) -> TruthFrame {
        TruthFrame {
            frame: vec![None; n],
            seq: None,
            listening: false,
        }
    }

    /// Takes one truth (a newer sample starts a new frame; an invalid truth is ignored).
    fn take(&mut self, t: &TruthV1, run: u64, samples: u64) {
        let n = self.frame.len();
        if t.validate(run, n, samples).is_err() {
            return;
        }
        if self.seq != Some(t.seq) {
            self.seq = Some(t.seq);
            self.frame.iter_mut().for_each(|f| *f = None);
        }
        self.frame[t.robot as usize - 1] = Some(*t);
        self.listening = true;
    }

    /// The sample and every robot's true pose, once all are in (the frame is then cleared).
    fn complete(&mut self) -> Option<(u64, Vec<Pose>)> {
        let k = self.seq?;
        if self.frame.iter().any(|f| f.is_none()) {
            return None;
        }
        let poses = self
            .frame
            .iter_mut()
            .map(|t| {
                let t = t.take().expect("complete frame");
                Pose {
                    x: t.x,
                    y: t.y,
                    theta: t.theta,
                }
            })
            .collect();
        self.seq = None;
        Some((k, poses))
    }
}

/// Where the frames of a sample come from in step with the plant.
enum Frames {
    /// rendered from the truth (and recorded, if asked)
    Synthetic {
        camera: FloorCamera,
        imperfections: Imperfections,
        recorder: Option<BackgroundRecorder>,
    },
    /// a recorded run's frame k for sample k; `next`: the frame the capture reads next
    Replay {
        cap: Capture,
        next: u64,
        warned_end: bool,
    },
}

impl Frames {
    fn open(source: Source, measurer: &Measurer, n: usize) -> Result<Frames, Error> {
        Ok(match source {
            Source::Synthetic {
                camera,
                imperfections,
                record,
            } => {
                let recorder = match record {
                    Some(path) => Some(start_recording(&camera, &path, 1.0 / measurer.dt, n)?),
                    None => None,
                };
                Frames::Synthetic {
                    camera,
                    imperfections,
                    recorder,
                }
            }
            Source::Replay(cap, _) => Frames::Replay {
                cap,
                next: 0,
                warned_end: false,
            },
            Source::Live(..) => unreachable!("free running"),
        })
    }

    /// The poses measured in sample k's frame (robots at `truths`, for the synthetic camera).
    fn measure(
        &mut self,
        measurer: &mut Measurer,
        k: u64,
        truths: &[Pose],
        run: u64,
    ) -> Result<Vec<PoseV1>, Error> {
        let t = k as f64 * measurer.dt;
        match self {
            Frames::Synthetic {
                camera,
                imperfections,
                recorder,
            } => {
                let robots: Vec<(Pose, MarkerMount)> = truths
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (*p, mount(i + 1)))
                    .collect();
                let dict = measurer.det.dictionary();
                let img = render(camera, dict, &robots, imperfections, k as i32)?;
                if let Some(r) = recorder.as_mut() {
                    r.write(&img)?;
                }
                measurer.measure(&img, k, t, run)
            }
            Frames::Replay {
                cap,
                next,
                warned_end,
            } => {
                // The recording's frame k is sample k (skip what came before this run's
                // first sample).
                let mut img = None;
                while *next <= k {
                    let Some(f) = cap.next_frame()? else { break };
                    *next = f.index + 1;
                    if f.index == k {
                        img = Some(f.image);
                    }
                }
                if let Some(img) = img {
                    return measurer.measure(&img, k, t, run);
                }
                if !*warned_end {
                    eprintln!(
                        "vision: {}: no frame for sample {k}: the robots are reported unseen",
                        cap.name()
                    );
                    *warned_end = true;
                }
                Ok(measurer.unseen(k, t, run))
            }
        }
    }

    /// Closes the recording, if any (every frame written), and says whether it kept up.
    fn finish(self, errors: &mut Errors) -> Result<(), Error> {
        let Frames::Synthetic {
            recorder: Some(r), ..
        } = self
        else {
            return Ok(());
        };
        if r.waited > 0 {
            eprintln!(
                "vision: warning: the recorder could not keep up: the camera waited for it at \
                 {} frames, {:.1} s in all (a lossless 720p frame takes longer to encode than \
                 a period here; the recording is complete)",
                r.waited, r.waited_s
            );
        }
        errors.recorder_waits = r.waited;
        r.finish()?;
        Ok(())
    }
}

/// Starts recording the synthetic camera's frames at `path`, with the exact calibration of
/// the camera that made them beside it (for the replay).
fn start_recording(
    camera: &FloorCamera,
    path: &str,
    fps: f64,
    n: usize,
) -> Result<BackgroundRecorder, Error> {
    let recorder = Recorder::create(path, camera.width, camera.height, fps)?;
    let cal = Calibration {
        width: camera.width,
        height: camera.height,
        dictionary: "DICT_4X4_50".into(),
        image_to_floor: camera.floor_map().image_to_floor,
        reprojection_error_m: 0.0,
        robot: (1..=n)
            .map(|r| {
                let m = mount(r);
                crate::calib::RobotMarker {
                    robot: r,
                    marker: m.id,
                    side_m: m.side_m,
                    offset: [m.offset.0, m.offset.1],
                }
            })
            .collect(),
        lens: camera.lens().cloned(),
    };
    cal.save(&calibration_beside(path))?;
    Ok(BackgroundRecorder::start(recorder))
}

/// Robot i's pose message of sample `k`, captured at `t`, before anything is seen.
fn unseen_pose(i: usize, k: u64, t: f64, run: u64) -> PoseV1 {
    let mut p = zero_pose();
    p.robot = (i + 1) as u32;
    p.run = run;
    p.seq = k;
    p.capture_seq = k;
    p.t = t;
    p
}

/// The displacement from `a` to `b` along the heading `theta`.
fn along(a: &Pose, b: &Pose, theta: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    (b.x - a.x) * c + (b.y - a.y) * s
}
