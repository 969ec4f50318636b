//! # wire
//!
//! Everything that crosses between the processes of one formation system, in one place, so
//! that every process agrees on it by construction: the payload types (fixed-size
//! `#[repr(C)]`, explicit versioned type names), the service names, every service's limits
//! derived from the number of agents n, the domain (iceoryx2 prefix) that isolates independent
//! systems on one machine, and the plan's encoding.
//!
//! Services of a domain (n agents, robots numbered from 1):
//!
//! | service | pattern | payload | who publishes / notifies | who reads / listens |
//! |---|---|---|---|---|
//! | `fm/plan` | pub/sub, history 1 | [`PlanV1`] | supervisor | everyone |
//! | `fm/control` | pub/sub, history 4 | [`ControlV1`] | ctl, supervisor, the pose source (sequenced) | agents, plant, supervisor |
//! | `fm/pose/<i>` | pub/sub | [`PoseV1`] | plant-sim or vision | agent i, supervisor |
//! | `fm/state/<i>` | pub/sub | [`StateV1`] | agent i | agent i's current neighbours |
//! | `fm/commands` | pub/sub | [`CommandV2`] | every agent | plant-sim |
//! | `fm/record` | pub/sub | [`RecordV2`] | plant-sim | supervisor |
//! | `fm/status` | pub/sub | [`StatusV2`] | agents, plant-sim | supervisor, ctl |
//! | `fm/truth` | pub/sub | [`TruthV1`] | plant-sim (camera in the loop) | vision |
//!
//! Wake-ups do not use iceoryx2 events: every process has a doorbell (a futex word) in the
//! domain's `/dev/shm/fm_<domain>_doorbells` ([`Doorbells`]), and the agents share one more
//! for their frames; a publisher rings the bells of the processes that read what it
//! published.

use formation::reference::MAX_DIMS;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// The version every payload carries in its `version` field; a message with another version
/// is dropped and counted. 2: commands carry the agent's times and records the loop's
/// timeline (`CommandV2`, `RecordV2`), an agent's status where its CPU time goes
/// (`StatusV2`), the plan the agents' warm-up. 3: the plan carries the `ctl` topology
/// switches made so far (`PlanWire::switches`).
pub const WIRE_VERSION: u32 = 3;

/// Largest system the runtime sizes its services for.
pub const MAX_AGENTS: usize = 64;

mod claim;
mod doorbell;
pub mod gate;
pub use claim::{claim, role, Claim, Taken};
pub use doorbell::{doorbell_path, Bell, Doorbells, Who};

/// Largest encoded plan (the experiment file as TOML plus the run's settings).
pub const PLAN_BYTES: usize = 64 * 1024;

pub type Ipc = ipc::Service;
pub type Vec4 = [f64; MAX_DIMS];

/// A frame of the camera (or of the plant simulator standing in for it) for one robot.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::PoseV1")]
#[repr(C)]
pub struct PoseV1 {
    pub version: u32,
    /// robot number, from 1
    pub robot: u32,
    pub run: u64,
    /// the sample this frame serves (k)
    pub seq: u64,
    /// the sample at which it was captured (k - latency)
    pub capture_seq: u64,
    /// capture time, seconds: the agent's only clock
    pub t: f64,
    /// 0: the robot is not in this frame (dropped): the agent sends no new command
    pub seen: u32,
    pub _pad: u32,
    pub pos: Vec4,
    pub theta: f64,
    /// encoder speed (plant-sim) or speed estimated from the track (vision)
    pub speed: f64,
    /// velocity (double integrator)
    pub vel: Vec4,
    /// the command the robot executes now (NaN when unknown, as from a camera): lets an agent
    /// that (re)starts continue from it
    pub hint_v_cmd: f64,
    pub hint_u: Vec4,
}

/// What agent i tells its neighbours about sample `seq` (eq. 5, 6).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::StateV1")]
#[repr(C)]
pub struct StateV1 {
    pub version: u32,
    pub robot: u32,
    pub run: u64,
    pub seq: u64,
    /// 0: no frame this sample; neighbours drop the link at once
    pub valid: u32,
    pub _pad: u32,
    pub e: Vec4,
    pub de: Vec4,
    pub vm: Vec4,
    /// the agent's last acceleration (Ren's a_j)
    pub u_prev: Vec4,
}

/// Kinds of [`CommandV2`].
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
    pub version: u32,
    pub robot: u32,
    pub run: u64,
    pub seq: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Agent i's wheel command for sample `seq`, echoing the pose's sequence number.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::CommandV2")]
#[repr(C)]
pub struct CommandV2 {
    pub version: u32,
    pub robot: u32,
    pub run: u64,
    pub seq: u64,
    pub kind: u32,
    pub saturated: u32,
    pub u: Vec4,
    pub v_cmd: f64,
    pub omega: f64,
    pub wl: f64,
    pub wr: f64,
    /// how many neighbours' states were missing (deadline) for this sample
    pub missing_neighbours: u32,
    pub _pad: u32,
    /// when the agent had this sample's frame, had sent its state, and sent this command
    /// ([`now_ns`]: the machine's monotonic clock); for the latency figures only, never read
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
}

