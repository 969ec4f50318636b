//! The experiment description (a TOML file, or a built-in preset of the paper's sets), and
//! its validation into the plain data the simulator runs.

use crate::limits;
use crate::plant::RobotParams;
use crate::reference::{default_slots, CentrePath, NaturalSpline, Reference, MAX_DIMS};
use crate::safety::SafetyParams;
use crate::sensing::NoiseParams;
use crate::stability::Gains;
use crate::topology::{Schedule, Segment, Topology};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One revolution of the virtual centre at 0.1 rad/s: the paper's experiment length.
pub const REVOLUTION_S: f64 = 2.0 * PI / 0.1;

/// `plant`: the robots' model the simulator integrates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// Differential-drive robot with dynamic extension (eq. 28, 34, 35).
    Ddr,
    /// Double integrator in m dimensions (eq. 1).
    DoubleIntegrator,
}

/// `controller`: the control law every agent runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Tracking + consensus (eq. 2-4).
    Proposed,
    /// Tracking only (eq. 3): gamma = delta = 0 whatever the file says.
    Tracking,
    /// Ren's second-order model-reference consensus (eq. 43, with the paper's gaps settled as
    /// `sim::control_law` says).
    Ren,
}

impl ControllerKind {
    /// The name as the experiment file spells it (`proposed`, `tracking`, `ren`), for the summary.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Proposed => "proposed",
            ControllerKind::Tracking => "tracking",
            ControllerKind::Ren => "ren",
        }
    }
}

impl PlantKind {
    /// The name as the experiment file spells it (`ddr`, `double-integrator`), for the summary.
    pub fn name(self) -> &'static str {
        match self {
            PlantKind::Ddr => "ddr",
            PlantKind::DoubleIntegrator => "double-integrator",
        }
    }
}

/// `[trajectory]`: the circle family of eq. 38, 40, 41, or a centre through waypoints.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryFile {
    /// centre of the centre's circle (m coordinates; default the origin)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre: Option<Vec<f64>>,
    /// radius of the centre's circle, m (required unless `waypoints` is given)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre_radius: Option<f64>,
    /// rad/s
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre_rate: Option<f64>,
    /// the centre's phase on its circle at t = 0, rad (default 0)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre_phase: Option<f64>,
    /// rows `[t, x, y, ...]`: the centre passes through them (C2 natural cubic spline)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<Vec<Vec<f64>>>,
    /// theta(0): the formation's rotation at t = 0, rad (default 0)
    #[serde(default)]
    pub theta0: f64,
    /// rad/s: theta(t) = theta0 + theta_rate t
    pub theta_rate: f64,
    /// r0, m: r(t) = radius + radius_amplitude cos(radius_rate t)
    pub radius: f64,
    /// A of r(t), m (default 0: a constant radius)
    #[serde(default)]
    pub radius_amplitude: f64,
    /// rad/s, of r(t)'s oscillation (default 0)
    #[serde(default)]
    pub radius_rate: f64,
    /// phi_i in radians, one per robot (default 2 pi (i-1)/n)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slots: Option<Vec<f64>>,
}

/// `[[topology]]`: one segment of the schedule, in force from `start_s` until the next starts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopologyFile {
    /// when the segment starts, s (the first at 0, then strictly increasing)
    pub start_s: f64,
    /// `full`, `ring`, `tree` (the path 1-2-..-n), `star`, `none` or `custom`
    pub kind: String,
    /// rows of a_ij for `kind = "custom"`
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adjacency: Option<Vec<Vec<f64>>>,
}

/// `[[initial]]`: one robot's start, in robot order (robot 1 first); a robot left out starts
/// 4 cm off its slot.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialFile {
    /// m, one coordinate per dimension
    pub position: Vec<f64>,
    /// double integrator (default: the desired velocity at t = 0)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// DDR, radians (default: along the desired velocity at t = 0)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading: Option<f64>,
    /// DDR, m/s (default: the desired speed at t = 0)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
}

/// `[[perturbation]]`: a robot held still over (start_s, end_s) (eq. 42).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationFile {
    /// numbered from 1
    pub robot: usize,
    /// when the robot is stopped, s
    pub start_s: f64,
    /// when it is let go, s (after start_s)
    pub end_s: f64,
}

/// `[ren]`: gains of the comparison controller (43). The paper does not give them; by default
/// gamma0 = alpha and gamma1 = beta of `[gains]` (the same stiffness and damping as the
/// proposed controller), and every robot sees the reference (g_ir = 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenFile {
    /// position gain of (43), 1/s^2 (default `gains.alpha`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma0: Option<f64>,
    /// velocity gain of (43), 1/s (default `gains.beta`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma1: Option<f64>,
    /// g_ir, the weight of the reference in (43) (default 1: every robot sees it)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_gain: Option<f64>,
}

