//! The robot's rule set: obey the newest valid command for its time-to-live, then stop.

use crate::frame::{encode, Decoder, MAX_FRAME};
use crate::msg::{flags, Command, Report, MAX_TTL_MS};

/// The wheel speeds the motors are to hold now, milliradians per second.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Wheels {
    /// the left wheel's speed, mrad/s
    pub left_mrad_s: i32,
    /// the right wheel's speed, mrad/s
    pub right_mrad_s: i32,
}

/// One robot's protocol state. Time is the robot's own millisecond counter (wrapping).
pub struct Firmware {
    decoder: Decoder<Command>,
    /// the command obeyed, and until when
    held: Option<(Command, u32)>,
    last_seq: Option<u32>,
    /// the motors' limit, mrad/s (a command beyond it is clipped and says so)
    max_mrad_s: i32,
    bad_frames: u32,
    clipped: bool,
    /// the watchdog stopped the wheels since the last report
    watchdog_fired: bool,
    /// the last command's time-to-live ran out: the host may have restarted, any sequence
    /// is taken (not after a deliberate stop, a zero time-to-live)
    timed_out: bool,
}

impl Firmware {
    /// A robot that has obeyed no command yet (wheels stopped), with its motors' limit
    /// `max_mrad_s`, mrad/s: a command beyond it is clipped, and the report says so. `const`,
    /// so that the firmware can hold it in a static.
    pub const fn new(max_mrad_s: i32) -> Firmware {
        Firmware {
            decoder: Decoder::new(),
            held: None,
            last_seq: None,
            max_mrad_s,
            bad_frames: 0,
            clipped: false,
            watchdog_fired: false,
            timed_out: false,
        }
    }

    /// One byte from the host at time `now_ms`. `Some(report frame)` when it completed a
    /// command that was accepted: the caller writes those bytes back. `counts` and
    /// `battery_mv` are read only then.
    pub fn feed(
        &mut self,
        byte: u8,
        now_ms: u32,
        counts: impl FnOnce() -> (i32, i32),
        battery_mv: u16,
    ) -> Option<([u8; MAX_FRAME], usize)> {
        let cmd = match self.decoder.push(byte)? {
            Ok(c) => c,
            Err(_) => {
                self.bad_frames = self.bad_frames.saturating_add(1);
                return None;
            }
        };
        // The watchdog first: a robot stopped by it takes any sequence (its host may
        // have restarted and counts from anywhere).
        self.lapse(now_ms);
        let newer = self.timed_out
            || self
                .last_seq
                .is_none_or(|s| cmd.seq.wrapping_sub(s) as i32 > 0);
        if !newer {
            return None;
        }
        self.accept(cmd, now_ms);
        let (left_counts, right_counts) = counts();
        let mut report = Report {
            seq: cmd.seq,
            left_counts,
            right_counts,
            flags: 0,
            battery_mv,
        };
        self.take_flags(&mut report);
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&report, &mut out);
        Some((out, n))
    }

    fn accept(&mut self, cmd: Command, now_ms: u32) {
        let ttl = cmd.ttl_ms.min(MAX_TTL_MS) as u32;
        let clip = |w: i32| w.clamp(-self.max_mrad_s, self.max_mrad_s);
        let held = Command {
            left_mrad_s: clip(cmd.left_mrad_s),
            right_mrad_s: clip(cmd.right_mrad_s),
            ..cmd
        };
        self.clipped |= held != cmd;
        self.timed_out = false;
        self.last_seq = Some(cmd.seq);
        self.held = (ttl > 0).then_some((held, now_ms.wrapping_add(ttl)));
    }

    fn take_flags(&mut self, report: &mut Report) {
        for (on, f) in [
            (self.watchdog_fired, flags::WATCHDOG),
            (self.bad_frames > 0, flags::BAD_FRAMES),
            (self.clipped, flags::CLIPPED),
        ] {
            if on {
                report.flags |= f;
            }
        }
        self.watchdog_fired = false;
        self.bad_frames = 0;
        self.clipped = false;
    }

    /// The watchdog: the command in force lapses once its time-to-live has passed.
    fn lapse(&mut self, now_ms: u32) {
        if let Some((_, until)) = self.held {
            if now_ms.wrapping_sub(until) as i32 >= 0 {
                self.held = None;
                self.timed_out = true;
                self.watchdog_fired = true;
            }
        }
    }

    /// What the motors hold at `now_ms`: the command in force, or zero once its
    /// time-to-live has passed. Call it at least once per motor control period.
    pub fn wheels(&mut self, now_ms: u32) -> Wheels {
        self.lapse(now_ms);
        self.held.map_or(Wheels::default(), |(c, _)| Wheels {
            left_mrad_s: c.left_mrad_s,
            right_mrad_s: c.right_mrad_s,
        })
    }

    /// The sequence of the last command accepted.
    pub fn last_seq(&self) -> Option<u32> {
        self.last_seq
    }

    /// Frames dropped since the last report.
    pub fn bad_frames(&self) -> u32 {
        self.bad_frames
    }
}
