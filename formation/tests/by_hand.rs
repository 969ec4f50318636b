//! Truths worked out by hand (or read from an independent peer) for rules that mutation
//! testing found no test of: each test names the mutant it kills.

use formation::experiment::{parse, preset, TopologyFile, START_OFFSETS};
use formation::metrics::{self, recovery};
use formation::sim::{simulate, Batch, LaneGains, Plan, Record, RobotSample};
use formation::topology::Topology;

/// Truth: the numpy peer of the gain search (`bench/peers/sweep_numpy.py`) starts its robots
/// at these offsets; `--start offsets` and `bench-sim` rely on both being the same. (A sign
/// deleted in the table survived every other test.)
#[test]
fn the_start_offsets_are_the_numpy_peers() {
    let peer = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../bench/peers/sweep_numpy.py"
    ))
    .unwrap();
    let line = peer
        .lines()
        .find(|l| l.starts_with("START_OFFSETS = np.array("))
        .expect("the peer's table");
    let nums: Vec<f64> = line
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter_map(|s| s.parse().ok())
        .collect();
    let ours: Vec<f64> = START_OFFSETS.iter().flatten().copied().collect();
    assert_eq!(nums, ours);
}

/// Truth: c(t) = centre + R (cos(w t + phi), sin(w t + phi)), by hand at t = 0 and t = 1 for
/// R = 0.5, w = 0.3, phi = 1.0 (a phase subtracted instead of added survived).
#[test]
fn the_centre_circle_starts_at_its_phase() {
    let mut f = preset("set1").unwrap();
    f.trajectory.centre_radius = Some(0.5);
    f.trajectory.centre_rate = Some(0.3);
    f.trajectory.centre_phase = Some(1.0);
    let exp = f.validate().unwrap();
    for t in [0.0f64, 1.0] {
        let (c, dc, _) = exp.reference.centre(t);
        let a = 0.3 * t + 1.0;
        assert!((c[0] - 0.5 * a.cos()).abs() < 1e-15, "x at {t}");
        assert!((c[1] - 0.5 * a.sin()).abs() < 1e-15, "y at {t}");
        assert!((dc[0] + 0.15 * a.sin()).abs() < 1e-15, "vx at {t}");
    }
}

/// Truth: the natural cubic spline through (0, 0), (1, 1), (2, 0) (y of the centre; x runs
/// linearly), solved by hand: m0 = m2 = 0 and (2h/3) m1 = (y2 - y1)/h - (y1 - y0)/h = -2, so
/// m1 = -3 and on [0, 1] S(t) = 1.5 t - 0.5 t^3, S' = 1.5 - 1.5 t^2, S'' = -3 t; by symmetry
/// S(2 - t) = S(t). Outside the waypoints the path goes on straight with the end's slope:
/// S(-0.5) = S(0) - 0.5 S'(0) = -0.75, S(2.5) = S(2) + 0.5 S'(2) = -0.75, no acceleration.
/// (The end slope's term with `+ 2 m_end` made `- 2 m_end` survived, and must: it is an
/// equivalent mutant, a natural spline's end moment m_end being 0.)
#[test]
fn a_waypoint_spline_is_the_hand_solved_natural_cubic() {
    let mut f = preset("set1").unwrap();
    f.trajectory.centre_radius = None;
    f.trajectory.centre_rate = None;
    f.trajectory.waypoints = Some(vec![
        vec![0.0, 0.0, 0.0],
        vec![1.0, 1.0, 1.0],
        vec![2.0, 2.0, 0.0],
    ]);
    let exp = f.validate().unwrap();
    for (t, y, vy, ay) in [
        (0.5, 0.6875, 1.125, -1.5),
        (1.0, 1.0, 0.0, -3.0),
        (1.5, 0.6875, -1.125, -1.5),
        (0.25, 0.375 - 0.5 / 64.0, 1.5 - 1.5 / 16.0, -0.75),
        (-0.5, -0.75, 1.5, 0.0),
        (2.5, -0.75, -1.5, 0.0),
    ] {
        let (c, dc, ddc) = exp.reference.centre(t);
        assert!((c[0] - t).abs() < 1e-12, "x({t})");
        assert!((dc[0] - 1.0).abs() < 1e-12, "x'({t})");
        assert!((c[1] - y).abs() < 1e-12, "y({t}) = {} vs {y}", c[1]);
        assert!((dc[1] - vy).abs() < 1e-12, "y'({t}) = {} vs {vy}", dc[1]);
        assert!((ddc[1] - ay).abs() < 1e-12, "y''({t}) = {} vs {ay}", ddc[1]);
    }
}

