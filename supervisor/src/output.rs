//! What a run leaves behind: summary.json, samples.csv, trajectories.png, error.png.
//! Every file is written under a temporary name and renamed into place, so a reader never
//! sees half a file and a failed run leaves the previous outputs as they were.

use crate::files::write_atomic;
use crate::traces::Traces;
use formation::experiment::{Experiment, PlantKind};
use formation::metrics::Metrics;
use formation::reference::Desired;
use formation::sim::RobotSample;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::Path;

/// The summary object (summary.json): the experiment as run and its metrics, every field of
/// `Metrics` under its own name.
pub fn summary(exp: &Experiment, m: &Metrics) -> Value {
    let mut v = json!({
        "experiment": exp.name,
        "controller": exp.controller.name(),
        "plant": exp.plant.name(),
        "agents": exp.n,
        "dimensions": exp.dims,
        "duration_s": exp.duration_s,
        "rate_hz": exp.rate_hz,
        "samples": exp.samples,
        "seed": exp.seed,
        "gains": exp.gains,
        "noise": exp.noise,
        "robot": exp.robot,
        "safety": exp.safety,
        "perturbations": exp.perturbations.iter().map(|p| json!({
            "robot": p.robot + 1, "start_s": p.start_s, "end_s": p.end_s
        })).collect::<Vec<_>>(),
    });
    if let (Some(out), Value::Object(metrics)) = (
        v.as_object_mut(),
        serde_json::to_value(m).expect("metrics serialize as JSON"),
    ) {
        out.extend(metrics);
    }
    v
}

/// The header of samples.csv.
pub fn csv_header(exp: &Experiment) -> String {
    let axes = ["x", "y", "z", "w"];
    let mut h = String::from("t,robot");
    let cols = |h: &mut String, pre: &str, suf: &str| {
        for a in axes.iter().take(exp.dims) {
            let _ = write!(h, ",{pre}{a}{suf}");
        }
    };
    cols(&mut h, "", "");
    h.push_str(",theta,v");
    cols(&mut h, "", "d");
    cols(&mut h, "v", "d");
    cols(&mut h, "e", "");
    cols(&mut h, "de", "");
    cols(&mut h, "u", "");
    h.push_str(",omega,wl,wr,saturated,seen,safety\n");
    h
}

/// `,x` in the shortest form that reads back as the same f64 (zmij's, a whole number
/// without its `.0` as Rust prints it: `0`, `-0`, `5`, `0.25`, `5.510910595846148e-18`, not
/// 0.0000000000000000055...), `NaN`, `inf` or `-inf`.
fn put(s: &mut String, x: f64) {
    let mut b = zmij::Buffer::new();
    let text = b.format(x);
    s.push(',');
    s.push_str(text.strip_suffix(".0").unwrap_or(text));
}

/// The rows of sample k (one per robot, robots numbered from 1).
pub fn csv_rows(
    s: &mut String,
    exp: &Experiment,
    k: usize,
    robots: &[RobotSample<f64>],
    desired: &[Desired],
) {
    csv_rows_with(s, exp, k, robots, desired, |_, _| {});
}

/// Every robot's reference at sample k (robot i's at `[i]`): the slots the rows and the view
/// show, computed at once (the centre once a sample, not once a robot). `simulate` has them
/// from its plan instead.
pub fn desired_at(exp: &Experiment, k: usize) -> Vec<Desired> {
    let mut desired = vec![Desired::default(); exp.n];
    let t = formation::sim::sample_time(k, exp.rate_hz);
    exp.reference.desired_all(t, &mut desired);
    desired
}

/// The rows of sample k (`desired`: every robot's reference at t_k), `more(i, row)`
/// appending robot i's further columns (`run --robots`: the link's) at the end of its row.
pub fn csv_rows_with(
    s: &mut String,
    exp: &Experiment,
    k: usize,
    robots: &[RobotSample<f64>],
    desired: &[Desired],
    mut more: impl FnMut(usize, &mut String),
) {
    assert_eq!(desired.len(), robots.len(), "a reference per robot");
    let dims = exp.dims;
    let ddr = exp.plant == PlantKind::Ddr;
    let t = formation::sim::sample_time(k, exp.rate_hz);
    let mut t_text = String::new();
    let _ = write!(t_text, "{t}");
    for ((i, r), des) in robots.iter().enumerate().zip(desired) {
        s.push_str(&t_text);
        let _ = write!(s, ",{}", i + 1);
        for d in 0..dims {
            put(s, r.pos[d]);
        }
        if ddr {
            put(s, r.th);
            put(s, r.v);
        } else {
            s.push_str(",,");
        }
        for d in 0..dims {
            put(s, des.pos[d]);
        }
        for d in 0..dims {
            put(s, des.vel[d]);
        }
        for v in [&r.err, &r.derr, &r.u] {
            for &x in v.iter().take(dims) {
                put(s, x);
            }
        }
        if ddr {
            for x in [r.omega, r.wl, r.wr] {
                put(s, x);
            }
            let _ = write!(s, ",{}", r.saturated as u8);
        } else {
            s.push_str(",,,,0");
        }
        let _ = write!(s, ",{},{}", r.seen as u8, r.safety as u8);
        more(i, s);
        s.push('\n');
    }
}