/// The experiment file, as written by users and printed by `--print-config`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// names the output folder: a plain file name (default `experiment`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// n, the number of robots: 1 to 4096
    pub agents: usize,
    /// the run's length, s (the presets: one revolution, [`REVOLUTION_S`])
    pub duration_s: f64,
    /// the camera's rate, Hz: control is sampled and held
    pub rate_hz: f64,
    /// `ddr` (eq. 34-35) or `double-integrator` (eq. 1)
    pub plant: PlantKind,
    /// the number of dimensions m (default 2; a DDR needs 2)
    #[serde(default = "two")]
    pub dimensions: usize,
    /// `proposed` (eq. 2-4), `tracking` (eq. 3) or `ren` (eq. 43)
    pub controller: ControllerKind,
    /// the camera noise's seed (default 0)
    #[serde(default)]
    pub seed: u64,
    /// `[gains]`: alpha, beta (tracking, eq. 3) and gamma, delta (consensus, eq. 4)
    pub gains: Gains,
    /// `[ren]`: Ren's controller's gains (each defaults as [`RenFile`] says)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ren: Option<RenFile>,
    /// `[trajectory]`: the formation reference
    pub trajectory: TrajectoryFile,
    /// `[[topology]]`: the topology schedule, at least one segment
    pub topology: Vec<TopologyFile>,
    /// `[[initial]]`: the robots' starts, robot 1 first (default: 4 cm off each slot)
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub initial: Vec<InitialFile>,
    /// `[robot]`: the differential-drive robot's geometry, limits and delays
    #[serde(default)]
    pub robot: RobotParams,
    /// `[noise]`: the camera's noise and delay (default: a perfect camera)
    #[serde(default)]
    pub noise: NoiseParams,
    /// the safety filter: on when the section is there
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyParams>,
    /// `[[perturbation]]`: robots held still (eq. 42); none by default
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub perturbation: Vec<PerturbationFile>,
}

fn two() -> usize {
    2
}

/// A reason an experiment is not runnable, with the key it concerns (dotted path).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("key `{key}`: {reason}")]
pub struct ConfigError {
    /// the key's dotted path (`gains.alpha`, `topology[1].kind`), or `(file)` for a syntax error
    pub key: String,
    /// why the value is refused
    pub reason: String,
}

fn err<T>(key: impl Into<String>, reason: impl Into<String>) -> Result<T, ConfigError> {
    Err(ConfigError {
        key: key.into(),
        reason: reason.into(),
    })
}

/// Parses an experiment file's TOML text. Unknown (mistyped) and missing keys are reported
/// with their path.
pub fn parse(text: &str) -> Result<ExperimentFile, ConfigError> {
    parse_toml(text)
}

/// Parses TOML text into `T` (every configuration file of the project: the experiment,
/// robots.toml): a syntax error names its line and column, an unknown or missing key its
/// dotted path.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ConfigError> {
    let de = toml::de::Deserializer::parse(text).map_err(|e| {
        let at = e.span().map_or(String::new(), |s| {
            let before = &text[..s.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |p| p + 1) + 1;
            format!(" at line {line}, column {col}")
        });
        ConfigError {
            key: "(file)".into(),
            reason: format!("not valid TOML{at}: {}", e.message().trim()),
        }
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let reason = e.into_inner().message().to_string();
        // A missing key cannot be located by the path (it is not there): name it from the
        // message "missing field `x`".
        let missing = reason
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next())
            .map(str::to_string);
        let key = match (path.as_str(), missing) {
            (".", Some(m)) => m,
            (p, Some(m)) => format!("{p}.{m}"),
            (".", None) => "(top level)".into(),
            (p, None) => p.to_string(),
        };
        ConfigError { key, reason }
    })
}

/// Initial state of one robot, validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Initial {
    /// m (coordinates beyond `dims` unused)
    pub position: [f64; MAX_DIMS],
    /// m/s (a DDR's: its speed along its heading)
    pub velocity: [f64; MAX_DIMS],
    /// rad, from +x (DDR)
    pub heading: f64,
    /// m/s, along the heading (DDR)
    pub speed: f64,
}

/// Ren's controller parameters, validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenParams {
    /// position gain, 1/s^2
    pub gamma0: f64,
    /// velocity gain, 1/s
    pub gamma1: f64,
    /// g_ir, the weight of the reference
    pub reference_gain: f64,
}

/// Robot k (0-based) held still over (start_s, end_s) (eq. 42).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    /// 0-based
    pub robot: usize,
    /// when the robot is stopped, s
    pub start_s: f64,
    /// when it is let go, s
    pub end_s: f64,
}

