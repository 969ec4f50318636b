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
use formation::reference::Desired;
use formation::sim::{simulate_each, LaneGains, RobotSample};
use std::path::Path;

type Error = Box<dyn std::error::Error>;

/// Samples the recording's thread may be behind the kernel.
const QUEUED: usize = 32;

/// A sample on its way to the recording's thread: k, the records, the references at t_k.
type Queued = (usize, Vec<RobotSample<f64>>, Vec<Desired>);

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
    let view = match mcap {
        Some(at) => Some(View::open(exp, Some(at), None, toml)?),
        None => None,
    };
    let mut tally = Tally::new(exp);
    let mut traces = Traces::new(exp.n, exp.samples);
    let mut row = String::with_capacity(300 * exp.n);
    // The recording (encoding, compressing, writing run.mcap) on a thread of its own, fed
    // each sample through a bounded queue: the kernel and samples.csv go on meanwhile, and
    // wait for it only when it is QUEUED samples behind.
    let view = std::thread::scope(|s| -> Result<Option<View>, Error> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Queued>(QUEUED);
        let recorder = view.map(|mut v| {
            s.spawn(move || {
                for (k, rs, desired) in rx {
                    v.sample(exp, k, &rs, &desired, &|_| true);
                }
                v
            })
        });
        // the plan's references at t_k go along: each is computed once, by the kernel's plan
        let ran = simulate_each(exp, &LaneGains::of(&exp.gains), |k, rs, desired| {
            row.clear();
            output::csv_rows(&mut row, exp, k, rs, desired);
            csv.write_all(row.as_bytes())?;
            if recorder.is_some() && tx.send((k, rs.to_vec(), desired.to_vec())).is_err() {
                return Err(std::io::Error::other("the recording's thread stopped"));
            }
            tally.push(rs);
            traces.push(rs);
            Ok::<(), std::io::Error>(())
        });
        drop(tx);
        let view = recorder
            .map(|h| h.join().map_err(|_| "the recording's thread panicked"))
            .transpose()?;
        ran?;
        Ok(view)
    })?;
    csv.finish()?;
    if let Some(mut v) = view {
        v.events(exp, &[]);
        v.close()?;
    }
    Ok(Streamed {
        metrics: tally.finish(exp),
        series: tally.series().to_vec(),
        traces,
    })
}
