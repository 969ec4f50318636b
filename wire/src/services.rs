//! The services of a domain and their limits, all derived from the number of agents n, so
//! that every process opens every service with the same settings.

use crate::domain::supervisor_alive;
use crate::msg::{
    CommandV3, ControlV1, LinkV1, PoseV1, RecordV2, SceneV1, StateV1, StatusV3, TruthV1,
};
use crate::plan::{PlanV1, PlanWire};
use crate::{Ipc, MAX_AGENTS};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

/// The services' limits, all derived from n here so that every process opens every service
/// with the same settings (iceoryx2 refuses to open a service asking for more than it was
/// created with).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// the number of agents (robots) the services are sized for
    pub n: usize,
}

impl Limits {
    /// The limits for a system of n agents.
    pub fn for_agents(n: usize) -> Self {
        Limits { n }
    }
    /// processes that may open any one service: n agents (and their restarts), plant, vision,
    /// supervisor, ctl, tests
    pub fn nodes(&self) -> usize {
        2 * self.n + 8
    }
}

/// How many scenes a subscriber may hold at once (the agent's current, ahead and incoming).
const SCENES_HELD: usize = 3;

/// The iceoryx2 service name `s`, one of this crate's (`fm/...`); panics on an invalid one.
pub fn service_name(s: &str) -> ServiceName {
    ServiceName::new(s).expect("service names here are valid")
}

/// The error of this crate's fallible calls: a message naming what failed.
pub type Error = Box<dyn std::error::Error>;

/// Turns an iceoryx2 error into this crate's error, naming what failed.
pub trait OrWire<T> {
    /// The error as this crate's, prefixed with `what`.
    fn or_wire(self, what: &str) -> Result<T, Error>;
}

impl<T, E: Debug> OrWire<T> for Result<T, E> {
    fn or_wire(self, what: &str) -> Result<T, Error> {
        self.map_err(|err| format!("{what}: {err:?}").into())
    }
}

fn e<E: Debug>(what: &str) -> impl FnOnce(E) -> Error + '_ {
    move |err| format!("{what}: {err:?}").into()
}

/// Opens (or creates) the services of a domain with the settings for n agents.
pub struct Services<'a> {
    /// the node the services are opened on
    pub node: &'a Node<Ipc>,
    /// the limits for the domain's n
    pub limits: Limits,
}