/// A validated experiment: everything the simulator needs, nothing it must check again.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// names the output folder (a plain file name)
    pub name: String,
    /// the number of robots, 1 to 4096
    pub n: usize,
    /// the number of dimensions m: 2 to `MAX_DIMS` (2 for a DDR)
    pub dims: usize,
    /// the run's length, s
    pub duration_s: f64,
    /// the camera's sample rate, Hz
    pub rate_hz: f64,
    /// round(duration_s * rate_hz); sample k is taken at t_k = k / rate_hz
    pub samples: usize,
    /// the robots' model
    pub plant: PlantKind,
    /// the control law
    pub controller: ControllerKind,
    /// eq. 3, 4 (gamma = delta = 0 for the tracking controller)
    pub gains: Gains,
    /// eq. 43's gains, defaults settled (used by the `ren` controller only)
    pub ren: RenParams,
    /// the formation reference: the centre's path, rotation, radius and slots (eq. 38, 40, 41)
    pub reference: Reference,
    /// the topology in force over time
    pub schedule: Schedule,
    /// one per robot, robot 1 first
    pub initial: Vec<Initial>,
    /// the robots' geometry, wheel limit and delays (DDR)
    pub robot: RobotParams,
    /// the camera's noise and delay
    pub noise: NoiseParams,
    /// the safety filter's parameters (None: off)
    pub safety: Option<SafetyParams>,
    /// robots held still (eq. 42), in file order
    pub perturbations: Vec<Perturbation>,
    /// the camera noise's seed
    pub seed: u64,
}

/// `x` if it lies within the bound `b` (see [`crate::limits`]); else the error at `key`.
fn within(b: &limits::Bound, key: &str, x: f64) -> Result<f64, ConfigError> {
    b.check(x).or_else(|reason| err(key, reason))
}

impl ExperimentFile {
    /// Checks every value and builds the [`Experiment`].
    pub fn validate(&self) -> Result<Experiment, ConfigError> {
        let n = self.agents;
        if n == 0 || n > 4096 {
            return err("agents", format!("must be between 1 and 4096, got {n}"));
        }
        let dims = self.dimensions;
        if !(2..=MAX_DIMS).contains(&dims) {
            return err(
                "dimensions",
                format!("must be between 2 and {MAX_DIMS} (the formation lives in the x-y plane), got {dims}"),
            );
        }
        if self.plant == PlantKind::Ddr && dims != 2 {
            return err(
                "dimensions",
                format!("a differential-drive robot moves in 2 dimensions, got {dims}"),
            );
        }
        let duration_s = within(&limits::DURATION_S, "duration_s", self.duration_s)?;
        let rate_hz = within(&limits::RATE_HZ, "rate_hz", self.rate_hz)?;
        let samples = (duration_s * rate_hz).round() as usize;
        if !(1..=50_000_000).contains(&samples) {
            return err(
                "duration_s",
                format!("gives {samples} samples at rate_hz = {rate_hz}; need 1 to 50,000,000"),
            );
        }
        let (gains, ren) = self.gains_and_ren()?;
        let reference = self.trajectory_reference(n, dims)?;
        let schedule = self.schedule(n, duration_s)?;
        self.check_robot_and_noise()?;
        let safety = self.safety()?;
        let perturbations = self.perturbations(n)?;
        let initial = self.initial_states(n, dims, &reference)?;
        let name = self.name.clone().unwrap_or_else(|| "experiment".into());
        limits::check_name(&name).or_else(|reason| err("name", reason))?;
        Ok(Experiment {
            name,
            n,
            dims,
            duration_s,
            rate_hz,
            samples,
            plant: self.plant,
            controller: self.controller,
            gains,
            ren,
            reference,
            schedule,
            initial,
            robot: self.robot,
            noise: self.noise,
            safety,
            perturbations,
            seed: self.seed,
        })
    }

    /// `[gains]` (tracking only: no consensus) and `[ren]` (its gains default to ours).
    fn gains_and_ren(&self) -> Result<(Gains, RenParams), ConfigError> {
        let g = self.gains;
        within(&limits::ALPHA, "gains.alpha", g.alpha)?;
        within(&limits::BETA, "gains.beta", g.beta)?;
        within(&limits::GAMMA, "gains.gamma", g.gamma)?;
        within(&limits::DELTA, "gains.delta", g.delta)?;
        let gains = if self.controller == ControllerKind::Tracking {
            Gains {
                gamma: 0.0,
                delta: 0.0,
                ..g
            }
        } else {
            g
        };
        let ren_file = self.ren.unwrap_or(RenFile {
            gamma0: None,
            gamma1: None,
            reference_gain: None,
        });
        let ren = RenParams {
            gamma0: within(
                &limits::REN_GAMMA0,
                "ren.gamma0",
                ren_file.gamma0.unwrap_or(g.alpha),
            )?,
            gamma1: within(
                &limits::REN_GAMMA1,
                "ren.gamma1",
                ren_file.gamma1.unwrap_or(g.beta),
            )?,
            reference_gain: within(
                &limits::REN_REFERENCE_GAIN,
                "ren.reference_gain",
                ren_file.reference_gain.unwrap_or(1.0),
            )?,
        };
        Ok((gains, ren))
    }

