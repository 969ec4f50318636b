//! The payloads: fixed-size `#[repr(C)]` messages with explicit, versioned type names, their
//! validation (one header check shared by all), and zero-valued constructors for building
//! them field by field.

use crate::{Vec4, MAX_AGENTS, WIRE_VERSION};
use formation::reference::MAX_DIMS;
use iceoryx2::prelude::*;

/// A frame of the camera (or of the plant simulator standing in for it) for one robot.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::PoseV1")]
#[repr(C)]
pub struct PoseV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// robot number, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample this frame serves (k)
    pub seq: u64,
    /// the sample at which it was captured (k - latency)
    pub capture_seq: u64,
    /// capture time, seconds: the agent's only clock
    pub t: f64,
    /// 0: the robot is not in this frame (dropped): the agent sends no new command
    pub seen: u32,
    /// padding, always 0
    pub _pad: u32,
    /// measured position (true plus the camera's noise), m
    pub pos: Vec4,
    /// measured heading, rad (DDR; double integrator: unused)
    pub theta: f64,
    /// encoder speed (plant-sim) or speed estimated from the track (vision)
    pub speed: f64,
    /// velocity (double integrator)
    pub vel: Vec4,
    /// the robot's newest command, executing or still on its way over the radio (NaN when
    /// unknown, as from a camera): lets an agent that (re)starts continue from it
    pub hint_v_cmd: f64,
    /// the acceleration of that command, m/s^2 (NaN when unknown)
    pub hint_u: Vec4,
}

/// What agent i tells its neighbours for sample `seq`, sent just before its command of sample
/// `seq - 1`: that it is alive, and the acceleration of the command in force (Ren's
/// a_j of the previous sample). Its errors are not needed: each neighbour computes them from
/// i's pose in the scene, with the same function on the same numbers.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::StateV1")]
#[repr(C)]
pub struct StateV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// the agent's robot, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample this state is for (its neighbours use it in their law of `seq`)
    pub seq: u64,
    /// 1: `e`, `de`, `vm` are the agent's errors of sample `seq - 1` (its robot was in that
    /// frame); 0: it was not, they are zero
    pub valid: u32,
    /// padding, always 0
    pub _pad: u32,
    /// e_i: measured position less the reference's, m (eq. 5)
    pub e: Vec4,
    /// de_i: measured velocity less the reference's, m/s (eq. 6)
    pub de: Vec4,
    /// measured velocity (Ren's v_i), m/s
    pub vm: Vec4,
    /// the acceleration of the agent's command in force (Ren's a_j)
    pub u_prev: Vec4,
}

/// Kinds of [`CommandV3`].
pub mod command_kind {
    /// a new command computed from the frame of `seq`
    pub const NEW: u32 = 1;
    /// no frame this sample: keep executing the previous command
    pub const HOLD: u32 = 2;
}

/// Ground truth of robot i at the capture of sample `seq`, from the plant to a synthetic
/// camera (`vision --synthetic`), which renders and measures it.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::TruthV1")]
#[repr(C)]
pub struct TruthV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// robot number, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample whose capture this is
    pub seq: u64,
    /// true position, x, m
    pub x: f64,
    /// true position, y, m
    pub y: f64,
    /// true heading, rad
    pub theta: f64,
}

/// One robot's entry of a [`SceneV1`]: its measurement as its own frame ([`PoseV1`]) gives
/// it, every field the same.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct ScenePose {
    /// 0: not in this frame
    pub seen: u32,
    /// padding, always 0
    pub _pad: u32,
    /// the sample at which it was captured (k - latency)
    pub capture_seq: u64,
    /// measured position, m
    pub pos: Vec4,
    /// measured heading, rad (DDR)
    pub theta: f64,
    /// encoder speed (plant-sim) or speed estimated from the track (vision), m/s
    pub speed: f64,
    /// velocity (double integrator), m/s
    pub vel: Vec4,
}

impl ScenePose {
    /// The entry of a robot's frame.
    pub fn of(p: &PoseV1) -> ScenePose {
        ScenePose {
            seen: p.seen,
            _pad: 0,
            capture_seq: p.capture_seq,
            pos: p.pos,
            theta: p.theta,
            speed: p.speed,
            vel: p.vel,
        }
    }

