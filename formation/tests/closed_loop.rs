//! The simulator against independent truth.

use formation::experiment::{
    preset, ControllerKind, ExperimentFile, InitialFile, PlantKind, TopologyFile,
};
use formation::metrics;
use formation::plant::RobotParams;
use formation::sensing::NoiseParams;
use formation::sim::simulate;
use formation::stability::{error_matrix, Gains};
use formation::topology::laplacian;
use nalgebra::{DMatrix, DVector};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// A double-integrator experiment with random gains, n, m, a random directed weighted graph
/// and random initial errors.
fn random_double_integrator(seed: u64, rate_hz: f64) -> (ExperimentFile, Gains, DMatrix<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 3 + (rng.next_u64() % 4) as usize; // 3..6
    let m = 2 + (rng.next_u64() % 2) as usize; // 2..3
    let g = Gains {
        alpha: uniform(&mut rng, 0.2, 1.5),
        beta: uniform(&mut rng, 0.3, 1.5),
        gamma: uniform(&mut rng, 0.0, 1.0),
        delta: uniform(&mut rng, 0.0, 1.0),
    };
    // Directed, weighted: each ordered pair linked with probability 1/2.
    let mut adj = vec![vec![0.0; n]; n];
    for (i, row) in adj.iter_mut().enumerate() {
        for (j, a) in row.iter_mut().enumerate() {
            if i != j && rng.next_u64() % 2 == 0 {
                *a = uniform(&mut rng, 0.2, 2.0);
            }
        }
    }
    let mut f = preset("set2").unwrap();
    f.plant = PlantKind::DoubleIntegrator;
    f.controller = ControllerKind::Proposed;
    f.dimensions = m;
    f.agents = n;
    f.gains = g;
    f.rate_hz = rate_hz;
    f.duration_s = 6.0;
    f.noise = NoiseParams::OFF;
    f.robot = RobotParams::default(); // no command latency: the law of eq. 11
    f.trajectory.centre = Some(vec![0.0; m]);
    f.topology = vec![TopologyFile {
        start_s: 0.0,
        kind: "custom".into(),
        adjacency: Some(adj.clone()),
    }];
    let exp0 = {
        let mut f0 = f.clone();
        f0.initial.clear();
        f0.validate().unwrap()
    };
    f.initial = (0..n)
        .map(|i| {
            let d = exp0.reference.desired(i, 0.0);
            InitialFile {
                position: (0..m)
                    .map(|k| d.pos[k] + uniform(&mut rng, -0.1, 0.1))
                    .collect(),
                velocity: Some(
                    (0..m)
                        .map(|k| d.vel[k] + uniform(&mut rng, -0.05, 0.05))
                        .collect(),
                ),
                heading: None,
                speed: None,
            }
        })
        .collect();
    let a = DMatrix::from_fn(n, n, |i, j| adj[i][j]);
    (f, g, a)
}

/// Largest deviation over the run between the simulated errors and expm(E t) [e0; de0].
fn deviation_from_expm(seed: u64, rate_hz: f64) -> (f64, f64) {
    let (f, g, a) = random_double_integrator(seed, rate_hz);
    let exp = f.validate().unwrap();
    let (n, m) = (exp.n, exp.dims);
    let e = error_matrix(&g, &laplacian(&a), m);
    let rec = simulate(&exp);
    let state = |k: usize| {
        let at = rec.at(k);
        let mut x = DVector::zeros(2 * n * m);
        for i in 0..n {
            for d in 0..m {
                x[i * m + d] = at[i].err[d];
                x[n * m + i * m + d] = at[i].derr[d];
            }
        }
        x
    };
    let x0 = state(0);
    let mut worst: f64 = 0.0;
    for k in (0..rec.len()).step_by(97) {
        let truth = (&e * rec.time(k)).exp() * &x0;
        worst = worst.max((state(k) - truth).amax());
    }
    (worst, x0.amax())
}

/// Truth: with no disturbance the error of the double-integrator closed loop obeys
/// [e; de]' = E [e; de] (eq. 11), so [e(t); de(t)] = expm(E t) [e(0); de(0)].
///
/// The simulator holds each command over a sample (zero-order hold, as a robot does), which
/// departs from the continuous law by O(dt): the tolerance is therefore stated at 2 kHz as
/// 1% of the initial error, and the deviation must halve when dt halves (first order), which
/// a wrong law, sign or Laplacian would not do.
#[test]
fn double_integrator_errors_follow_expm_of_e() {
    for seed in 1..=4 {
        let (d1, x0) = deviation_from_expm(seed, 1000.0);
        let (d2, _) = deviation_from_expm(seed, 2000.0);
        assert!(
            d2 < 0.01 * x0,
            "seed {seed}: deviation {d2:e} vs initial error {x0:e}"
        );
        let order = d1 / d2;
        assert!(
            (1.7..2.3).contains(&order),
            "seed {seed}: halving dt divided the deviation by {order}"
        );
    }
}