    /// `[robot]` and `[noise]`: every number within its bound (named by the bound's key).
    fn check_robot_and_noise(&self) -> Result<(), ConfigError> {
        let (r, z) = (&self.robot, &self.noise);
        for (bound, x) in [
            (&limits::WHEEL_RADIUS, r.wheel_radius),
            (&limits::AXLE_LENGTH, r.axle_length),
            (&limits::MAX_WHEEL_SPEED, r.max_wheel_speed),
            (&limits::MIN_SPEED, r.min_speed),
            (&limits::WHEEL_LAG, r.wheel_lag_s),
            (&limits::COMMAND_LATENCY, r.command_latency_frames as f64),
            (&limits::POSITION_SIGMA, z.position_sigma_m),
            (&limits::HEADING_SIGMA, z.heading_sigma_deg),
            (&limits::DROP_PROBABILITY, z.drop_probability),
            (&limits::LATENCY_FRAMES, z.latency_frames as f64),
            (&limits::VELOCITY_FILTER, z.velocity_filter_s),
        ] {
            within(bound, bound.key, x)?;
        }
        Ok(())
    }

    /// `[safety]`: differential-drive robots only, every number within its bound, and a
    /// sensing radius beyond the closest the projected points may come.
    fn safety(&self) -> Result<Option<SafetyParams>, ConfigError> {
        let Some(s) = self.safety else {
            return Ok(None);
        };
        if self.plant != PlantKind::Ddr {
            return err(
                "safety",
                "the safety filter is for differential-drive robots (plant = \"ddr\")",
            );
        }
        for (bound, x) in [
            (&limits::SAFETY_RADIUS, s.radius_m),
            (&limits::SAFETY_PROJECTION, s.projection_m),
            (&limits::SAFETY_GAMMA, s.gamma),
            (&limits::SAFETY_SENSING, s.sensing_radius_m),
            (&limits::SAFETY_MARGIN, s.margin_m),
        ] {
            within(bound, bound.key, x)?;
        }
        if s.sensing_radius_m <= s.point_radius() {
            return err(
                "safety.sensing_radius_m",
                format!(
                    "must exceed radius_m + margin_m + 2 projection_m = {} m (a robot must be seen before it is too close), got {}",
                    s.point_radius(),
                    s.sensing_radius_m
                ),
            );
        }
        Ok(Some(s))
    }

    /// `[[perturbation]]`: robots numbered from 1, each interval inside the time bounds and
    /// ending after it starts.
    fn perturbations(&self, n: usize) -> Result<Vec<Perturbation>, ConfigError> {
        let mut out = Vec::new();
        for (k, p) in self.perturbation.iter().enumerate() {
            let key = |f: &str| format!("perturbation[{k}].{f}");
            if p.robot < 1 || p.robot > n {
                return err(
                    key("robot"),
                    format!("robots are numbered 1..={n}, got {}", p.robot),
                );
            }
            within(&limits::PERTURBATION_T, &key("start_s"), p.start_s)?;
            within(&limits::PERTURBATION_T, &key("end_s"), p.end_s)?;
            if p.end_s <= p.start_s {
                return err(
                    key("end_s"),
                    format!("must be after start_s = {}", p.start_s),
                );
            }
            out.push(Perturbation {
                robot: p.robot - 1,
                start_s: p.start_s,
                end_s: p.end_s,
            });
        }
        Ok(out)
    }

    fn trajectory_reference(&self, n: usize, dims: usize) -> Result<Reference, ConfigError> {
        let tr = &self.trajectory;
        let centre = match &tr.waypoints {
            Some(rows) => Self::waypoint_centre(rows, tr, dims)?,
            None => Self::circle_centre(tr, dims)?,
        };
        let slots = Self::slots(tr, n)?;
        Ok(Reference {
            centre,
            dims,
            theta0: within(&limits::THETA0, "trajectory.theta0", tr.theta0)?,
            theta_rate: within(&limits::THETA_RATE, "trajectory.theta_rate", tr.theta_rate)?,
            radius: within(&limits::RADIUS, "trajectory.radius", tr.radius)?,
            radius_amplitude: within(
                &limits::RADIUS_AMPLITUDE,
                "trajectory.radius_amplitude",
                tr.radius_amplitude,
            )?,
            radius_rate: within(
                &limits::RADIUS_RATE,
                "trajectory.radius_rate",
                tr.radius_rate,
            )?,
            slots,
        })
    }

