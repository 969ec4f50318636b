//! The physical bounds of every number an experiment file gives, in one table: a value
//! outside them is refused by name (`experiment::ExperimentFile::validate`), so that nothing
//! accepted can overflow, underflow to zero or hang a computation downstream (a 1e308 m
//! radius, a 1e-320 m wheel).
//!
//! The bounds are wide (a lab's robots sit well inside them) but finite: positions within
//! 10 km, rates within 1,000 rad/s, gains within 1e6, a wheel radius of 0.1 mm to 10 m.

/// A closed interval `[lo, hi]` with the unit of the quantity, for the error message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bound {
    /// the key as it stands in the file (`[k]` for an index)
    pub key: &'static str,
    /// the smallest value accepted
    pub lo: f64,
    /// the largest value accepted
    pub hi: f64,
    /// the unit, for the message (empty for a pure number)
    pub unit: &'static str,
}

const fn b(key: &'static str, lo: f64, hi: f64, unit: &'static str) -> Bound {
    Bound { key, lo, hi, unit }
}

impl Bound {
    /// A bound of another file's key (robots.toml's, say).
    pub const fn new(key: &'static str, lo: f64, hi: f64, unit: &'static str) -> Bound {
        b(key, lo, hi, unit)
    }
}

/// Farthest distance from the origin anything may be given at, metres.
pub const MAX_DISTANCE_M: f64 = 1e4;
/// Fastest rotation or rate of change, rad/s.
pub const MAX_RATE: f64 = 1e3;
/// Largest gain.
pub const MAX_GAIN: f64 = 1e6;
/// Largest angle given directly (phases, headings, slots), radians.
pub const MAX_ANGLE: f64 = 1e6;
/// Largest time given in the file (waypoints, perturbations), seconds.
pub const MAX_TIME_S: f64 = 1e7;

