//! `supervisor fit --recording DIR`: the sensing and robot parameters (position noise,
//! velocity filter, wheel lag, camera latency) whose simulated runs best reproduce a
//! recording's error statistics (`formation::fit`). Every candidate of the grid is simulated
//! under several seeds of the camera, on every core, and the candidates are ranked by the
//! distance of their mean statistics from the recording's.

use crate::load::{shown, ExperimentArgs, InputError};
use crate::Error;
use clap::Args;
use formation::experiment::Experiment;
use formation::fit::{grid, Candidate, ErrorSample, ErrorStats, SLOW};
use formation::limits;
use formation::sim::simulate;
use rayon::prelude::*;
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(Args, Debug, Clone)]
pub struct FitArgs {
    /// The recording's experiment (its trajectory, robots, topology, gains)
    #[command(flatten)]
    pub exp: ExperimentArgs,
    /// A run's output folder: its samples.csv (of `simulate`, `run`, or real robots)
    #[arg(long)]
    pub recording: PathBuf,
    /// Position noise standard deviations to try, m
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.0005,0.001,0.0015,0.002,0.003"
    )]
    pub sigma: Vec<f64>,
    /// Camera velocity filter time constants to try, s
    #[arg(long, value_delimiter = ',', default_value = "0,0.033,0.05,0.1,0.2")]
    pub filter: Vec<f64>,
    /// Wheel lags to try, s
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2")]
    pub lag: Vec<f64>,
    /// Camera latencies to try, frames
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,3")]
    pub latency: Vec<usize>,
    /// Seeds of the camera each candidate is simulated under (its statistics are their mean)
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub seeds: u32,
    /// How many of the best candidates to print
    #[arg(long, default_value_t = 5)]
    pub top: usize,
    /// Print the result as JSON on stdout
    #[arg(long)]
    pub json: bool,
}

/// One candidate's outcome.
struct Fitted {
    candidate: Candidate,
    stats: ErrorStats,
    distance: f64,
}

pub fn run(args: &FitArgs) -> Result<(), Error> {
    let (_, exp) = args.exp.load()?;
    let candidates = candidates(args)?;
    let target = ErrorStats::of(exp.n, &read_recording(&args.recording, exp.n)?);
    let mut fitted: Vec<Fitted> = candidates
        .par_iter()
        .map(|c| evaluate(&exp, c, args.seeds as u64, &target))
        .collect();
    fitted.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    fitted.truncate(args.top.max(1));
    if args.json {
        let v = json!({
            "experiment": exp.name,
            "recording": args.recording,
            "recording_stats": target,
            "candidates": candidates.len(),
            "seeds": args.seeds,
            "best": fitted.iter().map(|f| json!({
                "parameters": f.candidate, "stats": f.stats, "distance": f.distance,
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print_table(&target, &fitted, candidates.len(), args.seeds);
    }
    Ok(())
}

/// The grid, every value inside the bounds an experiment file has for it.
fn candidates(args: &FitArgs) -> Result<Vec<Candidate>, InputError> {
    let check = |b: &limits::Bound, option: &str, xs: &[f64]| {
        xs.iter().try_for_each(|&x| {
            b.check(x)
                .map(|_| ())
                .map_err(|reason| InputError(format!("--{option} {x}: {reason}")))
        })
    };
    check(&limits::POSITION_SIGMA, "sigma", &args.sigma)?;
    check(&limits::VELOCITY_FILTER, "filter", &args.filter)?;
    check(&limits::WHEEL_LAG, "lag", &args.lag)?;
    let lat: Vec<f64> = args.latency.iter().map(|&l| l as f64).collect();
    check(&limits::LATENCY_FRAMES, "latency", &lat)?;
    Ok(grid(&args.sigma, &args.filter, &args.lag, &args.latency))
}

fn evaluate(exp: &Experiment, c: &Candidate, seeds: u64, target: &ErrorStats) -> Fitted {
    let runs: Vec<ErrorStats> = (1..=seeds)
        .map(|s| {
            let mut e = c.apply(exp);
            e.seed = exp.seed.wrapping_add(1000 + s); // not the recording's own seed
            ErrorStats::of_record(&simulate(&e))
        })
        .collect();
    let (stats, sd) = ErrorStats::spread(&runs);
    Fitted {
        candidate: *c,
        distance: stats.distance(&sd, target),
        stats,
    }
}

/// The recording's errors and commands, sample-major, robots 1..=n in each sample.
fn read_recording(dir: &Path, n: usize) -> Result<Vec<ErrorSample>, InputError> {
    let path = dir.join("samples.csv");
    let name = shown(&path.to_string_lossy());
    let text = std::fs::read_to_string(&path).map_err(|e| InputError(format!("{name}: {e}")))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |c: &str| {
        header
            .iter()
            .position(|h| *h == c)
            .ok_or_else(|| InputError(format!("{name}: no column `{c}`")))
    };
    let cols = [
        col("robot")?,
        col("ex")?,
        col("ey")?,
        col("ux")?,
        col("uy")?,
    ];
    let mut out = Vec::new();
    for (k, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let num = |c: usize| -> Result<f64, InputError> {
            let cell = cells.get(cols[c]).copied().unwrap_or("");
            cell.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    let column = ["robot", "ex", "ey", "ux", "uy"][c];
                    InputError(format!(
                        "{name}: line {}, `{column}`: not a number: {cell:?}",
                        k + 2
                    ))
                })
        };
        if num(0)? != (k % n + 1) as f64 {
            return Err(InputError(format!(
                "{name}: line {}: robot {} where robot {} of {n} was expected (is it this experiment's recording?)",
                k + 2,
                num(0)?,
                k % n + 1
            )));
        }
        out.push([num(1)?, num(2)?, num(3)?, num(4)?]);
    }
    if out.is_empty() || out.len() % n != 0 {
        return Err(InputError(format!(
            "{name}: {} rows, not a whole number of samples of {n} robots",
            out.len()
        )));
    }
    Ok(out)
}

fn print_table(target: &ErrorStats, fitted: &[Fitted], tried: usize, seeds: u32) {
    let row = |s: &ErrorStats| {
        format!(
            "{:7.3} mm {:7.4} {:7.4} mm {:7.4} {:7.4} m/s^2",
            s.mean_error_norm_m * 1e3,
            s.error_jitter_m * 1e3,
            s.error_drift_m * 1e3,
            s.command_jitter_m_s2,
            s.command_drift_m_s2
        )
    };
    println!("statistics: mean |e|; change of e over 1 and {SLOW} samples; of u over 1 and {SLOW}");
    println!("recording: {}", row(target));
    println!("{tried} candidates, {seeds} seed(s) each; the best:");
    println!("  sigma (mm)  filter (s)  lag (s)  latency   distance   their statistics");
    for f in fitted {
        let c = &f.candidate;
        println!(
            "  {:10.2}  {:10.3}  {:7.3}  {:7}   {:8.5}   {}",
            c.position_sigma_m * 1e3,
            c.velocity_filter_s,
            c.wheel_lag_s,
            c.latency_frames,
            f.distance,
            row(&f.stats)
        );
    }
}
