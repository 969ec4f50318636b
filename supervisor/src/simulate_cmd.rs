//! `supervisor simulate`: an experiment in process, its outputs, and the table (or
//! summary.json on stdout).

use crate::load::{self, ExperimentArgs, InputError};
use crate::Error;
use crate::{files, output, seeds, simulate};
use formation::experiment;
use std::path::PathBuf;

/// The options of `simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub exp: ExperimentArgs,
    /// Output directory (default out/<experiment>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the experiment (after overrides) as TOML and exit
    #[arg(long)]
    pub print_config: bool,
    /// Print summary.json on stdout instead of the table
    #[arg(long)]
    pub json: bool,
    /// The run as MCAP for Foxglove / Lichtblick (default <out>/run.mcap)
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// No run.mcap (with a thousand robots the recording is most of the command's time)
    #[arg(long, conflicts_with = "mcap")]
    pub no_mcap: bool,
    /// Also run the next K-1 seeds of the camera's noise and report each metric's mean
    /// and standard deviation over the K (summary.json's `seeds`); the outputs are the
    /// first seed's
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10000))]
    pub seeds: u32,
}

/// `simulate`: the closed loop in process, its outputs, and the table (or summary.json).
pub fn command(a: &SimulateArgs) -> Result<(), Error> {
    let (file, e) = a.exp.load()?;
    if a.print_config {
        print!("{}", experiment::to_toml(&file));
        return Ok(());
    }
    // None: no recording; Some(None): the default, <out>/run.mcap
    let mcap = (!a.no_mcap).then_some(a.mcap.clone());
    let dir = a.out.clone().unwrap_or_else(|| a.exp.default_out(&e, ""));
    files::check_out_dir(&dir).map_err(InputError)?;
    files::check_out_file("--mcap", mcap.as_ref().and_then(|m| m.as_deref()))
        .map_err(InputError)?;
    load::check_memory(&a.exp.source(), &e, 0, false)?;
    load::check_disk(&dir, &e, mcap.is_some())?;
    let at = mcap.map(|m| m.unwrap_or_else(|| dir.join("run.mcap")));
    let run = simulate::stream(&e, &dir, at.as_deref(), &experiment::to_toml(&file))
        .map_err(|err| format!("{}: cannot write outputs: {err}", dir.display()))?;
    let m = run.metrics;
    let seeds = a.seeds as usize;
    let spread = (seeds > 1).then(|| seeds::summary(&e, &seeds::over_seeds(&e, seeds, m.clone())));
    let extra = spread.as_ref().map(|v| {
        let mut x = serde_json::Map::new();
        x.insert("seeds".into(), v.clone());
        x
    });
    let summary = output::write_run(&dir, &e, &run.traces, &run.series, &m, extra)
        .map_err(|err| format!("{}: cannot write outputs: {err}", dir.display()))?;
    if a.json {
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