    /// `trajectory.waypoints`: rows [t, x, y, ...], times strictly increasing; one natural
    /// cubic spline per axis.
    fn waypoint_centre(
        rows: &[Vec<f64>],
        tr: &TrajectoryFile,
        dims: usize,
    ) -> Result<CentrePath, ConfigError> {
        if tr.centre_radius.is_some() || tr.centre_rate.is_some() {
            return err(
                "trajectory.waypoints",
                "give either waypoints or centre_radius/centre_rate, not both",
            );
        }
        if rows.len() < 2 {
            return err(
                "trajectory.waypoints",
                format!("needs at least 2 rows, got {}", rows.len()),
            );
        }
        for (k, r) in rows.iter().enumerate() {
            if r.len() != dims + 1 {
                return err(
                    format!("trajectory.waypoints[{k}]"),
                    format!("must be [t, {} coordinates], got {} numbers", dims, r.len()),
                );
            }
            let key = format!("trajectory.waypoints[{k}]");
            within(&limits::WAYPOINT_T, &key, r[0])?;
            for &x in &r[1..] {
                within(&limits::WAYPOINT_X, &key, x)?;
            }
            if k > 0 && r[0] <= rows[k - 1][0] {
                return err(
                    format!("trajectory.waypoints[{k}]"),
                    "times must increase strictly",
                );
            }
        }
        let t: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        Ok(CentrePath::Waypoints(
            (0..dims)
                .map(|d| NaturalSpline::new(&t, &rows.iter().map(|r| r[d + 1]).collect::<Vec<_>>()))
                .collect(),
        ))
    }

    /// `trajectory.centre_radius`, `centre_rate` (and `centre`, `centre_phase`): a circle.
    fn circle_centre(tr: &TrajectoryFile, dims: usize) -> Result<CentrePath, ConfigError> {
        let Some(radius) = tr.centre_radius else {
            return err(
                "trajectory.centre_radius",
                "missing (or give trajectory.waypoints)",
            );
        };
        let Some(rate) = tr.centre_rate else {
            return err(
                "trajectory.centre_rate",
                "missing (or give trajectory.waypoints)",
            );
        };
        let mut c = [0.0; MAX_DIMS];
        if let Some(v) = &tr.centre {
            if v.len() != dims {
                return err(
                    "trajectory.centre",
                    format!("needs {dims} coordinates, got {}", v.len()),
                );
            }
            for (k, &x) in v.iter().enumerate() {
                c[k] = within(&limits::CENTRE, "trajectory.centre", x)?;
            }
        }
        Ok(CentrePath::Circle {
            centre: c,
            radius: within(&limits::CENTRE_RADIUS, "trajectory.centre_radius", radius)?,
            rate: within(&limits::CENTRE_RATE, "trajectory.centre_rate", rate)?,
            phase: within(
                &limits::CENTRE_PHASE,
                "trajectory.centre_phase",
                tr.centre_phase.unwrap_or(0.0),
            )?,
        })
    }

    /// `trajectory.slots`: one angle per robot (extra ones ignored), or evenly spaced.
    fn slots(tr: &TrajectoryFile, n: usize) -> Result<Vec<f64>, ConfigError> {
        Ok(match &tr.slots {
            Some(s) if s.len() < n => {
                return err(
                    "trajectory.slots",
                    format!("needs one angle per robot ({n}), got {}", s.len()),
                )
            }
            Some(s) => {
                for &x in s {
                    within(&limits::SLOTS, "trajectory.slots", x)?;
                }
                s[..n].to_vec()
            }
            None => default_slots(n),
        })
    }

    fn schedule(&self, n: usize, duration_s: f64) -> Result<Schedule, ConfigError> {
        if self.topology.is_empty() {
            return err("topology", "needs at least one [[topology]] segment");
        }
        let mut segments = Vec::new();
        for (k, s) in self.topology.iter().enumerate() {
            let key = |f: &str| format!("topology[{k}].{f}");
            let start = within(&limits::TOPOLOGY_START, &key("start_s"), s.start_s)?;
            if k == 0 && start != 0.0 {
                return err(
                    key("start_s"),
                    format!("the first segment must start at 0, got {start}"),
                );
            }
            if k > 0 && start <= self.topology[k - 1].start_s {
                return err(key("start_s"), "segments must start in increasing order");
            }
            if start >= duration_s {
                return err(
                    key("start_s"),
                    format!("starts after the run ends ({duration_s} s)"),
                );
            }
            let topology = Topology::from_parts(&s.kind, s.adjacency.as_deref(), Some(n))
                .or_else(|e| err(format!("topology[{k}].{}", e.at), e.why))?;
            segments.push(Segment {
                start_s: start,
                topology,
            });
        }
        Ok(Schedule { segments })
    }

