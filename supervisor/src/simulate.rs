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
use std::sync::mpsc::Receiver;

use crate::Error;

/// Samples the recording's thread may be behind the kernel.
const QUEUED: usize = 64;

/// What goes to the recording's thread.
enum ToRecorder {
    /// sample k: the records, the references at t_k
    Sample(usize, Vec<RobotSample<f64>>, Vec<Desired>),
    /// the run ended well: close the file (a run that failed never sends this, and its file
    /// is dropped unfinished, its temporary removed)
    Whole,
}

/// The recording's thread: `view` takes the samples until the run is whole, then closes
/// (its last chunk, its summary, its fsync), while samples.csv's last bytes reach the disk.
fn record(exp: &Experiment, mut view: View, rx: Receiver<ToRecorder>) -> Result<(), String> {
    for m in rx {
        match m {
            ToRecorder::Sample(k, rs, desired) => view.sample(exp, k, &rs, &desired, &|_| true),
            ToRecorder::Whole => {
                view.events(exp, &[]);
                return view.close().map_err(|e| e.to_string());
            }
        }
    }
    Ok(())
}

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
    std::thread::scope(|s| -> Result<(), Error> {
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUED);
        let recorder = view.map(|v| s.spawn(move || record(exp, v, rx)));
        // the plan's references at t_k go along: each is computed once, by the kernel's plan
        let ran = simulate_each(exp, &LaneGains::of(&exp.gains), |k, rs, desired| {
            row.clear();
            output::csv_rows(&mut row, exp, k, rs, desired);
            csv.write_all(row.as_bytes())?;
            if recorder.is_some()
                && tx
                    .send(ToRecorder::Sample(k, rs.to_vec(), desired.to_vec()))
                    .is_err()
            {
                return Err(std::io::Error::other("the recording's thread stopped"));
            }
            tally.push(rs);
            traces.push(rs);
            Ok::<(), std::io::Error>(())
        });
        if ran.is_ok() {
            let _ = tx.send(ToRecorder::Whole);
        }
        drop(tx);
        let csv = ran.map_err(Error::from).and_then(|()| Ok(csv.finish()?));
        if let Some(h) = recorder {
            h.join().map_err(|_| "the recording's thread panicked")??;
        }
        csv?;
        Ok(())
    })?;
    Ok(Streamed {
        metrics: tally.finish(exp),
        series: tally.series().to_vec(),
        traces,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The records of set1's first `k` samples, as the kernel hands them to the recording.
    fn samples(exp: &Experiment, k: usize) -> Vec<ToRecorder> {
        let mut out = vec![];
        let gains = LaneGains::of(&exp.gains);
        let _ = simulate_each(exp, &gains, |j, rs, desired| {
            out.push(ToRecorder::Sample(j, rs.to_vec(), desired.to_vec()));
            if j + 1 == k {
                return Err("enough");
            }
            Ok(())
        });
        out
    }

    /// Truth: the recording is renamed into place only when told the run is whole. A run that
    /// failed (the queue closed without `Whole`) leaves no run.mcap and no temporary file; a
    /// whole one leaves a file the `mcap` crate reads, with every sample's messages (4 robots:
    /// pose, desired, state each, and the scene: 13 a sample).
    #[test]
    fn the_recording_is_kept_only_when_the_run_is_whole() {
        let exp = formation::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        for whole in [false, true] {
            let dir = tempfile::tempdir().unwrap();
            let at = dir.path().join("run.mcap");
            let view = View::open(&exp, Some(&at), None, "").unwrap();
            let (tx, rx) = std::sync::mpsc::sync_channel(QUEUED);
            let recorder = std::thread::spawn({
                let exp = exp.clone();
                move || record(&exp, view, rx)
            });
            for m in samples(&exp, 10) {
                tx.send(m).unwrap();
            }
            if whole {
                tx.send(ToRecorder::Whole).unwrap();
            }
            drop(tx);
            recorder.join().unwrap().unwrap();
            let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
            if !whole {
                assert!(names.is_empty(), "a failed run left {names:?}");
                continue;
            }
            assert_eq!(names.len(), 1, "only run.mcap: {names:?}");
            let bytes = std::fs::read(&at).unwrap();
            let messages = mcap::MessageStream::new(&bytes).unwrap().count();
            assert_eq!(messages, 10 * 13);
        }
    }
}
