//! The figures the paper reports (its section 5), computed from a recorded run.
//! All of them use the true positions (the simulator knows them; the paper's camera was its
//! truth) against the reference at the sample's time.

use crate::experiment::Experiment;
use crate::safety::{self, Outcome};
use crate::sim::Record;

/// Error figures of one topology segment (Table 2).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SegmentMetrics {
    pub topology: String,
    pub start_s: f64,
    pub end_s: f64,
    pub mean_error_norm_m: f64,
    pub last10s_mean_error_norm_m: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// eq. 39: mean over samples and agents of ||xi_i - xi_iD||
    pub mean_error_norm_m: f64,
    /// mean over samples and agent pairs of ||(xi_i - xi_j) - (xi_iD - xi_jD)||
    pub formation_error_m: f64,
    /// mean over agents of ||xi_i - xi_iD|| at the last sample
    pub final_error_norm_m: f64,
    /// per robot: time with a wheel at its limit (samples x dt)
    pub saturation_s: Vec<f64>,
    /// time during which at least one robot was at its limit (the sweep's constraint)
    pub saturation_any_s: f64,
    /// the smallest distance between two robot centres over the run (true positions), m;
    /// None with one robot
    pub min_distance_m: Option<f64>,
    /// per robot: time its wheels executed a command the safety filter changed (samples x dt)
    pub safety_active_s: Vec<f64>,
    /// per robot: samples its wheels were stopped because no command met the constraints
    pub safety_infeasible_samples: Vec<u64>,
    /// from the first perturbation's start until the mean error norm stays below
    /// max(2 x its mean over the 5 s before, 1 mm) for 2 s; None without a perturbation or
    /// when the run ends first
    pub recovery_time_s: Option<f64>,
    /// the time at which that recovery begins (start + recovery_time_s)
    pub recovered_at_s: Option<f64>,
    /// the same rule on the perturbed robot's own error norm (the consensus spreads one
    /// robot's error over its neighbours, so the mean alone can hide how fast it comes back)
    pub robot_recovery_time_s: Option<f64>,
    pub robot_recovered_at_s: Option<f64>,
    pub segments: Vec<SegmentMetrics>,
}

/// (1/n) sum_i ||e_i|| at every sample: the summand of eq. 39, summed in the kernel's order.
pub fn mean_error_series(rec: &Record) -> Vec<f64> {
    (0..rec.len())
        .map(|k| {
            let mut s = 0.0;
            for r in rec.at(k) {
                s += r.err_norm;
            }
            s / rec.n as f64
        })
        .collect()
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut c) = (0.0, 0usize);
    for x in xs {
        s += x;
        c += 1;
    }
    if c == 0 {
        f64::NAN
    } else {
        s / c as f64
    }
}

/// Mean over samples and agent pairs of ||(xi_i - xi_j) - (xi_iD - xi_jD)|| (0 for one robot).
fn formation_error(rec: &Record) -> f64 {
    let n = rec.n;
    if n < 2 {
        return 0.0;
    }
    mean((0..rec.len()).flat_map(|k| {
        let at = rec.at(k);
        (0..n).flat_map(move |i| {
            (i + 1..n).map(move |j| {
                let mut sq = 0.0;
                for d in 0..rec.dims {
                    let x = at[i].err[d] - at[j].err[d];
                    sq += x * x;
                }
                sq.sqrt()
            })
        })
    }))
}

/// Table 2's figures per topology segment from the mean error series.
fn segments(exp: &Experiment, rec: &Record, series: &[f64]) -> Vec<SegmentMetrics> {
    let segs = &exp.schedule.segments;
    segs.iter()
        .enumerate()
        .map(|(s, seg)| {
            let end = segs.get(s + 1).map_or(exp.duration_s, |x| x.start_s);
            let in_seg: Vec<usize> = (0..series.len())
                .filter(|&k| exp.schedule.segment_at_sample(k, exp.rate_hz) == s)
                .collect();
            let last10 = in_seg
                .iter()
                .copied()
                .filter(|&k| rec.time(k) >= end - 10.0);
            SegmentMetrics {
                topology: seg.topology.name().to_string(),
                start_s: seg.start_s,
                end_s: end,
                mean_error_norm_m: mean(in_seg.iter().map(|&k| series[k])),
                last10s_mean_error_norm_m: mean(last10.map(|k| series[k])),
            }
        })
        .collect()
}

/// Every figure of a recorded run.
pub fn compute(exp: &Experiment, rec: &Record) -> Metrics {
    let series = mean_error_series(rec);
    let kk = series.len();
    let mut total = 0.0;
    for &s in &series {
        total += s;
    }
    let mean_error_norm_m = total / kk as f64;

    let formation_error_m = formation_error(rec);
    let segments = segments(exp, rec, &series);

    let (recovery_time_s, recovered_at_s) = match exp.perturbations.first() {
        Some(p) => recovery(&series, exp.rate_hz, p.start_s, p.end_s),
        None => (None, None),
    };
    let (robot_recovery_time_s, robot_recovered_at_s) = match exp.perturbations.first() {
        Some(p) => {
            let own: Vec<f64> = (0..kk).map(|k| rec.at(k)[p.robot].err_norm).collect();
            recovery(&own, exp.rate_hz, p.start_s, p.end_s)
        }
        None => (None, None),
    };

    Metrics {
        mean_error_norm_m,
        formation_error_m,
        final_error_norm_m: series.last().copied().unwrap_or(f64::NAN),
        saturation_s: rec
            .saturated_samples
            .iter()
            .map(|c| c / exp.rate_hz)
            .collect(),
        saturation_any_s: rec.any_saturated_samples / exp.rate_hz,
        min_distance_m: min_distance(rec),
        safety_active_s: safety_count(rec, Outcome::Active)
            .iter()
            .map(|&c| c as f64 / exp.rate_hz)
            .collect(),
        safety_infeasible_samples: safety_count(rec, Outcome::Infeasible),
        recovery_time_s,
        recovered_at_s,
        robot_recovery_time_s,
        robot_recovered_at_s,
        segments,
    }
}