    /// `[[initial]]`: robot i's entry over its default (on its slot at t = 0 with the desired
    /// velocity, or 4 cm off it when the file gives none), checked by key.
    fn initial_states(
        &self,
        n: usize,
        dims: usize,
        reference: &Reference,
    ) -> Result<Vec<Initial>, ConfigError> {
        if self.initial.len() > n {
            return err(
                "initial",
                format!("has {} entries for {n} robots", self.initial.len()),
            );
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let d = reference.desired(i, 0.0);
            let mut st = Initial {
                position: d.pos,
                velocity: d.vel,
                heading: d.vel[1].atan2(d.vel[0]),
                speed: (d.vel[0] * d.vel[0] + d.vel[1] * d.vel[1]).sqrt(),
            };
            match self.initial.get(i) {
                Some(f) => self.apply_initial(f, i, dims, &mut st)?,
                None => {
                    // Not given: 4 cm from the slot, in a direction that differs per robot.
                    let a = 2.4 * (i + 1) as f64;
                    st.position[0] += 0.04 * a.cos();
                    st.position[1] += 0.04 * a.sin();
                }
            }
            if self.plant == PlantKind::Ddr {
                st.velocity = [0.0; MAX_DIMS];
                st.velocity[0] = st.speed * st.heading.cos();
                st.velocity[1] = st.speed * st.heading.sin();
            }
            out.push(st);
        }
        Ok(out)
    }

    /// `initial[i]`'s numbers into `st`: a position of `dims` coordinates; a DDR's heading
    /// and speed, a double integrator's velocity, each within its bound.
    fn apply_initial(
        &self,
        f: &InitialFile,
        i: usize,
        dims: usize,
        st: &mut Initial,
    ) -> Result<(), ConfigError> {
        let key = |s: &str| format!("initial[{i}].{s}");
        let coordinates = |what: &str, xs: &[f64], b: &limits::Bound, to: &mut [f64]| {
            if xs.len() != dims {
                return err(
                    key(what),
                    format!("needs {dims} coordinates, got {}", xs.len()),
                );
            }
            for (k, &x) in xs.iter().enumerate() {
                to[k] = within(b, &key(what), x)?;
            }
            Ok(())
        };
        coordinates(
            "position",
            &f.position,
            &limits::INITIAL_POSITION,
            &mut st.position,
        )?;
        if let Some(v) = &f.velocity {
            if self.plant == PlantKind::Ddr {
                return err(
                    key("velocity"),
                    "a DDR starts from heading and speed, not velocity",
                );
            }
            coordinates("velocity", v, &limits::INITIAL_VELOCITY, &mut st.velocity)?;
        }
        if self.plant == PlantKind::DoubleIntegrator && (f.heading.is_some() || f.speed.is_some()) {
            return err(
                key("heading"),
                "a double integrator starts from velocity, not heading/speed",
            );
        }
        if let Some(h) = f.heading {
            st.heading = within(&limits::INITIAL_HEADING, &key("heading"), h)?;
        }
        if let Some(s) = f.speed {
            st.speed = within(&limits::INITIAL_SPEED, &key("speed"), s)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// The paper's experiments (sets 1-5 of its section 5)

/// Names of the built-in presets, with what each reproduces.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "set1",
        "eq. 40: circle, slow rotation; full topology (override with --topology)",
    ),
    (
        "set2",
        "eq. 41: circle, rotation and scaling; full topology (override with --topology)",
    ),
    (
        "set3",
        "set1 trajectory; tree -> ring at 20.94 s -> full at 41.88 s (Table 2)",
    ),
    (
        "set3-full-ring",
        "set1 trajectory; full -> ring at 30 s, robot 1 held still 29.5-30.5 s (Table 3)",
    ),
    ("set3-full-tree", "as set3-full-ring, full -> tree"),
    ("set3-ring-full", "as set3-full-ring, ring -> full"),
    ("set3-ring-tree", "as set3-full-ring, ring -> tree"),
    ("set3-tree-full", "as set3-full-ring, tree -> full"),
    ("set3-tree-ring", "as set3-full-ring, tree -> ring"),
    ("set4", "Ren's controller (43), set1 trajectory, tree"),
    (
        "set4-scaling",
        "Ren's controller (43), set2 trajectory, tree",
    ),
    ("set5", "tracking only (3), set2 trajectory"),
    (
        "set5-perturbation",
        "tracking only (3), set1 trajectory, robot 1 held still 29.5-30.5 s (eq. 42)",
    ),
    (
        "swap",
        "four robots start opposite their slots and must cross the centre; safety filter on",
    ),
    (
        "contract",
        "set1's path with r(t) = 0.1 + 0.3 cos(0.05 t): the slots cross at 38.2 s; safety filter on",
    ),
];

/// Start offsets from the slots (m), `--start offsets`: the same as the numpy peer's
/// (bench/peers/sweep_numpy.py), so that its gain search and ours simulate the same runs. The
/// presets start the robots on their slots: the paper does not give its start poses, and its
/// 1.57 mm mean over a whole set1 run leaves no room for a convergence from centimetres away.
pub const START_OFFSETS: [[f64; 2]; 4] =
    [[0.06, -0.02], [0.01, 0.04], [-0.03, -0.05], [0.02, 0.03]];

fn set1_file() -> ExperimentFile {
    let traj = TrajectoryFile {
        centre: None,
        centre_radius: Some(0.7),
        centre_rate: Some(0.1),
        centre_phase: None,
        waypoints: None,
        theta0: 0.0,
        theta_rate: 0.1,
        radius: 0.2,
        radius_amplitude: 0.0,
        radius_rate: 0.0,
        slots: None,
    };
    let mut f = ExperimentFile {
        name: Some("set1".into()),
        agents: 4,
        duration_s: REVOLUTION_S,
        rate_hz: 30.0,
        plant: PlantKind::Ddr,
        dimensions: 2,
        controller: ControllerKind::Proposed,
        seed: 1,
        gains: Gains::PAPER,
        ren: None,
        trajectory: traj,
        topology: vec![TopologyFile {
            start_s: 0.0,
            kind: "full".into(),
            adjacency: None,
        }],
        initial: vec![],
        robot: RobotParams::LAB,
        noise: NoiseParams::LAB,
        safety: None,
        perturbation: vec![],
    };
    f.set_initial_offsets(&[[0.0; 2]; 4]);
    f
}

impl ExperimentFile {
    /// Places robot i at its slot at t = 0 plus `off[i]`, heading along and at the speed of
    /// its desired velocity.
    fn set_initial_offsets(&mut self, off: &[[f64; 2]]) {
        self.try_initial_offsets(off)
            .expect("preset trajectory is valid");
    }

