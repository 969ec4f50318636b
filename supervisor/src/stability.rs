//! `supervisor stability`: per topology segment, the continuous-time error matrix E (eq. 11)
//! and the sampled loop the lab runs (`formation::sampled`): spectral radius per Laplacian
//! mode and delay margin in frames. Exit status 1 when a segment's sampled loop is not stable.

use crate::load::ExperimentArgs;
use crate::Error;
use formation::experiment::Experiment;
use formation::sampled::{self, SampledLoop};
use formation::stability::{self, StabilityReport};
use formation::topology::{laplacian, Segment};
use nalgebra::Complex;
use serde_json::{json, Value};

/// The largest camera latency the delay margin is searched to (10 s at 30 Hz).
const MAX_MARGIN_FRAMES: usize = 300;

/// One segment's figures.
struct SegmentReport<'a> {
    segment: &'a Segment,
    continuous: StabilityReport,
    /// (mu, spectral radius of its mode)
    modes: Vec<(Complex<f64>, f64)>,
    radius: f64,
    /// Ok(Some(L)): stable up to L frames of camera latency; Ok(None): not even with none;
    /// Err(max): still stable at the search's end
    margin: Result<Option<usize>, usize>,
}

impl SegmentReport<'_> {
    fn stable(&self) -> bool {
        self.radius < 1.0
    }
}

fn analyse<'a>(e: &Experiment, s: &'a Segment) -> SegmentReport<'a> {
    let adjacency = s.topology.adjacency(e.n);
    let mus = sampled::laplacian_modes(&laplacian(&adjacency));
    let lp = SampledLoop::of(e);
    let modes: Vec<(Complex<f64>, f64)> = mus
        .iter()
        .map(|&mu| (mu, sampled::spectral_radius(&lp, &e.gains, mu)))
        .collect();
    SegmentReport {
        segment: s,
        continuous: stability::analyse(&e.gains, &adjacency, e.dims),
        radius: modes.iter().map(|m| m.1).fold(0.0, f64::max),
        modes,
        margin: sampled::delay_margin(&lp, &e.gains, &mus, MAX_MARGIN_FRAMES),
    }
}

pub fn command(args: &ExperimentArgs, json: bool) -> Result<(), Error> {
    let (_, e) = args.load()?;
    let segs: Vec<SegmentReport> = e.schedule.segments.iter().map(|s| analyse(&e, s)).collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&report_json(&e, &segs))?);
    } else {
        print_table(&e, &segs);
    }
    match segs.iter().filter(|s| !s.stable()).count() {
        0 => Ok(()),
        k => Err(format!("{k} of {} segments' sampled loop is not stable", segs.len()).into()),
    }
}

fn margin_json(m: &Result<Option<usize>, usize>) -> Value {
    match m {
        Ok(Some(l)) => json!(l),
        Ok(None) => Value::Null,
        Err(max) => json!(format!(">= {max}")),
    }
}

fn report_json(e: &Experiment, segs: &[SegmentReport]) -> Value {
    let pairs = |v: &[Complex<f64>]| v.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>();
    let lp = SampledLoop::of(e);
    json!({
        "experiment": e.name,
        "gains": e.gains,
        "agents": e.n,
        "dimensions": e.dims,
        "sampled_loop": {
            "dt_s": lp.dt,
            "camera_latency_frames": lp.latency,
            "velocity": lp.velocity,
            "velocity_filter_s": lp.velocity_filter_s,
            "command_latency_frames": lp.command_latency,
            "wheel_lag_s": lp.wheel_lag_s,
        },
        "stable": segs.iter().all(|s| s.stable()),
        "segments": segs.iter().map(|s| json!({
            "topology": s.segment.topology.name(),
            "start_s": s.segment.start_s,
            "eigenvalues": pairs(&s.continuous.eigenvalues),
            "laplacian_eigenvalues": pairs(&s.continuous.laplacian_eigenvalues),
            "max_real_part": s.continuous.max_real_part,
            "continuous_stable": s.continuous.stable,
            "gershgorin_discs_neg_laplacian": s.continuous.gershgorin,
            "modes": s.modes.iter().map(|(mu, r)| json!({"mu": [mu.re, mu.im], "spectral_radius": r})).collect::<Vec<_>>(),
            "spectral_radius": s.radius,
            "stable": s.stable(),
            "delay_margin_frames": margin_json(&s.margin),
        })).collect::<Vec<_>>(),
    })
}

fn print_table(e: &Experiment, segs: &[SegmentReport]) {
    let g = e.gains;
    let lp = SampledLoop::of(e);
    println!(
        "{}: n = {}, m = {}, alpha = {}, beta = {}, gamma = {}, delta = {}",
        e.name, e.n, e.dims, g.alpha, g.beta, g.gamma, g.delta
    );
    println!(
        "sampled loop: dt = {:.4} s, camera {} frame(s), velocity {:?} (filter {} s), radio {} frame(s), wheel lag {} s",
        lp.dt, lp.latency, lp.velocity, lp.velocity_filter_s, lp.command_latency, lp.wheel_lag_s
    );
    if e.safety.is_some() {
        // The filter is a switching nonlinearity: no linearisation holds across it.
        println!("(the safety filter is not in this analysis: it holds where it leaves the commands unchanged)");
    }
    let fmt = |v: &[Complex<f64>]| {
        v.iter()
            .map(|z| format!("{:.5}{:+.5}i", z.re, z.im))
            .collect::<Vec<_>>()
            .join("  ")
    };
    for s in segs {
        let c = &s.continuous;
        println!(
            "segment from {:.2} s, topology {}:",
            s.segment.start_s,
            s.segment.topology.name()
        );
        println!(
            "  continuous (eq. 11): max Re(lambda(E)) = {:.6} -> {}",
            c.max_real_part,
            if c.stable { "stable" } else { "NOT stable" }
        );
        println!("  eig(L): {}", fmt(&c.laplacian_eigenvalues));
        println!("  eig(E): {}", fmt(&c.eigenvalues));
        for (mu, r) in &s.modes {
            println!(
                "  sampled, mode mu = {:.5}{:+.5}i: spectral radius {r:.6}",
                mu.re, mu.im
            );
        }
        let margin = match s.margin {
            Ok(Some(l)) => format!("{l} frame(s) of camera latency"),
            Ok(None) => "none (unstable without camera latency)".into(),
            Err(max) => format!("at least {max} frames"),
        };
        println!(
            "  sampled: spectral radius {:.6} -> {}; delay margin {margin}",
            s.radius,
            if s.stable() { "stable" } else { "NOT stable" }
        );
    }
}