/// The smallest distance between two robots' true positions (x, y) over the run.
pub fn min_distance(rec: &Record) -> Option<f64> {
    if rec.n < 2 {
        return None;
    }
    let mut points = Vec::with_capacity(rec.n);
    let mut best = f64::INFINITY;
    for k in 0..rec.len() {
        points.clear();
        points.extend(rec.at(k).iter().map(|r| [r.pos[0], r.pos[1]]));
        best = best.min(safety::min_distance(&mut points));
    }
    Some(best)
}

/// Per robot: the samples whose command in force had the safety filter's outcome `o`.
pub fn safety_count(rec: &Record, o: Outcome) -> Vec<u64> {
    let mut c = vec![0; rec.n];
    for k in 0..rec.len() {
        for (i, r) in rec.at(k).iter().enumerate() {
            c[i] += (Outcome::of_code(r.safety as u32) == o) as u64;
        }
    }
    c
}

/// Recovery after a perturbation over (start, end): the first sample t >= end from which the
/// mean error norm stays below the threshold for 2 s; returns (t - start, t).
pub fn recovery(series: &[f64], rate_hz: f64, start: f64, end: f64) -> (Option<f64>, Option<f64>) {
    let t = |k: usize| k as f64 / rate_hz;
    let before: Vec<f64> = (0..series.len())
        .filter(|&k| t(k) >= start - 5.0 && t(k) < start)
        .map(|k| series[k])
        .collect();
    let thr = if before.is_empty() {
        1e-3
    } else {
        (2.0 * before.iter().sum::<f64>() / before.len() as f64).max(1e-3)
    };
    let hold = (2.0 * rate_hz).round() as usize;
    let first = (0..series.len()).find(|&k| t(k) >= end);
    let Some(first) = first else {
        return (None, None);
    };
    let mut run = 0usize;
    for (k, &x) in series.iter().enumerate().skip(first) {
        if x < thr {
            run += 1;
            if run > hold {
                let k0 = k - hold;
                return (Some(t(k0) - start), Some(t(k0)));
            }
        } else {
            run = 0;
        }
    }
    (None, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: a hand-made series that exceeds the threshold until sample 100 exactly.
    #[test]
    fn recovery_finds_the_first_sample_of_a_two_second_calm() {
        let rate = 10.0;
        let mut s = vec![0.001; 400];
        for (k, x) in s.iter_mut().enumerate() {
            if (50..100).contains(&k) {
                *x = 0.05;
            }
        }
        s[120] = 0.05; // a blip: calm restarts at 121
        let (rt, at) = recovery(&s, rate, 5.0, 6.0);
        assert_eq!(at, Some(12.1));
        assert!((rt.unwrap() - 7.1).abs() < 1e-12);
    }

    /// A series at `pre` for the 5 s before a perturbation at 5-6 s, then `after`.
    fn series(pre: f64, after: f64) -> Vec<f64> {
        (0..300)
            .map(|k| {
                if k < 50 {
                    pre
                } else if k < 60 {
                    1.0
                } else {
                    after
                }
            })
            .collect()
    }

    /// Truth: the rule's threshold is max(2 x the pre-perturbation mean, 1 mm), exactly: just
    /// below it is calm at once (recovered at the end of the perturbation), just above it is
    /// never calm.
    #[test]
    fn recovery_threshold_is_twice_the_calm_mean_with_a_1_mm_floor() {
        let r = |pre, after| recovery(&series(pre, after), 10.0, 5.0, 6.0);
        assert_eq!(r(0.004, 0.0079), (Some(1.0), Some(6.0)));
        assert_eq!(r(0.004, 0.0081), (None, None), "never recovers");
        // 2 x 0.1 mm is below the floor: the threshold is 1 mm
        assert_eq!(r(0.0001, 0.00099), (Some(1.0), Some(6.0)));
        assert_eq!(r(0.0001, 0.00101), (None, None));
        // the mean of the 5 s before (one spike raises it: (49 x 0.004 + 0.2) / 50 = 0.00792,
        // threshold 0.01584), not a typical value of them (0.004: threshold 0.008)
        let mut s = series(0.004, 0.0081);
        s[49] = 0.2;
        assert_eq!(recovery(&s, 10.0, 5.0, 6.0), (Some(1.0), Some(6.0)));
    }

    /// Truth: calm means 2 s of samples below the threshold, both ends included (21 samples at
    /// 10 Hz): a calm of 20 samples, then a blip, does not count; 21 do.
    #[test]
    fn recovery_needs_two_whole_seconds_of_calm() {
        let mut s = series(0.004, 0.001);
        s[80] = 1.0; // calm 60..=79: 20 samples
        let (_, at) = recovery(&s, 10.0, 5.0, 6.0);
        assert_eq!(at, Some(8.1));
        let mut s = series(0.004, 0.001);
        s[81] = 1.0; // calm 60..=80: 21 samples
        let (_, at) = recovery(&s, 10.0, 5.0, 6.0);
        assert_eq!(at, Some(6.0));
    }
}
