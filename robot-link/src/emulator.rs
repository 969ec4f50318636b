//! Emulated robots at the far end of a serial line: each answers its protocol's frames
//! (the project's: `robot_proto::Firmware`, watchdog included; the e-puck2's: its factory
//! firmware's binary commands, no watchdog), drives its wheels through a first-order motor
//! lag and counts encoder pulses. `robot-link emulate` serves them on pseudo-terminals;
//! `plant-sim` hosts them to move its simulated robots.

use crate::config::{ProtocolKind, RobotPort, EPUCK2_STEPS_PER_REV};
use crate::protocol::epuck2;
use crate::pty::Pty;
use robot_proto::Firmware;
use std::f64::consts::TAU;
use std::io::{Read, Write};

/// Two wheels with a first-order lag towards their target speed (rad/s), and the angle
/// each has turned (rad).
#[derive(Clone, Debug, Default)]
pub struct Motor {
    pub tau_s: f64,
    pub w: [f64; 2],
    pub angle: [f64; 2],
}

impl Motor {
    pub fn new(tau_s: f64) -> Motor {
        Motor {
            tau_s,
            ..Motor::default()
        }
    }

    /// Advances `dt` seconds towards `target` (held constant), exactly:
    /// w(t) = target + (w0 - target) e^(-t/tau). Returns the mean speed over the step
    /// (what moves the robot), so that angle grows by mean * dt.
    pub fn advance(&mut self, dt: f64, target: [f64; 2]) -> [f64; 2] {
        let mut mean = [0.0; 2];
        for k in 0..2 {
            let d = self.w[k] - target[k];
            let (decay, frac) = if self.tau_s > 0.0 {
                let e = (-dt / self.tau_s).exp();
                (e, self.tau_s / dt * (1.0 - e))
            } else {
                (0.0, 0.0)
            };
            mean[k] = target[k] + d * frac;
            self.w[k] = target[k] + d * decay;
            self.angle[k] += mean[k] * dt;
        }
        mean
    }

    /// Encoder pulses counted, `ppr` per revolution (wrapping like a firmware counter).
    pub fn counts(&self, ppr: u32) -> [i32; 2] {
        self.angle
            .map(|a| ((a / TAU * ppr as f64).floor() as i64) as i32)
    }
}

/// A robot's firmware, as its host sees it over the line.
pub trait RobotEnd: Send {
    /// One byte from the host at `now_ms`: the bytes to answer with, if any.
    fn feed(&mut self, byte: u8, now_ms: u32, counts: [i32; 2]) -> Option<Vec<u8>>;
    /// The motor speeds the firmware holds now, rad/s.
    fn target(&mut self, now_ms: u32) -> [f64; 2];
    /// The last command it accepted (the project's protocol: its sequence).
    fn accepted(&self) -> Option<u32>;
    /// Frames dropped so far.
    fn bad_frames(&self) -> u64;
}

/// The project's protocol: `robot_proto::Firmware` as is.
pub struct FmEnd {
    fw: Firmware,
    battery_mv: u16,
    bad: u64,
}

impl RobotEnd for FmEnd {
    fn feed(&mut self, byte: u8, now_ms: u32, counts: [i32; 2]) -> Option<Vec<u8>> {
        let before = self.fw.bad_frames();
        let out = self
            .fw
            .feed(byte, now_ms, || (counts[0], counts[1]), self.battery_mv);
        self.bad += (self.fw.bad_frames() > before) as u64;
        let (frame, n) = out?;
        Some(frame[..n].to_vec())
    }

    fn target(&mut self, now_ms: u32) -> [f64; 2] {
        let w = self.fw.wheels(now_ms);
        [
            w.left_mrad_s as f64 / 1000.0,
            w.right_mrad_s as f64 / 1000.0,
        ]
    }

    fn accepted(&self) -> Option<u32> {
        self.fw.last_seq()
    }

    fn bad_frames(&self) -> u64 {
        self.bad
    }
}

/// The e-puck2's factory firmware, binary mode: `-'D'` sets the speeds (steps/s, held
/// until the next), `-'Q'` answers the step counters, `-'b'` the battery; 0 ends a
/// request and sends its answers. Other commands are read and ignored (no arguments
/// assumed: the emulator knows only the three).
#[derive(Default)]
pub struct Epuck2End {
    speed: [i16; 2],
    /// the SET_SPEED arguments read so far
    args: Option<Vec<u8>>,
    answer: Vec<u8>,
    requests: u32,
    battery_raw: u16,
}

