//! `robots.toml`: which serial port reaches which robot, in which protocol, with which
//! wheels; and the link's timeouts. Validated like the experiment file: an error names the
//! key, and nothing runs on a file that fails.

use formation::experiment::{parse_toml, ConfigError};
use formation::limits::{self, Bound};
use serde::Deserialize;

/// The protocols a robot may speak (`protocol = "..."`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProtocolKind {
    /// the project's own (`docs/robot-protocol.md`, the `robot-proto` crate)
    Fm,
    /// GCtronic's e-puck2, advanced sercom v2 in binary mode (its factory firmware)
    Epuck2,
}

impl ProtocolKind {
    pub fn name(self) -> &'static str {
        match self {
            ProtocolKind::Fm => "fm",
            ProtocolKind::Epuck2 => "epuck2",
        }
    }
}

/// `[link]`: timing of the link, the same for every robot.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkParams {
    /// time-to-live of each command (the project's protocol: the robot stops itself after
    /// it), ms
    pub ttl_ms: u16,
    /// a robot that answers nothing for this long is lost, ms
    pub lost_after_ms: u32,
    /// how often a lost robot's port is opened again, ms
    pub reconnect_ms: u32,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            ttl_ms: 150,
            lost_after_ms: 500,
            reconnect_ms: 500,
        }
    }
}

/// `[[robot]]`: one robot's port and wheels.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotPort {
    /// the robot's number in the experiment (1..=n)
    pub number: usize,
    /// its serial device: `/dev/rfcomm0` (Bluetooth), `/dev/ttyUSB0`, `/dev/ttyACM0`, ...
    pub port: String,
    #[serde(default = "default_baud")]
    pub baud: u32,
    pub protocol: ProtocolKind,
    /// the robot's real wheels, m (the link maps the controller's wheel speeds through
    /// them: the robot drives the speed and turn rate the controller meant)
    pub wheel_radius: f64,
    pub axle_length: f64,
    /// the motors' limit, rad/s at the wheel
    pub max_wheel_speed: f64,
    /// +1, or -1 for a motor mounted the other way round
    #[serde(default = "plus")]
    pub left_sign: i8,
    #[serde(default = "plus")]
    pub right_sign: i8,
    /// encoder pulses (e-puck2: motor steps) per wheel revolution
    #[serde(default = "default_pulses")]
    pub pulses_per_rev: u32,
}