/// A preset with a perfect camera and ideal robots (no lag, no latency), started a few cm off
/// the slots: the mathematics alone.
fn run(name: &str, f: impl FnOnce(&mut ExperimentFile)) -> metrics::Metrics {
    let mut file = preset(name).unwrap();
    file.noise = NoiseParams::OFF;
    file.robot = RobotParams::default();
    file.start_at_slots(true).unwrap();
    f(&mut file);
    let exp = file.validate().unwrap();
    metrics::compute(&exp, &simulate(&exp))
}

/// Truth: the error dynamics are exponentially stable for these gains (every eigenvalue of E
/// in the left half plane), so a noise-free run decays from its initial offsets (several cm)
/// to the residual of sampled control, which is first order in dt: under 1 mm at 30 Hz on
/// the fast set2 formation, and ten times less at ten times the rate.
#[test]
fn noise_free_set1_and_set2_converge() {
    for name in ["set1", "set2"] {
        for topo in ["full", "ring", "tree"] {
            let m = run(name, |f| f.set_topology(topo));
            assert!(
                m.final_error_norm_m < 1e-3,
                "{name} {topo}: final {}",
                m.final_error_norm_m
            );
            assert!(
                m.segments[0].last10s_mean_error_norm_m < 1e-3,
                "{name} {topo}"
            );
            assert!(m.saturation_any_s < 0.5, "{name} {topo}");
        }
    }
    let at30 = run("set2", |_| {}).segments[0].last10s_mean_error_norm_m;
    let at300 = run("set2", |f| f.rate_hz = 300.0).segments[0].last10s_mean_error_norm_m;
    let ratio = at30 / at300;
    assert!(
        (7.0..13.0).contains(&ratio),
        "residual ratio 30 Hz / 300 Hz = {ratio}"
    );
}

/// The paper: Ren's controller (43) on set1 has a mean error norm of 48.35 mm against the
/// proposed controller's 1.57 mm, because it ignores the velocity of the formation offsets.
/// Its steady error follows from the offsets' rotation rate and does not decay.
#[test]
fn ren_controller_fails_on_the_rotating_formation() {
    let ren = run("set4", |_| {});
    let proposed = run("set4", |f| f.controller = ControllerKind::Proposed);
    assert!(
        ren.mean_error_norm_m > 10.0 * proposed.mean_error_norm_m,
        "{ren:?} vs {proposed:?}"
    );
    assert!(
        ren.final_error_norm_m > 0.01,
        "Ren's error should persist: {}",
        ren.final_error_norm_m
    );
}

/// Both controllers recover from robot 1 being held still (eq. 42), and the recovery times
/// are measured from the perturbation's start.
#[test]
fn tracking_and_proposed_both_recover_from_the_perturbation() {
    let tracking = run("set5-perturbation", |_| {});
    let proposed = run("set5-perturbation", |f| {
        f.controller = ControllerKind::Proposed;
        f.set_topology("tree");
    });
    for m in [&tracking, &proposed] {
        let r = m.recovery_time_s.expect("recovers within the run");
        assert!(r > 1.0 && r < 30.0, "{r}");
        assert!((m.recovered_at_s.unwrap() - 29.5 - r).abs() < 1e-9);
    }
}

/// Truth: the held robot does not move while held (eq. 42: its velocity is 0).
#[test]
fn perturbed_robot_is_held_still() {
    let mut f = preset("set5-perturbation").unwrap();
    f.noise = NoiseParams::OFF;
    let exp = f.validate().unwrap();
    let rec = simulate(&exp);
    let k0 = (29.5f64 * 30.0).ceil() as usize + 1; // first sample after the hold began
    let k1 = (30.5f64 * 30.0).floor() as usize; // last held sample
    let p0 = rec.at(k0)[0].pos;
    for k in k0..=k1 {
        assert_eq!(rec.at(k)[0].pos, p0);
        if k > k0 {
            assert_eq!(rec.at(k)[0].v, 0.0); // speed over the interval before sample k
        }
    }
    assert_ne!(rec.at(k1 + 2)[0].pos, p0);
}

/// Same seed, same numbers; another seed, other numbers.
#[test]
fn noisy_runs_are_reproducible() {
    let exp = preset("set3").unwrap().validate().unwrap();
    let a = simulate(&exp);
    let b = simulate(&exp);
    for (x, y) in a.samples.iter().zip(&b.samples) {
        assert_eq!(x.pos, y.pos);
        assert_eq!(x.u, y.u);
    }
    let mut f = preset("set3").unwrap();
    f.seed = 99;
    let c = simulate(&f.validate().unwrap());
    assert_ne!(a.samples.last().unwrap().pos, c.samples.last().unwrap().pos);
}