/// The plant's ground-truth record of robot i at sample `seq` (what `samples.csv` holds).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::RecordV2")]
#[repr(C)]
pub struct RecordV2 {
    pub version: u32,
    pub robot: u32,
    pub run: u64,
    pub seq: u64,
    pub flags: u32,
    pub saturated: u32,
    pub pos: Vec4,
    pub vel: Vec4,
    pub theta: f64,
    pub v: f64,
    pub err: Vec4,
    pub derr: Vec4,
    pub err_norm: f64,
    pub u: Vec4,
    pub omega: f64,
    pub wl: f64,
    pub wr: f64,
    /// wall time from publishing this sample's poses to holding every live agent's command
    pub loop_ns: u64,
    /// live agents that missed the deadline of this sample
    pub late_agents: u32,
    /// malformed messages the plant dropped so far
    pub malformed: u32,
    /// neighbours whose state the agent missed for this sample (from its command)
    pub missing_neighbours: u32,
    pub _pad: u32,
    /// wall time from publishing this sample's poses to the agent having its frame, having
    /// sent its state, and having sent its command, ns (0: no answer); latency figures only
    pub hop_ns: [u64; 3],
}

/// Who sends a [`StatusV2`].
pub mod status_kind {
    pub const AGENT: u32 = 1;
    pub const PLANT: u32 = 2;
    /// the synthetic camera, once it listens to the ground truth
    pub const VISION: u32 = 3;
}

/// Periodic status of a process (and its final one, with `exiting = 1`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::StatusV2")]
#[repr(C)]
pub struct StatusV2 {
    pub version: u32,
    pub kind: u32,
    pub robot: u32,
    pub exiting: u32,
    pub run: u64,
    pub seq: u64,
    pub pid: u32,
    /// number of robots in the system (so that a tool can learn n from any status)
    pub agents: u32,
    pub neighbours: u32,
    /// samples with a neighbour missing, so far
    pub samples_missing_neighbours: u64,
    pub malformed: u64,
    pub poses: u64,
    pub commands: u64,
    /// |e_i| of the last sample
    pub error_norm: f64,
    /// CPU time spent so far, ns
    pub cpu_ns: u64,
    /// (agents) where that CPU time went, summed over the samples, ns: [`phase`]
    pub phase_cpu_ns: [u64; 4],
    /// (agents) blocking waits that returned, so far: each one a wake-up by another process
    /// or a timeout
    pub wakes: u64,
}

/// The phases of an agent's sample, as [`StatusV2::phase_cpu_ns`] counts them.
pub mod phase {
    /// from the end of the last sample to holding this sample's pose (waiting, waking,
    /// control, subscriptions)
    pub const POSE: usize = 0;
    /// own errors, state published, listeners notified
    pub const STATE: usize = 1;
    /// waiting for the neighbours' states
    pub const NEIGHBOURS: usize = 2;
    /// control law, dynamic extension, command published, plant notified
    pub const COMMAND: usize = 3;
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
    pub version: u32,
    pub op: u32,
    pub run: u64,
    /// a unique id of the request (so a request and its assignment can be matched)
    pub request: u64,
    pub from_seq: u64,
    /// EXPECT: the robot, from 1
    pub robot: u32,
    /// number of robots the adjacency below is for
    pub n: u32,
    /// topology kind (see [`topology_kind`]); `CUSTOM` uses `adjacency`
    pub kind: u32,
    pub adjacency: [[f64; MAX_AGENTS]; MAX_AGENTS],
}

pub mod topology_kind {
    pub const FULL: u32 = 1;
    pub const RING: u32 = 2;
    pub const TREE: u32 = 3;
    pub const STAR: u32 = 4;
    pub const NONE: u32 = 5;
    pub const CUSTOM: u32 = 6;
}

/// The plan: the experiment and the run's settings, postcard-encoded.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::PlanV1")]
#[repr(C)]
pub struct PlanV1 {
    pub version: u32,
    pub len: u32,
    pub run: u64,
    pub bytes: [u8; PLAN_BYTES],
}

/// What the plan says, decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanWire {
    pub run: u64,
    /// the experiment file (after command-line overrides), as TOML
    pub experiment_toml: String,
    /// lockstep (a sample advances when all answered) or real time (a 30 Hz clock)
    pub lockstep: bool,
    /// how long the plant waits for a live agent's command, and an agent for a live
    /// neighbour's state, in microseconds of wall time
    pub deadline_us: u64,
    /// who publishes the poses agents read: the plant (`false`) or `vision --synthetic`
    /// rendering the plant's ground truth (`true`)
    pub vision_poses: bool,
    /// the poses come from a live camera (`vision` free running: a V4L2 camera, a video, an
    /// image sequence) and there is nothing to simulate: `plant-sim` is the robots' side of
    /// the wire (holds and records the commands with what the camera measured)
    pub camera_poses: bool,
    /// real time: how long before its next frame is due an agent wakes once to touch what
    /// the frame will need (its ports, its neighbours' queues), so that the frame finds it
    /// warm; 0: never. See [`default_warm_up_us`].
    pub warm_up_us: u64,
    /// scripted restarts (`--restart K@T`): (robot, sample) at which the plant expects the
    /// restarted agent, so that in lockstep it holds that very sample for it, however far
    /// behind the supervisor's recording (which starts the agent) runs
    pub expect: Vec<(u32, u64)>,
    /// the topology switches `ctl` asked for so far, as the pose source assigned them (each
    /// replaces the schedule from its sample on), so that an agent (re)started after a switch
    /// uses the topology in force, not the schedule's; the most recent ones if they would
    /// not all fit the plan
    pub switches: Vec<SwitchWire>,
}