impl RobotEnd for Epuck2End {
    fn feed(&mut self, byte: u8, _now_ms: u32, counts: [i32; 2]) -> Option<Vec<u8>> {
        if let Some(a) = &mut self.args {
            a.push(byte);
            if a.len() == 4 {
                self.speed = [
                    i16::from_le_bytes([a[0], a[1]]),
                    i16::from_le_bytes([a[2], a[3]]),
                ];
                self.args = None;
            }
            return None;
        }
        match byte {
            epuck2::SET_SPEED => self.args = Some(Vec::with_capacity(4)),
            epuck2::GET_STEPS => {
                for c in counts {
                    self.answer.extend_from_slice(&(c as i16).to_le_bytes());
                }
            }
            epuck2::GET_BATTERY => self
                .answer
                .extend_from_slice(&self.battery_raw.to_le_bytes()),
            0 => {
                self.requests = self.requests.wrapping_add(1);
                let a = std::mem::take(&mut self.answer);
                return (!a.is_empty()).then_some(a);
            }
            _ => {}
        }
        None
    }

    fn target(&mut self, _now_ms: u32) -> [f64; 2] {
        self.speed
            .map(|s| s as f64 * TAU / EPUCK2_STEPS_PER_REV as f64)
    }

    fn accepted(&self) -> Option<u32> {
        self.requests.checked_sub(1)
    }

    fn bad_frames(&self) -> u64 {
        0
    }
}

/// One emulated robot: its firmware, motors, and the wheels of robots.toml.
pub struct Emulated {
    pub end: Box<dyn RobotEnd>,
    pub motor: Motor,
    pub port: RobotPort,
}

/// The emulator's battery: a full 1S lithium cell (the project's protocol, mV), and the
/// e-puck2's raw reading of about the same.
const BATTERY_MV: u16 = 4100;
const EPUCK2_BATTERY_RAW: u16 = 3600;

impl Emulated {
    pub fn new(port: &RobotPort, tau_s: f64) -> Emulated {
        let max = crate::protocol::mrad_s(port.max_wheel_speed);
        let end: Box<dyn RobotEnd> = match port.protocol {
            ProtocolKind::Fm => Box::new(FmEnd {
                fw: Firmware::new(max),
                battery_mv: BATTERY_MV,
                bad: 0,
            }),
            ProtocolKind::Epuck2 => Box::new(Epuck2End {
                battery_raw: EPUCK2_BATTERY_RAW,
                ..Epuck2End::default()
            }),
        };
        Emulated {
            end,
            motor: Motor::new(tau_s),
            port: port.clone(),
        }
    }

    /// One byte from the host: the answer to write back, if any.
    pub fn feed(&mut self, byte: u8, now_ms: u32) -> Option<Vec<u8>> {
        let counts = self.motor.counts(self.port.pulses_per_rev);
        self.end.feed(byte, now_ms, counts)
    }

    /// Moves the motors `dt` seconds under the firmware's targets at `now_ms`; the mean
    /// wheel speeds over the step, forward positive (motor signs undone), rad/s.
    pub fn advance(&mut self, dt: f64, now_ms: u32) -> [f64; 2] {
        let target = self.end.target(now_ms);
        let m = self.motor.advance(dt, target);
        [
            m[0] * self.port.left_sign as f64,
            m[1] * self.port.right_sign as f64,
        ]
    }
}

/// The bytes waiting on a robot's line fed to its firmware at `now_ms`, its answers written
/// back; `mangle` sees every byte both ways (a noisy line; identity otherwise). A line with
/// no host on it (EIO) is not an error.
pub fn answer(
    pty: &mut Pty,
    emu: &mut Emulated,
    now_ms: u32,
    mut mangle: impl FnMut(u8) -> u8,
) -> std::io::Result<()> {
    let mut buf = [0u8; 512];
    let n = match pty.master.read(&mut buf) {
        Ok(n) => n,
        Err(e) if e.raw_os_error() == Some(libc::EIO) => 0,
        Err(e) => return Err(e),
    };
    for &b in &buf[..n] {
        if let Some(reply) = emu.feed(mangle(b), now_ms) {
            let reply: Vec<u8> = reply.into_iter().map(&mut mangle).collect();
            pty.master.write_all(&reply)?;
        }
    }
    Ok(())
}
