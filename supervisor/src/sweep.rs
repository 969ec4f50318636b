//! `supervisor sweep`: the paper's gain search on every core, with a progress bar and Ctrl-C.

use formation::experiment::{ControllerKind, Experiment, PlantKind};
use formation::sim::Plan;
use formation::stability::Gains;
use formation::sweep::{combination, evaluate, Outcome, Status, TopK, LANES};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::load::InputError;

pub struct SweepConfig {
    /// the values every gain takes (the grid is their 4-fold product)
    pub values: Vec<f64>,
    pub top: usize,
    pub saturation_limit_s: f64,
    pub progress: bool,
}

/// What a sweep found, and how much work it did.
pub struct SweepResult {
    pub best: Vec<Outcome>,
    pub combinations: usize,
    pub evaluated: usize,
    pub kept: usize,
    pub saturated: usize,
    pub outranked: usize,
    pub diverged: usize,
    /// samples simulated / (combinations x samples per run)
    pub work_fraction: f64,
    /// the same with each bundle's dead lanes counted until its last lane stopped (the
    /// kernel's actual work)
    pub bundle_fraction: f64,
    pub seconds: f64,
    pub cancelled: bool,
}

pub fn check(exp: &Experiment) -> Result<(), InputError> {
    if exp.plant != PlantKind::Ddr {
        return Err(InputError(format!(
            "{}: key `plant`: the gain search keeps combinations by wheel saturation, so it needs plant = \"ddr\"",
            exp.name
        )));
    }
    if exp.controller != ControllerKind::Proposed {
        return Err(InputError(format!(
            "{}: key `controller`: the gain search tunes alpha, beta, gamma, delta of the proposed controller; got {}",
            exp.name,
            exp.controller.name()
        )));
    }
    Ok(())
}

/// What the threads of a sweep share: the top K (whose K-th best is the bound that
/// abandons a combination early) and the counts.
struct Shared {
    top: Mutex<TopK>,
    bound_bits: AtomicU64,
    /// kept, saturated, outranked, diverged
    counts: [AtomicUsize; 4],
    samples_run: AtomicU64,
    /// samples the bundles stepped, LANES lanes each, dead lanes included
    bundle_samples: AtomicU64,
    evaluated: AtomicUsize,
}

impl Shared {
    fn new(k: usize) -> Shared {
        Shared {
            top: Mutex::new(TopK::new(k)),
            bound_bits: AtomicU64::new(f64::INFINITY.to_bits()),
            counts: Default::default(),
            samples_run: AtomicU64::new(0),
            bundle_samples: AtomicU64::new(0),
            evaluated: AtomicUsize::new(0),
        }
    }

    fn bound(&self) -> f64 {
        f64::from_bits(self.bound_bits.load(Ordering::Relaxed))
    }

    /// Counts a bundle's outcomes and offers its kept ones to the top K.
    fn take(&self, outs: &[formation::sweep::Outcome], bar: &ProgressBar) {
        let mut ran = 0u64;
        for o in outs {
            ran += o.samples_run as u64;
            let slot = match o.status {
                Status::Kept => 0,
                Status::Saturated => 1,
                Status::Outranked => 2,
                Status::Diverged => 3,
            };
            self.counts[slot].fetch_add(1, Ordering::Relaxed);
        }
        self.samples_run.fetch_add(ran, Ordering::Relaxed);
        let widest = outs.iter().map(|o| o.samples_run as u64).max().unwrap_or(0);
        self.bundle_samples
            .fetch_add(widest * LANES as u64, Ordering::Relaxed);
        self.evaluated.fetch_add(outs.len(), Ordering::Relaxed);
        if outs
            .iter()
            .any(|o| o.status == Status::Kept && o.summed_error_norm <= self.bound())
        {
            let mut t = self.top.lock().expect("no panics while holding the lock");
            for o in outs {
                t.offer(*o);
            }
            self.bound_bits
                .store(t.bound().to_bits(), Ordering::Relaxed);
            if let Some(b) = t.items().first() {
                bar.set_message(format!("best {:.3} mm", b.mean_error_norm_m * 1e3));
            }
        }
        bar.inc(outs.len() as u64);
    }
}