/// A topology switch in force from sample `from_seq` on: a [`ControlV1`] `TOPOLOGY` in the
/// plan's encoding (`adjacency`: n x n, row-major, for `CUSTOM` only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchWire {
    pub from_seq: u64,
    pub n: u32,
    pub kind: u32,
    pub adjacency: Vec<f64>,
}

impl SwitchWire {
    pub fn of(c: &ControlV1) -> SwitchWire {
        let n = (c.n as usize).min(MAX_AGENTS);
        let adjacency = if c.kind == topology_kind::CUSTOM {
            c.adjacency[..n]
                .iter()
                .flat_map(|r| r[..n].to_vec())
                .collect()
        } else {
            Vec::new()
        };
        SwitchWire {
            from_seq: c.from_seq,
            n: c.n,
            kind: c.kind,
            adjacency,
        }
    }

    /// The topology, checked as a control message is ([`control_topology`]).
    pub fn topology(&self) -> Result<formation::topology::Topology, Malformed> {
        let n = self.n as usize;
        if n > MAX_AGENTS || (self.kind == topology_kind::CUSTOM && self.adjacency.len() != n * n) {
            return Err(Malformed(format!(
                "plan: switch at sample {}",
                self.from_seq
            )));
        }
        let mut c = zero_control();
        c.n = self.n;
        c.kind = self.kind;
        for (k, &w) in self.adjacency.iter().enumerate() {
            c.adjacency[k / n][k % n] = w;
        }
        control_topology(&c)
    }
}

/// The warm-up an agent does before each frame in real time (see [`PlanWire::warm_up_us`]).
///
/// Measured here (`supervisor bench`, 2 vCPUs): a thread woken after a whole 33 ms period
/// asleep takes 26-35 us to run, one woken after 200 us 3-4 us, and the loop's p50 fell from
/// ~340 to ~245 us with 4 agents and from ~700 to ~500 us with 16 when each agent woke 1 ms
/// ahead. With 64 agents it rose (~1.6-2.0 to ~1.9-2.7 ms): 64 warm-ups are 1-2 ms of CPU
/// of their own, and the working sets of 64 processes do not stay in the caches until the
/// frame. Hence: 1 ms ahead for up to 16 agents, none above.
pub fn default_warm_up_us(n: usize, lockstep: bool) -> u64 {
    if lockstep || n > 16 {
        0
    } else {
        1000
    }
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

impl PlanWire {
    /// Adds a switch the pose source assigned (a `TOPOLOGY` control message) and encodes the
    /// plan again; the oldest switches go if they no longer fit (only the latest one in force
    /// matters to an agent that starts now). Err, and the switch not kept, if it alone does
    /// not fit.
    pub fn with_switch(&mut self, c: &ControlV1) -> Result<PlanV1, Malformed> {
        self.switches.push(SwitchWire::of(c));
        loop {
            match self.encode() {
                Ok(m) => return Ok(m),
                Err(e) if self.switches.len() <= 1 => {
                    self.switches.clear();
                    return Err(e);
                }
                Err(_) => {
                    self.switches.remove(0);
                }
            }
        }
    }

    pub fn encode(&self) -> Result<PlanV1, Malformed> {
        let bytes = postcard::to_stdvec(self).map_err(|e| Malformed(format!("plan: {e}")))?;
        if bytes.len() > PLAN_BYTES {
            return Err(Malformed(format!(
                "plan: {} bytes encoded, the wire carries at most {PLAN_BYTES}",
                bytes.len()
            )));
        }
        let mut msg = PlanV1 {
            version: WIRE_VERSION,
            len: bytes.len() as u32,
            run: self.run,
            bytes: [0; PLAN_BYTES],
        };
        msg.bytes[..bytes.len()].copy_from_slice(&bytes);
        Ok(msg)
    }

    /// The experiment the plan carries, validated as a file would be.
    pub fn experiment(&self) -> Result<formation::experiment::Experiment, Malformed> {
        let f = formation::experiment::parse(&self.experiment_toml)
            .map_err(|e| Malformed(format!("plan: {e}")))?;
        let exp = f.validate().map_err(|e| Malformed(format!("plan: {e}")))?;
        if exp.n > MAX_AGENTS {
            return Err(Malformed(format!(
                "plan: {} agents; the runtime carries at most {MAX_AGENTS}",
                exp.n
            )));
        }
        Ok(exp)
    }

    pub fn decode(msg: &PlanV1) -> Result<PlanWire, Malformed> {
        if msg.version != WIRE_VERSION {
            return Err(Malformed(format!(
                "plan: wire version {} (expected {WIRE_VERSION})",
                msg.version
            )));
        }
        let len = msg.len as usize;
        if len > PLAN_BYTES {
            return Err(Malformed(format!(
                "plan: length {len} exceeds {PLAN_BYTES}"
            )));
        }
        let p: PlanWire = postcard::from_bytes(&msg.bytes[..len])
            .map_err(|e| Malformed(format!("plan: undecodable: {e}")))?;
        if p.run != msg.run {
            return Err(Malformed("plan: run id of header and body differ".into()));
        }
        Ok(p)
    }
}

fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

/// Checks shared by every message: version, run, robot number.
fn check_header(
    what: &str,
    version: u32,
    run: u64,
    robot: u32,
    expect_run: u64,
    n: usize,
) -> Result<(), Malformed> {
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
    pub fn validate(&self, run: u64, n: usize, samples: u64) -> Result<(), Malformed> {
        check_header("state", self.version, self.run, self.robot, run, n)?;
        check_seq("state", self.seq, samples)?;
        if self.valid > 1 {
            return Err(Malformed("state: bad flag".into()));
        }
        if self.valid == 1
            && !(finite(&self.e) && finite(&self.de) && finite(&self.vm) && finite(&self.u_prev))
        {
            return Err(Malformed("state: non-finite value".into()));
        }
        Ok(())
    }
}

impl CommandV2 {
    pub fn validate(&self, run: u64, n: usize, max_wheel_speed: f64) -> Result<(), Malformed> {
        check_header("command", self.version, self.run, self.robot, run, n)?;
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
                Ok(())
            }
            k => Err(Malformed(format!("command: unknown kind {k}"))),
        }
    }
}

