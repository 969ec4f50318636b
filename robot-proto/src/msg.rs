//! The two messages, one per direction.

use serde::{Deserialize, Serialize};

/// The longest time-to-live a command may ask for: a robot never drives longer than this
/// on one command.
pub const MAX_TTL_MS: u16 = 1000;

/// Host -> robot: the wheel speeds to hold, and for how long.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Command {
    /// increases by one per frame (wrapping); the robot obeys only a newer one
    pub seq: u32,
    /// wheel angular speeds, milliradians per second, at the wheel (signs already applied)
    pub left_mrad_s: i32,
    /// the right wheel's, as `left_mrad_s`
    pub right_mrad_s: i32,
    /// the robot stops its wheels if no newer valid frame arrives within this, ms;
    /// 0 stops at once, above [`MAX_TTL_MS`] counts as [`MAX_TTL_MS`]
    pub ttl_ms: u16,
}

/// Robot -> host: the answer to an accepted command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Report {
    /// the sequence of the command this answers
    pub seq: u32,
    /// encoder pulses counted since power-up (wrapping), per wheel
    pub left_counts: i32,
    /// the right wheel's, as `left_counts`
    pub right_counts: i32,
    /// [`flags`]
    pub flags: u8,
    /// battery voltage, millivolts; 0: not measured
    pub battery_mv: u16,
}

/// The bits of [`Report::flags`].
pub mod flags {
    /// the wheels had been stopped by the watchdog before this command came
    pub const WATCHDOG: u8 = 1;
    /// frames were dropped (bad CRC, undecodable, too long) since the last report
    pub const BAD_FRAMES: u8 = 2;
    /// the command was beyond the motors' limit and was clipped
    pub const CLIPPED: u8 = 4;
}
