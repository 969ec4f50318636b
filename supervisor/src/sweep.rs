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

mod order;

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
            if let Some(b) = t.best() {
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

/// Runs `order`'s combinations in bundles of LANES, on every core. With `keep_lifetimes`, returns
/// each combination's (index, lifetime), else nothing. The lifetime is the samples it ran
/// when its gains ended it (saturated, diverged), the whole run when the bound did or nothing
/// did: where the bound ends a combination depends on when in the coarse pass the bound
/// came down, not on its gains.
fn run_bundles(
    (plan, cfg, shared, bar): (&Plan, &SweepConfig, &Shared, &ProgressBar),
    order: &[usize],
    keep_lifetimes: bool,
    cancel: &AtomicBool,
) -> Vec<(usize, usize)> {
    order
        .par_chunks(LANES)
        .flat_map_iter(|chunk| {
            if cancel.load(Ordering::Relaxed) {
                return vec![];
            }
            let combos: Vec<(usize, Gains)> = chunk
                .iter()
                .map(|&i| (i, combination(&cfg.values, i)))
                .collect();
            let outs = evaluate(plan, &combos, cfg.saturation_limit_s, || shared.bound());
            shared.take(&outs, bar);
            let life = |o: &Outcome| match o.status {
                Status::Saturated | Status::Diverged => o.samples_run,
                Status::Kept | Status::Outranked => plan.samples,
            };
            let kept = outs.iter().filter(|_| keep_lifetimes);
            kept.map(|o| (o.index, life(o))).collect()
        })
        .collect()
}

/// The gain to bundle the rest of the grid along: the one over which the coarse
/// sub-grid's lifetimes change least (`order::steadiest_gain`); delta, the grid's own
/// order, when the coarse pass was cancelled.
fn bundle_gain(v: usize, picks: &[usize], coarse: &[(usize, usize)]) -> usize {
    if coarse.len() < picks.len().pow(4) {
        return 3;
    }
    let lifetimes: std::collections::HashMap<usize, usize> = coarse.iter().copied().collect();
    let at = |p: [usize; 4]| order::index_of(v, p.map(|j| picks[j]));
    order::steadiest_gain(picks.len(), |p| lifetimes[&at(p)] as f64)
}

/// Runs the sweep. `cancel` is polled between bundles.
pub fn run(exp: &Experiment, cfg: &SweepConfig, cancel: &AtomicBool) -> SweepResult {
    let t0 = Instant::now();
    let plan = Plan::new(exp);
    let v = cfg.values.len();
    let total = v * v * v * v;
    let shared = Shared::new(cfg.top);
    let bar = progress_bar(cfg.progress, total);
    let picks = order::coarse_picks(v);
    let coarse = order::coarse(v, &picks);
    let with = (&plan, cfg, &shared, &bar);
    let lifetimes = run_bundles(with, &coarse, true, cancel);
    let along = bundle_gain(v, &picks, &lifetimes);
    tracing::debug!(
        gain = ["alpha", "beta", "gamma", "delta"][along],
        "the rest bundled along"
    );
    for start in (0..v * v * v).step_by(order::SLAB) {
        if cancel.load(Ordering::Relaxed) {
            break;
        }
        let slab = start..(start + order::SLAB).min(v * v * v);
        run_bundles(
            with,
            &order::rest_slab(v, &picks, along, slab),
            false,
            cancel,
        );
    }
    bar.finish_and_clear();
    let ev = shared.evaluated.load(Ordering::Relaxed);
    let count = |k: usize| shared.counts[k].load(Ordering::Relaxed);
    SweepResult {
        best: shared.top.into_inner().expect("lock not poisoned").items(),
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

    /// Truth: an exhaustive evaluation. Every combination of a 5^4 grid run to its end with
    /// no bound (`evaluate` with an infinite bound, in grid order), the kept ones ranked:
    /// the sweep's top 10 must be those, in that order, with the same figures, whatever order
    /// its driver ran them in. With the lab's camera noise, set1's lanes saturate at different
    /// times and the driver bundles along another gain than delta (checked, so that the test
    /// covers the reordering).
    #[test]
    fn the_sweep_in_its_order_finds_what_an_exhaustive_one_does() {
        let mut f = formation::experiment::preset("set1").unwrap();
        f.noise = formation::sensing::NoiseParams::LAB;
        let exp = f.validate().unwrap();
        let values = formation::sweep::grid_values(5, 0.0, 1.0);
        let cfg = SweepConfig {
            values: values.clone(),
            top: 10,
            saturation_limit_s: 0.5,
            progress: false,
        };
        let plan = Plan::new(&exp);
        let shared = Shared::new(cfg.top);
        let (bar, never) = (ProgressBar::hidden(), AtomicBool::new(false));
        let picks = order::coarse_picks(5);
        let coarse = order::coarse(5, &picks);
        let lifetimes = run_bundles((&plan, &cfg, &shared, &bar), &coarse, true, &never);
        assert_ne!(bundle_gain(5, &picks, &lifetimes), 3, "bundled along delta");

        let got = run(&exp, &cfg, &never);
        let mut all = TopK::new(10);
        for chunk in (0..625).collect::<Vec<_>>().chunks(LANES) {
            let combos: Vec<(usize, Gains)> = chunk
                .iter()
                .map(|&i| (i, combination(&values, i)))
                .collect();
            for o in evaluate(&plan, &combos, 0.5, || f64::INFINITY) {
                all.offer(o);
            }
        }
        let key = |o: &Outcome| {
            (
                o.index,
                o.summed_error_norm.to_bits(),
                o.saturation_s.to_bits(),
            )
        };
        let want: Vec<_> = all.items().iter().map(key).collect();
        assert_eq!(got.best.iter().map(key).collect::<Vec<_>>(), want);
        assert_eq!(got.evaluated, 625);
    }

    /// The process's peak resident memory so far (VmHWM), bytes. The kernel sums its RSS
    /// counters per CPU lazily, so two reads may differ by a few pages either way.
    fn peak_bytes() -> u64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
        let kb: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
        kb * 1024
    }

    /// Truth: the order is made a slab at a time. The largest grid the CLI takes (200^4 =
    /// 1.6 billion combinations), cancelled before it starts, returns having evaluated
    /// nothing and with the process's peak memory grown by far less than the 12.8 GB that
    /// the grid's order made at once would take (the bound, 1 GB, leaves room for the
    /// tests running beside it).
    #[test]
    fn the_largest_grid_takes_the_memory_of_a_slab() {
        let exp = formation::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        let cfg = SweepConfig {
            values: formation::sweep::grid_values(200, 0.0, 1.0),
            top: 10,
            saturation_limit_s: 0.5,
            progress: false,
        };
        let before = peak_bytes();
        let r = run(&exp, &cfg, &AtomicBool::new(true));
        assert_eq!((r.evaluated, r.combinations), (0, 200usize.pow(4)));
        assert!(r.cancelled);
        // Saturating: a later read may come out a few pages below an earlier one (a fresh-clone
        // CI run read 16 KiB less, and the subtraction overflowed).
        let grown = peak_bytes().saturating_sub(before);
        assert!(grown < 1 << 30, "peak memory grew by {grown} bytes");
    }
}