/// The services' limits, all derived from n here so that every process opens every service
/// with the same settings (iceoryx2 refuses to open a service asking for more than it was
/// created with).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub n: usize,
}

impl Limits {
    pub fn for_agents(n: usize) -> Self {
        Limits { n }
    }
    /// processes that may open any one service: n agents (and their restarts), plant, vision,
    /// supervisor, ctl, tests
    pub fn nodes(&self) -> usize {
        2 * self.n + 8
    }
}

/// A domain: the iceoryx2 prefix of one system's files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain(pub String);

impl Domain {
    pub fn parse(s: &str) -> Result<Domain, String> {
        let ok = !s.is_empty()
            && s.len() <= 32
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Domain(s.to_string()))
        } else {
            Err(format!(
                "domain `{s}`: use 1 to 32 letters, digits, '-' or '_'"
            ))
        }
    }

    /// File-name prefix of the domain's shared memory and metadata files.
    pub fn prefix(&self) -> String {
        format!("fm_{}_", self.0)
    }

    pub fn config(&self) -> Config {
        let mut c = Config::default();
        c.global.prefix = FileName::new(self.prefix().as_bytes())
            .expect("a validated domain is a valid file name");
        c
    }

    /// A node of this domain.
    pub fn node(&self, name: &str) -> Result<Node<Ipc>, String> {
        // iceoryx2 warns each time it cleans up after a dead process (a killed agent, which
        // here is a test of the system, not a fault), in one line of several kB: errors only,
        // unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Error);
        let node_name = NodeName::new(name).map_err(|e| format!("node name {name}: {e:?}"))?;
        let create = || {
            NodeBuilder::new()
                .name(&node_name)
                .config(&self.config())
                .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
                .create::<Ipc>()
        };
        match create() {
            // A process killed while it set up the domain's node counter leaves it unusable:
            // with nobody left in the domain it is removed (with the other leftovers) and
            // made anew.
            Err(iceoryx2::node::NodeCreationFailure::UnableToGenerateUniqueNodeId)
                if remove_domain_leftovers(self) =>
            {
                create()
            }
            r => r,
        }
        .map_err(|e| format!("cannot create an iceoryx2 node in domain {}: {e:?}", self.0))
    }
}

pub fn service_name(s: &str) -> ServiceName {
    ServiceName::new(s).expect("service names here are valid")
}

pub type Err = Box<dyn std::error::Error>;

/// Turns an iceoryx2 error into this crate's error, naming what failed.
pub trait OrWire<T> {
    fn or_wire(self, what: &str) -> Result<T, Err>;
}

impl<T, E: Debug> OrWire<T> for Result<T, E> {
    fn or_wire(self, what: &str) -> Result<T, Err> {
        self.map_err(|err| format!("{what}: {err:?}").into())
    }
}

fn e<E: Debug>(what: &str) -> impl FnOnce(E) -> Err + '_ {
    move |err| format!("{what}: {err:?}").into()
}

/// Opens (or creates) the services of a domain with the settings for n agents.
pub struct Services<'a> {
    pub node: &'a Node<Ipc>,
    pub limits: Limits,
}