/// Writes the figures and summary.json of a run into `dir` (created if missing; samples.csv
/// is the run's own, streamed as it went). `series`: the mean error norm of every sample;
/// `extra` adds keys to summary.json.
pub fn write_run(
    dir: &Path,
    exp: &Experiment,
    traces: &Traces,
    series: &[f64],
    m: &Metrics,
    extra: Option<serde_json::Map<String, Value>>,
) -> std::io::Result<Value> {
    std::fs::create_dir_all(dir)?;
    let mut v = summary(exp, m);
    if let (Some(obj), Some(extra)) = (v.as_object_mut(), extra) {
        obj.extend(extra);
    }
    let mut sum = serde_json::to_string_pretty(&v).expect("summary serialises");
    sum.push('\n');
    let (paths, errors) = rayon::join(
        || crate::plot::trajectories(dir, exp, traces),
        || crate::plot::error(dir, exp, traces, series),
    );
    paths?;
    errors?;
    write_atomic(dir, "summary.json", sum.as_bytes())?;
    Ok(v)
}

/// The short table printed after a run, with the paper's figure where it gives one.
pub fn print_table(exp: &Experiment, m: &Metrics) {
    let mm = |x: f64| format!("{:.3} mm", x * 1e3);
    println!(
        "{} | {} controller, {} plant, {} robots, {:.2} s at {} Hz ({} samples)",
        exp.name,
        exp.controller.name(),
        exp.plant.name(),
        exp.n,
        exp.duration_s,
        exp.rate_hz,
        exp.samples
    );
    println!("  mean error norm (eq. 39)  {}", mm(m.mean_error_norm_m));
    println!("  formation (shape) error   {}", mm(m.formation_error_m));
    println!("  final error norm          {}", mm(m.final_error_norm_m));
    println!("  segment     start    end      mean         last 10 s");
    for s in &m.segments {
        println!(
            "  {:<10} {:>6.2} {:>6.2}   {:>11} {:>11}",
            s.topology,
            s.start_s,
            s.end_s,
            mm(s.mean_error_norm_m),
            mm(s.last10s_mean_error_norm_m)
        );
    }
    let sat: Vec<String> = m.saturation_s.iter().map(|s| format!("{s:.2}")).collect();
    println!(
        "  saturation per robot (s)  [{}]  any: {:.2} s",
        sat.join(", "),
        m.saturation_any_s
    );
    if let Some(d) = m.min_distance_m {
        println!("  closest two robots        {}", mm(d));
    }
    if let Some(s) = &exp.safety {
        let on: Vec<String> = m
            .safety_active_s
            .iter()
            .map(|s| format!("{s:.2}"))
            .collect();
        let inf: Vec<String> = m
            .safety_infeasible_samples
            .iter()
            .map(u64::to_string)
            .collect();
        println!(
            "  safety filter (radius {:.3} m) active per robot (s) [{}]  infeasible samples [{}]",
            s.radius_m,
            on.join(", "),
            inf.join(", ")
        );
    }
    match (m.recovery_time_s, m.recovered_at_s) {
        (Some(r), Some(a)) => {
            println!("  recovery                  {r:.2} s (calm from t = {a:.2} s)")
        }
        _ if !exp.perturbations.is_empty() => {
            println!("  recovery                  not within the run")
        }
        _ => {}
    }
    match (m.robot_recovery_time_s, m.robot_recovered_at_s) {
        (Some(r), Some(a)) => {
            println!("  perturbed robot recovery  {r:.2} s (calm from t = {a:.2} s)")
        }
        _ if !exp.perturbations.is_empty() => {
            println!("  perturbed robot recovery  not within the run")
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    /// Truth: every float reads back to the same bits, and tiny ones carry an exponent.
    #[test]
    fn csv_numbers_round_trip_without_noise() {
        for x in [
            0.0,
            -0.0,
            1.0,
            0.1,
            1e-4,
            9.99e-5,
            5.510910595846148e-18,
            -3.3e20,
            123.456,
        ] {
            let mut s = String::new();
            super::put(&mut s, x);
            let back: f64 = s[1..].parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{s}");
            assert!(s.len() < 26, "{s}");
        }
        let shown = |x: f64| {
            let mut s = String::new();
            super::put(&mut s, x);
            s
        };
        assert_eq!(shown(5.510910595846148e-18), ",5.510910595846148e-18");
        assert_eq!(shown(0.25), ",0.25");
        assert_eq!(shown(0.0), ",0");
        assert_eq!(shown(-0.0), ",-0");
        assert_eq!(shown(5.0), ",5");
        assert_eq!(shown(1.3), ",1.3");
        assert_eq!(shown(f64::NAN), ",NaN");
        assert_eq!(shown(f64::NEG_INFINITY), ",-inf");
    }
}