impl<'a> Services<'a> {
    /// The services of a domain of n agents, opened on `node`.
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
    ) -> Result<PubSubFactory<Ipc, T, ()>, Error> {
        let q = (buffer, history, 2);
        self.pubsub_holding(name, publishers, subscribers, q, safe_overflow)
    }

    /// As [`Services::pubsub`], with each subscriber holding up to `borrowed` samples at once
    /// (`q`: buffer, history, borrowed).
    fn pubsub_holding<T: Debug + ZeroCopySend>(
        &self,
        name: &str,
        publishers: usize,
        subscribers: usize,
        (buffer, history, borrowed): (usize, usize, usize),
        safe_overflow: bool,
    ) -> Result<PubSubFactory<Ipc, T, ()>, Error> {
        self.node
            .service_builder(&service_name(name))
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .subscriber_max_borrowed_samples(borrowed)
            .max_nodes(self.limits.nodes())
            .enable_safe_overflow(safe_overflow)
            .open_or_create()
            .map_err(e(name))
    }

    /// The plan: independent of n (it is how a process learns n).
    pub fn plan(node: &Node<Ipc>) -> Result<PubSubFactory<Ipc, PlanV1, ()>, Error> {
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

    /// Control (`fm/control`): stop, topology requests and switches, restarts expected;
    /// history 4, for a process that subscribes late.
    pub fn control(&self) -> Result<PubSubFactory<Ipc, ControlV1, ()>, Error> {
        let n = self.limits.n;
        self.pubsub("fm/control", 8, n + 8, 8, 4, true)
    }
    /// Robot `robot`'s frames (`fm/pose/<robot>`, from 1): the pose source publishes, its agent
    /// reads; history 1.
    pub fn pose(&self, robot: usize) -> Result<PubSubFactory<Ipc, PoseV1, ()>, Error> {
        self.pubsub(&format!("fm/pose/{robot}"), 4, 6, 8, 1, true)
    }
    /// Agent `robot`'s state for its neighbours (`fm/state/<robot>`, from 1): its current
    /// neighbours read it.
    pub fn state(&self, robot: usize) -> Result<PubSubFactory<Ipc, StateV1, ()>, Error> {
        let n = self.limits.n;
        self.pubsub(&format!("fm/state/{robot}"), 4, n + 4, 8, 0, true)
    }
    /// Every agent's wheel commands (`fm/commands`): the plant reads them.
    pub fn commands(&self) -> Result<PubSubFactory<Ipc, CommandV3, ()>, Error> {
        let n = self.limits.n;
        self.pubsub("fm/commands", 2 * n + 4, 4, 8 * n + 8, 0, true)
    }
    /// Records are never dropped in lockstep (the plant's publisher blocks on a full buffer).
    pub fn record(&self) -> Result<PubSubFactory<Ipc, RecordV2, ()>, Error> {
        let n = self.limits.n;
        // subscribers: the supervisor, and observers (`supervisor watch`, `top`)
        self.pubsub("fm/record", 2, 4, 256 * n, 0, false)
    }
    /// `robot-link`'s record of what it sent (one publisher; the supervisor reads it).
    pub fn link(&self) -> Result<PubSubFactory<Ipc, LinkV1, ()>, Error> {
        let n = self.limits.n;
        self.pubsub("fm/link", 2, 2, 256 * n, 0, true)
    }
    /// Every process's status (`fm/status`), and its hello and goodbye.
    pub fn status(&self) -> Result<PubSubFactory<Ipc, StatusV3, ()>, Error> {
        let n = self.limits.n;
        // subscribers: the plant, the link, the supervisor, `ctl`, `top`, tests
        self.pubsub("fm/status", 2 * n + 4, 8, 8 * n + 8, 0, true)
    }
    /// A publisher on every robot's pose service (robot i at index i - 1).
    pub fn pose_publishers(
        &self,
    ) -> Result<Vec<iceoryx2::port::publisher::Publisher<Ipc, PoseV1, ()>>, Error> {
        (1..=self.limits.n)
            .map(|i| {
                self.pose(i)?
                    .publisher_builder()
                    .create()
                    .or_wire("pose publisher")
            })
            .collect()
    }

    /// Every robot's pose of a frame (one publisher: the plant's camera or `vision`; the
    /// agents read it: their neighbours' measurements, and the safety filter's).
    pub fn scene(&self) -> Result<PubSubFactory<Ipc, SceneV1, ()>, Error> {
        let n = self.limits.n;
        // an agent reads its scene in place: it holds the one it serves, one ahead, and the
        // one it is receiving (`SCENES_HELD`)
        self.pubsub_holding("fm/scene", 2, n + 4, (4, 1, SCENES_HELD), true)
    }

    /// The plant's ground truth (`fm/truth`), for a synthetic camera in the loop to render.
    pub fn truth(&self) -> Result<PubSubFactory<Ipc, TruthV1, ()>, Error> {
        let n = self.limits.n;
        self.pubsub("fm/truth", 2, 4, 8 * n + 8, 0, true)
    }
}

/// Opens existing services whatever n they were created for (a tool that does not know n,
/// such as `supervisor ctl` after the supervisor died): every limit is asked at its minimum.
pub struct Existing<'a> {
    /// the node the services are opened on
    pub node: &'a Node<Ipc>,
}

