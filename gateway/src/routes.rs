//! One route per service that crosses hosts: a subscriber here whose samples (not the
//! route's own) go out to the other hosts, and a publisher here for what comes in from them,
//! checked like a local reader checks it, then the bells of those who read it rung.

use crate::carried::{from_bytes, to_bytes, Carried, RunContext};
use crate::transport::Transport;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use wire::{Doorbells, Error, Ipc, Malformed, OrWire, Who};

/// Whose bells a message from another host rings (what its local publisher would ring).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ring {
    /// nobody: its readers look on their own (the plan)
    Nobody,
    /// a frame or a scene: the agents' shared bell
    Agents,
    /// a state: every agent's own bell (the gateway does not know the topology; an agent that
    /// is not a neighbour looks and waits again)
    EveryAgent,
    /// a command: the plant's
    Plant,
    /// a status (an agent's hello among them): the supervisor's and the plant's
    Status,
    /// control: everyone's, and the count of control messages the agents look at
    Everyone,
}

/// What a gateway counted.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct Counts {
    pub out_messages: u64,
    pub out_bytes: u64,
    pub in_messages: u64,
    pub in_bytes: u64,
    /// messages from other hosts that failed their check (dropped)
    pub refused: u64,
}

/// A route of one payload type, behind one interface for the bridge's table.
pub trait Way {
    fn service(&self) -> &str;
    /// Sends every new local sample (not one this route published) to the other hosts.
    fn carry_out(&self, t: &mut dyn Transport, counts: &mut Counts) -> Result<(), Error>;
    /// Publishes here a message from another host, if it passes its check, and rings.
    fn carry_in(
        &self,
        bytes: &[u8],
        ctx: &RunContext,
        bells: Option<&Doorbells>,
    ) -> Result<(), Malformed>;
}

pub struct Route<T: Carried> {
    /// the name under `fm/`: `pose/3`
    service: String,
    sub: Subscriber<Ipc, T, ()>,
    publ: Publisher<Ipc, T, ()>,
    ring: Ring,
    /// the robot of a per-robot service (`pose/3`: 3)
    robot: Option<u32>,
}

impl<T: Carried> Route<T> {
    /// The route of service `fm/<service>`, opened through `factory` (from `wire::Services`,
    /// so with the limits every process uses).
    pub fn new(
        service: &str,
        factory: &PortFactory<Ipc, T, ()>,
        ring: Ring,
    ) -> Result<Route<T>, Error> {
        Ok(Route {
            service: service.to_string(),
            sub: factory
                .subscriber_builder()
                .create()
                .or_wire("gateway subscriber")?,
            publ: factory
                .publisher_builder()
                .create()
                .or_wire("gateway publisher")?,
            ring,
            robot: service.rsplit_once('/').and_then(|(_, k)| k.parse().ok()),
        })
    }

    /// The next local sample not published by this route.
    pub fn next_local(&self) -> Result<Option<T>, Error> {
        while let Some(s) = self.sub.receive().or_wire("gateway receive")? {
            if s.header().publisher_id() != self.publ.id() {
                return Ok(Some(*s.payload()));
            }
        }
        Ok(None)
    }

    /// Publishes `v` here (it passed its check).
    pub fn publish(&self, v: T) -> Result<(), Error> {
        self.publ.send_copy(v).or_wire("gateway send")?;
        Ok(())
    }
}

fn ring(r: Ring, bells: &Doorbells, n: usize) {
    match r {
        Ring::Nobody => {}
        Ring::Agents => bells.ring_inbound(Who::Agents),
        Ring::EveryAgent => (1..=n).for_each(|k| bells.ring_inbound(Who::Agent(k))),
        Ring::Plant => bells.ring_inbound(Who::Plant),
        Ring::Status => {
            bells.ring_inbound(Who::Supervisor);
            bells.ring_inbound(Who::Plant);
        }
        Ring::Everyone => {
            bells.note_control();
            for who in [Who::Plant, Who::Vision, Who::Supervisor, Who::Agents] {
                bells.ring_inbound(who);
            }
            (1..=n).for_each(|k| bells.ring_inbound(Who::Agent(k)));
        }
    }
}

impl<T: Carried> Way for Route<T> {
    fn service(&self) -> &str {
        &self.service
    }

    fn carry_out(&self, t: &mut dyn Transport, counts: &mut Counts) -> Result<(), Error> {
        while let Some(v) = self.next_local()? {
            let b = to_bytes(&v);
            t.send(&self.service, b)?;
            counts.out_messages += 1;
            counts.out_bytes += b.len() as u64;
        }
        Ok(())
    }

    fn carry_in(
        &self,
        bytes: &[u8],
        ctx: &RunContext,
        bells: Option<&Doorbells>,
    ) -> Result<(), Malformed> {
        let v = from_bytes::<T>(bytes)?;
        v.check(ctx)?;
        if self.robot.is_some() && v.robot() != self.robot {
            return Err(Malformed(format!("{}: another robot's", self.service)));
        }
        self.publish(v)
            .map_err(|e| Malformed(format!("{}: {e}", self.service)))?;
        if let Some(b) = bells {
            ring(self.ring, b, ctx.n.min(wire::MAX_AGENTS));
        }
        Ok(())
    }
}
