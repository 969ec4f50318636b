//! A wake-up from one process to another behind one small trait, so that the doorbells the
//! runtime uses can be measured against iceoryx2's own event service in the same run
//! (`supervisor bench`): with its socket-based default (`ipc::Service`: a unix datagram
//! socket per listener) and with its semaphore-based implementation ([`SemaphoreIpc`], a
//! service type of our own that differs from `ipc::Service` in its events only).

use crate::doorbell::{Bell, Doorbells, Who};
use crate::services::{service_name, Error, OrWire};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;
use std::fmt::Debug;
use std::time::Duration;

/// One side of a wake-up between two parties.
pub trait Wake {
    /// Wakes the other side (or makes its next wait return at once).
    fn ring(&self);
    /// Waits until this side is rung (or was rung since the last wait returned), at most
    /// `timeout`; true if it was.
    fn wait(&mut self, timeout: Duration) -> bool;
}

/// The doorbells: a futex word per process in the domain's shared memory.
pub struct DoorbellWake {
    bells: Doorbells,
    mine: Bell,
    other: Who,
}

impl DoorbellWake {
    /// Waits at `mine`'s bell, rings `other`'s.
    pub fn new(bells: &Doorbells, mine: Who, other: Who) -> DoorbellWake {
        DoorbellWake {
            bells: bells.clone(),
            mine: bells.bell(mine),
            other,
        }
    }
}

impl Wake for DoorbellWake {
    fn ring(&self) {
        self.bells.ring(self.other);
    }
    fn wait(&mut self, timeout: Duration) -> bool {
        self.mine.wait(timeout)
    }
}

/// iceoryx2's event service of service type `S`: a listener on my service, a notifier on
/// the other side's.
pub struct EventWake<S: iceoryx2::service::Service> {
    listener: Listener<S>,
    notifier: Notifier<S>,
}

impl<S: iceoryx2::service::Service> EventWake<S> {
    /// `mine`, `other`: the two sides' event service names.
    pub fn open(node: &Node<S>, mine: &str, other: &str) -> Result<EventWake<S>, Error> {
        let event = |name: &str| {
            node.service_builder(&service_name(name))
                .event()
                .open_or_create()
                .or_wire(name)
        };
        Ok(EventWake {
            listener: event(mine)?.listener_builder().create().or_wire(mine)?,
            notifier: event(other)?.notifier_builder().create().or_wire(other)?,
        })
    }
}

impl<S: iceoryx2::service::Service> Wake for EventWake<S> {
    fn ring(&self) {
        let _ = self.notifier.notify();
    }
    fn wait(&mut self, timeout: Duration) -> bool {
        self.listener
            .timed_wait(|_| {}, timeout)
            .is_ok_and(|n| n > 0)
    }
}

/// `ipc::Service` with iceoryx2's semaphore-based events (a POSIX semaphore in shared
/// memory per listener) instead of its unix datagram sockets.
#[derive(Debug, Clone)]
pub struct SemaphoreIpc {}

impl iceoryx2::service::Service for SemaphoreIpc {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::implementations::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<SemaphoreIpc> for SemaphoreIpc {}

/// A node of service type `S` in `domain` (for [`EventWake`] of another service type than
/// the runtime's).
pub fn node_of<S: iceoryx2::service::Service>(
    domain: &crate::Domain,
    name: &str,
) -> Result<Node<S>, Error> {
    use iceoryx2::prelude::{NodeBuilder, NodeName};
    let name = NodeName::new(name).or_wire("node name")?;
    NodeBuilder::new()
        .name(&name)
        .config(&domain.config())
        .create::<S>()
        .or_wire("node")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Domain;

    /// Truth: the protocol every implementation keeps. A ring before the wait is not lost; a
    /// wait nobody rings for times out; each side wakes only at its own bell.
    fn keeps_the_protocol(a: &mut dyn Wake, b: &mut dyn Wake) {
        let short = Duration::from_millis(30);
        assert!(!a.wait(short), "nobody rang");
        b.ring();
        assert!(a.wait(short), "a ring before the wait is kept");
        assert!(!a.wait(short), "and taken once");
        assert!(!b.wait(short), "b's ring woke a, not b");
        a.ring();
        assert!(b.wait(short));
    }

    #[test]
    fn every_wake_keeps_the_protocol() {
        let d = Domain(format!("waketest{}", std::process::id()));
        let bells = Doorbells::create(&d, 2).unwrap();
        let mut a = DoorbellWake::new(&bells, Who::Agent(1), Who::Agent(2));
        let mut b = DoorbellWake::new(&bells, Who::Agent(2), Who::Agent(1));
        keeps_the_protocol(&mut a, &mut b);
        {
            let node = node_of::<iceoryx2::prelude::ipc::Service>(&d, "t").unwrap();
            let mut a = EventWake::open(&node, "fm/test/a", "fm/test/b").unwrap();
            let mut b = EventWake::open(&node, "fm/test/b", "fm/test/a").unwrap();
            keeps_the_protocol(&mut a, &mut b);
        }
        {
            let node = node_of::<SemaphoreIpc>(&d, "t").unwrap();
            let mut a = EventWake::open(&node, "fm/test/a", "fm/test/b").unwrap();
            let mut b = EventWake::open(&node, "fm/test/b", "fm/test/a").unwrap();
            keeps_the_protocol(&mut a, &mut b);
        }
        drop(bells);
        crate::remove_domain_leftovers(&d);
        let _ = std::fs::remove_file(crate::doorbell_path(&d));
    }
}
