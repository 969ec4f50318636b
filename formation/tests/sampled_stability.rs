//! The sampled-data stability analysis (`formation::sampled`) against brute force: the
//! closed-loop kernel (`simulate`), an independent implementation of the same loop, run on
//! motions where the kernel is exactly the linear recurrence: double integrators holding a
//! static formation, and DDRs driving a straight line with their errors along it.

use formation::experiment::{preset, ExperimentFile, InitialFile, PlantKind};
use formation::metrics::mean_error_series;
use formation::sampled::{delay_margin, laplacian_modes, loop_radius, SampledLoop};
use formation::sensing::{NoiseParams, VelocitySource};
use formation::sim::simulate;
use formation::topology::laplacian;
use nalgebra::Complex;

/// The experiment: 4 robots, `topology`, the lab's velocity filter, camera latency `cam` and
/// radio latency `radio`; each robot starts `off[i]` metres ahead of its slot along the
/// motion (x), at the reference's velocity.
fn experiment(plant: PlantKind, topology: &str, cam: usize, radio: usize) -> ExperimentFile {
    experiment_with(plant, topology, cam, radio, VelocitySource::Camera)
}

/// `experiment`, with the velocity measured by `velocity`.
fn experiment_with(
    plant: PlantKind,
    topology: &str,
    cam: usize,
    radio: usize,
    velocity: VelocitySource,
) -> ExperimentFile {
    let mut f = preset("set1").unwrap();
    f.plant = plant;
    f.set_topology(topology);
    f.duration_s = 60.0;
    f.noise = NoiseParams {
        latency_frames: cam,
        velocity,
        velocity_filter_s: 0.05,
        ..NoiseParams::OFF
    };
    f.robot.command_latency_frames = radio;
    f.robot.wheel_lag_s = 0.1;
    f.robot.max_wheel_speed = 1e4; // no wheel limit: the loop stays linear
    f.gains.delta = 2.0; // a faster consensus: a margin of a few frames
    f.trajectory.theta_rate = 0.0;
    f.trajectory.centre_radius = None;
    f.trajectory.centre_rate = None;
    let speed = if plant == PlantKind::Ddr { 0.1 } else { 0.0 };
    // a straight line at `speed` along x (a natural spline through collinear, evenly timed
    // points is that line), or a fixed point
    f.trajectory.waypoints = Some(
        (0..=4)
            .map(|k| vec![k as f64 * 20.0, k as f64 * 20.0 * speed, 0.0])
            .collect(),
    );
    // (a tenth of a micrometre: linear growth has 7 decades before a metre)
    let off = [4e-7, -2e-7, 1e-7, -3e-7];
    let e0 = {
        let mut g = f.clone();
        g.initial.clear();
        g.validate().unwrap()
    };
    let ddr = plant == PlantKind::Ddr;
    f.initial = (0..4)
        .map(|i| {
            let d = e0.reference.desired(i, 0.0);
            InitialFile {
                position: vec![d.pos[0] + off[i], d.pos[1]],
                velocity: (!ddr).then(|| vec![d.vel[0], d.vel[1]]),
                heading: ddr.then_some(0.0),
                speed: ddr.then_some(speed),
            }
        })
        .collect();
    f
}

/// The predicted spectral radius of the experiment's loop.
fn predicted(f: &ExperimentFile) -> f64 {
    let exp = f.validate().unwrap();
    let l = laplacian(&exp.schedule.segments[0].topology.adjacency(exp.n));
    let mus: Vec<Complex<f64>> = laplacian_modes(&l);
    loop_radius(&SampledLoop::of(&exp), &exp.gains, &mus)
}

/// The kernel's growth per sample, from the envelope (the largest mean error norm over a
/// second) 8 s apart, as late as possible: at the end of the run, or (a growing error)
/// before it passes 1 m, where the wheels' limits would make the loop nonlinear. Late, so
/// that the slowest-decaying or fastest-growing mode dominates the others.
fn measured(f: &ExperimentFile) -> f64 {
    let exp = f.validate().unwrap();
    let s = mean_error_series(&simulate(&exp));
    let end = s.iter().position(|&x| x > 1.0).unwrap_or(s.len());
    let env = |k: usize| s[k..k + 30].iter().fold(0.0f64, |a, &b| a.max(b));
    let k2 = end - 30;
    let k1 = k2.checked_sub(240).expect("8 s of linear growth");
    (env(k2) / env(k1)).powf(1.0 / (k2 - k1) as f64)
}

/// Truth: the kernel's own growth rate. For stable and unstable loops alike, the spectral
/// radius the analysis predicts is the factor by which the kernel's error shrinks or grows
/// per sample, to 2e-3 (the envelope's ripple over 300 samples).
#[test]
fn the_spectral_radius_is_the_kernels_growth_per_sample() {
    let mut seen_unstable = false;
    for plant in [PlantKind::DoubleIntegrator, PlantKind::Ddr] {
        for (topology, cam, radio) in [
            ("full", 1, 1),
            ("ring", 2, 0),
            ("tree", 0, 3),
            ("full", 6, 1),
            ("ring", 0, 0), // no latency at all: the histories hold only the position
        ] {
            let f = experiment(plant, topology, cam, radio);
            let (want, got) = (predicted(&f), measured(&f));
            assert!(
                (want - got).abs() < 2e-3,
                "{plant:?} {topology} camera {cam} radio {radio}: predicted {want}, kernel {got}"
            );
            seen_unstable |= want > 1.0;
        }
    }
    assert!(seen_unstable, "an unstable case is among them");
}

