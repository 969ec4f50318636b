//! The paper's gain search (section 5.1.2), as pure computation: the grid, and the
//! evaluation of a bundle of gain combinations through the same kernel `simulate` runs.
//!
//! Speed comes from doing less, never from a cheaper model:
//! - the reference, camera noise, perturbations and topology schedule are computed once per
//!   sweep ([`Plan`]) and shared by every combination;
//! - [`LANES`] combinations advance side by side in SIMD lanes;
//! - a combination is abandoned as soon as it cannot be kept: its saturation time reached the
//!   limit, or its running sum of error norms (which only grows) passed the worst of the best
//!   K found so far, or it diverged.
//!
//! The parallel driver (threads, progress, Ctrl-C) lives in the `supervisor` binary.

// Loops index lanes are indexed across parallel arrays (status, cost, saturation).
#![allow(clippy::needless_range_loop)]
use crate::isa::Isa;
use crate::lane::Lanes;
use crate::sim::{Batch, LaneGains, Plan};
use crate::stability::Gains;

/// Combinations per bundle: 16 doubles, two AVX-512 registers, four AVX2 ones. Wider than
/// one register on purpose: a step's work that is not lane arithmetic (the plan's tables and
/// their indices, the neighbour lists, the loops' counters and branches) is done once per
/// bundle, so more lanes share it; the cost is dead lanes (a bundle steps until its last lane
/// ends), which the sweep's order keeps few (`supervisor::sweep::order`).
pub const LANES: usize = 16;

/// How often (in samples) a bundle checks whether its lanes can be abandoned.
const CHECK_EVERY: usize = 16;

/// `count` values in the open interval (lo, hi): lo + (hi - lo) k / (count + 1), k = 1..count.
/// With (0, 1) and 30 values this is the grid of the numpy peer (k / 31).
pub fn grid_values(count: usize, lo: f64, hi: f64) -> Vec<f64> {
    (1..=count)
        .map(|k| lo + (hi - lo) * k as f64 / (count + 1) as f64)
        .collect()
}

/// Combination `index` of the grid, alpha varying slowest, delta fastest.
pub fn combination(values: &[f64], index: usize) -> Gains {
    let v = values.len();
    Gains {
        alpha: values[index / (v * v * v)],
        beta: values[(index / (v * v)) % v],
        gamma: values[(index / v) % v],
        delta: values[index % v],
    }
}

/// Why a combination ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// ran to the end within the saturation limit
    Kept,
    /// wheels at their limit for `limit` seconds or more
    Saturated,
    /// summed error already above the K-th best: it cannot be in the top K
    Outranked,
    /// the error stopped being a finite number
    Diverged,
}

/// One gain combination's result: how it ended and what it cost.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Outcome {
    /// its index in the grid ([`combination`])
    pub index: usize,
    /// its gains
    pub gains: Gains,
    /// why it ended
    pub status: Status,
    /// sum over samples of (1/n) sum_i ||e_i|| (the paper's "error norm summation"), so far
    pub summed_error_norm: f64,
    /// summed_error_norm / samples, as `simulate` reports it, when kept
    pub mean_error_norm_m: f64,
    /// time with any robot at a wheel limit, so far
    pub saturation_s: f64,
    /// samples simulated before it ended
    pub samples_run: usize,
}

/// Simulates up to [`LANES`] combinations of one plan together. `bound()` gives the current
/// K-th best summed error (infinity while fewer than K are kept); it is read as the run goes.
/// Runs on the widest vector instructions this CPU has (the same bits on any, `isa.rs`).
pub fn evaluate(
    plan: &Plan,
    combos: &[(usize, Gains)],
    saturation_limit_s: f64,
    bound: impl Fn() -> f64,
) -> Vec<Outcome> {
    evaluate_on(Isa::best(), plan, combos, saturation_limit_s, &bound)
}

/// [`evaluate`] on the instruction set `isa`, which this CPU must have (panics otherwise).
pub fn evaluate_on(
    isa: Isa,
    plan: &Plan,
    combos: &[(usize, Gains)],
    saturation_limit_s: f64,
    bound: &dyn Fn() -> f64,
) -> Vec<Outcome> {
    assert!(
        isa.available(),
        "{} is not available on this CPU",
        isa.name()
    );
    match isa {
        // SAFETY: the CPU has the instructions (checked just above).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { evaluate_avx2(plan, combos, saturation_limit_s, bound) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { evaluate_avx512(plan, combos, saturation_limit_s, bound) },
        _ => evaluate_lanes(plan, combos, saturation_limit_s, bound),
    }
}