impl<'a> Services<'a> {
    pub fn new(node: &'a Node<Ipc>, n: usize) -> Self {
        Services {
            node,
            limits: Limits::for_agents(n),
        }
    }

    fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        name: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
        history: usize,
        safe_overflow: bool,
    ) -> Result<PubSubFactory<Ipc, T, ()>, Err> {
        self.node
            .service_builder(&service_name(name))
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .subscriber_max_borrowed_samples(2)
            .max_nodes(self.limits.nodes())
            .enable_safe_overflow(safe_overflow)
            .open_or_create()
            .map_err(e(name))
    }

    /// The plan: independent of n (it is how a process learns n).
    pub fn plan(node: &Node<Ipc>) -> Result<PubSubFactory<Ipc, PlanV1, ()>, Err> {
        node.service_builder(&service_name("fm/plan"))
            .publish_subscribe::<PlanV1>()
            .max_publishers(2)
            .max_subscribers(MAX_AGENTS + 8)
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .subscriber_max_borrowed_samples(1)
            .max_nodes(2 * MAX_AGENTS + 8)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(e("fm/plan"))
    }

    pub fn control(&self) -> Result<PubSubFactory<Ipc, ControlV1, ()>, Err> {
        let n = self.limits.n;
        self.pubsub("fm/control", 8, n + 8, 8, 4, true)
    }
    pub fn pose(&self, robot: usize) -> Result<PubSubFactory<Ipc, PoseV1, ()>, Err> {
        self.pubsub(&format!("fm/pose/{robot}"), 4, 6, 8, 1, true)
    }
    pub fn state(&self, robot: usize) -> Result<PubSubFactory<Ipc, StateV1, ()>, Err> {
        let n = self.limits.n;
        self.pubsub(&format!("fm/state/{robot}"), 4, n + 4, 8, 0, true)
    }
    pub fn commands(&self) -> Result<PubSubFactory<Ipc, CommandV2, ()>, Err> {
        let n = self.limits.n;
        self.pubsub("fm/commands", 2 * n + 4, 4, 8 * n + 8, 0, true)
    }
    /// Records are never dropped in lockstep (the plant's publisher blocks on a full buffer).
    pub fn record(&self) -> Result<PubSubFactory<Ipc, RecordV2, ()>, Err> {
        let n = self.limits.n;
        self.pubsub("fm/record", 2, 2, 256 * n, 0, false)
    }
    pub fn status(&self) -> Result<PubSubFactory<Ipc, StatusV2, ()>, Err> {
        let n = self.limits.n;
        self.pubsub("fm/status", 2 * n + 4, 4, 8 * n + 8, 0, true)
    }
    /// A publisher on every robot's pose service (robot i at index i - 1).
    pub fn pose_publishers(
        &self,
    ) -> Result<Vec<iceoryx2::port::publisher::Publisher<Ipc, PoseV1, ()>>, Err> {
        (1..=self.limits.n)
            .map(|i| {
                self.pose(i)?
                    .publisher_builder()
                    .create()
                    .or_wire("pose publisher")
            })
            .collect()
    }

    pub fn truth(&self) -> Result<PubSubFactory<Ipc, TruthV1, ()>, Err> {
        let n = self.limits.n;
        self.pubsub("fm/truth", 2, 4, 8 * n + 8, 0, true)
    }
}

/// Opens existing services whatever n they were created for (a tool that does not know n,
/// such as `supervisor ctl` after the supervisor died): every limit is asked at its minimum.
pub struct Existing<'a> {
    pub node: &'a Node<Ipc>,
}

impl Existing<'_> {
    /// `Ok(None)`: no such service, i.e. no system is running in the domain.
    fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        name: &str,
    ) -> Result<Option<PubSubFactory<Ipc, T, ()>>, Err> {
        let r = self
            .node
            .service_builder(&service_name(name))
            .publish_subscribe::<T>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(1)
            .history_size(0)
            .subscriber_max_borrowed_samples(1)
            .max_nodes(1)
            .open();
        match r {
            Ok(f) => Ok(Some(f)),
            Err(PublishSubscribeOpenError::DoesNotExist) => Ok(None),
            Err(err) => Err(e(name)(err)),
        }
    }
    pub fn control(&self) -> Result<Option<PubSubFactory<Ipc, ControlV1, ()>>, Err> {
        self.pubsub("fm/control")
    }
    pub fn status(&self) -> Result<Option<PubSubFactory<Ipc, StatusV2, ()>>, Err> {
        self.pubsub("fm/status")
    }
}

/// The live iceoryx2 nodes of the domain: (node name, pid). An agent's node is `agent-K`
/// (one robot, one controller), the supervisor's `supervisor`.
pub fn alive_nodes(domain: &Domain) -> Vec<(String, i32)> {
    let mut nodes = Vec::new();
    let _ = Node::<Ipc>::list(&domain.config(), |s| {
        if let NodeState::Alive(view) = s {
            if let (Some(d), Ok(pid)) = (view.details().as_ref(), view.id().pid::<Ipc>()) {
                nodes.push((d.name().as_str().to_string(), pid.value()));
            }
        }
        CallbackProgression::Continue
    });
    nodes.sort();
    nodes
}

