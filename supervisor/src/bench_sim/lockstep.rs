//! Lockstep `run` against `simulate`: the whole set1 run with its 4 agents, and what one more
//! sample costs each command. The marginal cost is the difference between a full run and a
//! short one, divided by the samples between them, so that start-up and the figures (a fixed
//! cost each) cancel; both commands write the same outputs.

use super::child::{run_self, Usage};
use super::{median, Error, Report};
use formation::experiment::preset;
use serde_json::json;

/// The short run's length, s; the long run is set1's own (one revolution, 62.83 s).
const SHORT_S: f64 = 10.0;

/// Samples in set1 run for `duration` seconds (its own when None).
fn samples(duration: Option<f64>) -> Result<usize, Error> {
    let mut f = preset("set1").expect("preset");
    if let Some(d) = duration {
        f.duration_s = d;
    }
    Ok(f.validate()?.samples)
}

/// One `command` (run or simulate) of set1 into a temporary folder, for `duration` seconds
/// (set1's own when None). `run` gets a domain of its own, so that a system the user has
/// running on the default domain is not touched.
fn once(command: &str, duration: Option<f64>) -> Result<Usage, Error> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().to_str().ok_or("temporary folder not UTF-8")?;
    let domain = format!("bench-lockstep-{}", std::process::id());
    let d = duration.map(|d| d.to_string());
    let mut args = vec![command, "-e", "set1", "--out", out];
    if let Some(d) = &d {
        args.extend(["--duration", d.as_str()]);
    }
    if command == "run" {
        args.extend(["--domain", domain.as_str()]);
    }
    run_self(&args)
}

/// Per-sample cost of `command`: (whole run, marginal wall s, CPU s and waits per sample),
/// medians over `reps` pairs of a long and a short run.
fn marginal(command: &str, reps: usize, extra: f64) -> Result<(f64, [f64; 3]), Error> {
    let (mut whole, mut wall, mut cpu, mut waits) = (vec![], vec![], vec![], vec![]);
    for _ in 0..reps {
        let long = once(command, None)?;
        let short = once(command, Some(SHORT_S))?;
        whole.push(long.wall_s);
        wall.push((long.wall_s - short.wall_s) / extra);
        cpu.push((long.cpu_s - short.cpu_s) / extra);
        waits.push((long.waits - short.waits) / extra);
    }
    Ok((median(whole), [median(wall), median(cpu), median(waits)]))
}

/// Prints and reports lockstep `run` against `simulate` on set1 with 4 robots.
pub fn lockstep_vs_simulate(json: bool, reps: usize, report: &mut Report) -> Result<(), Error> {
    let (long, short) = (samples(None)?, samples(Some(SHORT_S))?);
    let extra = (long - short) as f64;
    let (run_whole, run) = marginal("run", reps, extra)?;
    let (sim_whole, sim) = marginal("simulate", reps, extra)?;
    say!(
        json,
        "lockstep run, set1, 4 agents, {long} samples: the command {run_whole:.3} s (simulate {sim_whole:.3} s); one more sample (runs of {long} and {short} samples, medians of {reps}): run {:.1} us wall, {:.1} us CPU, {:.2} blocking waits; simulate {:.1} us wall, {:.1} us CPU, {:.2} waits: {:.1}x",
        run[0] * 1e6,
        run[1] * 1e6,
        run[2],
        sim[0] * 1e6,
        sim[1] * 1e6,
        sim[2],
        run[0] / sim[0]
    );
    report.insert(
        "lockstep_set1".into(),
        json!({
            "samples": long, "run_s": run_whole, "simulate_s": sim_whole,
            "run_per_sample": {"wall_s": run[0], "cpu_s": run[1], "waits": run[2]},
            "simulate_per_sample": {"wall_s": sim[0], "cpu_s": sim[1], "waits": sim[2]},
            "ratio": run[0] / sim[0],
        }),
    );
    Ok(())
}