/// The kernel compiled again with AVX2: what it inlines (the whole step but the safety
/// filter's per-lane search, which runs as compiled for the build) takes the set's registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn evaluate_avx2(p: &Plan, c: &[(usize, Gains)], s: f64, b: &dyn Fn() -> f64) -> Vec<Outcome> {
    evaluate_lanes(p, c, s, b)
}

/// The kernel compiled again with AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn evaluate_avx512(p: &Plan, c: &[(usize, Gains)], s: f64, b: &dyn Fn() -> f64) -> Vec<Outcome> {
    evaluate_lanes(p, c, s, b)
}

#[inline(always)]
fn evaluate_lanes(
    plan: &Plan,
    combos: &[(usize, Gains)],
    saturation_limit_s: f64,
    bound: &dyn Fn() -> f64,
) -> Vec<Outcome> {
    assert!(!combos.is_empty() && combos.len() <= LANES);
    let lane = |f: fn(&Gains) -> f64| {
        let mut a = [f(&combos[0].1); LANES];
        for (l, c) in combos.iter().enumerate() {
            a[l] = f(&c.1);
        }
        Lanes(a)
    };
    let gains = LaneGains {
        alpha: lane(|g| g.alpha),
        beta: lane(|g| g.beta),
        gamma: lane(|g| g.gamma),
        delta: lane(|g| g.delta),
    };
    let mut batch: Batch<Lanes<LANES>> = Batch::new(plan, gains);
    let mut cost = Lanes([0.0; LANES]);
    let mut sat = Lanes([0.0; LANES]);
    let mut status: [Option<(Status, usize)>; LANES] = [None; LANES];
    let used = combos.len();
    let sat_limit_samples = saturation_limit_s * plan.rate_hz;
    for k in 0..plan.samples {
        let o = batch.step::<false>(plan, &mut []);
        cost = cost + o.mean_err;
        sat = sat + o.any_saturated;
        if (k + 1) % CHECK_EVERY == 0 || k + 1 == plan.samples {
            let b = bound();
            let mut alive = 0;
            for l in 0..used {
                if status[l].is_some() {
                    continue;
                }
                let c = cost.0[l];
                let why = if !c.is_finite() {
                    Some(Status::Diverged)
                } else if sat.0[l] >= sat_limit_samples - 1e-9 {
                    Some(Status::Saturated)
                } else if c > b {
                    Some(Status::Outranked)
                } else {
                    None
                };
                match why {
                    Some(s) => status[l] = Some((s, k + 1)),
                    None => alive += 1,
                }
            }
            if alive == 0 {
                break;
            }
        }
    }
    (0..used)
        .map(|l| {
            let (st, run) = status[l].unwrap_or((Status::Kept, plan.samples));
            Outcome {
                index: combos[l].0,
                gains: combos[l].1,
                status: st,
                summed_error_norm: cost.0[l],
                mean_error_norm_m: if st == Status::Kept {
                    cost.0[l] / plan.samples as f64
                } else {
                    f64::NAN
                },
                saturation_s: sat.0[l] / plan.rate_hz,
                samples_run: run,
            }
        })
        .collect()
}

/// The best K kept outcomes: ranked by summed error, then by index. A heap of at most K
/// with the worst on top, so that an offer costs O(log K) whatever K (a sweep may be asked
/// for its whole grid ranked: 810,000), and the best so far beside it.
#[derive(Clone, Debug)]
pub struct TopK {
    k: usize,
    heap: std::collections::BinaryHeap<Ranked>,
    best: Option<Outcome>,
}

/// An outcome ordered by its rank: (summed error, index), lower is better.
#[derive(Clone, Copy, Debug)]
struct Ranked(Outcome);

impl Ranked {
    fn key(&self) -> (f64, usize) {
        (self.0.summed_error_norm, self.0.index)
    }
}

