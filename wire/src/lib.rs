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
//! | `fm/scene` | pub/sub, history 1 | [`SceneV1`] | plant-sim or vision | every agent |
//! | `fm/state/<i>` | pub/sub | [`StateV1`] | agent i | agent i's current neighbours |
//! | `fm/commands` | pub/sub | [`CommandV3`] | every agent | plant-sim |
//! | `fm/record` | pub/sub | [`RecordV2`] | plant-sim | supervisor |
//! | `fm/status` | pub/sub | [`StatusV3`] | agents, plant-sim | supervisor, ctl |
//! | `fm/truth` | pub/sub | [`TruthV1`] | plant-sim (camera in the loop) | vision |
//!
//! Wake-ups do not use iceoryx2 events: every process has a doorbell (a futex word) in the
//! domain's `/dev/shm/fm_<domain>_doorbells` ([`Doorbells`]), and the agents share one more
//! for their frames; a publisher rings the bells of the processes that read what it
//! published.
#![warn(missing_docs)]

/// The version every payload carries in its `version` field; a message with another version
/// is dropped and counted. Raised whenever a payload's layout or the plan's encoding changes.
pub const WIRE_VERSION: u32 = 9;

/// Largest system the runtime sizes its services for.
pub const MAX_AGENTS: usize = 64;

mod claim;
mod control;
mod domain;
mod doorbell;
mod frames;
pub mod gate;
mod hosts;
mod log;
mod member;
mod msg;
mod os;
mod plan;
mod remote;
mod services;
mod topology;
pub mod wake;

pub use claim::{claim, role, Claim, Taken};
pub use control::{Control, ControlReader};
pub use domain::{alive_nodes, local_nodes, remove_domain_leftovers, Domain, ICEORYX2_ROOT};
pub use doorbell::{doorbell_path, Bell, Doorbells, Who};
pub use frames::FramePublisher;
pub use hosts::{check_endpoint, HostsFile, RemoteHost};
pub use log::LogArgs;
pub use member::{exit_status, run_member, MemberArgs, Refused};
pub use msg::*;
pub use os::{
    allowed_cpus, cpu_ns, die_with_parent, find_binary, now_ns, pin_to_one_cpu, process_gone,
    python_with, read_config_file, termination_requested, thread_cpu_ns, PYTHONS,
};
pub use plan::{PlanV1, PlanWire, PoseSource, SwitchWire, PLAN_BYTES, PLAN_REPUBLISH};
pub use remote::{
    endpoint_words, gateway_alive, gateway_endpoints, gateway_joined, joins, plain_word,
    remote_nodes, remote_nodes_path, remove_remote_nodes, write_remote_nodes, RemoteNode,
};
pub use services::{service_name, wait_for_plan, Error, Existing, Limits, OrWire, Services};
pub use topology::{control_topology, topology_control, topology_kind};

/// The iceoryx2 service type of every service here (inter-process, in shared memory).
pub type Ipc = iceoryx2::prelude::ipc::Service;
/// A vector on the wire, in `formation`'s up to four dimensions (unused ones 0): a position
/// (m), a velocity (m/s) or an acceleration (m/s^2), as the field says.
pub type Vec4 = [f64; formation::reference::MAX_DIMS];
