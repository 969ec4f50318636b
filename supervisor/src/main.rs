//! `supervisor`: runs the paper's experiments.
//!
//! Offline commands (this file): `simulate` (in-process closed loop), `stability`
//! (eigenvalues of E per topology segment), `sweep` (the paper's gain search), `presets`,
//! `bench`. Every piece of mathematics is in the `formation` crate; this binary parses
//! arguments, reads and writes files, and reports.

// `say!`, the text report's line (stdout, or stderr with `--json`), in every module.
#[macro_use]
extern crate wire;

mod bench;
mod bench_safety;
mod bench_sim;
mod ctl;
mod files;
mod fit;
mod load;
mod output;
mod plot;
mod replay;
mod run;
mod seeds;
mod simulate;
mod stability;
mod sweep;
mod top;
mod traces;
mod view;
mod watch;

use clap::{Parser, Subcommand};
use formation::experiment::{self, PRESETS};
use load::{ExperimentArgs, InputError};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Parser)]
#[command(
    name = "supervisor",
    version,
    about = "Time-varying formation tracking of differential-drive robots (Gonzalez-Yances et al. 2023): experiments, stability, gain search",
    long_about = None
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    log: wire::LogArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Run an experiment in process and write summary.json, samples.csv, trajectories.png,
    /// error.png
    Simulate {
        #[command(flatten)]
        exp: ExperimentArgs,
        /// Output directory (default out/<experiment>)
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the experiment (after overrides) as TOML and exit
        #[arg(long)]
        print_config: bool,
        /// Print summary.json on stdout instead of the table
        #[arg(long)]
        json: bool,
        /// The run as MCAP for Foxglove / Lichtblick (default <out>/run.mcap)
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// No run.mcap (with a thousand robots the recording is most of the command's time)
        #[arg(long, conflicts_with = "mcap")]
        no_mcap: bool,
        /// Also run the next K-1 seeds of the camera's noise and report each metric's mean
        /// and standard deviation over the K (summary.json's `seeds`); the outputs are the
        /// first seed's
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10000))]
        seeds: u32,
    },
    /// Per topology segment: the continuous-time error matrix E (eq. 11) and its
    /// eigenvalues, and the sampled loop the lab runs (30 Hz, camera and radio latency,
    /// velocity filter, wheel lag): its spectral radius per Laplacian mode and its delay
    /// margin in frames. Exit status 0 when every segment's sampled loop is stable, 1 when not
    Stability {
        #[command(flatten)]
        exp: ExperimentArgs,
        /// Print JSON instead of a table
        #[arg(long)]
        json: bool,
    },
    /// The paper's gain search (section 5.1.2): every combination of --values values per
    /// gain, kept if no wheel saturates for 0.5 s or more, ranked by summed error norm
    Sweep {
        #[command(flatten)]
        exp: ExperimentArgs,
        /// Values per gain (the grid has values^4 combinations)
        #[arg(long, default_value_t = 30)]
        values: usize,
        /// The open interval the values are spread over, LO,HI
        #[arg(long, default_value = "0,1", value_parser = parse_range)]
        range: (f64, f64),
        /// How many of the best to keep and write
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Saturation limit in seconds (time any robot has a wheel at its limit)
        #[arg(long, default_value_t = 0.5)]
        saturation_limit: f64,
        /// Output directory for sweep.csv (default out/<experiment>-sweep)
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the result as JSON on stdout (the progress bar stays on stderr)
        #[arg(long)]
        json: bool,
    },
    /// The sensing and robot parameters (position noise, velocity filter, wheel lag, camera
    /// latency) whose simulated runs best reproduce a recording's error statistics
    Fit(Box<fit::FitArgs>),
    /// Run an experiment as one process per robot over iceoryx2 (plant-sim + n agents),
    /// recording it; writes what `simulate` writes plus events and message counts
    Run(Box<run::RunArgs>),
    /// Talk to a running system: status, topology switch, stop
    Ctl {
        /// iceoryx2 domain of the system
        #[arg(long, default_value = "main", global = true)]
        domain: String,
        #[command(subcommand)]
        command: ctl::CtlCommand,
    },
    /// Serve a recording (run.mcap) to the live view again, at its pace times --speed, from
    /// the moment a viewer subscribes
    Replay {
        /// the recording (an MCAP file, e.g. out/set1-run/run.mcap)
        file: PathBuf,
        /// where the live view listens (host:port; port 0: any free one)
        #[arg(long, default_value = "127.0.0.1:8765")]
        live: String,
        /// how many times faster than recorded
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
    },
    /// Attach to a running system as an observer (nothing it runs is disturbed): serve it to
    /// the live view and/or write an MCAP, until the run ends or Ctrl-C
    Watch {
        /// iceoryx2 domain of the system
        #[arg(long, default_value = "main")]
        domain: String,
        /// where the live view listens (host:port; port 0: any free one)
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        live: Option<String>,
        /// write what was watched to this MCAP file
        #[arg(long)]
        mcap: Option<PathBuf>,
    },
    /// A terminal monitor of a running system (q quits): per agent its liveness, pid, sample,
    /// |e|, neighbours, CPU per sample; the loop latency; the topology; the last events
    Top {
        /// iceoryx2 domain of the system
        #[arg(long, default_value = "main")]
        domain: String,
        /// print each frame as text instead of drawing it
        #[arg(long)]
        plain: bool,
        /// stop after this many seconds
        #[arg(long, value_name = "SECONDS")]
        r#for: Option<f64>,
    },
    /// List the built-in presets (the paper's experiment sets)
    Presets {
        /// Print them as JSON
        #[arg(long)]
        json: bool,
    },
    /// Latency of the process runtime's control loop (real time), against UDP on 127.0.0.1
    Bench(bench::BenchArgs),
    /// Speed of the in-process simulator: the gain search against the numpy peer, one set2
    /// run, 50 robots in a ring
    BenchSim(bench_sim::BenchSimArgs),
    /// Cost of the safety filter per agent per sample, 4 and 64 robots in range, against the
    /// same QP solved by enumerating its KKT points
    BenchSafety(bench_safety::BenchSafetyArgs),
    /// One waiter of `bench`'s rounds of bare wake-ups, as its own process
    #[command(hide = true)]
    BenchWaiter {
        #[arg(long)]
        domain: String,
    },
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected LO,HI")?;
    let lo: f64 = a.trim().parse().map_err(|e| format!("LO: {e}"))?;
    let hi: f64 = b.trim().parse().map_err(|e| format!("HI: {e}"))?;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(format!("need finite LO < HI, got {lo},{hi}"));
    }
    Ok((lo, hi))
}