    /// The measurement it carries, as `formation::sim` takes it.
    pub fn measurement(&self) -> formation::sim::Measurement<f64> {
        formation::sim::Measurement {
            pos: self.pos,
            th: self.theta,
            v: self.speed,
            vel: self.vel,
        }
    }

    /// Whether it is, bit for bit, the measurement `p` carries.
    pub fn is_of(&self, p: &PoseV1) -> bool {
        let e = ScenePose::of(p);
        self.seen == e.seen
            && self.capture_seq == e.capture_seq
            && (self.numbers().iter().zip(e.numbers())).all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// Its floating-point fields.
    fn numbers(&self) -> [f64; 2 + 2 * MAX_DIMS] {
        let mut out = [0.0; 2 + 2 * MAX_DIMS];
        out[..MAX_DIMS].copy_from_slice(&self.pos);
        out[MAX_DIMS..2 * MAX_DIMS].copy_from_slice(&self.vel);
        out[2 * MAX_DIMS] = self.theta;
        out[2 * MAX_DIMS + 1] = self.speed;
        out
    }
}

/// Every robot's measurement of the frame serving sample `seq` (what the camera sees of all
/// of them): the agents compute their neighbours' errors from it, and the safety filter
/// avoids every robot in it; published before the robots' own frames.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::SceneV1")]
#[repr(C)]
pub struct SceneV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// how many entries of `robots` are the plan's (robot i at index i - 1)
    pub n: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample this frame serves (k)
    pub seq: u64,
    /// every robot's entry, robot i at index i - 1; those past `n` unused (not seen)
    pub robots: [ScenePose; crate::MAX_AGENTS],
}

impl SceneV1 {
    /// The scene of a sample's frames (`poses[i]` robot i + 1's).
    pub fn of_frames(run: u64, seq: u64, poses: &[PoseV1]) -> SceneV1 {
        let mut s = SceneV1 {
            version: WIRE_VERSION,
            n: poses.len() as u32,
            run,
            seq,
            robots: [ScenePose::of(&zero_pose()); crate::MAX_AGENTS],
        };
        for (e, p) in s.robots.iter_mut().zip(poses) {
            *e = ScenePose::of(p);
        }
        s
    }

    /// A scene this run's camera could have sent: of this run and its n, a sample of the plan,
    /// every seen entry finite.
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        self.validate_header(run, n, samples)?;
        (0..n).try_for_each(|i| self.check_entry(i))
    }

    /// Its header checks of [`SceneV1::validate`]: of this run and its n, a sample of the plan.
    pub fn validate_header(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_version_run("scene", self.version, self.run, run)?;
        if self.n as usize != n || n > crate::MAX_AGENTS {
            return Err(Malformed(format!(
                "scene: {} robots, the plan has {n}",
                self.n
            )));
        }
        check_seq("scene", self.seq, samples)
    }

    /// Robot i + 1's entry is one a camera could have sent: seen or not, and finite if seen.
    pub fn check_entry(&self, i: usize) -> Result<(), Malformed> {
        let e = &self.robots[i];
        match e.seen > 1 || (e.seen == 1 && !finite(&e.numbers())) {
            true => Err(Malformed(format!("scene: robot {}'s entry", i + 1))),
            false => Ok(()),
        }
    }
}

/// Agent i's wheel command for sample `seq`, echoing the pose's sequence number.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::CommandV3")]
#[repr(C)]
pub struct CommandV3 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// the agent's robot, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample it answers (its pose's `seq`)
    pub seq: u64,
    /// a new command or a hold: [`command_kind`]
    pub kind: u32,
    /// 1 when the nominal wheel speeds exceeded the limit
    pub saturated: u32,
    /// the planar acceleration u_i, m/s^2 (the double integrator applies it; Ren's a_j)
    pub u: Vec4,
    /// DDR: the speed command (the integrated acceleration), m/s
    pub v_cmd: f64,
    /// DDR: turn rate, rad/s (eq. 34)
    pub omega: f64,
    /// DDR: left wheel speed, rad/s, after the limit (eq. 35)
    pub wl: f64,
    /// DDR: right wheel speed, rad/s, after the limit (eq. 35)
    pub wr: f64,
    /// how many neighbours' states were missing (deadline) for this sample
    pub missing_neighbours: u32,
    /// the safety filter's outcome for this command (`formation::safety::Outcome::code`)
    pub safety: u32,
    /// the process id of the agent that sent it: the plant tells a new agent's first answer
    /// (a rejoin of a new agent) from the answers of the one it heard before by this, not by
    /// the agent's hello, which may come later or never (a status publisher not yet connected)
    pub pid: u32,
    /// padding, always 0
    pub _pad: u32,
    /// when the agent had this sample's frame, had its neighbours' terms, and sent this command
    /// ([`now_ns`](crate::now_ns): the machine's monotonic clock); for the latency figures only, never read
    /// by the control
    pub t_ns: [u64; 3],
}

