//! The figures the paper reports (its section 5), computed from a recorded run.
//! All of them use the true positions (the simulator knows them; the paper's camera was its
//! truth) against the reference at the sample's time.

use crate::experiment::Experiment;
use crate::safety::{self, Outcome};
use crate::sim::{sample_time, Record, RobotSample};

/// Error figures of one topology segment (Table 2).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SegmentMetrics {
    /// the topology's kind (`full`, `ring`, `tree`, `star`, `none`, `custom`)
    pub topology: String,
    /// when the segment starts, s
    pub start_s: f64,
    /// when it ends (the next segment's start, or the run's end), s
    pub end_s: f64,
    /// eq. 39 over the segment's samples, m
    pub mean_error_norm_m: f64,
    /// eq. 39 over the segment's last 10 s, m (Table 2's)
    pub last10s_mean_error_norm_m: f64,
}

/// The figures the paper reports for one run (summary.json's): the errors, saturation, the
/// safety filter's work and the recovery from a perturbation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// eq. 39: mean over samples and agents of ||xi_i - xi_iD||
    pub mean_error_norm_m: f64,
    /// mean over samples of the root mean square over agent pairs of
    /// ||(xi_i - xi_j) - (xi_iD - xi_jD)|| ([`shape_error`])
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
    /// the time at which the perturbed robot's recovery begins (start + robot_recovery_time_s)
    pub robot_recovered_at_s: Option<f64>,
    /// Table 2's figures per topology segment, in schedule order
    pub segments: Vec<SegmentMetrics>,
}

/// (1/n) sum_i ||e_i|| at every sample: the summand of eq. 39, summed in the kernel's order.
pub fn mean_error_series(rec: &Record) -> Vec<f64> {
    (0..rec.len()).map(|k| mean_error(rec.at(k))).collect()
}