fn progress_bar(show: bool, total: usize) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total as u64);
    b.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} combinations  {per_sec}  eta {eta}  {msg}",
        )
        .expect("valid template"),
    );
    b
}

/// The order of the v^4 combinations: those on a coarse sub-grid first (they find a good
/// K-th best early, so that the rest are abandoned from their first samples on), then the
/// rest; each combination once.
fn coarse_first(v: usize) -> [Vec<usize>; 2] {
    let total = v * v * v * v;
    let c = v.min(3);
    let picks: Vec<usize> = (0..c).map(|j| ((2 * j + 1) * v) / (2 * c)).collect();
    let on_coarse = |i: usize| {
        let (a, b, c, d) = (i / (v * v * v), (i / (v * v)) % v, (i / v) % v, i % v);
        [a, b, c, d].iter().all(|x| picks.contains(x))
    };
    let first = (0..total).filter(|&i| on_coarse(i)).collect();
    let rest = (0..total).filter(|&i| !on_coarse(i)).collect();
    [first, rest]
}

/// Runs the sweep. `cancel` is polled between bundles.
pub fn run(exp: &Experiment, cfg: &SweepConfig, cancel: &AtomicBool) -> SweepResult {
    let t0 = Instant::now();
    let plan = Plan::new(exp);
    let values = &cfg.values;
    let v = values.len();
    let total = v * v * v * v;
    let shared = Shared::new(cfg.top);
    let bar = progress_bar(cfg.progress, total);
    for order in coarse_first(v) {
        order.par_chunks(LANES).for_each(|chunk| {
            if cancel.load(Ordering::Relaxed) {
                return;
            }
            let combos: Vec<(usize, Gains)> =
                chunk.iter().map(|&i| (i, combination(values, i))).collect();
            let outs = evaluate(&plan, &combos, cfg.saturation_limit_s, || shared.bound());
            shared.take(&outs, &bar);
        });
    }
    bar.finish_and_clear();
    let ev = shared.evaluated.load(Ordering::Relaxed);
    let count = |k: usize| shared.counts[k].load(Ordering::Relaxed);
    SweepResult {
        best: shared
            .top
            .into_inner()
            .expect("lock not poisoned")
            .items()
            .to_vec(),
        combinations: total,
        evaluated: ev,
        kept: count(0),
        saturated: count(1),
        outranked: count(2),
        diverged: count(3),
        work_fraction: shared.samples_run.load(Ordering::Relaxed) as f64
            / (ev.max(1) as f64 * plan.samples as f64),
        bundle_fraction: shared.bundle_samples.load(Ordering::Relaxed) as f64
            / (ev.max(1) as f64 * plan.samples as f64),
        seconds: t0.elapsed().as_secs_f64(),
        cancelled: cancel.load(Ordering::Relaxed),
    }
}

/// The top K as CSV (rank 1 = best).
pub fn csv(r: &SweepResult) -> String {
    let mut s = String::from(
        "rank,alpha,beta,gamma,delta,summed_error_norm,mean_error_norm_m,saturation_s\n",
    );
    for (k, o) in r.best.iter().enumerate() {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            k + 1,
            o.gains.alpha,
            o.gains.beta,
            o.gains.gamma,
            o.gains.delta,
            o.summed_error_norm,
            o.mean_error_norm_m,
            o.saturation_s
        ));
    }
    s
}