/// Flags of [`RecordV2`].
pub mod record_flag {
    /// the robot's agent was silent too long: wheels at zero
    pub const STOPPED: u32 = 1;
    /// a command arrived again after the robot was stopped
    pub const REJOINED: u32 = 2;
    /// the robot was in this sample's frame
    pub const SEEN: u32 = 4;
    /// a new command (not a held one) is in force for this sample
    pub const NEW_COMMAND: u32 = 8;
    /// the robot's agent answered this sample (a new command or a hold)
    pub const ANSWERED: u32 = 16;
    /// with REJOINED: the answer is a new agent's (a restart, or one started by hand), not
    /// the same agent's back from a stall
    pub const NEW_AGENT: u32 = 32;
}

/// The plant's ground-truth record of robot i at sample `seq` (what `samples.csv` holds).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::RecordV2")]
#[repr(C)]
pub struct RecordV2 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// robot number, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample recorded (k)
    pub seq: u64,
    /// what happened to the robot this sample: [`record_flag`] bits
    pub flags: u32,
    /// 1 when the wheel command in force hit the limit
    pub saturated: u32,
    /// true position, m (with a live camera: the measured one)
    pub pos: Vec4,
    /// true velocity, m/s (a DDR's: its speed along its heading)
    pub vel: Vec4,
    /// DDR: true heading, rad
    pub theta: f64,
    /// DDR: speed over the last interval, m/s
    pub v: f64,
    /// true position error against the reference, m (eq. 5)
    pub err: Vec4,
    /// true velocity error against the reference, m/s (eq. 6)
    pub derr: Vec4,
    /// ||e_i||, the norm of `err`, m (eq. 39's summand)
    pub err_norm: f64,
    /// commanded acceleration in force, m/s^2 (new if seen, else held)
    pub u: Vec4,
    /// DDR: turn rate command in force, rad/s
    pub omega: f64,
    /// DDR: left wheel speed command in force, after the limit, rad/s
    pub wl: f64,
    /// DDR: right wheel speed command in force, after the limit, rad/s
    pub wr: f64,
    /// wall time from publishing this sample's poses to holding every live agent's command
    pub loop_ns: u64,
    /// live agents that missed the deadline of this sample
    pub late_agents: u32,
    /// malformed messages the plant dropped so far
    pub malformed: u32,
    /// neighbours whose state the agent missed for this sample (from its command)
    pub missing_neighbours: u32,
    /// the safety filter's outcome for the command in force (`formation::safety::Outcome::code`)
    pub safety: u32,
    /// wall time from publishing this sample's poses to the agent having its frame, having
    /// sent its state, and having sent its command, ns (0: no answer); latency figures only
    pub hop_ns: [u64; 3],
}

/// Who sends a [`StatusV3`].
pub mod status_kind {
    /// an agent: robot `robot`'s controller
    pub const AGENT: u32 = 1;
    /// `plant-sim`: the simulated robots, or the robots' side of a live run
    pub const PLANT: u32 = 2;
    /// the synthetic camera, once it listens to the ground truth
    pub const VISION: u32 = 3;
    /// `robot-link` beside a simulated plant (with a live camera it is the plant)
    pub const LINK: u32 = 4;
}

/// What `robot-link` sent robot `robot` for sample `seq`, and what the robot last said
/// (the link's columns of samples.csv).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::LinkV1")]
#[repr(C)]
pub struct LinkV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// robot number, from 1
    pub robot: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the sample of the command sent
    pub seq: u64,
    /// [`link_state`]
    pub state: u32,
    /// the robot's last report's flags (`robot_proto::flags`)
    pub robot_flags: u32,
    /// the wheel speeds sent, rad/s at the robot's wheels, motor signs applied
    pub sent: [f64; 2],
    /// the robot's last encoder counts (e-puck2: motor steps)
    pub counts: [i64; 2],
    /// the robot's battery (the project's protocol: mV; e-puck2: raw ADC); 0: none
    pub battery: u32,
    /// frames from the robot dropped so far (bad CRC, undecodable)
    pub bad_frames: u32,
    /// from the command held to its frame written on the port, ns
    pub write_ns: u64,
    /// round trip of the last answered frame (written to its echo read), ns; 0: none yet
    pub echo_ns: u64,
    /// sample of the command the last report answered
    pub echo_seq: u64,
}

