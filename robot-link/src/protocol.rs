//! The host's side of the two robot protocols, without I/O: a command becomes bytes to
//! write, bytes read become replies. `robot-link` drives them over a serial port.

use crate::config::{ProtocolKind, EPUCK2_MAX_STEPS_S, EPUCK2_STEPS_PER_REV};
use robot_proto::{encode, Command, Decoder, Report, MAX_FRAME};
use std::f64::consts::TAU;

/// What a robot answered to a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reply {
    /// the sequence of the command it answers
    pub seq: u32,
    /// encoder pulses (e-puck2: motor steps, its 16-bit counters unwrapped), per wheel
    pub counts: [i64; 2],
    /// `robot_proto::flags` (the e-puck2 has none)
    pub flags: u8,
    /// the project's protocol: millivolts; e-puck2: its ADC's raw reading; 0: none
    pub battery: u16,
}

/// One robot protocol, host side.
pub trait Protocol: Send {
    /// Appends the bytes that ask the robot to hold `wheels` (rad/s at its wheels, motor
    /// signs applied) for `ttl_ms`, and to answer; `seq` numbers the command.
    fn request(&mut self, seq: u32, wheels: [f64; 2], ttl_ms: u16, out: &mut Vec<u8>);
    /// One byte read from the robot: a reply once one is complete; `Err` for a frame
    /// that was dropped (bad CRC, undecodable).
    fn feed(&mut self, byte: u8) -> Option<Result<Reply, ()>>;
}

pub fn for_kind(kind: ProtocolKind) -> Box<dyn Protocol> {
    match kind {
        ProtocolKind::Fm => Box::new(Fm::default()),
        ProtocolKind::Epuck2 => Box::new(Epuck2::default()),
    }
}

/// rad/s to the project's mrad/s, saturating.
pub fn mrad_s(w: f64) -> i32 {
    (w * 1000.0).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

/// The project's protocol (`docs/robot-protocol.md`).
#[derive(Default)]
pub struct Fm {
    decoder: Decoder<Report>,
}

impl Protocol for Fm {
    fn request(&mut self, seq: u32, wheels: [f64; 2], ttl_ms: u16, out: &mut Vec<u8>) {
        let c = Command {
            seq,
            left_mrad_s: mrad_s(wheels[0]),
            right_mrad_s: mrad_s(wheels[1]),
            ttl_ms,
        };
        let mut f = [0u8; MAX_FRAME];
        let n = encode(&c, &mut f);
        out.extend_from_slice(&f[..n]);
    }

    fn feed(&mut self, byte: u8) -> Option<Result<Reply, ()>> {
        Some(match self.decoder.push(byte)? {
            Ok(r) => Ok(Reply {
                seq: r.seq,
                counts: [r.left_counts as i64, r.right_counts as i64],
                flags: r.flags,
                battery: r.battery_mv,
            }),
            Err(_) => Err(()),
        })
    }
}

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

pub mod epuck2 {
    /// -'D', -'Q', -'b' as the robot reads them (a negative byte is binary mode)
    pub const SET_SPEED: u8 = (-(b'D' as i8)) as u8;
    pub const GET_STEPS: u8 = (-(b'Q' as i8)) as u8;
    pub const GET_BATTERY: u8 = (-(b'b' as i8)) as u8;
    /// the answer to GET_STEPS then GET_BATTERY
    pub const REPLY_LEN: usize = 6;
}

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
        out.push(epuck2::SET_SPEED);
        out.extend_from_slice(&steps_s(wheels[0]).to_le_bytes());
        out.extend_from_slice(&steps_s(wheels[1]).to_le_bytes());
        out.extend_from_slice(&[epuck2::GET_STEPS, epuck2::GET_BATTERY, 0]);
    }

    fn feed(&mut self, byte: u8) -> Option<Result<Reply, ()>> {
        let Some(seq) = self.pending else {
            return Some(Err(())); // nothing was asked: noise
        };
        self.reply.push(byte);
        if self.reply.len() < epuck2::REPLY_LEN {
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
