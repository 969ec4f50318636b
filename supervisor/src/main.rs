//! `supervisor`: runs the paper's experiments.
//!
//! This file: the command line (one variant of `Command` per subcommand, each handed to its
//! room: `simulate_cmd`, `sweep_cmd`, `stability`, `fit`, `run`, `ctl`, `watch`, `top`,
//! `replay`, the benches), `presets`, and the exit status. Every piece of mathematics is in
//! the `formation` crate; this binary parses arguments, reads and writes files, and reports.

// `say!`, the text report's line (stdout, or stderr with `--json`), in every module.
#[macro_use]
extern crate wire;

mod bench;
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
mod simulate_cmd;
mod stability;
mod sweep;
mod sweep_cmd;
mod top;
mod traces;
mod view;
mod watch;

use clap::{Parser, Subcommand};
use formation::experiment::PRESETS;
use load::{ExperimentArgs, InputError};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// The supervisor's one error type: any error, printed as `error: ...`; one that is an
/// [`InputError`] (the user's input refused before anything was written or started) exits
/// 2, any other 1.
pub type Error = Box<dyn std::error::Error>;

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
    Simulate(simulate_cmd::SimulateArgs),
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
    Sweep(sweep_cmd::SweepArgs),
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
    BenchSafety(bench_kit::safety::BenchSafetyArgs),
    /// One waiter of `bench`'s rounds of bare wake-ups, as its own process
    #[command(hide = true)]
    BenchWaiter {
        #[arg(long)]
        domain: String,
    },
}

/// `presets`: the paper's experiments by name.
fn presets_command(json: bool) -> Result<(), Error> {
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

fn run(cli: Cli) -> Result<(), Error> {
    match cli.command {
        Command::Simulate(args) => simulate_cmd::command(&args)?,
        Command::Stability { exp, json } => stability::command(&exp, json)?,
        Command::Sweep(args) => sweep_cmd::command(&args)?,
        Command::Presets { json } => presets_command(json)?,
        Command::Fit(args) => fit::run(&args)?,
        Command::Bench(args) => bench::run(&args)?,
        Command::BenchSim(args) => bench_sim::run(&args)?,
        Command::BenchSafety(args) => bench_kit::safety::run(&args)?,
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