    fn try_initial_offsets(&mut self, off: &[[f64; 2]]) -> Result<(), ConfigError> {
        if self.dimensions != 2 {
            return err("dimensions", "starts on or off the slots are planar (2)");
        }
        let reference = self.trajectory_reference(self.agents, 2)?;
        self.initial = off
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let d = reference.desired(i, 0.0);
                let position = vec![d.pos[0] + o[0], d.pos[1] + o[1]];
                // the slot's velocity, in the form each plant starts from
                match self.plant {
                    PlantKind::DoubleIntegrator => InitialFile {
                        position,
                        velocity: Some(vec![d.vel[0], d.vel[1]]),
                        heading: None,
                        speed: None,
                    },
                    PlantKind::Ddr => InitialFile {
                        position,
                        velocity: None,
                        heading: Some(d.vel[1].atan2(d.vel[0])),
                        speed: Some((d.vel[0] * d.vel[0] + d.vel[1] * d.vel[1]).sqrt()),
                    },
                }
            })
            .collect();
        Ok(())
    }

    /// `swap`: a fixed centre, radius 0.4 m turning at 0.05 rad/s; robot i starts at rest on
    /// the slot opposite its own, facing the centre, so that all four cross it (without the
    /// filter they meet there).
    fn use_swap(&mut self) {
        self.duration_s = 40.0;
        self.trajectory.centre_radius = Some(0.0);
        self.trajectory.centre_rate = Some(0.0);
        self.trajectory.theta_rate = 0.05;
        self.trajectory.radius = 0.4;
        self.set_initial_offsets(&[[0.0; 2]; 4]);
        let slot = |i: usize| self.initial[i].position.clone();
        let opposite: Vec<Vec<f64>> = (0..4).map(|i| slot((i + 2) % 4)).collect();
        for (ini, p) in self.initial.iter_mut().zip(opposite) {
            ini.heading = Some((-p[1]).atan2(-p[0]));
            ini.speed = Some(0.0);
            ini.position = p;
        }
        self.safety = Some(SafetyParams::LAB);
    }

    /// `contract`: set1's path with a radius that passes through zero (eq. 41's form), from
    /// 0.4 m to -0.2 m over the run.
    fn use_contract(&mut self) {
        self.trajectory.radius = 0.1;
        self.trajectory.radius_amplitude = 0.3;
        self.trajectory.radius_rate = 0.05;
        self.set_initial_offsets(&[[0.0; 2]; 4]);
        self.safety = Some(SafetyParams::LAB);
    }

    fn use_set2_trajectory(&mut self) {
        self.trajectory.theta_rate = 0.3;
        self.trajectory.radius = 0.4;
        self.trajectory.radius_amplitude = 0.2;
        self.trajectory.radius_rate = 0.2;
        let off = vec![[0.0; 2]; self.agents];
        self.set_initial_offsets(&off);
    }

    /// `--start`: every robot starts on its slot, or (`offsets`) `START_OFFSETS` off it
    /// (robot i takes entry i mod 4), heading along and at the speed of its desired velocity.
    pub fn start_at_slots(&mut self, offsets: bool) -> Result<(), ConfigError> {
        let off: Vec<[f64; 2]> = (0..self.agents)
            .map(|i| {
                if offsets {
                    START_OFFSETS[i % 4]
                } else {
                    [0.0; 2]
                }
            })
            .collect();
        self.try_initial_offsets(&off)
    }

    fn topologies(&mut self, seq: &[(f64, &str)]) {
        self.topology = seq
            .iter()
            .map(|&(s, k)| TopologyFile {
                start_s: s,
                kind: k.into(),
                adjacency: None,
            })
            .collect();
    }

    /// Replaces the schedule by one topology for the whole run (the `--topology` option).
    pub fn set_topology(&mut self, kind: &str) {
        self.topologies(&[(0.0, kind)]);
    }

    /// Changes the number of robots (`--agents`): slots respaced, initial states beyond the
    /// new count dropped, missing ones defaulted, custom adjacencies must then fit (checked).
    pub fn set_agents(&mut self, n: usize) {
        self.agents = n;
        self.initial.truncate(n);
        if let Some(s) = &mut self.trajectory.slots {
            if s.len() != n {
                self.trajectory.slots = None;
            }
        }
    }
}