/// [`LinkV1::state`].
pub mod link_state {
    /// the robot answers
    pub const UP: u32 = 0;
    /// no answer within the link's timeout, or its port is gone: told to stop, reconnecting
    pub const LOST: u32 = 1;
    /// its agent is silent (or stopped): the robot is sent zero wheel speeds
    pub const STOPPED: u32 = 2;
}

impl LinkV1 {
    /// A link record of this run: a robot of the plan, a sample of the plan, a known state,
    /// finite speeds.
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("link", self.version, self.run, self.robot, run, n)?;
        check_seq("link", self.seq, samples)?;
        if self.state > link_state::STOPPED || !finite(&self.sent) {
            return Err(Malformed("link: bad state or non-finite speed".into()));
        }
        Ok(())
    }
}

/// A link record with every number zero.
pub fn zero_link() -> LinkV1 {
    LinkV1 {
        version: WIRE_VERSION,
        robot: 0,
        run: 0,
        seq: 0,
        state: 0,
        robot_flags: 0,
        sent: [0.0; 2],
        counts: [0; 2],
        battery: 0,
        bad_frames: 0,
        write_ns: 0,
        echo_ns: 0,
        echo_seq: 0,
    }
}

/// Periodic status of a process (and its final one, with `exiting = 1`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::StatusV3")]
#[repr(C)]
pub struct StatusV3 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// who sends it: [`status_kind`]
    pub kind: u32,
    /// an agent's robot, from 1; 0 for the plant's and the camera's
    pub robot: u32,
    /// 1: the process's final status, it is exiting
    pub exiting: u32,
    /// the run's id (the plan's `run`): a message of another run is dropped
    pub run: u64,
    /// the last sample the process served (an agent's last frame, the plant's sample)
    pub seq: u64,
    /// the sender's process id (tells a restarted agent's statuses from its earlier one's)
    pub pid: u32,
    /// number of robots in the system (so that a tool can learn n from any status)
    pub agents: u32,
    /// (agents) how many neighbours the agent listens to in the topology in force
    pub neighbours: u32,
    /// padding, always 0
    pub _pad: u32,
    /// samples with a neighbour missing, so far
    pub samples_missing_neighbours: u64,
    /// malformed messages dropped so far
    pub malformed: u64,
    /// (agents) frames served so far
    pub poses: u64,
    /// (agents) commands sent so far
    pub commands: u64,
    /// |e_i| of the last sample
    pub error_norm: f64,
    /// CPU time spent so far, ns
    pub cpu_ns: u64,
    /// (agents) where that CPU time went, summed over the samples, ns: [`phase`]; estimated
    /// from the samples the agent profiles (one in 8, each counted 8 times)
    pub phase_cpu_ns: [u64; phase::COUNT],
    /// (agents) blocking waits that returned, so far: each one a wake-up by another process
    /// or a timeout
    pub wakes: u64,
}

/// The phases of an agent's sample, as [`StatusV3::phase_cpu_ns`] counts them.
pub mod phase {
    /// from the wait for this sample's frame to holding its pose (the wait's return, the
    /// wake-up, the frame's receive, control)
    pub const POSE: usize = 0;
    /// own errors; the scene of the sample found (waited for when it is not in yet)
    pub const SCENE: usize = 1;
    /// the neighbours' states for the sample (waited for when not in yet), their errors
    pub const NEIGHBOURS: usize = 2;
    /// control law, dynamic extension, command published, plant notified; my state for the
    /// next sample published, its readers notified
    pub const COMMAND: usize = 3;
    /// from the last sample's command out to the wait for this one's frame (the plan in its
    /// turn, the next subscriptions, the status in its turn)
    pub const TO_WAIT: usize = 4;
    /// How many phases there are.
    pub const COUNT: usize = 5;
    /// Each phase's name, at its index (the keys `supervisor bench --json` reports them by).
    pub const NAMES: [&str; COUNT] = ["pose", "scene", "neighbours", "command", "to_wait"];
}