impl Existing<'_> {
    /// `Ok(None)`: no such service, i.e. no system is running in the domain.
    fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        name: &str,
    ) -> Result<Option<PubSubFactory<Ipc, T, ()>>, Error> {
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
    /// The domain's control service; `Ok(None)`: no system runs there.
    pub fn control(&self) -> Result<Option<PubSubFactory<Ipc, ControlV1, ()>>, Error> {
        self.pubsub("fm/control")
    }
    /// The domain's status service; `Ok(None)`: no system runs there.
    pub fn status(&self) -> Result<Option<PubSubFactory<Ipc, StatusV3, ()>>, Error> {
        self.pubsub("fm/status")
    }
}

/// Reads the plan of a domain, waiting up to `timeout`, or until no supervisor is left to
/// publish it (its plan dies with it: a process it started must not wait for nothing). On a
/// host with a gateway, the supervisor may be on another host not heard of yet: the wait
/// goes on to the timeout.
pub fn wait_for_plan(
    node: &Node<Ipc>,
    timeout: std::time::Duration,
) -> Result<Option<PlanWire>, Error> {
    let plan = Services::plan(node)?;
    let subscribe = || {
        let sub = plan
            .subscriber_builder()
            .create()
            .map_err(e("fm/plan subscriber"));
        ask_for_the_plan(node);
        sub
    };
    let mut sub = subscribe()?;
    let t0 = std::time::Instant::now();
    let (mut looked, mut subscribed) = (t0, t0);
    let mut undecodable = 0u64;
    loop {
        while let Some(s) = sub.receive().map_err(e("fm/plan receive"))? {
            match PlanWire::decode(&s) {
                Ok(p) => return Ok(Some(p)),
                Err(_) => undecodable += 1,
            }
        }
        // what the waiter saw, for its log: who publishes the plan here, who else is there
        let gave_up = |why: &str| {
            let d = plan.dynamic_config();
            tracing::warn!(
                why,
                waited_s = t0.elapsed().as_secs_f64(),
                publishers = d.number_of_publishers(),
                subscribers = d.number_of_subscribers(),
                undecodable,
                "no plan: stopped waiting"
            );
            Ok(None)
        };
        if t0.elapsed() > timeout {
            return gave_up("timeout");
        }
        if looked.elapsed() > std::time::Duration::from_millis(500) {
            let prefix = node.config().global.prefix.to_string();
            if !supervisor_alive(node) && !crate::remote::gateway_joined(&prefix) {
                return gave_up("no supervisor here, and no gateway joined to another host");
            }
            looked = std::time::Instant::now();
        }
        if subscribed.elapsed() > RESUBSCRIBE {
            // A new subscriber changes the service's subscriber list, so every publisher
            // connects again (see RESUBSCRIBE).
            drop(sub);
            sub = subscribe()?;
            subscribed = std::time::Instant::now();
        }
        if node.wait(PLAN_POLL).is_err() {
            return Ok(None);
        }
    }
}

/// How long a subscriber of the plan waits before it subscribes anew. The plan is published
/// every 200 ms (by the supervisor, and by a host's gateway as it arrives), so a subscriber
/// that heard nothing for this long may be one a publisher failed to connect to: iceoryx2
/// (0.10, `Publisher::update_connections`) connects to a new subscriber when it sees the
/// subscriber list change and does not try again if that connection fails. A new subscriber
/// is a new change.
const RESUBSCRIBE: std::time::Duration = std::time::Duration::from_millis(1000);

/// How often a process waiting for the plan looks: the supervisor hands it over as soon as
/// it is asked (below), so a short look finds it within a couple of milliseconds.
const PLAN_POLL: std::time::Duration = std::time::Duration::from_millis(2);

/// Rings the supervisor's bell, if the domain has doorbells, so that it hands the plan to
/// the new subscriber (the plan service's history, delivered when the publisher updates its
/// connections) now instead of at its next periodic look (up to 20 ms).
fn ask_for_the_plan(node: &Node<Ipc>) {
    let Some(domain) = crate::Domain::of_prefix(&node.config().global.prefix.to_string()) else {
        return;
    };
    if let Ok((bells, _)) = crate::Doorbells::open(&domain) {
        bells.ring(crate::Who::Supervisor);
    }
}