impl Ord for Ranked {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        let ((a, i), (b, j)) = (self.key(), o.key());
        a.total_cmp(&b).then(i.cmp(&j))
    }
}

impl PartialOrd for Ranked {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl PartialEq for Ranked {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o).is_eq()
    }
}

impl Eq for Ranked {}

impl TopK {
    /// An empty ranking that keeps the best `k` (at least 1).
    pub fn new(k: usize) -> Self {
        TopK {
            k: k.max(1),
            heap: Default::default(),
            best: None,
        }
    }

    /// Takes `o` if it is kept and ranks among the best K so far.
    pub fn offer(&mut self, o: Outcome) {
        if o.status != Status::Kept {
            return;
        }
        let r = Ranked(o);
        if self.heap.len() == self.k {
            match self.heap.peek() {
                Some(worst) if r < *worst => {
                    self.heap.pop();
                }
                _ => return,
            }
        }
        if self.best.is_none_or(|b| r < Ranked(b)) {
            self.best = Some(o);
        }
        self.heap.push(r);
    }

    /// The K-th best summed error, or infinity while fewer than K are kept.
    pub fn bound(&self) -> f64 {
        match self.heap.peek() {
            Some(worst) if self.heap.len() == self.k => worst.0.summed_error_norm,
            _ => f64::INFINITY,
        }
    }

    /// The best so far.
    pub fn best(&self) -> Option<&Outcome> {
        self.best.as_ref()
    }

