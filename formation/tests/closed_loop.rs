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
    f(&mut file);
    file.start_at_slots(true).unwrap(); // after `f`: the start state depends on the plant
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

/// Ren's law (43) in steady state on a formation whose offsets rotate at omega, by hand.
///
/// Truth: write positions as complex numbers and every signal as a phasor X e^{i omega t}
/// (set1: the centre and the offsets delta_i = r e^{i(theta + phi_i)} turn at the same
/// omega = 0.1 rad/s). With a_i = s^2 q_i (s = i omega), e_i = q_i - c - delta_i and
/// k_i = g_r + sum_j a_ij, eq. 43 becomes, after the centre's terms cancel (Ren follows a
/// moving centre exactly), one complex linear equation per robot:
///
///   k_i s^2 E_i - sum_j a_ij s^2 E_j + sum_j a_ij (g0 + g1 s)(E_i - E_j) + g_r (g0 + g1 s) E_i
///     = -(k_i s^2 D_i - sum_j a_ij s^2 D_j + g1 s sum_j a_ij (D_i - D_j) + g_r g1 s D_i)
///
/// The forcing is the offsets' velocity and acceleration, which the law ignores: the error
/// never decays, its norm |E_i| is constant, and with no offset rotation (omega = 0 for the
/// offsets) the right-hand side vanishes and the error goes to 0.
fn ren_steady_error_norms(exp: &formation::experiment::Experiment, omega: f64) -> Vec<f64> {
    use nalgebra::Complex;
    let n = exp.n;
    let a = laplacian(&exp.schedule.segments[0].topology.adjacency(n));
    let (g0, g1, gr) = (exp.ren.gamma0, exp.ren.gamma1, exp.ren.reference_gain);
    let s = Complex::new(0.0, omega);
    let r = 0.2; // set1's radius; slots phi_i = 2 pi i / n
    let d: Vec<Complex<f64>> = (0..n)
        .map(|i| Complex::from_polar(r, std::f64::consts::TAU * i as f64 / n as f64))
        .collect();
    let w = |i: usize, j: usize| if i == j { 0.0 } else { -a[(i, j)] };
    let k = |i: usize| gr + a[(i, i)];
    let mut m = nalgebra::DMatrix::<Complex<f64>>::zeros(n, n);
    let mut b = nalgebra::DVector::<Complex<f64>>::zeros(n);
    for i in 0..n {
        m[(i, i)] += s * s * k(i) + (s * g1 + g0) * gr;
        b[i] -= s * s * k(i) * d[i] + s * g1 * gr * d[i];
        for j in (0..n).filter(|&j| w(i, j) != 0.0) {
            m[(i, j)] -= s * s * w(i, j) + (s * g1 + g0) * w(i, j);
            m[(i, i)] += (s * g1 + g0) * w(i, j);
            b[i] -= -(s * s * w(i, j) * d[j]) + s * g1 * w(i, j) * (d[i] - d[j]);
        }
    }
    let e = m.lu().solve(&b).expect("a regular system");
    e.iter().map(|z| z.norm()).collect()
}

/// The paper: Ren's controller (43) fails on the rotating formation (48.35 mm against the
/// proposed controller's 1.57 mm) because it ignores the velocity of the offsets. Truth: its
/// steady error is the phasor solution of [`ren_steady_error_norms`] (a broken Ren, with a
/// sign or a term wrong, has another one), it is far above the proposed controller's, and
/// Ren converges when the offsets do not turn.
///
/// The simulator is sampled (30 Hz, a_j of the previous sample), the truth continuous: they
/// differ by O(dt), 0.006 % measured; the bound is 0.1 %.
#[test]
fn ren_controller_fails_on_the_rotating_formation() {
    let di = |f: &mut ExperimentFile| f.plant = PlantKind::DoubleIntegrator;
    let ren = run("set4", di);
    let proposed = run("set4", |f| {
        di(f);
        f.controller = ControllerKind::Proposed
    });
    let exp = preset("set4").unwrap().validate().unwrap();
    let truth = ren_steady_error_norms(&exp, 0.1);
    let mean_truth = truth.iter().sum::<f64>() / truth.len() as f64;
    let got = ren.segments[0].last10s_mean_error_norm_m;
    assert!(
        (got / mean_truth - 1.0).abs() < 1e-3,
        "Ren's steady error {got} m, phasor solution {mean_truth} m ({truth:?})"
    );
    assert!(ren.mean_error_norm_m > 10.0 * proposed.mean_error_norm_m);
    // the offsets held still (theta' = 0): nothing forces the error, Ren converges
    let still = run("set4", |f| {
        di(f);
        f.trajectory.theta_rate = 0.0
    });
    assert!(
        still.segments[0].last10s_mean_error_norm_m < 1e-3,
        "{still:?}"
    );
}

