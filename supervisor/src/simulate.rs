//! `simulate`'s run: the closed loop in process, each sample streamed as it is made to
//! samples.csv, run.mcap, the figures' traces and the metrics' tally. The run itself is
//! never held: memory is a window of the plan's rows and the traces (16 bytes a robot and
//! sample).

use crate::files::AtomicFile;
use crate::output;
use crate::traces::Traces;
use crate::view::View;
use formation::experiment::Experiment;
use formation::metrics::{Metrics, Tally};
use formation::sim::{simulate_each, LaneGains};
use std::path::Path;

type Error = Box<dyn std::error::Error>;

/// What the run leaves for the figures and the summary.
pub struct Streamed {
    pub metrics: Metrics,
    pub traces: Traces,
    /// the mean error norm of every sample
    pub series: Vec<f64>,
}

/// Runs `exp`: samples.csv into `dir` and the recording to `mcap` if any (`toml`: the
/// experiment as run, attached), each renamed into place once whole.
pub fn stream(
    exp: &Experiment,
    dir: &Path,
    mcap: Option<&Path>,
    toml: &str,
) -> Result<Streamed, Error> {
    std::fs::create_dir_all(dir)?;
    let mut csv = AtomicFile::create(dir, "samples.csv")?;
    csv.write_all(output::csv_header(exp).as_bytes())?;
    let mut view = match mcap {
        Some(at) => Some(View::open(exp, Some(at), None, toml)?),
        None => None,
    };
    let mut tally = Tally::new(exp);
    let mut traces = Traces::new(exp.n, exp.samples);
    let mut row = String::with_capacity(300 * exp.n);
    simulate_each(exp, &LaneGains::of(&exp.gains), |k, rs| {
        row.clear();
        output::csv_rows(&mut row, exp, k, rs);
        csv.write_all(row.as_bytes())?;
        if let Some(v) = &mut view {
            v.sample(exp, k, rs, &|_| true);
        }
        tally.push(rs);
        traces.push(rs);
        Ok::<(), std::io::Error>(())
    })?;
    csv.finish()?;
    if let Some(v) = view {
        v.events(exp, &[]);
        v.close()?;
    }
    Ok(Streamed {
        metrics: tally.finish(exp),
        series: tally.series().to_vec(),
        traces,
    })
}