    /// The best K so far, best first.
    pub fn items(&self) -> Vec<Outcome> {
        let mut v: Vec<Ranked> = self.heap.iter().copied().collect();
        v.sort();
        v.into_iter().map(|r| r.0).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::preset;
    use crate::metrics;
    use crate::sim::simulate;

    #[test]
    fn grid_matches_the_peer_and_indexes_all_combinations() {
        let v = grid_values(30, 0.0, 1.0);
        assert_eq!(v.len(), 30);
        assert!((v[0] - 1.0 / 31.0).abs() < 1e-15 && (v[29] - 30.0 / 31.0).abs() < 1e-15);
        let g = combination(&v, 30 * 30 * 30 * 30 - 1);
        assert_eq!((g.alpha, g.delta), (v[29], v[29]));
        let g = combination(&v, 1 + 30 * 2 + 900 * 3 + 27000 * 4);
        assert_eq!(
            (g.alpha, g.beta, g.gamma, g.delta),
            (v[4], v[3], v[2], v[1])
        );
    }

    /// Truth by hand: three values strictly inside (0.4, 1.2) split it into four equal steps
    /// of 0.2, so they are 0.6, 0.8, 1.0 (a range that does not start at 0 tells `hi - lo`
    /// from `hi + lo`).
    #[test]
    fn grid_of_a_range_away_from_zero_splits_it_evenly() {
        let v = grid_values(3, 0.4, 1.2);
        for (got, want) in v.iter().zip([0.6, 0.8, 1.0]) {
            assert!((got - want).abs() < 1e-15, "{v:?}");
        }
        assert_eq!(v.len(), 3);
    }

    /// Truth: `simulate` of the same experiment with those gains. The kernel is the same and
    /// runs the same IEEE operations in the same order, so the figures agree to the bit, on
    /// every instruction set this CPU has (`isa.rs`: none of them changes a bit). set1 and
    /// set3 have the lab's camera (noise, drops, latency, filtered velocity); `swap` has the
    /// safety filter on.
    #[test]
    fn sweep_figures_equal_simulate_for_the_same_gains() {
        let isas: Vec<Isa> = Isa::ALL.into_iter().filter(|i| i.available()).collect();
        for (name, isa) in ["set1", "set3", "swap"]
            .into_iter()
            .flat_map(|n| isas.iter().map(move |&i| (n, i)))
        {
            let mut f = preset(name).unwrap();
            f.duration_s = 45.0;
            let exp = f.validate().unwrap();
            let plan = Plan::new(&exp);
            let v = grid_values(5, 0.0, 1.0);
            let combos: Vec<(usize, Gains)> = [17usize, 300, 451, 624, 8, 99, 211]
                .iter()
                .map(|&i| (i, combination(&v, i)))
                .collect();
            let outs = evaluate_on(isa, &plan, &combos, 1e9, &|| f64::INFINITY);
            for o in outs {
                let mut e = exp.clone();
                e.gains = o.gains;
                let m = metrics::compute(&e, &simulate(&e));
                assert_eq!(o.status, Status::Kept);
                assert_eq!(
                    o.mean_error_norm_m.to_bits(),
                    m.mean_error_norm_m.to_bits(),
                    "{name} on {isa:?}: {:?}",
                    o.gains
                );
                assert_eq!(o.saturation_s, m.saturation_any_s);
            }
        }
    }

    /// Truth: `simulate_plan`'s summed error norm C of one combination, over a run whose
    /// length is not a multiple of `CHECK_EVERY`. Under a bound just below C the lane is
    /// still inside it at the last periodic check (its error adds up after it) and outranked
    /// at the run's last sample: the final check is made. (Without it, it was kept.)
    #[test]
    fn the_last_sample_is_a_check() {
        let mut f = preset("set1").unwrap();
        f.duration_s = (10 * CHECK_EVERY + 7) as f64 / f.rate_hz;
        let exp = f.validate().unwrap();
        let plan = Plan::new(&exp);
        assert_ne!(plan.samples % CHECK_EVERY, 0);
        let g = exp.gains;
        let rec = crate::sim::simulate_plan(&plan, &LaneGains::of(&g));
        let c: f64 = (0..plan.samples)
            .map(|k| rec.at(k).iter().map(|r| r.err_norm).sum::<f64>() / plan.n as f64)
            .sum();
        let outs = evaluate(&plan, &[(0, g)], 1e9, || c * (1.0 - 1e-9));
        assert_eq!(outs[0].status, Status::Outranked, "{outs:?}");
        assert_eq!(outs[0].samples_run, plan.samples);
    }

    /// Truth: the exhaustive ranking orders ties by index (`TopK`), and the combinations
    /// are evaluated in any order (rayon). A combination whose summed error equals the K-th
    /// best's exactly may have the lower index and then belongs in the top K: a tie with the
    /// bound is not outranked.
    #[test]
    fn a_tie_with_the_bound_is_kept_and_ranks_by_index() {
        let mut f = preset("set1").unwrap();
        f.duration_s = 5.0;
        let exp = f.validate().unwrap();
        let plan = Plan::new(&exp);
        let g = exp.gains;
        let first = evaluate(&plan, &[(5, g)], 1e9, || f64::INFINITY);
        let mut top = TopK::new(1);
        top.offer(first[0]);
        let bound = top.bound();
        assert_eq!(bound, first[0].summed_error_norm);
        // the same gains under a lower index: the same arithmetic, the same sum to the bit
        let again = evaluate(&plan, &[(2, g)], 1e9, || bound);
        assert_eq!(again[0].status, Status::Kept, "{again:?}");
        assert_eq!(again[0].summed_error_norm.to_bits(), bound.to_bits());
        top.offer(again[0]);
        assert_eq!(top.items()[0].index, 2);
    }

    /// Truth: the check schedule. A bundle looks at its lanes every `CHECK_EVERY` samples and
    /// at the last: a lane abandoned (outranked under a tight bound, or saturated under a
    /// tight limit) has run a whole number of check periods, a kept one every sample.
    #[test]
    fn lanes_are_abandoned_only_at_the_checks() {
        let mut f = preset("set1").unwrap();
        f.duration_s = 20.0;
        f.start_at_slots(true).unwrap(); // off the slots: some gains saturate the wheels
        let exp = f.validate().unwrap();
        let plan = Plan::new(&exp);
        let v = grid_values(5, 0.0, 1.0);
        let combos: Vec<(usize, Gains)> =
            (0..8).map(|i| (i * 70, combination(&v, i * 70))).collect();
        for (limit, bound, want) in [
            (1e9, 1e-3, Status::Outranked),
            (1e-9, f64::INFINITY, Status::Saturated),
            (1e9, f64::INFINITY, Status::Kept),
        ] {
            let outs = evaluate(&plan, &combos, limit, || bound);
            assert!(outs.iter().any(|o| o.status == want), "{want:?}: {outs:?}");
            if want != Status::Kept {
                // abandoned at a check before the end (checks only at the end survived)
                assert!(
                    outs.iter().any(|o| o.samples_run < plan.samples),
                    "{outs:?}"
                );
            }
            for o in &outs {
                if o.status == Status::Kept {
                    assert_eq!(o.samples_run, plan.samples, "{o:?}");
                } else {
                    let at_a_check =
                        o.samples_run % CHECK_EVERY == 0 || o.samples_run == plan.samples;
                    assert!(
                        at_a_check,
                        "abandoned after {} samples: {o:?}",
                        o.samples_run
                    );
                }
            }
        }
    }

    // Equivalent mutants (cargo-mutants), which no test can kill: either of `offer`'s `<`
    // (against the worst kept, against the best) made `<=` differs only for an outcome whose
    // (summed error, index) equals a kept one's, and then swaps it for its equal; the sweep
    // offers each combination's index once.
    #[test]
    fn top_k_keeps_the_lowest_and_reports_its_bound() {
        let mk = |i: usize, c: f64| Outcome {
            index: i,
            gains: Gains::PAPER,
            status: Status::Kept,
            summed_error_norm: c,
            mean_error_norm_m: c,
            saturation_s: 0.0,
            samples_run: 1,
        };
        let mut t = TopK::new(2);
        assert_eq!(t.bound(), f64::INFINITY);
        t.offer(mk(0, 3.0));
        t.offer(mk(1, 1.0));
        t.offer(mk(2, 2.0));
        t.offer(Outcome {
            status: Status::Saturated,
            ..mk(3, 0.1)
        });
        assert_eq!(
            t.items().iter().map(|o| o.index).collect::<Vec<_>>(),
            vec![1, 2]
        );
        assert_eq!(t.bound(), 2.0);
    }

    /// Truth: the definition, sort and cut. Outcomes with many ties (summed errors drawn
    /// from 20 values), some offered twice and some not kept, offered in a scrambled order
    /// to a top K for K = 1, 7, 100 and more than were offered: the items are the kept ones
    /// sorted by (summed error, index) and cut to K, the bound the K-th summed error (or
    /// infinity), the best the first. Then the whole of a 30^4 grid ranked (K = 810,000),
    /// which a sorted insertion (the code before) would take about an hour for: 810,000
    /// inserts moving half a list of 88-byte outcomes each.
    #[test]
    fn top_k_is_sort_and_cut_for_any_k() {
        let mk = |i: usize, c: f64, kept: bool| Outcome {
            index: i,
            gains: Gains::PAPER,
            status: if kept {
                Status::Kept
            } else {
                Status::Outranked
            },
            summed_error_norm: c,
            mean_error_norm_m: c,
            saturation_s: 0.0,
            samples_run: 1,
        };
        let mut x = 12345u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 33) as usize
        };
        let offers: Vec<Outcome> = (0..500)
            .map(|_| {
                let i = next() % 300;
                mk(i, (next() % 20) as f64 * 0.5, next() % 5 != 0)
            })
            .collect();
        for k in [1, 7, 100, 1000] {
            let mut t = TopK::new(k);
            for o in &offers {
                t.offer(*o);
            }
            let mut want: Vec<(f64, usize)> = offers
                .iter()
                .filter(|o| o.status == Status::Kept)
                .map(|o| (o.summed_error_norm, o.index))
                .collect();
            want.sort_by(|a, b| a.partial_cmp(b).unwrap());
            want.truncate(k);
            let got: Vec<(f64, usize)> = t
                .items()
                .iter()
                .map(|o| (o.summed_error_norm, o.index))
                .collect();
            assert_eq!(got, want, "k {k}");
            let bound = if want.len() == k {
                want[k - 1].0
            } else {
                f64::INFINITY
            };
            assert_eq!(t.bound(), bound, "k {k}");
            assert_eq!(
                t.best().map(|o| (o.summed_error_norm, o.index)),
                want.first().copied()
            );
        }
        let n = 30usize.pow(4);
        let mut all = TopK::new(n);
        for i in 0..n {
            all.offer(mk(i, ((i * 7919) % 1000) as f64, true));
        }
        let items = all.items();
        assert_eq!(items.len(), n);
        assert!(items
            .windows(2)
            .all(|w| (w[0].summed_error_norm, w[0].index) < (w[1].summed_error_norm, w[1].index)));
    }
}