/// Operations of [`ControlV1`].
pub mod control_op {
    /// every process of the domain exits
    pub const STOP: u32 = 1;
    /// a topology request (from ctl): the pose source assigns it a sample
    pub const TOPOLOGY_REQUEST: u32 = 2;
    /// a topology switch in force from `from_seq` on (assigned by the pose source)
    pub const TOPOLOGY: u32 = 3;
    /// robot `robot`'s agent is being (re)started: the plant waits for it again
    pub const EXPECT: u32 = 4;
}

/// A command to a running system.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::ControlV1")]
#[repr(C)]
pub struct ControlV1 {
    /// the wire version: [`WIRE_VERSION`] (a message of another is dropped)
    pub version: u32,
    /// what it asks: [`control_op`]
    pub op: u32,
    /// the run it is for; 0: any (from `ctl`, which may not know the run)
    pub run: u64,
    /// a unique id of the request (so a request and its assignment can be matched)
    pub request: u64,
    /// TOPOLOGY: the first sample the topology is in force for
    pub from_seq: u64,
    /// EXPECT: the robot, from 1
    pub robot: u32,
    /// number of robots the adjacency below is for
    pub n: u32,
    /// topology kind (see [`topology_kind`](crate::topology_kind)); `CUSTOM` uses `adjacency`
    pub kind: u32,
    /// padding, always 0
    pub _pad: u32,
    /// `CUSTOM`: row i, whom robot i listens to and with what weight (the first n rows and
    /// columns; the rest 0)
    pub adjacency: [[f64; MAX_AGENTS]; MAX_AGENTS],
}

/// An error decoding or validating something that came over the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Malformed(pub String);

impl std::fmt::Display for Malformed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Malformed {}

fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

/// The check every message passes first: its version and its run.
fn check_version_run(what: &str, version: u32, run: u64, expect_run: u64) -> Result<(), Malformed> {
    if version != WIRE_VERSION {
        return Err(Malformed(format!(
            "{what}: wire version {version} (expected {WIRE_VERSION})"
        )));
    }
    if run != expect_run {
        return Err(Malformed(format!(
            "{what}: run {run} is not this run ({expect_run})"
        )));
    }
    Ok(())
}

/// Checks shared by every message about one robot: version, run, robot number.
fn check_header(
    what: &str,
    version: u32,
    run: u64,
    robot: u32,
    expect_run: u64,
    n: usize,
) -> Result<(), Malformed> {
    check_version_run(what, version, run, expect_run)?;
    if robot < 1 || robot as usize > n {
        return Err(Malformed(format!("{what}: robot {robot} outside 1..={n}")));
    }
    Ok(())
}

/// The most frames between a capture and its use (the experiment's `noise.latency_frames`
/// is at most this).
pub const MAX_LATENCY_FRAMES: u64 = 1000;

/// A sample number from the wire: inside the plan's `samples` (it indexes the plan's tables).
fn check_seq(what: &str, seq: u64, samples: u64) -> Result<(), Malformed> {
    if seq >= samples {
        return Err(Malformed(format!(
            "{what}: sample {seq} is past the plan's {samples}"
        )));
    }
    Ok(())
}

impl PoseV1 {
    /// `samples`: the plan's number of samples (every sample number indexes its tables).
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("pose", self.version, self.run, self.robot, run, n)?;
        check_seq("pose", self.seq, samples)?;
        if self.capture_seq > self.seq
            || self.seq - self.capture_seq > MAX_LATENCY_FRAMES
            || self.seen > 1
        {
            return Err(Malformed(
                "pose: captured after its use or too long before, or bad flag".into(),
            ));
        }
        if self.seen == 1
            && !(finite(&self.pos)
                && finite(&self.vel)
                && self.theta.is_finite()
                && self.speed.is_finite()
                && self.t.is_finite())
        {
            return Err(Malformed("pose: non-finite value".into()));
        }
        Ok(())
    }
}