/// Once no process of the domain is alive: removes dead nodes' stale resources and the
/// small node-counter segment iceoryx2 keeps per domain in /dev/shm, so that a stopped system
/// leaves no shared-memory files behind. Returns false (and removes nothing) while a process
/// of the domain is alive.
pub fn remove_domain_leftovers(domain: &Domain) -> bool {
    let cfg = domain.config();
    let mut alive = 0;
    let mut dead = Vec::new();
    let mut undefined = Vec::new();
    let _ = Node::<Ipc>::list(&cfg, |s| {
        match s {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(view) => dead.push(view),
            NodeState::Undefined(id) => undefined.push(id),
            NodeState::Inaccessible(_) => {}
        }
        CallbackProgression::Continue
    });
    // A node whose process was killed while it created (or removed) it has only some of its
    // files (no details: iceoryx2 finds nothing to clean and leaves them, or calls the node
    // undefined). A live process may be creating one right now: only a dead process's are
    // removed.
    for view in dead {
        let id = *view.id();
        if view.try_remove_stale_resources().is_err() {
            undefined.push(id);
        }
    }
    let creating = |id: &iceoryx2::identifiers::UniqueNodeId| {
        // SAFETY: kill(2) with signal 0 only checks that the process exists.
        id.pid::<Ipc>()
            .is_ok_and(|pid| unsafe { libc::kill(pid.value(), 0) } == 0)
    };
    if undefined.iter().any(creating) {
        return false;
    }
    let node_dir = std::path::PathBuf::from(cfg.global.node_dir().to_string());
    for id in &undefined {
        let stem = format!("{}{}.", domain.prefix(), id.value());
        remove_node_files(&node_dir, |name| name.starts_with(&stem));
    }
    if alive > 0 {
        return false;
    }
    // Some of a node's files without the rest are not even listed: with nobody left in the
    // domain, remove those too (not fresh ones, which a process joining now is writing).
    let prefix = domain.prefix();
    remove_node_dirs_of(&node_dir, &prefix);
    remove_node_files(&node_dir, |name| {
        name.strip_prefix(&prefix)
            .is_some_and(node_file_of_this_domain)
            && std::fs::metadata(node_dir.join(name))
                .and_then(|m| m.modified())
                .is_ok_and(|t| {
                    t.elapsed()
                        .is_ok_and(|a| a > std::time::Duration::from_secs(1))
                })
    });
    let _ = std::fs::remove_file(doorbell_path(domain));
    // SAFETY: no process of this domain is alive (checked just above), which is the
    // function's precondition.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&cfg) }.is_ok()
}

/// Whether a supervisor lives in the domain of `node`.
fn supervisor_alive(node: &Node<Ipc>) -> bool {
    let mut alive = false;
    let _ = Node::<Ipc>::list(node.config(), |s| {
        if let NodeState::Alive(view) = s {
            alive |= view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == "supervisor");
        }
        CallbackProgression::Continue
    });
    alive
}