/// Truth: the file format: a later topology segment must start before the run ends (one at
/// or after the end is refused by key), and a file without `dimensions` is planar. (The
/// segment rule applied to the first segment only, and a default of 0 dimensions, survived.)
#[test]
fn segments_end_with_the_run_and_dimensions_default_to_two() {
    let mut f = preset("set1").unwrap();
    for start in [f.duration_s, f.duration_s + 1.0] {
        f.topology = vec![
            TopologyFile {
                start_s: 0.0,
                kind: "full".into(),
                adjacency: None,
            },
            TopologyFile {
                start_s: start,
                kind: "ring".into(),
                adjacency: None,
            },
        ];
        let e = f.validate().unwrap_err();
        assert_eq!(e.key, "topology[1].start_s", "{e:?}");
    }
    f.topology.truncate(1);
    let text = formation::experiment::to_toml(&f)
        .lines()
        .filter(|l| !l.starts_with("dimensions"))
        .collect::<Vec<_>>()
        .join("\n");
    assert_eq!(parse(&text).unwrap().validate().unwrap().dims, 2);
}

/// Truth: the neighbour lists of the ring of 4 by hand: robot 1 hears 2 and 4, robot 2 hears
/// 1 and 3, ... each with weight 1, in ascending order, and nobody hears itself or a robot
/// it has no link to. (Keeping the zero-weight entries survived: they change no sum.)
#[test]
fn neighbour_lists_hold_exactly_the_links() {
    let nb = Topology::Ring.neighbours(4);
    assert_eq!(
        nb,
        vec![
            vec![(1, 1.0), (3, 1.0)],
            vec![(0, 1.0), (2, 1.0)],
            vec![(1, 1.0), (3, 1.0)],
            vec![(0, 1.0), (2, 1.0)],
        ]
    );
    assert_eq!(Topology::None.neighbours(3), vec![vec![]; 3]);
}

/// Truth: the formation (shape) error by hand: the mean over samples of the root mean square
/// over robot pairs of ||e_i - e_j||. Two samples: errors (0, 0), (3, 4), (0, 0), (0, 0) then
/// all (1, 1): the pairs of the first sample 5, 0, 0, 5, 5, 0 (squares' mean 75/6 = 12.5), of
/// the second 0: (sqrt(12.5) + 0) / 2. Two robots: (5 + 0) / 2. One robot has no pairs: 0.
/// (The rule for n < 2 made n > 2 or n == 2 survived.)
#[test]
fn the_formation_error_by_hand() {
    for (n, want) in [(4usize, 12.5f64.sqrt() / 2.0), (2, 2.5), (1, 0.0)] {
        let mut f = preset("set1").unwrap();
        f.set_agents(n);
        f.initial.clear();
        f.duration_s = 2.0 / f.rate_hz;
        let exp = f.validate().unwrap();
        let mut samples = vec![RobotSample::zero(); 2 * n];
        if n > 1 {
            samples[1].err = [3.0, 4.0, 0.0, 0.0];
            samples[1].err_norm = 5.0;
        }
        for s in &mut samples[n..] {
            s.err = [1.0, 1.0, 0.0, 0.0];
            s.err_norm = 2f64.sqrt();
        }
        let rec = Record {
            n,
            dims: 2,
            rate_hz: exp.rate_hz,
            samples,
        };
        let m = metrics::compute(&exp, &rec);
        assert!(
            (m.formation_error_m - want).abs() < 1e-12,
            "n = {n}: {}",
            m.formation_error_m
        );
    }
}

/// Truth: the calm threshold is twice the mean over the 5 s before the perturbation, not
/// over anything earlier: at 10 Hz with the perturbation at 10-11 s and 4 mm over 5-10 s, the
/// threshold is 8 mm and an error of 8.1 mm after it never calms, though 0.1 m over 0-5 s
/// would have raised it (the window taken from start / 5 instead survived). A value of the
/// window itself does raise it: 0.1 m at 5.0 s makes it 11.8 mm, and 8.1 mm is calm at once.
#[test]
fn the_calm_threshold_looks_back_five_seconds() {
    let s: Vec<f64> = (0..300)
        .map(|k| match k {
            0..50 => 0.1,
            50..100 => 0.004,
            100..110 => 1.0,
            _ => 0.0081,
        })
        .collect();
    assert_eq!(recovery(&s, 10.0, 10.0, 11.0), (None, None));
    let mut inside = s.clone();
    inside[50] = 0.1;
    assert_eq!(recovery(&inside, 10.0, 10.0, 11.0), (Some(1.0), Some(11.0)));
}