/// The preset called `name`, as a file users can print and edit.
pub fn preset(name: &str) -> Option<ExperimentFile> {
    let mut f = set1_file();
    let perturb = |f: &mut ExperimentFile| {
        f.perturbation = vec![PerturbationFile {
            robot: 1,
            start_s: 29.5,
            end_s: 30.5,
        }];
    };
    match name {
        "set1" => {}
        "set2" => f.use_set2_trajectory(),
        "swap" => f.use_swap(),
        "contract" => f.use_contract(),
        "set3" => f.topologies(&[(0.0, "tree"), (20.94, "ring"), (41.88, "full")]),
        "set4" => {
            f.controller = ControllerKind::Ren;
            f.set_topology("tree");
        }
        "set4-scaling" => {
            f.use_set2_trajectory();
            f.controller = ControllerKind::Ren;
            f.set_topology("tree");
        }
        "set5" => {
            f.use_set2_trajectory();
            f.controller = ControllerKind::Tracking;
            f.set_topology("none");
        }
        "set5-perturbation" => {
            f.controller = ControllerKind::Tracking;
            f.set_topology("none");
            perturb(&mut f);
        }
        other => {
            let rest = other.strip_prefix("set3-")?;
            let (a, b) = rest.split_once('-')?;
            let ok = |k: &str| ["full", "ring", "tree"].contains(&k);
            if !ok(a) || !ok(b) || a == b {
                return None;
            }
            f.topologies(&[(0.0, a), (30.0, b)]);
            perturb(&mut f);
        }
    }
    f.name = Some(name.into());
    Some(f)
}

/// TOML text of a file (`--print-config`).
pub fn to_toml(f: &ExperimentFile) -> String {
    toml::to_string(f).expect("an experiment file always serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    // Equivalent mutant (cargo-mutants), which no test can kill: `use_swap`'s opposite slot
    // `(i + 2) % 4` made `(i - 2) % 4`. The release profile (README's test command, and
    // `--profile mutants`) wraps on overflow, and 4 divides 2^64, so the wrapped difference
    // leaves the same remainder for every i (a debug build would panic at i < 2 instead).

    #[test]
    fn every_preset_validates_and_round_trips_through_toml() {
        for (name, _) in PRESETS {
            let f = preset(name).unwrap();
            f.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            let back = parse(&to_toml(&f)).unwrap();
            assert_eq!(back, f, "{name}");
        }
        assert!(preset("set3-ring-ring").is_none());
        assert!(preset("set9").is_none());
    }

    #[test]
    fn errors_name_the_key() {
        let base = to_toml(&preset("set1").unwrap());
        let e = parse(&base.replace("alpha = 0.172", "alpah = 0.172")).unwrap_err();
        assert!(e.key.contains("gains") && e.reason.contains("alpah"), "{e}");
        let e = parse(&base.replace("rate_hz = 30.0", "")).unwrap_err();
        assert!(e.reason.contains("rate_hz"), "{e}");
        let mut f = preset("set1").unwrap();
        f.gains.beta = -1.0;
        assert_eq!(f.validate().unwrap_err().key, "gains.beta");
        f.gains.beta = f64::NAN;
        assert_eq!(f.validate().unwrap_err().key, "gains.beta");
        let mut f = preset("set1").unwrap();
        f.topology[0] = TopologyFile {
            start_s: 0.0,
            kind: "custom".into(),
            adjacency: Some(vec![vec![0.0, 1.0, 0.0, 0.0]; 3]),
        };
        assert_eq!(f.validate().unwrap_err().key, "topology[0].adjacency");
        f.topology[0].adjacency = Some(vec![vec![0.0, 1.0, 0.0]; 4]);
        assert_eq!(f.validate().unwrap_err().key, "topology[0].adjacency[0]");
        let mut f = preset("set1").unwrap();
        f.rate_hz = 0.0;
        assert_eq!(f.validate().unwrap_err().key, "rate_hz");
    }
}
