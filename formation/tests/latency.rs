//! The camera's latency against an independently written closed loop.

use formation::experiment::{preset, PlantKind};
use formation::plant::RobotParams;
use formation::sensing::{NoiseParams, VelocitySource};
use formation::sim::simulate;

/// A value per robot and axis.
type States = Vec<Vec<f64>>;

/// The law of eq. 2-4 written out: every robot's acceleration from positions `p` and
/// velocities `v` (of one frame) against the reference at time `t`.
fn hand_law(
    exp: &formation::experiment::Experiment,
    t: f64,
    p: &States,
    v: &States,
    nb: &[Vec<(usize, f64)>],
) -> States {
    let (n, dims, g) = (exp.n, exp.dims, exp.gains);
    let des: Vec<_> = (0..n).map(|i| exp.reference.desired(i, t)).collect();
    let e = |i: usize, d: usize| p[i][d] - des[i].pos[d];
    let de = |i: usize, d: usize| v[i][d] - des[i].vel[d];
    (0..n)
        .map(|i| {
            (0..dims)
                .map(|d| {
                    let cons: f64 = nb[i]
                        .iter()
                        .map(|&(j, w)| {
                            w * (g.gamma * (e(i, d) - e(j, d)) + g.delta * (de(i, d) - de(j, d)))
                        })
                        .sum();
                    des[i].acc[d] - g.beta * de(i, d) - g.alpha * e(i, d) - cons
                })
                .collect()
        })
        .collect()
}

/// Truth: the closed loop written out by hand for double integrators (the exact step
/// x += v dt + u dt^2 / 2, v += u dt) with the law of eq. 2-4 evaluated on the frame captured
/// L samples earlier: errors of the state at k - L against the reference at t_{k-L}, the
/// reference's acceleration at t_{k-L}, the neighbours' errors of the same frame; no command
/// before the first frame arrives (k < L: the initial command, u = 0, is held). `simulate`
/// must follow it sample by sample (to 1e-9 m); a latency one frame short leaves it by
/// 0.3 mm, the reference taken at t_k instead of the capture time by 9 mm (both measured
/// with those mutants of this loop).
#[test]
#[allow(clippy::needless_range_loop)] // i (robot) and d (axis) index several tables at once
fn simulate_acts_on_the_frame_captured_latency_samples_before() {
    let latency = 3;
    let mut f = preset("set1").unwrap();
    f.plant = PlantKind::DoubleIntegrator;
    f.initial.clear(); // the default start: off the slots, at the desired velocity
    f.set_topology("ring");
    f.duration_s = 20.0;
    f.noise = NoiseParams {
        latency_frames: latency,
        ..NoiseParams::OFF
    };
    f.robot = RobotParams::default();
    let exp = f.validate().unwrap();
    let rec = simulate(&exp);
    let (n, dims, rate) = (exp.n, exp.dims, exp.rate_hz);
    let dt = 1.0 / rate;
    let nb = exp.schedule.segments[0].topology.neighbours(n);
    let mut p: States = (0..n)
        .map(|i| exp.initial[i].position[..dims].to_vec())
        .collect();
    let mut v: States = (0..n)
        .map(|i| exp.initial[i].velocity[..dims].to_vec())
        .collect();
    let mut u = vec![vec![0.0; dims]; n];
    // every frame captured: (positions, velocities) of every robot
    let mut frames: Vec<(States, States)> = Vec::new();
    let mut worst = 0.0f64;
    for k in 0..rec.len() {
        for i in 0..n {
            for d in 0..dims {
                worst = worst.max((rec.at(k)[i].pos[d] - p[i][d]).abs());
            }
        }
        frames.push((p.clone(), v.clone()));
        if k >= latency {
            let kc = k - latency;
            let t = kc as f64 / rate;
            let (pc, vc) = &frames[kc];
            u = hand_law(&exp, t, pc, vc, &nb);
        }
        for i in 0..n {
            for d in 0..dims {
                p[i][d] += v[i][d] * dt + 0.5 * u[i][d] * dt * dt;
                v[i][d] += u[i][d] * dt;
            }
        }
    }
    assert!(
        worst < 1e-9,
        "simulate left the hand-written loop by {worst} m"
    );
    // and the latency mattered: the same loop with the frame of sample k is another path
    let mut f0 = f.clone();
    f0.noise = NoiseParams::OFF;
    let rec0 = simulate(&f0.validate().unwrap());
    let apart = (0..rec.len())
        .map(|k| (rec.at(k)[0].pos[0] - rec0.at(k)[0].pos[0]).abs())
        .fold(0.0, f64::max);
    assert!(
        apart > 1e-4,
        "latency {latency} changed robot 1's path by only {apart} m"
    );
}