/// Truth: the kernel's per-sample mean error norm (the summand of eq. 39) is the same number
/// whether the step records or not (the sweep's path and `simulate`'s), and equals the mean
/// of the recorded norms. (A sign flipped in the recording path's sum survived: `simulate`
/// recomputes its figures from the record.)
#[test]
fn the_step_reports_the_same_mean_with_and_without_recording() {
    let exp = preset("set3").unwrap().validate().unwrap();
    let plan = Plan::new(&exp);
    let g = LaneGains::of(&exp.gains);
    let (mut a, mut b) = (Batch::new(&plan, g), Batch::new(&plan, g));
    let mut out = vec![RobotSample::zero(); plan.n];
    for _ in 0..300 {
        let x = a.step::<true>(&plan, &mut out);
        let y = b.step::<false>(&plan, &mut []);
        assert_eq!(x.mean_err.to_bits(), y.mean_err.to_bits());
        let mean = out.iter().map(|r| r.err_norm).sum::<f64>() / plan.n as f64;
        assert_eq!(x.mean_err.to_bits(), mean.to_bits());
    }
    assert!(simulate(&exp).samples.len() == plan.n * plan.samples);
}

/// Truth: the definition itself, pair by pair: sqrt of the mean over the n(n - 1)/2 pairs of
/// ||e_i - e_j||^2, against `shape_error`'s O(n) form, on random errors for n = 2..12 in 1 to
/// 4 dimensions (one robot far off the others included).
#[test]
fn the_shape_error_is_the_pairs_root_mean_square() {
    use formation::metrics::shape_error;
    let mut seed = 7u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for n in 2..=12 {
        for dims in 1..=4 {
            let mut rs = vec![RobotSample::zero(); n];
            for r in &mut rs {
                for d in 0..dims {
                    r.err[d] = rnd();
                }
            }
            rs[n - 1].err[0] += 3.0;
            let (mut sq, mut pairs) = (0.0, 0.0);
            for i in 0..n {
                for j in i + 1..n {
                    let d2: f64 = (0..dims)
                        .map(|d| (rs[i].err[d] - rs[j].err[d]).powi(2))
                        .sum();
                    sq += d2;
                    pairs += 1.0;
                }
            }
            let want = (sq / pairs).sqrt();
            let got = shape_error(&rs, dims);
            assert!(
                (got - want).abs() < 1e-12 * want.max(1.0),
                "n {n} dims {dims}: {got} vs {want}"
            );
        }
    }
}

/// Truth: the memory a recording is refused by is the bytes a recorded run's samples take
/// (one `RobotSample` per robot and sample, counted from the run itself).
#[test]
fn a_recordings_estimate_is_its_samples_bytes() {
    for (name, n) in [("set1", 4), ("set2", 7)] {
        let mut f = preset(name).unwrap();
        f.set_agents(n);
        f.duration_s = 3.0;
        let exp = f.validate().unwrap();
        let rec = formation::sim::simulate(&exp);
        let held = rec.samples.len() * std::mem::size_of::<RobotSample<f64>>();
        assert_eq!(Record::bytes_for(&exp), held as u64, "{name}");
    }
}

/// Truth: the memory a plan is refused by is what a plan's per-sample tables hold, counted
/// from a plan itself: its references, camera noise and held flags (one each per robot and
/// sample), its centre motions and topology segments (one each per sample).
#[test]
fn a_plans_estimate_is_its_tables_bytes() {
    use std::mem::size_of_val;
    for (name, n) in [("set1", 4), ("set2", 7)] {
        let mut f = preset(name).unwrap();
        f.set_agents(n);
        f.duration_s = 3.0;
        let exp = f.validate().unwrap();
        let p = formation::sim::Plan::new(&exp);
        let held = size_of_val(&p.desired[..])
            + size_of_val(&p.noise[..])
            + size_of_val(&p.held[..])
            + size_of_val(&p.centre_motion[..])
            + size_of_val(&p.segment_of_sample[..]);
        assert_eq!(p.desired.len(), n * exp.samples, "{name}");
        assert_eq!(formation::sim::Plan::bytes_for(&exp), held as u64, "{name}");
    }
}

