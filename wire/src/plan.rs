//! The plan: the experiment and the run's settings, postcard-encoded in one message that
//! every process reads at start.

use crate::msg::{zero_control, ControlV1, Malformed};
use crate::topology::{control_topology, topology_kind};
use crate::{MAX_AGENTS, WIRE_VERSION};
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Largest encoded plan (the experiment file as TOML plus the run's settings).
pub const PLAN_BYTES: usize = 64 * 1024;

/// How often the supervisor publishes the plan again during a run: for agents started by
/// hand, and for an agent that missed a topology switch on control (one subscribing during
/// the switch), which looks at the plan once in this period (`agent`).
pub const PLAN_REPUBLISH: std::time::Duration = std::time::Duration::from_millis(200);

/// The plan: the experiment and the run's settings, postcard-encoded.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("fm::PlanV1")]
#[repr(C)]
pub struct PlanV1 {
    /// the wire version: [`WIRE_VERSION`] (a plan of another is refused)
    pub version: u32,
    /// how many bytes of `bytes` the encoded plan takes
    pub len: u32,
    /// the run's id, the same as the encoded plan's (checked on decoding)
    pub run: u64,
    /// the postcard-encoded [`PlanWire`] in its first `len` bytes, the rest 0
    pub bytes: [u8; PLAN_BYTES],
}

/// Who publishes the poses the agents read, and so who paces a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PoseSource {
    /// the plant's own camera model
    Plant,
    /// `vision` in step with the plant: it renders the plant's ground truth as the overhead
    /// camera would see it (or replays a recorded run's frames) and detects the markers
    Vision,
    /// a free-running camera (a V4L2 camera, a video, an image sequence): there is nothing
    /// to simulate, `plant-sim` is the robots' side of the wire (it holds and records the
    /// commands with what the camera measured)
    Camera,
}

/// What each pose source implies for the rest of the system: every process asks these
/// instead of comparing the variants, so a new source is one place to add.
impl PoseSource {
    /// The robots are simulated (`plant-sim` moves them from its ground truth); with a live
    /// camera there is nothing to simulate.
    pub fn simulated(self) -> bool {
        self != PoseSource::Camera
    }

    /// A `vision` process publishes the poses (the run starts one and records its report,
    /// vision.json).
    pub fn from_vision(self) -> bool {
        self != PoseSource::Plant
    }

    /// `vision` follows the plant sample by sample: it renders (or replays) the plant's
    /// ground truth, so it needs the truth service and can run in lockstep.
    pub fn renders_truth(self) -> bool {
        self == PoseSource::Vision
    }

    /// A free-running camera measures real robots: `robot-link` is the robots' side of the
    /// wire, what the camera measured is all the truth there is, and the camera ending (a
    /// video's last frame) ends the run.
    pub fn live_camera(self) -> bool {
        self == PoseSource::Camera
    }
}

/// What the plan says, decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanWire {
    /// the run's id (never 0): every message of the run carries it, and one of another run is
    /// dropped
    pub run: u64,
    /// the experiment file (after command-line overrides), as TOML
    pub experiment_toml: String,
    /// lockstep (a sample advances when all answered) or real time (a 30 Hz clock)
    pub lockstep: bool,
    /// how long the plant waits for a live agent's command, and an agent for a live
    /// neighbour's state, in microseconds of wall time
    pub deadline_us: u64,
    /// who publishes the poses the agents read
    pub poses: PoseSource,
    /// real time: how long before its next frame is due an agent wakes once to touch what
    /// the frame will need (its ports, its neighbours' queues), so that the frame finds it
    /// warm; 0: never. See the supervisor's `default_warm_up_us`.
    pub warm_up_us: u64,
    /// scripted restarts (`--restart K@T`): (robot, sample) at which the plant expects the
    /// restarted agent, so that in lockstep it holds that very sample for it, however far
    /// behind the supervisor's recording (which starts the agent) runs
    pub expect: Vec<(u32, u64)>,
    /// scripted kills (`--kill K@T`): (robot, sample) at which the supervisor kills the
    /// agent, so that in lockstep the plant holds that very sample until the agent is gone,
    /// however far behind the supervisor's recording (which decides the kill) runs
    pub kills: Vec<(u32, u64)>,
    /// the topology switches `ctl` asked for so far, as the pose source assigned them (each
    /// replaces the schedule from its sample on), so that an agent (re)started after a switch
    /// uses the topology in force, not the schedule's; the most recent ones if they would
    /// not all fit the plan
    pub switches: Vec<SwitchWire>,
    /// `--robots`: robots.toml's text (the serial links to the robots, `robot-link` reads
    /// it; with the plant's poses, `plant-sim` hosts emulated robots at those ports); None:
    /// no robot link
    pub robots: Option<String>,
}

/// A topology switch in force from sample `from_seq` on: a [`ControlV1`] `TOPOLOGY` in the
/// plan's encoding (`adjacency`: n x n, row-major, for `CUSTOM` only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchWire {
    /// the first sample the topology is in force for
    pub from_seq: u64,
    /// number of robots the topology is for
    pub n: u32,
    /// topology kind ([`topology_kind`])
    pub kind: u32,
    /// `CUSTOM`: the n x n adjacency, row-major (row i: whom robot i listens to); else empty
    pub adjacency: Vec<f64>,
}

impl SwitchWire {
    /// The switch a `TOPOLOGY` control message carries, in the plan's encoding.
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

    /// The plan as one message; Err if it encodes to more than [`PLAN_BYTES`].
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

    /// The plan a message carries: of this wire version, at most [`PLAN_BYTES`], decodable, and
    /// of the header's run.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::control_op;
    use crate::topology::topology_control;

    #[test]
    fn plan_round_trips_and_rejects_corruption() {
        let p = PlanWire {
            run: 7,
            experiment_toml: "agents = 4\n".into(),
            lockstep: true,
            deadline_us: 50_000,
            poses: PoseSource::Vision,
            warm_up_us: 1000,
            expect: vec![(2, 450)],
            kills: vec![(3, 120)],
            switches: vec![],
            robots: None,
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
            poses: PoseSource::Plant,
            warm_up_us: 0,
            expect: vec![],
            kills: vec![],
            switches: vec![],
            robots: None,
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
}