/// `simulate`: the closed loop in process, its outputs, and the table (or summary.json).
fn simulate_command(
    exp: &ExperimentArgs,
    out: Option<PathBuf>,
    // None: no recording; Some(None): the default, <out>/run.mcap
    mcap: Option<Option<PathBuf>>,
    seeds: usize,
    print_config: bool,
    json: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let (file, e) = exp.load()?;
    if print_config {
        print!("{}", experiment::to_toml(&file));
        return Ok(());
    }
    let dir = out.unwrap_or_else(|| exp.default_out(&e, ""));
    files::check_out_dir(&dir).map_err(InputError)?;
    files::check_out_file("--mcap", mcap.as_ref().and_then(|m| m.as_deref()))
        .map_err(InputError)?;
    load::check_memory(&exp.source(), &e, 0, false)?;
    load::check_disk(&dir, &e, mcap.is_some())?;
    let at = mcap.map(|m| m.unwrap_or_else(|| dir.join("run.mcap")));
    let run = simulate::stream(&e, &dir, at.as_deref(), &experiment::to_toml(&file))
        .map_err(|err| format!("{}: cannot write outputs: {err}", dir.display()))?;
    let m = run.metrics;
    let spread = (seeds > 1).then(|| seeds::summary(&e, &seeds::over_seeds(&e, seeds, m.clone())));
    let extra = spread.as_ref().map(|v| {
        let mut x = serde_json::Map::new();
        x.insert("seeds".into(), v.clone());
        x
    });
    let summary = output::write_run(&dir, &e, &run.traces, &run.series, &m, extra)
        .map_err(|err| format!("{}: cannot write outputs: {err}", dir.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    output::print_table(&e, &m);
    if let Some(v) = &spread {
        seeds::print(v);
    }
    let beside = at.as_ref().is_some_and(|m| *m == dir.join("run.mcap"));
    let mcap = if beside { ", run.mcap" } else { "" };
    println!(
        "  wrote {}/{{summary.json, samples.csv, trajectories.png, error.png{mcap}}}",
        dir.display()
    );
    if let Some(m) = at.filter(|_| !beside) {
        println!("  wrote {}", m.display());
    }
    Ok(())
}

/// `sweep`: the paper's gain search, its table (or JSON) and sweep.csv.
fn sweep_command(
    exp: &ExperimentArgs,
    values: usize,
    range: (f64, f64),
    top: usize,
    saturation_limit: f64,
    out: Option<PathBuf>,
    json: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let (_, e) = exp.load()?;
    sweep::check(&e)?;
    let dir = out.unwrap_or_else(|| exp.default_out(&e, "-sweep"));
    files::check_out_dir(&dir).map_err(InputError)?;
    if values == 0 || values > 200 {
        return Err(Box::new(InputError(format!(
            "--values: must be between 1 and 200, got {values}"
        ))));
    }
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || c.store(true, Ordering::Relaxed));
    }
    let cfg = sweep::SweepConfig {
        values: formation::sweep::grid_values(values, range.0, range.1),
        top,
        saturation_limit_s: saturation_limit,
        progress: true,
    };
    let r = sweep::run(&e, &cfg, &cancel);
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&sweep::json(&r, &cfg.values))?
        );
    } else {
        sweep::print(&r);
    }
    for w in sweep::edge_warnings(&r, &cfg.values) {
        eprintln!("{w}");
    }
    std::fs::create_dir_all(&dir).map_err(|err| format!("{}: {err}", dir.display()))?;
    let p = files::write_atomic(&dir, "sweep.csv", sweep::csv(&r).as_bytes())
        .map_err(|err| format!("{}: {err}", dir.display()))?;
    if !json {
        println!("  wrote {}", p.display());
    }
    if r.cancelled {
        return Err("cancelled".into());
    }
    Ok(())
}

