//! Fitting the lab model to a recording: the error statistics a run leaves behind, a
//! candidate set of sensing and robot parameters, and how far a candidate's statistics are
//! from a recording's. (`supervisor fit` runs the candidates of a grid and ranks them.)
//!
//! The statistics, each a mean over robots and samples of the recorded columns:
//! - the mean error norm (eq. 39): how far the robots are from their slots;
//! - the error's change over one sample and over a third of a second (RMS): what the
//!   camera's noise leaves in the path, seen through the filter and the delays;
//! - the same of the commanded acceleration: the noise the law passes on, which the velocity
//!   filter's time constant sets, and its slower part, which the delays shape.
//!
//! A candidate's statistics vary with the camera's seed; a recording is one seed. The
//! distance counts each statistic's difference in units of its spread over the candidate's
//! seeds, so that the mean error norm (which one seed moves by several percent) weighs less
//! than the jitters (which it hardly moves).
//!
//! Camera latency and radio latency are not told apart by a recording (one frame of each is
//! the same loop as two frames of camera latency, to the bit): the fit varies the camera's
//! and keeps the experiment's radio latency.

use crate::experiment::Experiment;
use crate::sensing::VelocitySource;
use crate::sim::Record;

/// A run's error statistics (SI units).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// eq. 39: the mean over robots and samples of the error norm, m
    pub mean_error_norm_m: f64,
    /// RMS of the error's change over one sample
    pub error_jitter_m: f64,
    /// RMS of the error's change over `SLOW` samples
    pub error_drift_m: f64,
    /// RMS of the commanded acceleration's change over one sample
    pub command_jitter_m_s2: f64,
    /// RMS of the commanded acceleration's change over `SLOW` samples
    pub command_drift_m_s2: f64,
}

/// One robot at one sample, as far as the statistics go: error (ex, ey) and commanded
/// acceleration (ux, uy).
pub type ErrorSample = [f64; 4];

/// The longer of the two spans the changes are taken over, samples (a third of a second at
/// 30 Hz: the scale of the loop's delays and filter).
pub const SLOW: usize = 10;

/// RMS over robots and samples of the change of columns `c..c + 2` over `span` samples.
fn rms_change(n: usize, samples: &[ErrorSample], c: usize, span: usize) -> f64 {
    let len = samples.len() / n.max(1);
    let mut sum = 0.0;
    for k in span..len {
        for i in 0..n {
            let (s, p) = (&samples[k * n + i], &samples[(k - span) * n + i]);
            sum += (s[c] - p[c]).powi(2) + (s[c + 1] - p[c + 1]).powi(2);
        }
    }
    (sum / (n * len.saturating_sub(span)).max(1) as f64).sqrt()
}

impl ErrorStats {
    /// From `samples[k * n + i]`.
    pub fn of(n: usize, samples: &[ErrorSample]) -> ErrorStats {
        let norm: f64 = samples.iter().map(|s| s[0].hypot(s[1])).sum();
        ErrorStats {
            mean_error_norm_m: norm / samples.len().max(1) as f64,
            error_jitter_m: rms_change(n, samples, 0, 1),
            error_drift_m: rms_change(n, samples, 0, SLOW),
            command_jitter_m_s2: rms_change(n, samples, 2, 1),
            command_drift_m_s2: rms_change(n, samples, 2, SLOW),
        }
    }

    /// From a recorded run: its errors (ex, ey) and commanded accelerations (ux, uy).
    pub fn of_record(rec: &Record) -> ErrorStats {
        let samples: Vec<ErrorSample> = rec
            .samples
            .iter()
            .map(|s| [s.err[0], s.err[1], s.u[0], s.u[1]])
            .collect();
        ErrorStats::of(rec.n, &samples)
    }

    fn as_array(&self) -> [f64; 5] {
        [
            self.mean_error_norm_m,
            self.error_jitter_m,
            self.error_drift_m,
            self.command_jitter_m_s2,
            self.command_drift_m_s2,
        ]
    }

