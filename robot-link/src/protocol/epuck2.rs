//! The e-puck2's protocol, host side.

use super::{Protocol, Reply};
use crate::config::{EPUCK2_MAX_STEPS_S, EPUCK2_STEPS_PER_REV};
use std::f64::consts::TAU;

/// The e-puck2's "advanced sercom v2", binary mode (GCtronic's factory firmware, over
/// Bluetooth or USB): a request is a run of commands, each a negated ASCII letter and its
/// little-endian 16-bit arguments, ended by a 0 byte; the robot answers with the answers of
/// the commands that have one, concatenated, in order. We send
/// `-'D' left right` (set motor speeds, steps/s), `-'Q'` (motor positions: two i16 step
/// counters, 4 bytes) and `-'b'` (battery, raw ADC, 2 bytes): 8 bytes out, 6 back. The
/// protocol has no framing, checksum, sequence or watchdog: a reply is attributed to the
/// request before it, and a robot whose host dies keeps its last speeds.
#[derive(Default)]
pub struct Epuck2 {
    reply: Vec<u8>,
    pending: Option<u32>,
    /// the robot's last 16-bit step counters, and their unwrapped totals
    raw: Option<[i16; 2]>,
    total: [i64; 2],
}

/// -'D', -'Q', -'b' as the robot reads them (a negative byte is binary mode)
pub const SET_SPEED: u8 = (-(b'D' as i8)) as u8;
pub const GET_STEPS: u8 = (-(b'Q' as i8)) as u8;
pub const GET_BATTERY: u8 = (-(b'b' as i8)) as u8;
/// the answer to GET_STEPS then GET_BATTERY
pub const REPLY_LEN: usize = 6;

/// rad/s at the wheel to the e-puck2's steps/s (its limit applied).
pub fn steps_s(w: f64) -> i16 {
    let s = (w * EPUCK2_STEPS_PER_REV as f64 / TAU).round();
    s.clamp(-EPUCK2_MAX_STEPS_S as f64, EPUCK2_MAX_STEPS_S as f64) as i16
}

impl Protocol for Epuck2 {
    fn request(&mut self, seq: u32, wheels: [f64; 2], _ttl_ms: u16, out: &mut Vec<u8>) {
        // A reply still incomplete belongs to no request any more.
        self.reply.clear();
        self.pending = Some(seq);
        out.push(SET_SPEED);
        out.extend_from_slice(&steps_s(wheels[0]).to_le_bytes());
        out.extend_from_slice(&steps_s(wheels[1]).to_le_bytes());
        out.extend_from_slice(&[GET_STEPS, GET_BATTERY, 0]);
    }

    fn feed(&mut self, byte: u8) -> Option<Result<Reply, ()>> {
        let Some(seq) = self.pending else {
            return Some(Err(())); // nothing was asked: noise
        };
        self.reply.push(byte);
        if self.reply.len() < REPLY_LEN {
            return None;
        }
        let b = std::mem::take(&mut self.reply);
        self.pending = None;
        let i16_at = |k: usize| i16::from_le_bytes([b[k], b[k + 1]]);
        let now = [i16_at(0), i16_at(2)];
        // A counter moves less than half its range between two answers (32768 steps: 32
        // turns in 33 ms): the wrapping difference is the motion.
        let last = self.raw.unwrap_or([0, 0]);
        for k in 0..2 {
            self.total[k] += now[k].wrapping_sub(last[k]) as i64;
        }
        self.raw = Some(now);
        Some(Ok(Reply {
            seq,
            counts: self.total,
            flags: 0,
            battery: u16::from_le_bytes([b[4], b[5]]),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: 1000 steps per revolution, so w rad/s is w * 1000 / (2 pi) steps/s, rounded,
    /// within the motors' +-1000.
    #[test]
    fn speeds_are_steps_per_second_within_the_motors_limit() {
        assert_eq!(steps_s(TAU), 1000);
        assert_eq!(steps_s(-TAU / 4.0), -250);
        assert_eq!(steps_s(0.00314), 0); // half a step/s rounds to 0 (0.4997)
        assert_eq!(steps_s(1e9), 1000);
        assert_eq!(steps_s(-1e9), -1000);
        assert_eq!(steps_s(f64::NAN), 0);
    }
}