/// Truth: the unicycle's fast sinc (`small_turns`) is allowed exactly when the wheel limit
/// bounds the half-turn of a sample, R w_max dt / L, by pi/4 (`unicycle_exact`'s condition).
/// By hand for set1's robot, and for robots whose limit allows a half-turn of 0.5 and 1.0
/// rad a sample (at 30 Hz: w_max = 0.5 L / (R dt) and 1.0 L / (R dt)).
#[test]
fn small_turns_are_promised_only_when_the_wheel_limit_bounds_them() {
    let base = preset("set1").unwrap();
    let r = base.validate().unwrap().robot;
    let dt = 1.0 / 30.0;
    let half_turn = r.wheel_radius * r.max_wheel_speed * dt / r.axle_length;
    assert!(half_turn < std::f64::consts::FRAC_PI_4, "{half_turn}");
    assert!(Plan::new(&base.validate().unwrap()).small_turns);
    for (turn, small) in [(0.5, true), (1.0, false)] {
        let mut f = preset("set1").unwrap();
        f.robot.max_wheel_speed = turn * r.axle_length / (r.wheel_radius * dt);
        let exp = f.validate().unwrap();
        assert_eq!(exp.rate_hz, 30.0);
        assert_eq!(Plan::new(&exp).small_turns, small, "half-turn {turn} rad");
    }
}

/// Truth: a recording holds its samples: one of no sample is empty, a run's is not and has
/// one row of n robots per sample.
#[test]
fn a_record_is_empty_only_without_samples() {
    let mut f = preset("set1").unwrap();
    f.duration_s = 1.0;
    let exp = f.validate().unwrap();
    let rec = simulate(&exp);
    assert!(!rec.is_empty());
    assert_eq!(rec.len(), exp.samples);
    let none = Record {
        samples: Vec::new(),
        ..rec
    };
    assert!(none.is_empty());
    assert_eq!(none.len(), 0);
}

/// Truth: a differential-drive robot's recorded velocity is v (cos th, sin th) in closed
/// form, and its error's derivative that less the reference's velocity at the sample.
#[test]
fn a_ddr_records_its_velocity_from_its_speed_and_heading() {
    use formation::experiment::PlantKind;
    use formation::sim::{record_sample, PlantRobot};
    let exp = preset("set2").unwrap().validate().unwrap();
    assert_eq!(exp.plant, PlantKind::Ddr);
    let plan = Plan::new(&exp);
    let mut r = PlantRobot::<f64>::initial(&plan, 1);
    let (v, th) = (0.3, 1.1f64);
    r.v = v;
    r.th = th;
    let rec = record_sample(&plan, 5, 1, &r, true);
    let want = [v * th.cos(), v * th.sin()];
    let des = plan.desired(5, 1);
    for (d, w) in want.into_iter().enumerate() {
        // (the kernel's sin and cos are within 2 ulp of libm's)
        assert!((rec.vel[d] - w).abs() < 1e-15, "velocity {d}");
        assert!(
            (rec.derr[d] - (w - des.vel[d])).abs() < 1e-15,
            "error derivative {d}"
        );
    }
}

/// Truth, by hand: a scripted event at time t lands on the first sample k with k / rate >= t,
/// and a time written as k / rate (rounded as a decimal is) lands on k itself.
#[test]
fn a_scripted_time_lands_on_the_first_sample_at_or_after_it() {
    use formation::sim::{first_sample_at, sample_time};
    assert_eq!(first_sample_at(1.5, 30.0), 45);
    assert_eq!(first_sample_at(1.51, 30.0), 46);
    assert_eq!(first_sample_at(0.1, 30.0), 3);
    assert_eq!(first_sample_at(0.0, 30.0), 0);
    assert_eq!(first_sample_at(-2.0, 30.0), 0);
    for k in 0..2000 {
        let t = sample_time(k, 30.0);
        assert_eq!(first_sample_at(t, 30.0), k as u64, "t = {t}");
        assert!(sample_time(first_sample_at(t, 30.0) as usize, 30.0) >= t);
    }
}