/// Truth: the same hand-written double-integrator loop with the lab's sensing and radio:
/// the camera's velocity is the difference of its last two frames' positions over dt, through
/// the first-order filter v <- v + (1 - exp(-dt / tau)) (raw - v) (the first frame reports the
/// initial velocity), frames arrive `cam` samples late, and a command acts `radio` samples
/// after it was computed (the initial command, u = 0, until the first arrives). `simulate`
/// must follow it to 1e-9 m; without the filter, or with the radio's latency folded into
/// nothing, it leaves it (checked below).
#[test]
#[allow(clippy::needless_range_loop)]
fn camera_velocity_and_command_latency_follow_a_hand_written_loop() {
    let (cam, radio, tau) = (1usize, 2usize, 0.1);
    let mut f = preset("set1").unwrap();
    f.plant = PlantKind::DoubleIntegrator;
    f.initial.clear();
    f.set_topology("ring");
    f.duration_s = 20.0;
    f.noise = NoiseParams {
        latency_frames: cam,
        velocity: VelocitySource::Camera,
        velocity_filter_s: tau,
        ..NoiseParams::OFF
    };
    f.robot = RobotParams {
        command_latency_frames: radio,
        ..RobotParams::default()
    };
    let exp = f.validate().unwrap();
    let rec = simulate(&exp);
    let (n, dims, rate) = (exp.n, exp.dims, exp.rate_hz);
    let dt = 1.0 / rate;
    let a = 1.0 - (-dt / tau).exp();
    let nb = exp.schedule.segments[0].topology.neighbours(n);
    let mut p: States = (0..n)
        .map(|i| exp.initial[i].position[..dims].to_vec())
        .collect();
    let mut v: States = (0..n)
        .map(|i| exp.initial[i].velocity[..dims].to_vec())
        .collect();
    let mut vcam = v.clone();
    let mut in_force = vec![vec![0.0; dims]; n];
    let mut sent: Vec<States> = Vec::new(); // the commands computed at each sample
    let mut frames: Vec<States> = Vec::new();
    let mut worst = 0.0f64;
    for k in 0..rec.len() {
        for i in 0..n {
            for d in 0..dims {
                worst = worst.max((rec.at(k)[i].pos[d] - p[i][d]).abs());
            }
        }
        frames.push(p.clone());
        let mut u = vec![vec![0.0; dims]; n];
        if k >= cam {
            let kc = k - cam;
            if kc > 0 {
                for i in 0..n {
                    for d in 0..dims {
                        let raw = (frames[kc][i][d] - frames[kc - 1][i][d]) / dt;
                        vcam[i][d] += a * (raw - vcam[i][d]);
                    }
                }
            }
            let t = kc as f64 / rate;
            let pc = &frames[kc];
            u = hand_law(&exp, t, pc, &vcam, &nb);
        }
        sent.push(u);
        if k >= cam + radio {
            in_force = sent[k - radio].clone();
        }
        for i in 0..n {
            for d in 0..dims {
                p[i][d] += v[i][d] * dt + 0.5 * in_force[i][d] * dt * dt;
                v[i][d] += in_force[i][d] * dt;
            }
        }
    }
    assert!(
        worst < 1e-9,
        "simulate left the hand-written loop by {worst} m"
    );
    // each of the three mattered
    let apart = |change: &dyn Fn(&mut formation::experiment::ExperimentFile)| {
        let mut g = f.clone();
        change(&mut g);
        let other = simulate(&g.validate().unwrap());
        (0..rec.len())
            .map(|k| (rec.at(k)[0].pos[0] - other.at(k)[0].pos[0]).abs())
            .fold(0.0, f64::max)
    };
    assert!(apart(&|g| g.noise.velocity_filter_s = 0.0) > 1e-4);
    assert!(apart(&|g| g.noise.velocity = VelocitySource::Encoder) > 1e-4);
    assert!(apart(&|g| g.robot.command_latency_frames = 1) > 1e-4);
}

/// Truth: the pipe's definition: what robot i's agent sent at k comes out at k + d, unless
/// the robot was stopped (cleared) in between; other robots' commands are untouched.
#[test]
fn a_cleared_pipe_delivers_nothing_of_what_was_on_its_way() {
    let mut p = formation::sim::CommandPipe::new(2, 2);
    assert_eq!(p.pass(0, 0, Some(10)), None);
    assert_eq!(p.pass(0, 1, Some(20)), None);
    assert_eq!(p.pass(1, 0, Some(11)), None);
    p.clear(0);
    assert_eq!(p.pass(2, 0, Some(12)), None, "10 was dropped");
    assert_eq!(
        p.pass(2, 1, None),
        Some(20),
        "robot 2's command is untouched"
    );
    assert_eq!(p.pass(3, 0, None), None, "11 was dropped");
    assert_eq!(p.pass(4, 0, None), Some(12));
}

/// Truth: the pipe's definition again, written out by hand per sample: with a latency of d,
/// what was sent at k arrives at k + d, and a sample in which nothing arrives keeps the
/// command in force; and `CommandPipe::pass`, the plant's, on the same sequence. The
/// kernel's `SentRing` must give both for d = 0..3 on a sequence with gaps, and hand its
/// agent the last command it sent (or its first) as the one to integrate from.
#[test]
fn the_kernels_ring_delivers_as_the_pipe_does() {
    // sent by robot 1 (of 2) at samples 0..9 (None: no frame, nothing sent)
    let sent = [
        Some(1),
        None,
        Some(3),
        Some(4),
        None,
        None,
        Some(7),
        Some(8),
        None,
    ];
    for d in 0..4usize {
        let mut ring = formation::sim::SentRing::new(2, d, |i| 100 + i as i32);
        let mut pipe = formation::sim::CommandPipe::new(2, d);
        let (mut held, mut last) = (0, 101);
        for (k, s) in sent.iter().enumerate() {
            let (before, this, sends) = ring.last_and_this(k);
            assert_eq!(before[1], last, "d = {d}, k = {k}: the last one sent");
            (this[0], sends[0]) = (-1, false);
            this[1] = s.unwrap_or(before[1]);
            sends[1] = s.is_some();
            last = this[1];
            if let Some(&c) = ring.arrived(k, 1) {
                held = c;
            }
            // by hand: the latest command sent at or before k - d, else the initial 0
            let by_hand = (0..=k)
                .rev()
                .filter(|&j| j + d <= k)
                .find_map(|j| sent[j])
                .unwrap_or(0);
            assert_eq!(held, by_hand, "d = {d}, k = {k}");
            assert_eq!(
                ring.arrived(k, 1).copied(),
                pipe.pass(k, 1, *s),
                "d = {d}, k = {k}"
            );
            assert_eq!(ring.arrived(k, 0), None, "robot 0 sent nothing");
        }
    }
}