    fn from_array(a: [f64; 5]) -> ErrorStats {
        ErrorStats {
            mean_error_norm_m: a[0],
            error_jitter_m: a[1],
            error_drift_m: a[2],
            command_jitter_m_s2: a[3],
            command_drift_m_s2: a[4],
        }
    }

    /// The mean and the sample standard deviation of several runs' statistics (one
    /// candidate under several seeds); the deviation is 0 for one run.
    pub fn spread(all: &[ErrorStats]) -> (ErrorStats, ErrorStats) {
        let k = all.len().max(1) as f64;
        let mut mean = [0.0; 5];
        let mut var = [0.0; 5];
        for s in all {
            for (m, x) in mean.iter_mut().zip(s.as_array()) {
                *m += x / k;
            }
        }
        for s in all {
            for ((v, m), x) in var.iter_mut().zip(mean).zip(s.as_array()) {
                *v += (x - m).powi(2) / (k - 1.0).max(1.0);
            }
        }
        (
            ErrorStats::from_array(mean),
            ErrorStats::from_array(var.map(f64::sqrt)),
        )
    }

    /// How far a recording's statistics `target` are from a candidate's, whose runs under
    /// several seeds have the mean `self` and the standard deviation `sd`: the sum over the
    /// statistics of the squared difference in units of the seeds' spread (floored at 1 %
    /// of the recording's value, for statistics the seed hardly moves).
    pub fn distance(&self, sd: &ErrorStats, target: &ErrorStats) -> f64 {
        self.as_array()
            .iter()
            .zip(sd.as_array())
            .zip(target.as_array())
            .map(|((x, s), t)| ((x - t) / s.max(0.01 * t.abs()).max(1e-300)).powi(2))
            .sum()
    }
}

/// The parameters a fit varies.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// the camera's position noise (standard deviation), m
    pub position_sigma_m: f64,
    /// the camera velocity's low-pass time constant, s
    pub velocity_filter_s: f64,
    /// each wheel's first-order lag, s
    pub wheel_lag_s: f64,
    /// the camera's latency, frames
    pub latency_frames: usize,
}

impl Candidate {
    /// `exp` with this candidate's camera (velocity from the camera) and wheels.
    pub fn apply(&self, exp: &Experiment) -> Experiment {
        let mut e = exp.clone();
        e.noise.position_sigma_m = self.position_sigma_m;
        e.noise.velocity = VelocitySource::Camera;
        e.noise.velocity_filter_s = self.velocity_filter_s;
        e.noise.latency_frames = self.latency_frames;
        e.robot.wheel_lag_s = self.wheel_lag_s;
        e
    }
}

