//! The host's side of the two robot protocols, without I/O: a command becomes bytes to
//! write, bytes read become replies. `robot-link` drives them over a serial port.

pub mod epuck2;
mod fm;

pub use epuck2::{steps_s, Epuck2};
pub use fm::Fm;

use crate::config::ProtocolKind;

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