/// Whether a node file name, after the domain's prefix, is this domain's (`<decimal id>.<kind>`)
/// and not one of a domain whose name extends it (`fm_a_` is also how `fm_a_1_...` starts).
fn node_file_of_this_domain(rest: &str) -> bool {
    rest.split_once('.')
        .is_some_and(|(id, _)| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
}

/// Removes the per-node folders (`<node dir>/<id>/`) that hold only files of this domain
/// (the node's details, `fm_<domain>_node.details`, and its services' tags,
/// `fm_<domain>_<hash>.service_tag`) and are not fresh.
fn remove_node_dirs_of(dir: &std::path::Path, prefix: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let ours = |name: &str| {
        name.strip_prefix(prefix).is_some_and(|rest| {
            rest == "node.details"
                || rest
                    .split_once('.')
                    .is_some_and(|(h, _)| h.len() == 40 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        })
    };
    // (age by the files inside: removing a file, as the clean-up of a dead node just did,
    // freshens its folder's own time)
    let old = |p: &std::path::Path| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .is_ok_and(|t| {
                t.elapsed()
                    .is_ok_and(|a| a > std::time::Duration::from_secs(1))
            })
    };
    for e in entries.flatten() {
        let path = e.path();
        if !path.is_dir() {
            continue;
        }
        let files: Vec<(String, std::path::PathBuf)> = std::fs::read_dir(&path)
            .map(|r| {
                r.flatten()
                    .map(|f| (f.file_name().to_string_lossy().into_owned(), f.path()))
                    .collect()
            })
            .unwrap_or_default();
        if !files.is_empty() && files.iter().all(|(n, p)| ours(n) && old(p)) {
            let _ = std::fs::remove_dir_all(&path);
        }
    }
}

/// Removes the files of a node directory whose names `pick` picks.
fn remove_node_files(dir: &std::path::Path, pick: impl Fn(&str) -> bool) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        if pick(&e.file_name().to_string_lossy()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Reads the plan of a domain, waiting up to `timeout`, or until no supervisor is left to
/// publish it (its plan dies with it: a process it started must not wait for nothing).
pub fn wait_for_plan(
    node: &Node<Ipc>,
    timeout: std::time::Duration,
) -> Result<Option<PlanWire>, Err> {
    let plan = Services::plan(node)?;
    let sub = plan
        .subscriber_builder()
        .create()
        .map_err(e("fm/plan subscriber"))?;
    let t0 = std::time::Instant::now();
    let mut looked = t0;
    loop {
        while let Some(s) = sub.receive().map_err(e("fm/plan receive"))? {
            if let Ok(p) = PlanWire::decode(&s) {
                return Ok(Some(p));
            }
        }
        if t0.elapsed() > timeout {
            return Ok(None);
        }
        if looked.elapsed() > std::time::Duration::from_millis(500) {
            if !supervisor_alive(node) {
                return Ok(None);
            }
            looked = std::time::Instant::now();
        }
        if node.wait(std::time::Duration::from_millis(10)).is_err() {
            return Ok(None);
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
        _pad: 0,
        hop_ns: [0; 3],
    }
}

pub fn zero_command() -> CommandV2 {
    CommandV2 {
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
        _pad: 0,
        t_ns: [0; 3],
    }
}

pub fn zero_status() -> StatusV2 {
    StatusV2 {
        version: WIRE_VERSION,
        kind: 0,
        robot: 0,
        exiting: 0,
        run: 0,
        seq: 0,
        pid: std::process::id(),
        agents: 0,
        neighbours: 0,
        samples_missing_neighbours: 0,
        malformed: 0,
        poses: 0,
        commands: 0,
        error_norm: 0.0,
        cpu_ns: 0,
        phase_cpu_ns: [0; 4],
        wakes: 0,
    }
}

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
        adjacency: [[0.0; MAX_AGENTS]; MAX_AGENTS],
    }
}

/// The topology a [`ControlV1`] describes, for n robots.
pub fn control_topology(c: &ControlV1) -> Result<formation::topology::Topology, Malformed> {
    use formation::topology::Topology;
    let n = c.n as usize;
    if n == 0 || n > MAX_AGENTS {
        return Err(Malformed(format!("control: n = {n}")));
    }
    Ok(match c.kind {
        topology_kind::FULL => Topology::Full,
        topology_kind::RING => Topology::Ring,
        topology_kind::TREE => Topology::Tree,
        topology_kind::STAR => Topology::Star,
        topology_kind::NONE => Topology::None,
        topology_kind::CUSTOM => {
            let rows: Vec<Vec<f64>> = (0..n).map(|i| c.adjacency[i][..n].to_vec()).collect();
            for (i, r) in rows.iter().enumerate() {
                for (j, &w) in r.iter().enumerate() {
                    let weight = formation::limits::ADJACENCY.check(w);
                    if weight.is_err() || (i == j && w != 0.0) {
                        return Err(Malformed(format!("control: adjacency[{i}][{j}] = {w}")));
                    }
                }
            }
            Topology::Custom(rows)
        }
        k => return Err(Malformed(format!("control: unknown topology kind {k}"))),
    })
}

/// Encodes a topology into a [`ControlV1`].
pub fn topology_control(t: &formation::topology::Topology, n: usize) -> ControlV1 {
    use formation::topology::Topology;
    let mut c = zero_control();
    c.n = n as u32;
    c.kind = match t {
        Topology::Full => topology_kind::FULL,
        Topology::Ring => topology_kind::RING,
        Topology::Tree => topology_kind::TREE,
        Topology::Star => topology_kind::STAR,
        Topology::None => topology_kind::NONE,
        Topology::Custom(rows) => {
            for (i, r) in rows.iter().enumerate().take(MAX_AGENTS) {
                for (j, &w) in r.iter().enumerate().take(MAX_AGENTS) {
                    c.adjacency[i][j] = w;
                }
            }
            topology_kind::CUSTOM
        }
    };
    c
}

/// Makes the kernel kill this process when its parent dies (used for the children of a
/// lockstep run, so that a SIGKILLed supervisor leaves no orphans).
pub fn die_with_parent() {
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number and has no memory effects.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    // The parent may have died before the call: then we were re-parented already.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        std::process::exit(1);
    }
}

