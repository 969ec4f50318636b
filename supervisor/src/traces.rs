//! What the figures draw of a run, gathered one sample at a time: each robot's path, the
//! error norms of the robots drawn, the samples where the safety filter acted. About 16 bytes
//! per robot and sample where a recording holds some 230.

use formation::safety::Outcome;
use formation::sim::{Record, RobotSample};

/// The most robots whose error norm `error.png` draws one by one.
pub const MAX_ERROR_LINES: usize = 64;

/// A cross on a robot's path: where the filter changed its command or stopped it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    pub robot: usize,
    pub at: (f64, f64),
    pub outcome: Outcome,
}

#[derive(Clone, Debug, Default)]
pub struct Traces {
    n: usize,
    /// robot i's position at sample k: `xy[k * n + i]`
    xy: Vec<(f64, f64)>,
    /// robot i's error norm at sample k, for the first [`MAX_ERROR_LINES`] robots
    err: Vec<f64>,
    pub marks: Vec<Mark>,
}

impl Traces {
    pub fn new(n: usize, samples: usize) -> Traces {
        Traces {
            n,
            xy: Vec::with_capacity(n * samples),
            err: Vec::with_capacity(n.min(MAX_ERROR_LINES) * samples),
            marks: vec![],
        }
    }

    /// The bytes the traces of `exp` hold.
    pub fn bytes_for(exp: &formation::experiment::Experiment) -> u64 {
        let per = std::mem::size_of::<(f64, f64)>() as u64;
        let drawn = exp.n.min(MAX_ERROR_LINES) as u64 * std::mem::size_of::<f64>() as u64;
        exp.samples as u64 * (exp.n as u64 * per + drawn)
    }

    /// The traces of a whole recording.
    pub fn of(rec: &Record) -> Traces {
        let mut t = Traces::new(rec.n, rec.len());
        for k in 0..rec.len() {
            t.push(rec.at(k));
        }
        t
    }

    /// Takes the next sample (robot i's record at `robots[i]`).
    pub fn push(&mut self, robots: &[RobotSample<f64>]) {
        for (i, r) in robots.iter().enumerate() {
            let at = (r.pos[0], r.pos[1]);
            self.xy.push(at);
            if i < MAX_ERROR_LINES {
                self.err.push(r.err_norm);
            }
            match Outcome::of_code(r.safety as u32) {
                Outcome::Pass => {}
                outcome => self.marks.push(Mark {
                    robot: i,
                    at,
                    outcome,
                }),
            }
        }
    }

    pub fn robots(&self) -> usize {
        self.n
    }

    /// Samples taken.
    pub fn len(&self) -> usize {
        self.xy.len().checked_div(self.n).unwrap_or(0)
    }

    /// Robot i's path, sample by sample.
    pub fn path(&self, i: usize) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.xy.iter().skip(i).step_by(self.n.max(1)).copied()
    }

    /// Every position taken.
    pub fn positions(&self) -> &[(f64, f64)] {
        &self.xy
    }

    /// Robot i's error norm, sample by sample (i below [`MAX_ERROR_LINES`]).
    pub fn error(&self, i: usize) -> impl Iterator<Item = f64> + '_ {
        let m = self.n.min(MAX_ERROR_LINES);
        self.err.iter().skip(i).step_by(m.max(1)).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: robot i at sample k placed at (k, i) with error norm 1000 k + i, and the filter
    /// active on robot 3 at sample 2 only: each path and error series reads back robot by
    /// robot, for 70 robots (the error kept for the first 64 only), one mark.
    #[test]
    fn traces_read_back_robot_by_robot() {
        let (n, kk) = (70, 5);
        let mut t = Traces::new(n, kk);
        for k in 0..kk {
            let rs: Vec<RobotSample<f64>> = (0..n)
                .map(|i| {
                    let mut r = RobotSample::zero();
                    r.pos[0] = k as f64;
                    r.pos[1] = i as f64;
                    r.err_norm = (1000 * k + i) as f64;
                    if (k, i) == (2, 3) {
                        r.safety = Outcome::Active.code() as f64;
                    }
                    r
                })
                .collect();
            t.push(&rs);
        }
        assert_eq!((t.robots(), t.len()), (n, kk));
        for i in [0, 3, 63, 69] {
            let want: Vec<(f64, f64)> = (0..kk).map(|k| (k as f64, i as f64)).collect();
            assert_eq!(t.path(i).collect::<Vec<_>>(), want, "robot {i}");
        }
        for i in [0, 3, 63] {
            let want: Vec<f64> = (0..kk).map(|k| (1000 * k + i) as f64).collect();
            assert_eq!(t.error(i).collect::<Vec<_>>(), want, "robot {i}");
        }
        assert_eq!(
            t.marks,
            vec![Mark {
                robot: 3,
                at: (2.0, 3.0),
                outcome: Outcome::Active
            }]
        );
    }
}