/// Every combination of the given values, in the order sigma, filter, lag, latency (the
/// last varying fastest).
pub fn grid(sigma: &[f64], filter: &[f64], lag: &[f64], latency: &[usize]) -> Vec<Candidate> {
    let mut out = Vec::new();
    for &position_sigma_m in sigma {
        for &velocity_filter_s in filter {
            for &wheel_lag_s in lag {
                for &latency_frames in latency {
                    out.push(Candidate {
                        position_sigma_m,
                        velocity_filter_s,
                        wheel_lag_s,
                        latency_frames,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: worked by hand. Two robots, SLOW + 1 samples: robot 1's error (3, 4) at
    /// sample 0 and (0, 0) after, robot 2's (0, 0) throughout; robot 1's command on x 1 at
    /// sample 0, 3 after. Norms: one 5 among 2 (SLOW + 1): mean 5 / (2 SLOW + 2). Changes over
    /// one sample: one of length 5 (error) and one of 2 (command) among 2 SLOW pairs; over
    /// SLOW samples: one each among 2 pairs.
    #[test]
    fn statistics_by_hand() {
        let z = [0.0; 4];
        let mut s = vec![[3.0, 4.0, 1.0, 0.0], z];
        for _ in 0..SLOW {
            s.extend([[0.0, 0.0, 3.0, 0.0], z]);
        }
        let st = ErrorStats::of(2, &s);
        let pairs = 2.0 * SLOW as f64;
        assert!((st.mean_error_norm_m - 5.0 / (pairs + 2.0)).abs() < 1e-15);
        assert!((st.error_jitter_m - (25.0 / pairs).sqrt()).abs() < 1e-15);
        assert!((st.command_jitter_m_s2 - (4.0 / pairs).sqrt()).abs() < 1e-15);
        assert!((st.error_drift_m - (25.0f64 / 2.0).sqrt()).abs() < 1e-15);
        assert!((st.command_drift_m_s2 - (4.0f64 / 2.0).sqrt()).abs() < 1e-15);
        let (m, sd) = ErrorStats::spread(&[st, st]);
        assert_eq!(m, st);
        assert_eq!(st.distance(&sd, &st), 0.0);
        let mut double = st;
        double.mean_error_norm_m *= 2.0;
        // one statistic off by its own value, with no spread: 100 units of 1 %
        assert!((double.distance(&sd, &st) - 1e4).abs() < 1e-6);
    }

    /// Truth: by hand, each robot's change against its own sample before: robot 1 moves
    /// (1, 0) and robot 2 (0, 2) in one sample, so the RMS change over the 2 robot-pairs is
    /// sqrt((1 + 4) / 2); the commands (columns 2, 3) likewise with 3 and 4: sqrt(25 / 2).
    #[test]
    fn each_robot_changes_against_itself() {
        let s = vec![
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [1.0, 0.0, 3.0, 0.0],
            [0.0, 2.0, 0.0, 4.0],
        ];
        let st = ErrorStats::of(2, &s);
        assert!((st.error_jitter_m - 2.5f64.sqrt()).abs() < 1e-15, "{st:?}");
        assert!(
            (st.command_jitter_m_s2 - 12.5f64.sqrt()).abs() < 1e-15,
            "{st:?}"
        );
    }

    /// Truth: a change is a difference, so a robot standing still at an error and a command
    /// away from 0 in both coordinates changes by 0 over any span (a sum of the two samples
    /// would not).
    #[test]
    fn a_robot_standing_still_away_from_zero_does_not_change() {
        let s = vec![[1.5, -2.0, 0.5, 3.0]; 2 * (SLOW + 3)];
        let st = ErrorStats::of(2, &s);
        assert_eq!(st.error_jitter_m, 0.0, "{st:?}");
        assert_eq!(st.error_drift_m, 0.0, "{st:?}");
        assert_eq!(st.command_jitter_m_s2, 0.0, "{st:?}");
        assert_eq!(st.command_drift_m_s2, 0.0, "{st:?}");
        assert!((st.mean_error_norm_m - 2.5).abs() < 1e-15, "{st:?}");
    }

    /// Truth: the sample standard deviation by hand: runs whose statistics are 1 and 3 have
    /// the mean 2 and the deviation sqrt(((1-2)^2 + (3-2)^2) / (2 - 1)) = sqrt(2) (the
    /// divisor K - 1, not K).
    #[test]
    fn spread_is_the_sample_mean_and_deviation() {
        let at = |x: f64| ErrorStats::from_array([x; 5]);
        let (m, sd) = ErrorStats::spread(&[at(1.0), at(3.0)]);
        assert_eq!(m, at(2.0));
        for v in sd.as_array() {
            assert!((v - 2f64.sqrt()).abs() < 1e-15, "{v}");
        }
        assert_eq!(ErrorStats::spread(&[at(5.0)]).1, at(0.0));
        // three runs, 1, 2 and 6: mean 3, squares 4 + 1 + 9 = 14 over K - 1 = 2, so sqrt(7)
        let (m, sd) = ErrorStats::spread(&[at(1.0), at(2.0), at(6.0)]);
        assert_eq!(m, at(3.0));
        for v in sd.as_array() {
            assert!((v - 7f64.sqrt()).abs() < 1e-15, "{v}");
        }
    }

    #[test]
    fn the_grid_varies_the_latency_fastest() {
        let g = grid(&[1.0, 2.0], &[0.1], &[0.0, 0.5], &[0, 1, 2]);
        assert_eq!(g.len(), 12);
        assert_eq!(g[1].latency_frames, 1);
        assert_eq!(g[3].wheel_lag_s, 0.5);
        assert_eq!(g[6].position_sigma_m, 2.0);
    }
}