/// The machine's monotonic clock (`CLOCK_MONOTONIC`), ns: the same clock in every process,
/// so that times taken by two processes subtract. Only for latency figures and deadlines,
/// never for the control law, whose time comes from the samples.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec we pass it.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Whether this process was asked to end (SIGINT or SIGTERM, caught by the handler its
/// iceoryx2 node installed): what `Node::wait` checks, without the `nanosleep` system call
/// that `Node::wait(Duration::ZERO)` makes. For loops that check it at every wake-up.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// CPU time of this process so far, ns.
pub fn cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec we pass it.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_round_trips_and_rejects_corruption() {
        let p = PlanWire {
            run: 7,
            experiment_toml: "agents = 4\n".into(),
            lockstep: true,
            deadline_us: 50_000,
            vision_poses: true,
            camera_poses: false,
            warm_up_us: 1000,
            expect: vec![(2, 450)],
            switches: vec![],
        };
        let msg = p.encode().unwrap();
        assert_eq!(PlanWire::decode(&msg).unwrap(), p);
        let mut bad = msg;
        bad.version = 99;
        assert!(PlanWire::decode(&bad).is_err());
        let mut bad = msg;
        bad.len = (PLAN_BYTES + 1) as u32;
        assert!(PlanWire::decode(&bad).is_err());
        let mut bad = msg;
        bad.run = 8;
        assert!(PlanWire::decode(&bad).is_err());
    }

    /// Truth: the topologies themselves. A named and a custom (directed, weighted) switch come
    /// back from the plan's bytes as they went in; with 64 robots one custom adjacency is
    /// 4096 f64 (32 KiB), so a second does not fit beside it in the 64 KiB plan and the older
    /// is dropped, the newer kept.
    #[test]
    fn switches_ride_in_the_plan_and_the_oldest_make_room() {
        use formation::topology::Topology;
        let mut p = PlanWire {
            run: 1,
            experiment_toml: "agents = 4\n".into(),
            lockstep: false,
            deadline_us: 20_000,
            vision_poses: false,
            camera_poses: false,
            warm_up_us: 0,
            expect: vec![],
            switches: vec![],
        };
        let custom = |n: usize, w: f64| {
            Topology::Custom(
                (0..n)
                    .map(|i| {
                        (0..n)
                            .map(|j| if j == (i + 1) % n { w } else { 0.0 })
                            .collect()
                    })
                    .collect(),
            )
        };
        let switch = |t: &Topology, n: usize, from: u64| {
            let mut c = topology_control(t, n);
            c.op = control_op::TOPOLOGY;
            c.from_seq = from;
            c
        };
        p.with_switch(&switch(&Topology::Star, 4, 100)).unwrap();
        let msg = p.with_switch(&switch(&custom(4, 0.5), 4, 200)).unwrap();
        let back = PlanWire::decode(&msg).unwrap();
        assert_eq!(back.switches.len(), 2);
        assert_eq!(back.switches[0].from_seq, 100);
        assert_eq!(back.switches[0].topology().unwrap(), Topology::Star);
        assert_eq!(back.switches[1].from_seq, 200);
        assert_eq!(back.switches[1].topology().unwrap(), custom(4, 0.5));

        p.switches.clear();
        p.with_switch(&switch(&custom(64, 1.0), 64, 300)).unwrap();
        let msg = p.with_switch(&switch(&custom(64, 2.0), 64, 400)).unwrap();
        let back = PlanWire::decode(&msg).unwrap();
        assert_eq!(back.switches.len(), 1);
        assert_eq!(back.switches[0].from_seq, 400);
        assert_eq!(back.switches[0].topology().unwrap(), custom(64, 2.0));
        // a malformed one (adjacency of the wrong size) is refused, not guessed
        let mut bad = back.switches[0].clone();
        bad.adjacency.pop();
        assert!(bad.topology().is_err());
    }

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
        let mut st = zero_state();
        st.robot = 1;
        st.run = 5;
        st.seq = 99;
        assert!(st.validate(5, 4, 100).is_ok());
        st.seq = 100;
        assert!(st.validate(5, 4, 100).is_err());
        let mut c = zero_command();
        c.robot = 4;
        c.run = 5;
        c.kind = command_kind::NEW;
        assert!(c.validate(5, 4, 6.9).is_ok());
        c.wl = 7.0;
        assert!(c.validate(5, 4, 6.9).is_err());
        c.robot = 5;
        assert!(c.validate(5, 4, 6.9).is_err());
    }

    #[test]
    fn topology_round_trips_through_control() {
        use formation::topology::Topology;
        for t in [
            Topology::Full,
            Topology::Ring,
            Topology::Custom(vec![
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 0.5],
                vec![2.0, 0.0, 0.0],
            ]),
        ] {
            let c = topology_control(&t, 3);
            assert_eq!(control_topology(&c).unwrap(), t);
        }
    }

    /// Truth: the names iceoryx2 gives node files (`<prefix><decimal id>.<kind>`); a domain
    /// `a` must not take the files of a domain `a_1`.
    #[test]
    fn node_files_are_told_apart_by_domain() {
        assert!(node_file_of_this_domain(
            "792282016604996326687959418643.node_monitor"
        ));
        assert!(!node_file_of_this_domain(
            "1_792282016604996326687959418643.node_monitor"
        ));
        assert!(!node_file_of_this_domain("doorbells"));
        assert!(!node_file_of_this_domain(".x"));
    }

    #[test]
    fn domains_are_file_name_safe() {
        assert!(Domain::parse("test-1_a").is_ok());
        assert!(Domain::parse("a/b").is_err());
        assert!(Domain::parse("").is_err());
        assert_eq!(Domain::parse("x").unwrap().prefix(), "fm_x_");
    }
}