/// `rate_hz`: the camera's sample rate.
pub const RATE_HZ: Bound = b("rate_hz", 0.1, 1e5, "Hz");
/// `duration_s`: the run's length.
pub const DURATION_S: Bound = b("duration_s", 1e-3, MAX_TIME_S, "s");
/// `gains.alpha`: the tracking stiffness (eq. 3).
pub const ALPHA: Bound = b("gains.alpha", 1e-9, MAX_GAIN, "1/s^2");
/// `gains.beta`: the tracking damping (eq. 3).
pub const BETA: Bound = b("gains.beta", 1e-9, MAX_GAIN, "1/s");
/// `gains.gamma`: the consensus stiffness (eq. 4).
pub const GAMMA: Bound = b("gains.gamma", 0.0, MAX_GAIN, "1/s^2");
/// `gains.delta`: the consensus damping (eq. 4).
pub const DELTA: Bound = b("gains.delta", 0.0, MAX_GAIN, "1/s");
/// `ren.gamma0`: Ren's position gain (eq. 43).
pub const REN_GAMMA0: Bound = b("ren.gamma0", 0.0, MAX_GAIN, "1/s^2");
/// `ren.gamma1`: Ren's velocity gain (eq. 43).
pub const REN_GAMMA1: Bound = b("ren.gamma1", 0.0, MAX_GAIN, "1/s");
/// `ren.reference_gain`: Ren's weight g_ir of the reference (eq. 43).
pub const REN_REFERENCE_GAIN: Bound = b("ren.reference_gain", 0.0, MAX_GAIN, "");
/// `trajectory.centre`: the centre circle's centre, each coordinate.
pub const CENTRE: Bound = b("trajectory.centre", -MAX_DISTANCE_M, MAX_DISTANCE_M, "m");
/// `trajectory.centre_radius`: the centre circle's radius.
pub const CENTRE_RADIUS: Bound = b("trajectory.centre_radius", 0.0, MAX_DISTANCE_M, "m");
/// `trajectory.centre_rate`: the centre's angular rate on its circle.
pub const CENTRE_RATE: Bound = b("trajectory.centre_rate", -MAX_RATE, MAX_RATE, "rad/s");
/// `trajectory.centre_phase`: the centre's phase at t = 0.
pub const CENTRE_PHASE: Bound = b("trajectory.centre_phase", -MAX_ANGLE, MAX_ANGLE, "rad");
/// `trajectory.waypoints[k][0]`: a waypoint's time.
pub const WAYPOINT_T: Bound = b("trajectory.waypoints[k][0]", -MAX_TIME_S, MAX_TIME_S, "s");
/// `trajectory.waypoints[k][1..]`: a waypoint's coordinates.
pub const WAYPOINT_X: Bound = b(
    "trajectory.waypoints[k][1..]",
    -MAX_DISTANCE_M,
    MAX_DISTANCE_M,
    "m",
);
/// `trajectory.theta0`: the formation's rotation at t = 0.
pub const THETA0: Bound = b("trajectory.theta0", -MAX_ANGLE, MAX_ANGLE, "rad");
/// `trajectory.theta_rate`: the formation's rotation rate.
pub const THETA_RATE: Bound = b("trajectory.theta_rate", -MAX_RATE, MAX_RATE, "rad/s");
/// `trajectory.radius`: the formation's radius r0.
pub const RADIUS: Bound = b("trajectory.radius", -MAX_DISTANCE_M, MAX_DISTANCE_M, "m");
/// `trajectory.radius_amplitude`: the amplitude A of the radius' oscillation.
pub const RADIUS_AMPLITUDE: Bound = b(
    "trajectory.radius_amplitude",
    -MAX_DISTANCE_M,
    MAX_DISTANCE_M,
    "m",
);
/// `trajectory.radius_rate`: the rate of the radius' oscillation.
pub const RADIUS_RATE: Bound = b("trajectory.radius_rate", -MAX_RATE, MAX_RATE, "rad/s");
/// `trajectory.slots`: a robot's slot angle phi_i.
pub const SLOTS: Bound = b("trajectory.slots", -MAX_ANGLE, MAX_ANGLE, "rad");
/// `topology[k].start_s`: when a topology segment starts.
pub const TOPOLOGY_START: Bound = b("topology[k].start_s", 0.0, MAX_TIME_S, "s");
/// `topology[k].adjacency`: a weight a_ij of a custom topology.
pub const ADJACENCY: Bound = b("topology[k].adjacency", 0.0, MAX_GAIN, "");
/// `initial[k].position`: a robot's start position, each coordinate.
pub const INITIAL_POSITION: Bound = b("initial[k].position", -MAX_DISTANCE_M, MAX_DISTANCE_M, "m");
/// `initial[k].velocity`: a double integrator's start velocity, each coordinate.
pub const INITIAL_VELOCITY: Bound = b("initial[k].velocity", -1e3, 1e3, "m/s");
/// `initial[k].heading`: a DDR's start heading.
pub const INITIAL_HEADING: Bound = b("initial[k].heading", -MAX_ANGLE, MAX_ANGLE, "rad");
/// `initial[k].speed`: a DDR's start speed.
pub const INITIAL_SPEED: Bound = b("initial[k].speed", -1e3, 1e3, "m/s");
/// `robot.wheel_radius`: the wheels' radius R.
pub const WHEEL_RADIUS: Bound = b("robot.wheel_radius", 1e-4, 10.0, "m");
/// `robot.axle_length`: the distance L between the wheels.
pub const AXLE_LENGTH: Bound = b("robot.axle_length", 1e-3, 100.0, "m");
/// `robot.max_wheel_speed`: the motors' limit at the wheel.
pub const MAX_WHEEL_SPEED: Bound = b("robot.max_wheel_speed", 1e-3, 1e5, "rad/s");
/// `robot.min_speed`: v_min, guarding the singular map (34).
pub const MIN_SPEED: Bound = b("robot.min_speed", 1e-9, 1.0, "m/s");
/// `robot.wheel_lag_s`: each wheel's first-order lag.
pub const WHEEL_LAG: Bound = b("robot.wheel_lag_s", 0.0, 10.0, "s");
/// `robot.command_latency_frames`: the radio link's delay.
pub const COMMAND_LATENCY: Bound = b("robot.command_latency_frames", 0.0, 1000.0, "frames");
/// `noise.position_sigma_m`: the camera's position noise (standard deviation).
pub const POSITION_SIGMA: Bound = b("noise.position_sigma_m", 0.0, 10.0, "m");
/// `noise.heading_sigma_deg`: the camera's heading noise (standard deviation).
pub const HEADING_SIGMA: Bound = b("noise.heading_sigma_deg", 0.0, 360.0, "deg");
/// (below 1: a camera that never sees a robot is no camera)
pub const DROP_PROBABILITY: Bound = b("noise.drop_probability", 0.0, 0.999, "");
/// `noise.latency_frames`: the camera's delay.
pub const LATENCY_FRAMES: Bound = b("noise.latency_frames", 0.0, 1000.0, "frames");
/// `noise.velocity_filter_s`: the camera velocity's low-pass time constant.
pub const VELOCITY_FILTER: Bound = b("noise.velocity_filter_s", 0.0, 10.0, "s");
/// `safety.radius_m`: the closest two robot centres may come.
pub const SAFETY_RADIUS: Bound = b("safety.radius_m", 1e-3, 10.0, "m");
/// (a point on the axle, d = 0, cannot turn on the spot: its velocity is not fully actuated)
pub const SAFETY_PROJECTION: Bound = b("safety.projection_m", 1e-3, 1.0, "m");
/// `safety.gamma`: the barrier's decay rate per sample, h(k+1) >= (1 - gamma) h(k).
pub const SAFETY_GAMMA: Bound = b("safety.gamma", 1e-6, 1.0, "");
/// `safety.sensing_radius_m`: robots farther than this are not considered.
pub const SAFETY_SENSING: Bound = b("safety.sensing_radius_m", 1e-3, MAX_DISTANCE_M, "m");
/// `safety.margin_m`: kept beyond `radius_m` for the camera's error.
pub const SAFETY_MARGIN: Bound = b("safety.margin_m", 0.0, 10.0, "m");
/// `perturbation[k].start_s/end_s`: when a robot is held still (eq. 42).
pub const PERTURBATION_T: Bound = b(
    "perturbation[k].start_s/end_s",
    -MAX_TIME_S,
    MAX_TIME_S,
    "s",
);