impl TruthV1 {
    /// A ground truth a plant could have sent: of this run and plan, finite, on the floor
    /// (within `formation::limits::MAX_DISTANCE_M` of the origin, where a camera can draw it).
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("truth", self.version, self.run, self.robot, run, n)?;
        check_seq("truth", self.seq, samples)?;
        let far = formation::limits::MAX_DISTANCE_M;
        if !(self.x.abs() <= far && self.y.abs() <= far && self.theta.is_finite()) {
            return Err(Malformed("truth: off the floor, or non-finite".into()));
        }
        Ok(())
    }
}

impl StateV1 {
    /// A state an agent of this run could have sent: a robot of the plan, a sample of the plan,
    /// a known flag; its acceleration finite, its errors too when it says they are valid.
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("state", self.version, self.run, self.robot, run, n)?;
        check_seq("state", self.seq, samples)?;
        if self.valid > 1 {
            return Err(Malformed("state: bad flag".into()));
        }
        if !finite(&self.u_prev)
            || (self.valid == 1 && !(finite(&self.e) && finite(&self.de) && finite(&self.vm)))
        {
            return Err(Malformed("state: non-finite value".into()));
        }
        Ok(())
    }
}

impl RecordV2 {
    /// A record the plant of this run could have sent: of this run, a robot of the plan, a
    /// sample of the plan.
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("record", self.version, self.run, self.robot, run, n)?;
        check_seq("record", self.seq, samples)
    }
}

impl StatusV3 {
    /// A status of this run (its robot is checked by kind: the plant's and the camera's
    /// carry none).
    pub fn validate(&self, run: u64) -> Result<(), Malformed> {
        check_version_run("status", self.version, self.run, run)
    }
}

impl CommandV3 {
    /// A command an agent of this run could have sent: a robot of the plan, a sender (pid); a
    /// new one finite, its wheel speeds within `max_wheel_speed` (rad/s), a known safety outcome.
    pub fn validate(&self, run: u64, n: usize, max_wheel_speed: f64) -> Result<(), Malformed> {
        check_header("command", self.version, self.run, self.robot, run, n)?;
        if self.pid == 0 {
            return Err(Malformed("command: no sender (pid 0)".into()));
        }
        match self.kind {
            command_kind::HOLD => Ok(()),
            command_kind::NEW => {
                if !(finite(&self.u) && finite(&[self.v_cmd, self.omega, self.wl, self.wr])) {
                    return Err(Malformed("command: non-finite value".into()));
                }
                if self.wl.abs() > max_wheel_speed || self.wr.abs() > max_wheel_speed {
                    return Err(Malformed(
                        "command: wheel speed beyond the robot's limit".into(),
                    ));
                }
                if self.safety > 2 {
                    return Err(Malformed(format!(
                        "command: unknown safety outcome {}",
                        self.safety
                    )));
                }
                Ok(())
            }
            k => Err(Malformed(format!("command: unknown kind {k}"))),
        }
    }
}

/// A pose with every number zero, for building messages field by field.
pub fn zero_pose() -> PoseV1 {
    PoseV1 {
        version: WIRE_VERSION,
        robot: 0,
        run: 0,
        seq: 0,
        capture_seq: 0,
        t: 0.0,
        seen: 0,
        _pad: 0,
        pos: [0.0; MAX_DIMS],
        theta: 0.0,
        speed: 0.0,
        vel: [0.0; MAX_DIMS],
        hint_v_cmd: f64::NAN,
        hint_u: [f64::NAN; MAX_DIMS],
    }
}

/// A state with every number zero (its errors not valid).
pub fn zero_state() -> StateV1 {
    StateV1 {
        version: WIRE_VERSION,
        robot: 0,
        run: 0,
        seq: 0,
        valid: 0,
        _pad: 0,
        e: [0.0; MAX_DIMS],
        de: [0.0; MAX_DIMS],
        vm: [0.0; MAX_DIMS],
        u_prev: [0.0; MAX_DIMS],
    }
}

/// A record with every number zero.
pub fn zero_record() -> RecordV2 {
    RecordV2 {
        version: WIRE_VERSION,
        robot: 0,
        run: 0,
        seq: 0,
        flags: 0,
        saturated: 0,
        pos: [0.0; MAX_DIMS],
        vel: [0.0; MAX_DIMS],
        theta: 0.0,
        v: 0.0,
        err: [0.0; MAX_DIMS],
        derr: [0.0; MAX_DIMS],
        err_norm: 0.0,
        u: [0.0; MAX_DIMS],
        omega: 0.0,
        wl: 0.0,
        wr: 0.0,
        loop_ns: 0,
        late_agents: 0,
        malformed: 0,
        missing_neighbours: 0,
        safety: 0,
        hop_ns: [0; 3],
    }
}