/// Where the best combination sits on the edge of the searched grid: the optimum may lie
/// beyond it. One line per gain, naming a wider `--range`.
pub fn edge_warnings(r: &SweepResult, values: &[f64]) -> Vec<String> {
    let (Some(b), Some(&lo), Some(&hi)) = (r.best.first(), values.first(), values.last()) else {
        return Vec::new();
    };
    let g = b.gains;
    let mut out = Vec::new();
    for (name, x) in [
        ("alpha", g.alpha),
        ("beta", g.beta),
        ("gamma", g.gamma),
        ("delta", g.delta),
    ] {
        let (edge, wider) = if x == hi {
            ("largest", format!("{:.3},{:.3}", lo.min(0.0), 2.0 * hi))
        } else if x == lo && values.len() > 1 {
            ("smallest", format!("0,{hi:.3}"))
        } else {
            continue;
        };
        if edge == "smallest" && lo <= values[1] / 2.0 {
            continue; // at the bottom of a range that starts near 0: nothing below to search
        }
        out.push(format!(
            "warning: the best {name} = {x:.4} is the {edge} value searched: the optimum may \
             lie beyond it; try a wider --range (e.g. --range {wider})"
        ));
    }
    out
}

/// The sweep's result as JSON: counts, timing, the best combinations, edge warnings.
pub fn json(r: &SweepResult, values: &[f64]) -> serde_json::Value {
    serde_json::json!({
        "combinations": r.combinations,
        "evaluated": r.evaluated,
        "kept": r.kept,
        "saturated": r.saturated,
        "outranked": r.outranked,
        "diverged": r.diverged,
        "work_fraction": r.work_fraction,
        "bundle_fraction": r.bundle_fraction,
        "seconds": r.seconds,
        "cancelled": r.cancelled,
        "best": r.best.iter().map(|o| serde_json::json!({
            "gains": o.gains,
            "summed_error_norm": o.summed_error_norm,
            "mean_error_norm_m": o.mean_error_norm_m,
            "saturation_s": o.saturation_s,
        })).collect::<Vec<_>>(),
        "warnings": edge_warnings(r, values),
    })
}

/// The sweep's report, line by line.
pub fn lines(r: &SweepResult) -> Vec<String> {
    let mut out = vec![
        format!(
            "{} of {} combinations in {:.2} s ({:.0} simulations/s){}",
            r.evaluated,
            r.combinations,
            r.seconds,
            r.evaluated as f64 / r.seconds,
            if r.cancelled {
                " -- cancelled, best so far:"
            } else {
                ""
            }
        ),
        format!(
            "  kept {}  saturated {}  outranked {}  diverged {}  (simulated {:.1}% of all samples; the bundles, dead lanes included, {:.1}%)",
            r.kept,
            r.saturated,
            r.outranked,
            r.diverged,
            r.work_fraction * 100.0,
            r.bundle_fraction * 100.0
        ),
    ];
    out.push(match r.best.first() {
        Some(b) => format!(
            "  best: alpha = {:.4}, beta = {:.4}, gamma = {:.4}, delta = {:.4}: summed error norm {:.6} m, mean {:.3} mm, saturation {:.2} s",
            b.gains.alpha,
            b.gains.beta,
            b.gains.gamma,
            b.gains.delta,
            b.summed_error_norm,
            b.mean_error_norm_m * 1e3,
            b.saturation_s
        ),
        None => "  no combination stayed below the saturation limit".into(),
    });
    out
}

pub fn print(r: &SweepResult) {
    for l in lines(r) {
        println!("{l}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: counted by hand. A bundle of three combinations that ran 10, 40 and 20 samples
    /// stepped all `LANES` lanes for 40 samples (until its last lane stopped): 70 lane
    /// samples simulated, 40 x LANES stepped.
    #[test]
    fn a_bundle_counts_its_dead_lanes_until_its_last_one_stops() {
        let shared = Shared::new(3);
        let out = |samples_run| Outcome {
            index: 0,
            gains: Gains {
                alpha: 0.5,
                beta: 0.5,
                gamma: 0.5,
                delta: 0.5,
            },
            status: Status::Outranked,
            summed_error_norm: 1.0,
            mean_error_norm_m: f64::NAN,
            saturation_s: 0.0,
            samples_run,
        };
        shared.take(&[out(10), out(40), out(20)], &ProgressBar::hidden());
        assert_eq!(shared.samples_run.load(Ordering::Relaxed), 70);
        assert_eq!(
            shared.bundle_samples.load(Ordering::Relaxed),
            40 * LANES as u64
        );
    }
}