/// An independent peer of the perturbation run (eq. 42): the continuous error equations of
/// the double integrator under eq. 2-4,
///   e_i'' = -beta e_i' - alpha e_i - sum_j a_ij (gamma (e_i - e_j) + delta (e_i' - e_j')),
/// integrated by RK4 at 1 ms from rest at the hold's start (29.5 s). While held (to 30.5 s),
/// robot 1 stands where its slot was at 29.5 s as the slot moves on: its errors are given,
/// e_1 = xi(29.5) - xi(t), e_1' = -xi'(t), with set1's slot xi(t) = 0.7 e^{i 0.1 t} +
/// 0.2 e^{i 0.1 t} (robot 1's phase is 0). Returns the recovery time by the metric's rule:
/// from the hold's end, the first instant after which the mean error norm stays under 1 mm
/// (the floor; a noise-free run is calm before) for 2 s, less the hold's start.
fn recovery_peer(g: &Gains, a: &DMatrix<f64>) -> f64 {
    use nalgebra::Complex;
    type C = Complex<f64>;
    let (t0, t1, h) = (29.5, 30.5, 1e-3);
    let slot = |t: f64| {
        let z = Complex::from_polar(0.7 + 0.2, 0.1 * t);
        (z, C::new(0.0, 0.1) * z)
    };
    let held = |t: f64| (slot(t0).0 - slot(t).0, -slot(t).1);
    let n = a.nrows();
    let deriv = |t: f64, x: &[(C, C)]| -> Vec<(C, C)> {
        let mut x = x.to_vec();
        if t < t1 {
            x[0] = held(t);
        }
        (0..n)
            .map(|i| {
                let mut acc = -x[i].1 * g.beta - x[i].0 * g.alpha;
                for j in 0..n {
                    acc -=
                        (((x[i].0 - x[j].0) * g.gamma) + (x[i].1 - x[j].1) * g.delta) * a[(i, j)];
                }
                (x[i].1, acc)
            })
            .collect()
    };
    let add = |x: &[(C, C)], k: &[(C, C)], f: f64| -> Vec<(C, C)> {
        x.iter()
            .zip(k)
            .map(|(a, b)| (a.0 + b.0 * f, a.1 + b.1 * f))
            .collect()
    };
    let mut x = vec![(C::new(0.0, 0.0), C::new(0.0, 0.0)); n];
    let steps = ((62.0 - t0) / h).round() as usize;
    let mut calm_from = None;
    for s in 0..steps {
        let t = t0 + s as f64 * h;
        let k1 = deriv(t, &x);
        let k2 = deriv(t + h / 2.0, &add(&x, &k1, h / 2.0));
        let k3 = deriv(t + h / 2.0, &add(&x, &k2, h / 2.0));
        let k4 = deriv(t + h, &add(&x, &k3, h));
        for i in 0..n {
            x[i].0 += (k1[i].0 + (k2[i].0 + k3[i].0) * 2.0 + k4[i].0) * (h / 6.0);
            x[i].1 += (k1[i].1 + (k2[i].1 + k3[i].1) * 2.0 + k4[i].1) * (h / 6.0);
        }
        let t = t + h;
        if t < t1 {
            x[0] = held(t);
            continue;
        }
        let mean = x.iter().map(|e| e.0.norm()).sum::<f64>() / n as f64;
        match (mean < 1e-3, calm_from) {
            (true, None) => calm_from = Some(t),
            (true, Some(c)) if t - c >= 2.0 => return c - t0,
            (false, _) => calm_from = None,
            _ => {}
        }
    }
    panic!("the peer does not recover by 62 s");
}

/// Both controllers recover from robot 1 being held still (eq. 42) when the peer above says
/// (14.65 s for tracking alone; 16.24 s for the proposed controller on the tree, whose
/// consensus spreads robot 1's error over its neighbours): the double integrator at 300 Hz
/// within 2 samples (the simulator holds over whole samples; 0.005 s measured), at the
/// preset's 30 Hz within 0.15 s (O(dt); 0.08 s measured).
#[test]
fn tracking_and_proposed_both_recover_from_the_perturbation() {
    fn setup(name: &str, f: &mut ExperimentFile) {
        if name == "proposed" {
            f.controller = ControllerKind::Proposed;
            f.set_topology("tree");
        }
    }
    for name in ["tracking", "proposed"] {
        let mut file = preset("set5-perturbation").unwrap();
        setup(name, &mut file);
        let e = file.validate().unwrap();
        let a = e.schedule.segments[0].topology.adjacency(e.n);
        let peer = recovery_peer(&e.gains, &a);
        for (rate, tol) in [(300.0, 2.0 / 300.0), (30.0, 0.15)] {
            let m = run("set5-perturbation", |f| {
                setup(name, f);
                f.plant = PlantKind::DoubleIntegrator;
                f.rate_hz = rate;
            });
            let r = m.recovery_time_s.expect("recovers within the run");
            assert!(
                (r - peer).abs() < tol,
                "{name} at {rate} Hz: recovers in {r} s, the peer in {peer} s"
            );
            assert!((m.recovered_at_s.unwrap() - 29.5 - r).abs() < 1e-9);
        }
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
