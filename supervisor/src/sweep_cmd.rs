//! `supervisor sweep`: the paper's gain search (section 5.1.2) from the command line, its
//! table (or JSON) and sweep.csv.

use crate::files;
use crate::load::{ExperimentArgs, InputError};
use crate::sweep;
use crate::Error;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The options of `sweep`.
#[derive(clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub exp: ExperimentArgs,
    /// Values per gain (the grid has values^4 combinations)
    #[arg(long, default_value_t = 30)]
    pub values: usize,
    /// The open interval the values are spread over, LO,HI
    #[arg(long, default_value = "0,1", value_parser = parse_range)]
    pub range: (f64, f64),
    /// How many of the best to keep and write
    #[arg(long, default_value_t = 10)]
    pub top: usize,
    /// Saturation limit in seconds (time any robot has a wheel at its limit)
    #[arg(long, default_value_t = 0.5)]
    pub saturation_limit: f64,
    /// Output directory for sweep.csv (default out/<experiment>-sweep)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the result as JSON on stdout (the progress bar stays on stderr)
    #[arg(long)]
    pub json: bool,
}

/// `--range LO,HI`: two finite numbers, LO below HI.
fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected LO,HI")?;
    let lo: f64 = a.trim().parse().map_err(|e| format!("LO: {e}"))?;
    let hi: f64 = b.trim().parse().map_err(|e| format!("HI: {e}"))?;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(format!("need finite LO < HI, got {lo},{hi}"));
    }
    Ok((lo, hi))
}

/// `sweep`: the paper's gain search, its table (or JSON) and sweep.csv.
pub fn command(a: &SweepArgs) -> Result<(), Error> {
    let (_, e) = a.exp.load()?;
    sweep::check(&e)?;
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| a.exp.default_out(&e, "-sweep"));
    files::check_out_dir(&dir).map_err(InputError)?;
    if a.values == 0 || a.values > 200 {
        return Err(Box::new(InputError(format!(
            "--values: must be between 1 and 200, got {}",
            a.values
        ))));
    }
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || c.store(true, Ordering::Relaxed));
    }
    let cfg = sweep::SweepConfig {
        values: formation::sweep::grid_values(a.values, a.range.0, a.range.1),
        top: a.top,
        saturation_limit_s: a.saturation_limit,
        progress: true,
    };
    let r = sweep::run(&e, &cfg, &cancel);
    if a.json {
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
    if !a.json {
        println!("  wrote {}", p.display());
    }
    if r.cancelled {
        return Err("cancelled".into());
    }
    Ok(())
}
