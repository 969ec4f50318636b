//! Which frames a reader takes (an agent its robot's, the robots' side of a live run the
//! camera's): a frame newer than the last one it took and within reach of it. A well-formed
//! frame from far in the future (a forged sequence number) would otherwise make the reader
//! ignore every real frame until the run caught up with it.
//!
//! Reach: the pose source serves at most one sample per `step` (the period in real time; in
//! lockstep it waits up to the deadline for a live agent), so `elapsed` after the last frame
//! taken, sample `last + SLACK + ceil(elapsed / step)` is the newest a real frame can be for.
//! A source that has really moved beyond that (an agent that stalled while the lockstep plant
//! stopped waiting for it), or that went back in time (an agent that started on a forged
//! frame), is followed once no frame has been taken for `REANCHOR`.

use std::time::{Duration, Instant};

/// Samples of leeway past the reach (scheduling jitter, a frame handed again).
pub const SLACK: u64 = 8;
/// How long frames may be refused before the gate follows them.
pub const REANCHOR: Duration = Duration::from_secs(1);

/// What a reader does with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// the next frame to use
    Take,
    /// already used, or older: ignored
    Old,
    /// beyond the reach of the last frame taken: refused and counted
    Refused,
}

/// A reader's gate: the last frame it took, and how fast the pose source may serve them.
pub struct FrameGate {
    step: Duration,
    /// the last frame taken and when
    last: Option<(u64, Instant)>,
}

impl FrameGate {
    /// A gate for a source that serves at most one sample per `step` (the period in real time;
    /// in lockstep, the deadline if shorter); it takes any first frame.
    pub fn new(step: Duration) -> FrameGate {
        FrameGate {
            step: step.max(Duration::from_micros(1)),
            last: None,
        }
    }

    /// The verdict on a frame of sample `seq` arriving at `now` (not yet taken: see `took`).
    pub fn judge(&self, seq: u64, now: Instant) -> Verdict {
        let Some((last, at)) = self.last else {
            return Verdict::Take;
        };
        let quiet = now.saturating_duration_since(at);
        if seq <= last {
            return if seq < last && quiet >= REANCHOR {
                Verdict::Take
            } else {
                Verdict::Old
            };
        }
        let served = quiet.as_nanos().div_ceil(self.step.as_nanos());
        let reach = last
            .saturating_add(SLACK)
            .saturating_add(served.min(u64::MAX as u128) as u64);
        if seq <= reach || quiet >= REANCHOR {
            Verdict::Take
        } else {
            Verdict::Refused
        }
    }

    /// The frame of `seq` is used from `now` on.
    pub fn took(&mut self, seq: u64, now: Instant) {
        self.last = Some((seq, now));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP: Duration = Duration::from_millis(33);

    /// Truth: the reach in closed form, last + SLACK + ceil(elapsed / step).
    #[test]
    fn frames_within_reach_are_taken_and_beyond_it_refused() {
        let t0 = Instant::now();
        let mut g = FrameGate::new(STEP);
        assert_eq!(g.judge(u64::MAX / 2, t0), Verdict::Take, "first frame");
        g.took(100, t0);
        assert_eq!(g.judge(100, t0), Verdict::Old);
        assert_eq!(g.judge(99, t0), Verdict::Old);
        assert_eq!(g.judge(101, t0), Verdict::Take);
        assert_eq!(g.judge(108, t0), Verdict::Take, "100 + SLACK");
        assert_eq!(g.judge(109, t0), Verdict::Refused);
        assert_eq!(
            g.judge(u64::MAX / 2, t0),
            Verdict::Refused,
            "the forged frame"
        );
        // 100 ms later: ceil(100 / 33) = 4 more samples can have been served
        let t1 = t0 + Duration::from_millis(100);
        assert_eq!(g.judge(112, t1), Verdict::Take);
        assert_eq!(g.judge(113, t1), Verdict::Refused);
        assert_eq!(g.judge(u64::MAX, t1), Verdict::Refused, "no overflow");
    }

    /// Truth: after REANCHOR without a frame taken, the gate follows the source wherever it
    /// is (a source far ahead, or one behind a forged start).
    #[test]
    fn a_quiet_gate_follows_the_source() {
        let t0 = Instant::now();
        let mut g = FrameGate::new(STEP);
        g.took(u64::MAX / 2, t0); // started on a forged frame
        let later = t0 + REANCHOR;
        assert_eq!(g.judge(5, t0 + Duration::from_millis(500)), Verdict::Old);
        assert_eq!(g.judge(5, later), Verdict::Take);
        g.took(5, later);
        assert_eq!(
            g.judge(5, later + REANCHOR),
            Verdict::Old,
            "never the same frame twice"
        );
        // the lockstep plant raced ahead while this agent stalled: reach 5 + 8 + 1 = 14
        let lockstep = FrameGate {
            step: Duration::from_secs(5),
            last: Some((5, later)),
        };
        let t = later + Duration::from_millis(999);
        assert_eq!(lockstep.judge(6000, t), Verdict::Refused);
        assert_eq!(lockstep.judge(6000, later + REANCHOR), Verdict::Take);
    }
}