fn default_baud() -> u32 {
    115_200
}
fn plus() -> i8 {
    1
}
fn default_pulses() -> u32 {
    937
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotsFile {
    #[serde(default)]
    pub link: LinkParams,
    pub robot: Vec<RobotPort>,
}

/// The e-puck2's speed unit: motor steps per second, 1000 steps per wheel revolution,
/// at most 1000 steps/s (GCtronic's documentation).
pub const EPUCK2_STEPS_PER_REV: u32 = 1000;
pub const EPUCK2_MAX_STEPS_S: i32 = 1000;

const BAUD: Bound = Bound::new("baud", 50.0, 4e6, "baud");
const TTL: Bound = Bound::new("link.ttl_ms", 10.0, robot_proto::MAX_TTL_MS as f64, "ms");
const LOST_AFTER: Bound = Bound::new("link.lost_after_ms", 50.0, 60_000.0, "ms");
const RECONNECT: Bound = Bound::new("link.reconnect_ms", 10.0, 60_000.0, "ms");

fn within(b: &Bound, key: &str, x: f64) -> Result<(), ConfigError> {
    b.check(x).map(|_| ()).map_err(|reason| ConfigError {
        key: key.into(),
        reason,
    })
}

fn bad<T>(key: String, reason: String) -> Result<T, ConfigError> {
    Err(ConfigError { key, reason })
}

/// The largest robots.toml read.
pub const MAX_ROBOTS_BYTES: u64 = 1 << 16;

impl RobotsFile {
    /// Reads and checks robots.toml at `path`: errors name the file, then the key.
    pub fn load(path: &std::path::Path, n: Option<usize>) -> Result<(RobotsFile, String), String> {
        let at = path.display();
        let text = wire::read_config_file(path, MAX_ROBOTS_BYTES, "robots.toml")
            .map_err(|why| format!("{at}: {why}"))?;
        let f = RobotsFile::parse(&text, n).map_err(|e| format!("{at}: {e}"))?;
        Ok((f, text))
    }

    /// Parses and checks robots.toml's text; `n`: the experiment's robots, each of which
    /// must have exactly one entry (None: not known yet, only the file's own rules).
    pub fn parse(text: &str, n: Option<usize>) -> Result<RobotsFile, ConfigError> {
        let f: RobotsFile = parse_toml(text)?;
        f.validate(n)?;
        Ok(f)
    }

    fn validate(&self, n: Option<usize>) -> Result<(), ConfigError> {
        let l = &self.link;
        within(&TTL, TTL.key, l.ttl_ms as f64)?;
        within(&LOST_AFTER, LOST_AFTER.key, l.lost_after_ms as f64)?;
        within(&RECONNECT, RECONNECT.key, l.reconnect_ms as f64)?;
        if self.robot.is_empty() {
            return bad("robot".into(), "at least one [[robot]] is needed".into());
        }
        for (k, r) in self.robot.iter().enumerate() {
            r.validate(&format!("robot[{k}]"))?;
            let first = self.robot.iter().position(|o| o.number == r.number);
            if first != Some(k) {
                return bad(
                    format!("robot[{k}].number"),
                    format!("robot {} is already robot[{}]", r.number, first.unwrap()),
                );
            }
            let first = self.robot.iter().position(|o| o.port == r.port);
            if first != Some(k) {
                return bad(
                    format!("robot[{k}].port"),
                    format!("{} is already robot[{}]'s port", r.port, first.unwrap()),
                );
            }
        }
        if let Some(n) = n {
            self.covers(n)?;
        }
        Ok(())
    }

    /// Every robot 1..=n of the experiment has a port, and no other robot is listed.
    pub fn covers(&self, n: usize) -> Result<(), ConfigError> {
        for (k, r) in self.robot.iter().enumerate() {
            if r.number > n {
                return bad(
                    format!("robot[{k}].number"),
                    format!("the experiment has {n} robots, not {}", r.number),
                );
            }
        }
        if let Some(i) = (1..=n).find(|&i| self.robot.iter().all(|r| r.number != i)) {
            return bad(
                "robot".into(),
                format!("robot {i} of the experiment has no port"),
            );
        }
        Ok(())
    }

    /// Robot i's entry (i from 1).
    pub fn robot(&self, i: usize) -> Option<&RobotPort> {
        self.robot.iter().find(|r| r.number == i)
    }
}

impl RobotPort {
    fn validate(&self, at: &str) -> Result<(), ConfigError> {
        if self.number == 0 || self.number > wire::MAX_AGENTS {
            return bad(
                format!("{at}.number"),
                format!("must be 1 to {}, got {}", wire::MAX_AGENTS, self.number),
            );
        }
        if self.port.is_empty() || self.port.contains('\0') {
            return bad(format!("{at}.port"), "must be a device path".into());
        }
        within(&BAUD, &format!("{at}.baud"), self.baud as f64)?;
        within(
            &limits::WHEEL_RADIUS,
            &format!("{at}.wheel_radius"),
            self.wheel_radius,
        )?;
        within(
            &limits::AXLE_LENGTH,
            &format!("{at}.axle_length"),
            self.axle_length,
        )?;
        within(
            &limits::MAX_WHEEL_SPEED,
            &format!("{at}.max_wheel_speed"),
            self.max_wheel_speed,
        )?;
        for (key, s) in [
            ("left_sign", self.left_sign),
            ("right_sign", self.right_sign),
        ] {
            if s != 1 && s != -1 {
                return bad(format!("{at}.{key}"), format!("must be 1 or -1, got {s}"));
            }
        }
        if !(1..=1_000_000).contains(&self.pulses_per_rev) {
            return bad(
                format!("{at}.pulses_per_rev"),
                format!("must be 1 to 1000000, got {}", self.pulses_per_rev),
            );
        }
        if self.protocol == ProtocolKind::Epuck2 {
            self.validate_epuck2(at)?;
        }
        Ok(())
    }

    /// The e-puck2 counts motor steps and takes steps/s: its pulses and speed limit are
    /// its motors'.
    fn validate_epuck2(&self, at: &str) -> Result<(), ConfigError> {
        if self.pulses_per_rev != EPUCK2_STEPS_PER_REV {
            return bad(
                format!("{at}.pulses_per_rev"),
                format!("an e-puck2 has {EPUCK2_STEPS_PER_REV} motor steps per revolution"),
            );
        }
        let limit = EPUCK2_MAX_STEPS_S as f64 * std::f64::consts::TAU / EPUCK2_STEPS_PER_REV as f64;
        if self.max_wheel_speed > limit + 1e-9 {
            return bad(
                format!("{at}.max_wheel_speed"),
                format!(
                    "an e-puck2's motors reach {limit:.4} rad/s ({EPUCK2_MAX_STEPS_S} steps/s)"
                ),
            );
        }
        Ok(())
    }

    /// The wheel speeds (rad/s, at this robot's wheels, its motor signs applied) that
    /// drive the speed and turn rate meant by `wl`, `wr` of a robot with `radius` and
    /// `axle` (the controller's model, eq. 35 inverted and applied again); beyond the
    /// motors' limit both are scaled down together (the path's curvature is kept). Returns
    /// the speeds and whether they were scaled.
    pub fn wheels_for(&self, wl: f64, wr: f64, radius: f64, axle: f64) -> ([f64; 2], bool) {
        let v = radius * (wr + wl) / 2.0;
        let omega = radius * (wr - wl) / axle;
        let half = omega * self.axle_length / 2.0;
        let (l, r) = (
            (v - half) / self.wheel_radius,
            (v + half) / self.wheel_radius,
        );
        let peak = l.abs().max(r.abs());
        let scale = if peak > self.max_wheel_speed {
            self.max_wheel_speed / peak
        } else {
            1.0
        };
        let signed = [
            l * scale * self.left_sign as f64,
            r * scale * self.right_sign as f64,
        ];
        (signed, scale < 1.0)
    }
}

impl RobotPort {
    /// The inverse of [`RobotPort::wheels_for`] (signs already undone): this robot's
    /// forward wheel speeds as the wheel speeds of the model robot (`radius`, `axle`) that
    /// would drive the same speed and turn rate.
    pub fn model_wheels(&self, forward: [f64; 2], radius: f64, axle: f64) -> [f64; 2] {
        let v = self.wheel_radius * (forward[1] + forward[0]) / 2.0;
        let omega = self.wheel_radius * (forward[1] - forward[0]) / self.axle_length;
        let half = omega * axle / 2.0;
        [(v - half) / radius, (v + half) / radius]
    }
}