/// Truth: the kernel's own growth rate, as above, with the velocity read from the encoders
/// (of the sample the frame was captured in, so camera latency delays it too): with no
/// latency the encoders' reading is the one of this sample; with latency, the one `cam`
/// samples before.
#[test]
fn the_spectral_radius_is_the_kernels_growth_with_encoder_velocity() {
    for plant in [PlantKind::DoubleIntegrator, PlantKind::Ddr] {
        for (topology, cam, radio) in [("ring", 0, 0), ("full", 2, 1), ("tree", 4, 0)] {
            let f = experiment_with(plant, topology, cam, radio, VelocitySource::Encoder);
            let (want, got) = (predicted(&f), measured(&f));
            assert!(
                (want - got).abs() < 2e-3,
                "{plant:?} {topology} camera {cam} radio {radio}: predicted {want}, kernel {got}"
            );
        }
    }
}

/// Truth: the kernel at the margin. With the predicted delay margin L of camera latency the
/// kernel's error decays; with L + 1 it grows.
#[test]
fn the_delay_margin_separates_decay_from_growth() {
    for plant in [PlantKind::DoubleIntegrator, PlantKind::Ddr] {
        let f = experiment(plant, "full", 0, 1);
        let exp = f.validate().unwrap();
        let l = laplacian(&exp.schedule.segments[0].topology.adjacency(exp.n));
        let m = delay_margin(
            &SampledLoop::of(&exp),
            &exp.gains,
            &laplacian_modes(&l),
            200,
        )
        .expect("a finite margin")
        .expect("stable without camera latency");
        assert!(m >= 1, "{plant:?}: margin {m}");
        let at = |cam: usize| measured(&experiment(plant, "full", cam, 1));
        assert!(at(m) < 1.0, "{plant:?}: latency {m} decays");
        assert!(at(m + 1) > 1.0, "{plant:?}: latency {} grows", m + 1);
    }
}

/// Truth: the Laplacians' spectra by hand. The undirected ring of 4: 2 - 2 cos(2 pi k / 4) =
/// 0, 2, 4, 2, so three modes; the full graph of 4: 0 and 4 three times, two modes; the
/// directed cycle 1 -> 2 -> 3 -> 4 -> 1: 1 - e^(i pi k / 2) = 0, 1 - i, 2, 1 + i, four. (A
/// duplicate mode changes no radius, so only the modes themselves show the de-duplication.)
#[test]
fn the_modes_are_the_distinct_eigenvalues() {
    use formation::topology::Topology;
    let close = |got: &[Complex<f64>], want: &[(f64, f64)]| {
        got.len() == want.len()
            && got
                .iter()
                .zip(want)
                .all(|(g, w)| (g.re - w.0).abs() < 1e-9 && (g.im - w.1).abs() < 1e-9)
    };
    let ring = laplacian_modes(&laplacian(&Topology::Ring.adjacency(4)));
    assert!(
        close(&ring, &[(0.0, 0.0), (2.0, 0.0), (4.0, 0.0)]),
        "{ring:?}"
    );
    let full = laplacian_modes(&laplacian(&Topology::Full.adjacency(4)));
    assert!(close(&full, &[(0.0, 0.0), (4.0, 0.0)]), "{full:?}");
    let mut a = nalgebra::DMatrix::zeros(4, 4);
    for i in 0..4 {
        a[((i + 1) % 4, i)] = 1.0; // robot i + 1 hears robot i
    }
    let cycle = laplacian_modes(&laplacian(&a));
    let want = [(0.0, 0.0), (1.0, -1.0), (1.0, 1.0), (2.0, 0.0)];
    assert!(close(&cycle, &want), "{cycle:?}");
    // An undirected graph's consensus-free mode (the eigenvector 1, mu = 0) is 0 exactly,
    // not the eigensolver's rounding of it: that mode is the tracking loop alone.
    for t in Topology::NAMED.iter().filter(|t| **t != Topology::None) {
        for n in [4, 5, 7] {
            let modes = laplacian_modes(&laplacian(&t.adjacency(n)));
            assert_eq!(
                modes[0],
                Complex::new(0.0, 0.0),
                "{t:?}, n = {n}: {modes:?}"
            );
        }
    }
}

/// Truth: `laplacian_modes`' documented rule, "a symmetric L's eigenvalues below 1e-12 of the
/// scale are 0": strictly below. A 1x1 symmetric matrix's eigenvalue is its entry, exactly,
/// so an entry at the threshold (scale 1) stays and one just under it is snapped to 0.
#[test]
fn only_eigenvalues_strictly_below_the_threshold_are_snapped_to_zero() {
    let one = |x: f64| laplacian_modes(&nalgebra::DMatrix::from_element(1, 1, x));
    assert_eq!(one(1e-12), [Complex::new(1e-12, 0.0)]);
    assert_eq!(one(0.99e-12), [Complex::new(0.0, 0.0)]);
    // The scale is the largest entry: beside 1e6 (a diagonal matrix's eigenvalues are its
    // entries, exactly) the threshold is 1e-6, so 0.5e-6 is snapped and 2e-6 stays.
    let diag = |x: f64| {
        laplacian_modes(&nalgebra::DMatrix::from_diagonal(
            &nalgebra::DVector::from_vec(vec![1e6, x]),
        ))
    };
    assert_eq!(
        diag(0.5e-6),
        [Complex::new(0.0, 0.0), Complex::new(1e6, 0.0)]
    );
    assert_eq!(
        diag(2e-6),
        [Complex::new(2e-6, 0.0), Complex::new(1e6, 0.0)]
    );
}