/// `presets`: the paper's experiments by name.
fn presets_command(json: bool) -> Result<(), Box<dyn std::error::Error>> {
    if json {
        let v: Vec<_> = PRESETS
            .iter()
            .map(|(name, what)| json!({"name": name, "reproduces": what}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for (name, what) in PRESETS {
            println!("{name:<20} {what}");
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        Command::Simulate {
            exp,
            out,
            print_config,
            json,
            mcap,
            no_mcap,
            seeds,
        } => {
            let mcap = (!no_mcap).then_some(mcap);
            simulate_command(&exp, out, mcap, seeds as usize, print_config, json)?
        }
        Command::Stability { exp, json } => stability::command(&exp, json)?,
        Command::Sweep {
            exp,
            values,
            range,
            top,
            saturation_limit,
            out,
            json,
        } => sweep_command(&exp, values, range, top, saturation_limit, out, json)?,
        Command::Presets { json } => presets_command(json)?,
        Command::Fit(args) => fit::run(&args)?,
        Command::Bench(args) => bench::run(&args)?,
        Command::BenchSim(args) => bench_sim::run(&args)?,
        Command::BenchSafety(args) => bench_safety::run(&args)?,
        Command::BenchWaiter { domain } => bench::waiter_process(&domain)?,
        Command::Run(args) => {
            run::run(&args)?;
        }
        Command::Ctl { domain, command } => ctl::run(&domain, &command)?,
        Command::Replay { file, live, speed } => replay::replay(&file, &live, speed)?,
        Command::Top {
            domain,
            plain,
            r#for,
        } => top::top(&domain, plain, r#for)?,
        Command::Watch { domain, live, mcap } => {
            watch::watch(&domain, live.as_deref(), mcap.as_deref())?
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // its console is the user's: warnings unless asked (-v); the children log to files
    cli.log.init_at("warn");
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            if e.is::<InputError>() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
