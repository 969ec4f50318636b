//! The safety filter in the closed loop (the lab model: camera noise, latencies, wheel lag).
//!
//! Truths: the distance between two robot centres is computed here from the recorded true
//! positions, all pairs; "collides" means closer than the safety radius; the paper's
//! formations keep their neighbours 28.3 cm apart, beyond what the filter guards, so with it
//! on their steady state must be what it is without it.

use formation::experiment::{preset, ExperimentFile};
use formation::lane::{Lane, Lanes};
use formation::metrics::compute;
use formation::safety::{Outcome, SafetyParams};
use formation::sim::{simulate, simulate_plan, Batch, LaneGains, Plan, Record};

fn closest(rec: &Record) -> f64 {
    let mut best = f64::INFINITY;
    for k in 0..rec.len() {
        let at = rec.at(k);
        for i in 0..rec.n {
            for j in i + 1..rec.n {
                let (dx, dy) = (at[i].pos[0] - at[j].pos[0], at[i].pos[1] - at[j].pos[1]);
                best = best.min((dx * dx + dy * dy).sqrt());
            }
        }
    }
    best
}

fn with_seed(name: &str, seed: u64, safety: Option<SafetyParams>) -> ExperimentFile {
    let mut f = preset(name).unwrap();
    f.seed = seed;
    f.safety = safety;
    f
}

#[test]
fn the_swap_never_collides_with_the_filter_and_does_without_it() {
    let radius = SafetyParams::LAB.radius_m;
    for seed in 1..=20 {
        let on = with_seed("swap", seed, Some(SafetyParams::LAB))
            .validate()
            .unwrap();
        let rec = simulate(&on);
        let d = closest(&rec);
        assert!(
            d >= radius,
            "seed {seed}: centres {d} m apart with the filter"
        );
        let m = compute(&on, &rec);
        assert_eq!(
            m.min_distance_m,
            Some(d),
            "the metric is the all-pairs minimum"
        );
        assert!(m.safety_active_s.iter().all(|&s| s > 0.0), "{m:?}");
        // and the swap completes: every robot ends within 5 cm of its slot
        assert!(m.final_error_norm_m < 0.05, "seed {seed}: {m:?}");
        let off = with_seed("swap", seed, None).validate().unwrap();
        let d_off = closest(&simulate(&off));
        assert!(
            d_off < radius,
            "seed {seed}: {d_off} m apart without the filter"
        );
    }
}

#[test]
fn the_contracting_formation_keeps_its_robots_apart() {
    for seed in 1..=20 {
        let on = with_seed("contract", seed, Some(SafetyParams::LAB))
            .validate()
            .unwrap();
        let d = closest(&simulate(&on));
        assert!(d >= SafetyParams::LAB.radius_m, "seed {seed}: {d} m");
    }
    let off = with_seed("contract", 1, None).validate().unwrap();
    assert!(
        closest(&simulate(&off)) < 0.05,
        "the slots meet at the centre"
    );
}

/// Truth: the paper's steady state (the last 10 s of each segment) without the filter.
#[test]
fn the_papers_presets_reach_the_same_steady_state_with_the_filter() {
    for name in ["set1", "set2", "set3", "set3-full-ring"] {
        let off = with_seed(name, 1, None).validate().unwrap();
        let on = with_seed(name, 1, Some(SafetyParams::LAB))
            .validate()
            .unwrap();
        let (m_off, m_on) = (compute(&off, &simulate(&off)), compute(&on, &simulate(&on)));
        for (a, b) in m_off.segments.iter().zip(&m_on.segments) {
            let gap = (a.last10s_mean_error_norm_m - b.last10s_mean_error_norm_m).abs();
            assert!(gap < 1e-3, "{name} {}: {gap} m", a.topology);
        }
        assert!(m_on.safety_infeasible_samples.iter().all(|&c| c == 0));
    }
}

/// The sweep's kernel (8 lanes, a gain combination each) filters each lane as `simulate`
/// filters its one run: the mean error of every sample equal to the bit.
#[test]
fn lanes_filter_as_one_run_does() {
    let exp = with_seed("swap", 3, Some(SafetyParams::LAB))
        .validate()
        .unwrap();
    let plan = Plan::new(&exp);
    let gains: Vec<LaneGains<f64>> = (0..8)
        .map(|l| LaneGains {
            alpha: 0.1 + 0.05 * l as f64,
            beta: 0.8,
            gamma: 0.172,
            delta: 0.5 + 0.1 * l as f64,
        })
        .collect();
    let pick = |f: fn(&LaneGains<f64>) -> f64| Lanes::<8>(std::array::from_fn(|l| f(&gains[l])));
    let lanes = LaneGains {
        alpha: pick(|g| g.alpha),
        beta: pick(|g| g.beta),
        gamma: pick(|g| g.gamma),
        delta: pick(|g| g.delta),
    };
    let mut batch = Batch::new(&plan, lanes);
    let series: Vec<Lanes<8>> = (0..plan.samples)
        .map(|_| batch.step::<false>(&plan, &mut []).mean_err)
        .collect();
    for (l, g) in gains.iter().enumerate() {
        let rec = simulate_plan(&plan, g);
        let active = rec
            .samples
            .iter()
            .filter(|r| r.safety == Outcome::Active.code() as f64)
            .count();
        assert!(active > 0, "lane {l}: the filter acts");
        for (k, s) in series.iter().enumerate() {
            let mean: f64 = rec.at(k).iter().map(|r| r.err_norm).sum::<f64>() / rec.n as f64;
            assert_eq!(s.lane(l).to_bits(), mean.to_bits(), "lane {l} sample {k}");
        }
    }
}

/// Truth: the geometry of `an_infeasible_configuration_stops_the_wheels`, in the closed loop:
/// robot 1 starts with robots 2 and 3 0.12 m away on either side, inside the 0.15 m radius,
/// so no command keeps both barriers; its first sample is recorded as stopped (code 2, not 1
/// or 0: "filtered" and "stopped" are apart in samples.csv's `safety`) with its wheels at 0,
/// and the metrics count it.
#[test]
fn a_robot_squeezed_at_the_start_is_recorded_stopped() {
    let mut f = with_seed("set1", 1, Some(SafetyParams::LAB));
    let at = |x: f64, y: f64, heading: f64| formation::experiment::InitialFile {
        position: vec![x, y],
        velocity: None,
        heading: Some(heading),
        speed: Some(0.0),
    };
    f.initial = vec![
        at(0.0, 0.0, 0.0),
        at(-0.12, 0.0, 0.0),
        at(0.12, 0.0, std::f64::consts::PI),
        at(1.5, 1.5, 0.0),
    ];
    let exp = f.validate().unwrap();
    let rec = simulate(&exp);
    // the first sample whose records show a command (the lab model's latencies before it)
    let shows_a_command = |k: usize| rec.at(k).iter().any(|r| r.safety != 0.0 || r.wl != 0.0);
    let k0 = (0..rec.len()).find(|&k| shows_a_command(k)).unwrap();
    let first = rec.at(k0)[0];
    assert_eq!(first.safety, Outcome::Infeasible.code() as f64);
    assert_eq!((first.wl, first.wr), (0.0, 0.0));
    let m = compute(&exp, &rec);
    // the metrics count every sample robot 1's records show stopped, counted here by hand
    let stopped = (0..rec.len())
        .filter(|&k| rec.at(k)[0].safety == Outcome::Infeasible.code() as f64)
        .count() as u64;
    assert!(
        stopped >= 1 && m.safety_infeasible_samples[0] == stopped,
        "{m:?}"
    );
}