/// A command with every number zero: a hold, of no sender yet (pid 0).
pub fn zero_command() -> CommandV3 {
    CommandV3 {
        version: WIRE_VERSION,
        robot: 0,
        run: 0,
        seq: 0,
        kind: command_kind::HOLD,
        saturated: 0,
        u: [0.0; MAX_DIMS],
        v_cmd: 0.0,
        omega: 0.0,
        wl: 0.0,
        wr: 0.0,
        missing_neighbours: 0,
        safety: 0,
        pid: 0,
        _pad: 0,
        t_ns: [0; 3],
    }
}

/// A status with every number zero, but for this process's pid.
pub fn zero_status() -> StatusV3 {
    StatusV3 {
        version: WIRE_VERSION,
        kind: 0,
        robot: 0,
        exiting: 0,
        run: 0,
        seq: 0,
        pid: std::process::id(),
        agents: 0,
        neighbours: 0,
        _pad: 0,
        samples_missing_neighbours: 0,
        malformed: 0,
        poses: 0,
        commands: 0,
        error_norm: 0.0,
        cpu_ns: 0,
        phase_cpu_ns: [0; phase::COUNT],
        wakes: 0,
    }
}

/// A control message with every number zero (no operation, run 0).
pub fn zero_control() -> ControlV1 {
    ControlV1 {
        version: WIRE_VERSION,
        op: 0,
        run: 0,
        request: 0,
        from_seq: 0,
        robot: 0,
        n: 0,
        kind: 0,
        _pad: 0,
        adjacency: [[0.0; MAX_AGENTS]; MAX_AGENTS],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_checked() {
        let mut p = zero_pose();
        p.robot = 2;
        p.run = 5;
        p.seen = 1;
        assert!(p.validate(5, 4, 100).is_ok());
        assert!(p.validate(6, 4, 100).is_err());
        // Truth: sample numbers index the plan's tables of 100 samples: 99 is the last.
        p.seq = 99;
        p.capture_seq = 98;
        assert!(p.validate(5, 4, 100).is_ok());
        p.seq = 100;
        assert!(p.validate(5, 4, 100).is_err(), "past the plan");
        p.seq = u64::MAX;
        assert!(
            p.validate(5, 4, u64::MAX).is_err(),
            "capture too long before"
        );
        p.capture_seq = u64::MAX - 1;
        assert!(
            p.validate(5, 4, u64::MAX).is_err(),
            "past a plan of u64::MAX"
        );
        p.seq = 50;
        p.capture_seq = 51;
        assert!(p.validate(5, 4, 100).is_err(), "captured after its use");
        p.capture_seq = 50;
        p.pos[0] = f64::NAN;
        assert!(p.validate(5, 4, 100).is_err());
        let mut tr = TruthV1 {
            version: WIRE_VERSION,
            robot: 4,
            run: 5,
            seq: 99,
            x: 1e4,
            y: -1e4,
            theta: 3.0,
        };
        assert!(tr.validate(5, 4, 100).is_ok());
        for bad in [1e308, f64::NAN, 10_000.001] {
            tr.x = bad;
            assert!(tr.validate(5, 4, 100).is_err(), "x = {bad}");
        }
        tr.x = 0.0;
        tr.seq = 100;
        assert!(tr.validate(5, 4, 100).is_err());
        let mut c = zero_command();
        c.robot = 4;
        c.run = 5;
        c.kind = command_kind::NEW;
        assert!(c.validate(5, 4, 6.9).is_err(), "no sender");
        c.pid = 4242;
        assert!(c.validate(5, 4, 6.9).is_ok());
        c.wl = 7.0;
        assert!(c.validate(5, 4, 6.9).is_err());
        c.robot = 5;
        assert!(c.validate(5, 4, 6.9).is_err());
        // records: of this run, robots 1..=n, samples of the plan
        let mut r = zero_record();
        r.robot = 4;
        r.run = 5;
        r.seq = 99;
        assert!(r.validate(5, 4, 100).is_ok());
        for (robot, run, seq) in [(0, 5, 99), (5, 5, 99), (4, 6, 99), (4, 5, 100)] {
            (r.robot, r.run, r.seq) = (robot, run, seq);
            assert!(r.validate(5, 4, 100).is_err(), "{robot} {run} {seq}");
        }
        // statuses: of this run and version, whatever their robot
        let mut s = zero_status();
        s.run = 5;
        assert!(s.validate(5).is_ok());
        assert!(s.validate(6).is_err());
        s.version += 1;
        assert!(s.validate(5).is_err());
    }

    /// Truth: a state is of this run, of robots 1..=n, for a sample of the plan; its
    /// acceleration (always used by Ren's law) is finite, its errors only when it says they
    /// are valid.
    #[test]
    fn states_are_checked() {
        let mut st = zero_state();
        st.robot = 1;
        st.run = 5;
        st.seq = 99;
        assert!(st.validate(5, 4, 100).is_ok());
        st.seq = 100;
        assert!(st.validate(5, 4, 100).is_err());
        // the acceleration is always used, the errors only when valid
        st.seq = 99;
        st.e[0] = f64::NAN;
        assert!(st.validate(5, 4, 100).is_ok());
        st.valid = 1;
        assert!(st.validate(5, 4, 100).is_err());
        (st.valid, st.e[0], st.u_prev[3]) = (0, 0.0, f64::INFINITY);
        assert!(st.validate(5, 4, 100).is_err());
    }

    /// Truth: a scene is the plan's (its run, its n, a sample of the plan) and every seen
    /// entry is a finite measurement; anything else would steer the neighbours' laws and the
    /// safety filter. An entry is its robot's frame, field for field.
    #[test]
    fn scenes_are_checked() {
        let mut frames = vec![zero_pose(); 4];
        for (i, f) in frames.iter_mut().enumerate() {
            (f.seen, f.pos[0], f.theta, f.speed) = (1, i as f64, 0.5, 0.25);
            (f.capture_seq, f.vel[1]) = (97, -0.125);
        }
        let good = SceneV1::of_frames(5, 99, &frames);
        assert!(good.validate(5, 4, 100).is_ok());
        let e = good.robots[3];
        assert_eq!((e.pos[0], e.theta, e.speed), (3.0, 0.5, 0.25));
        assert_eq!((e.capture_seq, e.vel[1]), (97, -0.125));
        assert!(e.is_of(&frames[3]) && !e.is_of(&frames[2]));
        let mut other = frames[3];
        other.vel[3] = -0.0; // one bit
        assert!(!e.is_of(&other));
        assert_eq!(good.robots[4].seen, 0, "entries past n are empty");
        let bad = |f: &dyn Fn(&mut SceneV1)| {
            let mut s = good;
            f(&mut s);
            s.validate(5, 4, 100).is_err()
        };
        assert!(bad(&|s| s.run = 6));
        assert!(bad(&|s| s.version += 1));
        assert!(bad(&|s| s.seq = 100));
        assert!(bad(&|s| s.n = 3));
        assert!(bad(&|s| s.robots[2].pos[0] = f64::NAN));
        assert!(bad(&|s| s.robots[1].theta = f64::INFINITY));
        assert!(bad(&|s| s.robots[1].speed = f64::NAN));
        assert!(bad(&|s| s.robots[3].vel[3] = f64::NEG_INFINITY));
        assert!(bad(&|s| s.robots[0].seen = 2));
        // the checks one by one: the header's, and each entry's on its own (an agent checks
        // the entries it uses); validate is the header's and every entry's
        let mut s = good;
        s.robots[2].pos[1] = f64::NAN;
        assert!(s.validate_header(5, 4, 100).is_ok() && s.check_entry(2).is_err());
        assert!([0, 1, 3].iter().all(|&j| s.check_entry(j).is_ok()));
        assert!(s.validate(5, 4, 100).is_err());
        s.seq = 100;
        assert!(s.validate_header(5, 4, 100).is_err() && s.check_entry(0).is_ok());
        // an unseen entry's numbers are not used
        let mut s = good;
        (s.robots[2].seen, s.robots[2].pos[0]) = (0, f64::NAN);
        assert!(s.validate(5, 4, 100).is_ok());
        let mut s = good;
        s.n = 65;
        assert!(
            s.validate(5, 65, 100).is_err(),
            "more robots than a scene holds"
        );
    }
}