/// Every bound, for the documentation and the tests.
pub const ALL: &[Bound] = &[
    RATE_HZ,
    DURATION_S,
    ALPHA,
    BETA,
    GAMMA,
    DELTA,
    REN_GAMMA0,
    REN_GAMMA1,
    REN_REFERENCE_GAIN,
    CENTRE,
    CENTRE_RADIUS,
    CENTRE_RATE,
    CENTRE_PHASE,
    WAYPOINT_T,
    WAYPOINT_X,
    THETA0,
    THETA_RATE,
    RADIUS,
    RADIUS_AMPLITUDE,
    RADIUS_RATE,
    SLOTS,
    TOPOLOGY_START,
    ADJACENCY,
    INITIAL_POSITION,
    INITIAL_VELOCITY,
    INITIAL_HEADING,
    INITIAL_SPEED,
    WHEEL_RADIUS,
    AXLE_LENGTH,
    MAX_WHEEL_SPEED,
    MIN_SPEED,
    WHEEL_LAG,
    COMMAND_LATENCY,
    POSITION_SIGMA,
    HEADING_SIGMA,
    DROP_PROBABILITY,
    LATENCY_FRAMES,
    VELOCITY_FILTER,
    SAFETY_RADIUS,
    SAFETY_PROJECTION,
    SAFETY_GAMMA,
    SAFETY_SENSING,
    SAFETY_MARGIN,
    PERTURBATION_T,
];

impl Bound {
    /// `x` if it is a number inside the bound; else the reason, naming the bound and unit.
    pub fn check(&self, x: f64) -> Result<f64, String> {
        if x.is_finite() && x >= self.lo && x <= self.hi {
            Ok(x)
        } else {
            let unit = if self.unit.is_empty() {
                String::new()
            } else {
                format!(" {}", self.unit)
            };
            Err(format!(
                "must be a number from {} to {}{unit}, got {x}",
                self.lo, self.hi
            ))
        }
    }
}

/// The longest experiment name, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// An experiment's name names its output folder: a plain file name (letters, digits, `-`,
/// `_`, `.`, `+`; not starting with `.`), so that it cannot leave the output directory.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || "-_.+".contains(c);
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(format!(
            "must be 1 to {MAX_NAME_LEN} characters, got {}",
            name.len()
        ));
    }
    if name.starts_with('.') || !name.chars().all(ok_char) {
        let shown: String = name.chars().take(MAX_NAME_LEN).collect();
        return Err(format!(
            "`{}` is not a plain file name: use letters, digits, '-', '_', '.', '+', not \
             starting with '.'",
            shown.escape_debug()
        ));
    }
    Ok(())
}

/// A name made from a file's stem: the characters a name may not hold become `_`.
pub fn name_from_stem(stem: &str) -> String {
    let s: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.+".contains(c) {
                c
            } else {
                '_'
            }
        })
        .take(MAX_NAME_LEN)
        .collect();
    let s = s.trim_start_matches('.').to_string();
    if s.is_empty() {
        "experiment".into()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the bound is closed, refuses non-numbers, and says the interval.
    #[test]
    fn a_bound_is_a_closed_interval_of_numbers() {
        assert_eq!(WHEEL_RADIUS.check(1e-4), Ok(1e-4));
        assert_eq!(WHEEL_RADIUS.check(10.0), Ok(10.0));
        for bad in [1e-320, 0.0, -1.0, 10.000001, f64::NAN, f64::INFINITY] {
            let e = WHEEL_RADIUS.check(bad).unwrap_err();
            assert!(e.contains("0.0001 to 10 m"), "{e}");
        }
        for bound in ALL {
            assert!(bound.lo <= bound.hi && bound.lo.is_finite() && bound.hi.is_finite());
        }
    }

    /// Truth: a name that could leave the output folder is refused; a stem is made safe.
    #[test]
    fn names_are_plain_file_names() {
        for ok in ["set1", "set3-full-ring", "my_exp.v2", "a+b"] {
            assert_eq!(check_name(ok), Ok(()), "{ok}");
        }
        let long = "x".repeat(1_000_000);
        for bad in [
            "", "../../x", "/abs", "a/b", ".hidden", "..", "a b", "é", &long,
        ] {
            let e = check_name(bad).unwrap_err();
            assert!(e.len() < 200, "the error stays short: {} bytes", e.len());
        }
        assert_eq!(name_from_stem("my exp"), "my_exp");
        assert_eq!(name_from_stem("..x"), "x");
        assert_eq!(name_from_stem("///"), "___");
        assert_eq!(name_from_stem(""), "experiment");
        assert_eq!(name_from_stem(&long).len(), MAX_NAME_LEN);
        assert_eq!(check_name(&name_from_stem("a/../b c")), Ok(()));
        // "1 to 64 characters": 64 is taken, 65 is not
        assert_eq!(check_name(&"x".repeat(MAX_NAME_LEN)), Ok(()));
        assert!(check_name(&"x".repeat(MAX_NAME_LEN + 1)).is_err());
    }
}