/// (1/n) sum_i ||e_i|| of one sample.
fn mean_error(robots: &[RobotSample<f64>]) -> f64 {
    let mut s = 0.0;
    for r in robots {
        s += r.err_norm;
    }
    s / robots.len() as f64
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

/// The formation (shape) error of one sample: the root mean square over the n(n - 1)/2
/// pairs of ||e_i - e_j|| = ||(xi_i - xi_j) - (xi_iD - xi_jD)|| (0 for one robot).
///
/// Computed in O(n), not over the pairs: sum_{i<j} ||e_i - e_j||^2 = n sum_i ||e_i - e_mean||^2
/// (expand the square; the cross terms sum to zero about the mean). The paper leaves the
/// shape error undefined; the root mean square is the one that needs no pair loop (a mean of
/// the pairs' norms would be O(n^2) a sample: 5 s of a 10 s run at n = 1000).
pub fn shape_error(robots: &[RobotSample<f64>], dims: usize) -> f64 {
    let n = robots.len();
    if n < 2 {
        return 0.0;
    }
    let mut spread = 0.0;
    for d in 0..dims {
        let centre = robots.iter().map(|r| r.err[d]).sum::<f64>() / n as f64;
        for r in robots {
            let x = r.err[d] - centre;
            spread += x * x;
        }
    }
    let pairs = (n * (n - 1) / 2) as f64;
    (n as f64 * spread / pairs).sqrt()
}

/// Table 2's figures per topology segment from the mean error series.
fn segments(exp: &Experiment, series: &[f64]) -> Vec<SegmentMetrics> {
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
                .filter(|&k| sample_time(k, exp.rate_hz) >= end - 10.0);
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

/// A run's figures gathered one sample at a time: what a run needs to keep is O(n + K)
/// numbers (the mean error series, a few per robot), never the run itself.
#[derive(Clone, Debug)]
pub struct Tally {
    n: usize,
    dims: usize,
    /// wheels (and their limits) only on differential-drive robots
    ddr: bool,
    /// the mean error norm of every sample (eq. 39's summands)
    series: Vec<f64>,
    /// the first perturbed robot and its own error norm at every sample
    perturbed: Option<(usize, Vec<f64>)>,
    shape_sum: f64,
    min_distance: f64,
    points: Vec<[f64; 2]>,
    saturated: Vec<u64>,
    any_saturated: u64,
    active: Vec<u64>,
    infeasible: Vec<u64>,
}

impl Tally {
    /// An empty tally for a run of `exp`.
    pub fn new(exp: &Experiment) -> Tally {
        let n = exp.n;
        Tally {
            n,
            dims: exp.dims,
            ddr: exp.plant == crate::experiment::PlantKind::Ddr,
            series: Vec::with_capacity(exp.samples),
            perturbed: exp.perturbations.first().map(|p| (p.robot, vec![])),
            shape_sum: 0.0,
            min_distance: f64::INFINITY,
            points: Vec::with_capacity(n),
            saturated: vec![0; n],
            any_saturated: 0,
            active: vec![0; n],
            infeasible: vec![0; n],
        }
    }

    /// The tally of a whole recording.
    pub fn of(exp: &Experiment, rec: &Record) -> Tally {
        let mut t = Tally::new(exp);
        for k in 0..rec.len() {
            t.push(rec.at(k));
        }
        t
    }

    /// Takes the next sample: every robot's record, robot-major.
    pub fn push(&mut self, robots: &[RobotSample<f64>]) {
        self.series.push(mean_error(robots));
        if let Some((i, own)) = &mut self.perturbed {
            own.push(robots[*i].err_norm);
        }
        self.shape_sum += shape_error(robots, self.dims);
        // (one robot: no pair, `min_distance` is infinite and the minimum stays so)
        self.points.clear();
        self.points
            .extend(robots.iter().map(|r| [r.pos[0], r.pos[1]]));
        self.min_distance = self
            .min_distance
            .min(safety::min_distance(&mut self.points));
        let mut any = false;
        for (i, r) in robots.iter().enumerate() {
            let sat = self.ddr && r.saturated != 0.0;
            self.saturated[i] += sat as u64;
            any |= sat;
            match Outcome::of_code(r.safety as u32) {
                Outcome::Active => self.active[i] += 1,
                Outcome::Infeasible => self.infeasible[i] += 1,
                Outcome::Pass => {}
            }
        }
        self.any_saturated += any as u64;
    }

    /// The mean error norm of every sample so far.
    pub fn series(&self) -> &[f64] {
        &self.series
    }

    /// Every figure of the samples taken.
    pub fn finish(&self, exp: &Experiment) -> Metrics {
        let series = &self.series[..];
        let kk = series.len();
        let per_s = |c: &Vec<u64>| c.iter().map(|&c| c as f64 / exp.rate_hz).collect();
        let window = exp.perturbations.first().map(|p| (p.start_s, p.end_s));
        let after =
            |s: &[f64]| window.map_or((None, None), |(a, b)| recovery(s, exp.rate_hz, a, b));
        let (recovery_time_s, recovered_at_s) = after(series);
        let own = self.perturbed.as_ref().map_or(&[][..], |(_, o)| &o[..]);
        let (robot_recovery_time_s, robot_recovered_at_s) = after(own);
        Metrics {
            mean_error_norm_m: series.iter().sum::<f64>() / kk as f64,
            formation_error_m: self.shape_sum / kk as f64,
            final_error_norm_m: series.last().copied().unwrap_or(f64::NAN),
            saturation_s: per_s(&self.saturated),
            saturation_any_s: self.any_saturated as f64 / exp.rate_hz,
            min_distance_m: (self.n > 1).then_some(self.min_distance),
            safety_active_s: per_s(&self.active),
            safety_infeasible_samples: self.infeasible.clone(),
            recovery_time_s,
            recovered_at_s,
            robot_recovery_time_s,
            robot_recovered_at_s,
            segments: segments(exp, series),
        }
    }
}

/// Every figure of `exp` run in process, with nothing of the run kept.
pub fn of_run(exp: &Experiment) -> Metrics {
    let mut t = Tally::new(exp);
    let gains = crate::sim::LaneGains::of(&exp.gains);
    let done: Result<(), std::convert::Infallible> =
        crate::sim::simulate_each(exp, &gains, |_, rs, _| {
            t.push(rs);
            Ok(())
        });
    let Ok(()) = done;
    t.finish(exp)
}

/// Every figure of a recorded run.
pub fn compute(exp: &Experiment, rec: &Record) -> Metrics {
    Tally::of(exp, rec).finish(exp)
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

    /// set1's figures of samples of 4 robots apart on a line, `set(r, x)` giving robot i its
    /// value `rows[k][i]` at sample k.
    fn set1_tally(
        rows: &[[f64; 4]],
        set: impl Fn(&mut RobotSample<f64>, f64),
    ) -> (Experiment, Metrics) {
        let exp = crate::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        let mut t = Tally::new(&exp);
        for row in rows {
            let robots: Vec<_> = (0..4)
                .map(|i| {
                    let mut r = RobotSample {
                        pos: [i as f64, 0.0, 0.0, 0.0],
                        ..RobotSample::zero()
                    };
                    set(&mut r, row[i]);
                    r
                })
                .collect();
            t.push(&robots);
        }
        let m = t.finish(&exp);
        (exp, m)
    }

    /// Truth: counting by hand. On differential-drive robots (set1's) a sample counts
    /// towards a robot's saturation time when its wheels were saturated, and towards "any"
    /// when at least one robot's were; 30 Hz, so k samples are k / 30 s.
    #[test]
    fn saturation_is_counted_per_robot_and_for_any() {
        let flags = [
            [1.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0],
            [0.0; 4],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let (exp, m) = set1_tally(&flags, |r, x| r.saturated = x);
        assert_eq!(exp.plant, crate::experiment::PlantKind::Ddr);
        let want = [2.0, 1.0, 0.0, 1.0].map(|k| k / exp.rate_hz);
        assert_eq!(m.saturation_s, want);
        assert_eq!(m.saturation_any_s, 3.0 / exp.rate_hz);
    }

    /// Truth: by hand, (1/n) sum_i ||e_i|| of each sample pushed, in order (the summand of
    /// eq. 39, what error.png draws).
    #[test]
    fn the_series_is_each_samples_mean_error_norm() {
        let exp = crate::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        let mut t = Tally::new(&exp);
        for row in [[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 8.0], [0.5; 4]] {
            let robots: Vec<_> = row
                .iter()
                .map(|&e| RobotSample {
                    err_norm: e,
                    ..RobotSample::zero()
                })
                .collect();
            t.push(&robots);
        }
        assert_eq!(t.series(), [2.5, 2.0, 0.5]);
    }

    /// Truth: counting by hand. A sample counts towards a robot's safety-active time when
    /// the filter changed its command (code 1), and towards its infeasible samples when it
    /// stopped it (code 2).
    #[test]
    fn safety_outcomes_are_counted_per_robot() {
        let codes = [
            [1.0, 0.0, 2.0, 0.0],
            [1.0, 1.0, 2.0, 0.0],
            [0.0, 1.0, 1.0, 0.0],
        ];
        let (exp, m) = set1_tally(&codes, |r, x| r.safety = x);
        let want = [2.0, 2.0, 1.0, 0.0].map(|k| k / exp.rate_hz);
        assert_eq!(m.safety_active_s, want);
        assert_eq!(m.safety_infeasible_samples, [0, 0, 2, 0]);
    }
}
