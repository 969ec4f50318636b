//! The bridge of one host: the plan's route from the start, and once a plan names the run,
//! a route for each of its services that crosses hosts; what arrives from the other hosts is
//! carried in through them, and the other hosts' live nodes are kept for this host's
//! processes (`wire::write_remote_nodes`).

use crate::carried::{from_bytes, RunContext};
use crate::routes::{Counts, Ring, Route, Way};
use crate::transport::{Inbound, Transport};
use iceoryx2::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use wire::{
    local_nodes, write_remote_nodes, Domain, Doorbells, Error, Ipc, PlanV1, PlanWire, RemoteNode,
    Services,
};

/// The bells the transport's wake-up rings (none until a run is known).
pub type WakeBells = Arc<Mutex<Option<Doorbells>>>;

/// What a run's routes need.
struct Run {
    ctx: RunContext,
    routes: BTreeMap<String, Box<dyn Way>>,
    bells: Doorbells,
}

pub struct Bridge<'a> {
    node: &'a Node<Ipc>,
    domain: Domain,
    endpoints: Vec<String>,
    plan: Route<PlanV1>,
    /// the plan's service, to see that it still lists this gateway's publisher
    plan_service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, PlanV1, ()>,
    run: Option<Run>,
    wake_bells: WakeBells,
    pub counts: Counts,
    remote: BTreeSet<RemoteNode>,
    remote_changed: bool,
}

/// The routes of a run of n robots: every service a process on one host may read of one on
/// another (the records and the truth stay on the plant's host, with their readers).
fn routes(svc: &Services, n: usize) -> Result<BTreeMap<String, Box<dyn Way>>, Error> {
    let mut r: Vec<Box<dyn Way>> = vec![
        Box::new(Route::new("control", &svc.control()?, Ring::Everyone)?),
        Box::new(Route::new("status", &svc.status()?, Ring::Status)?),
        Box::new(Route::new("commands", &svc.commands()?, Ring::Plant)?),
        Box::new(Route::new("scene", &svc.scene()?, Ring::Agents)?),
    ];
    for k in 1..=n {
        r.push(Box::new(Route::new(
            &format!("pose/{k}"),
            &svc.pose(k)?,
            Ring::Agents,
        )?));
        r.push(Box::new(Route::new(
            &format!("state/{k}"),
            &svc.state(k)?,
            Ring::EveryAgent,
        )?));
    }
    Ok(r.into_iter()
        .map(|w| (w.service().to_string(), w))
        .collect())
}

impl<'a> Bridge<'a> {
    /// `endpoints`: how this gateway reaches the other hosts (`wire::endpoint_words`),
    /// written in the remote nodes' file for an `agent --connect` to check.
    pub fn new(
        node: &'a Node<Ipc>,
        domain: &Domain,
        endpoints: Vec<String>,
        wake_bells: WakeBells,
    ) -> Result<Self, Error> {
        let plan_service = Services::plan(node)?;
        Ok(Bridge {
            node,
            domain: domain.clone(),
            endpoints,
            plan: Route::new("plan", &plan_service, Ring::Nobody)?,
            plan_service,
            run: None,
            wake_bells,
            counts: Counts::default(),
            remote: BTreeSet::new(),
            remote_changed: false,
        })
    }

    /// Whether the plan's service still lists a publisher (this gateway's, at least).
    pub fn plan_published(&self) -> bool {
        self.plan_service.dynamic_config().number_of_publishers() > 0
    }

    /// The run's bells and id, once a plan is known.
    pub fn bells(&self) -> Option<(&Doorbells, u64)> {
        self.run.as_ref().map(|r| (&r.bells, r.ctx.run))
    }

    /// A plan (from here or from another host): a new run's routes. The doorbells are the
    /// supervisor's where it runs, else this gateway makes them (before the plan is
    /// published here, so that a process that reads the plan finds them), or takes those a
    /// gateway before it made for as many robots (it was killed and restarted mid-run: the
    /// agents here still wait at them).
    fn learn(&mut self, plan: &PlanWire) -> Result<(), Error> {
        if self.run.as_ref().is_some_and(|r| r.ctx.run == plan.run) {
            return Ok(());
        }
        let ctx = RunContext::of(plan)?;
        if ctx.n > wire::MAX_AGENTS {
            return Err(format!("a plan of {} robots: at most {}", ctx.n, wire::MAX_AGENTS).into());
        }
        self.run = None;
        let supervisor_here = local_nodes(&self.domain)
            .iter()
            .any(|(name, _)| name == "supervisor");
        let bells = match Doorbells::open(&self.domain) {
            Ok((b, n)) if supervisor_here || n == ctx.n => b,
            // a gateway restarted mid-run finds the bells this host's agents wait at
            _ if supervisor_here => return Err("the supervisor's doorbells are not there".into()),
            _ => Doorbells::create(&self.domain, ctx.n)?,
        };
        bells.join_gateway();
        let routes = routes(&Services::new(self.node, ctx.n), ctx.n)?;
        *self.wake_bells.lock().expect("not poisoned") = Some(bells.clone());
        tracing::info!(run = %format!("{:x}", ctx.run), n = ctx.n, supervisor_here, "run learned");
        self.run = Some(Run { ctx, routes, bells });
        Ok(())
    }

    /// Every new local sample out to the other hosts (the plan's first: a run is learned
    /// from it).
    pub fn carry_out(&mut self, t: &mut dyn Transport) -> Result<(), Error> {
        while let Some(p) = self.plan.next_local()? {
            let Ok(plan) = PlanWire::decode(&p) else {
                continue;
            };
            self.learn(&plan)?;
            let b = crate::carried::to_bytes(&p);
            t.send("plan", b)?;
            self.counts.out_messages += 1;
            self.counts.out_bytes += b.len() as u64;
        }
        if let Some(r) = &self.run {
            for w in r.routes.values() {
                w.carry_out(t, &mut self.counts)?;
            }
        }
        Ok(())
    }

    /// What came from another host.
    pub fn arrive(&mut self, m: Inbound) -> Result<(), Error> {
        match m {
            Inbound::Message { service, bytes } => self.message(&service, &bytes),
            Inbound::NodeUp(n) => {
                self.remote_changed |= self.remote.insert(n);
                Ok(())
            }
            Inbound::NodeDown(n) => {
                self.remote_changed |= self.remote.remove(&n);
                Ok(())
            }
        }
    }

    fn message(&mut self, service: &str, bytes: &[u8]) -> Result<(), Error> {
        self.counts.in_messages += 1;
        self.counts.in_bytes += bytes.len() as u64;
        if service == "plan" {
            let decoded =
                from_bytes::<PlanV1>(bytes).and_then(|p| PlanWire::decode(&p).map(|w| (p, w)));
            let Ok((p, plan)) = decoded else {
                self.counts.refused += 1;
                return Ok(());
            };
            self.learn(&plan)?;
            return self.plan.publish(p);
        }
        let Some(r) = &self.run else {
            return Ok(()); // before the plan: nobody here can read it yet
        };
        let checked = match r.routes.get(service) {
            Some(w) => w.carry_in(bytes, &r.ctx, Some(&r.bells)),
            None => Err(wire::Malformed(format!("no service {service}"))),
        };
        if let Err(e) = checked {
            self.counts.refused += 1;
            tracing::debug!(service, error = %e, "refused a message from another host");
        }
        Ok(())
    }

    /// Rewrites this host's file of the other hosts' live nodes, if the set changed.
    pub fn publish_remote_nodes(&mut self) -> Result<(), Error> {
        if !self.remote_changed {
            return Ok(());
        }
        let nodes: Vec<RemoteNode> = self.remote.iter().cloned().collect();
        write_remote_nodes(&self.domain, &self.endpoints, &nodes)
            .map_err(|e| format!("remote nodes file: {e}"))?;
        self.remote_changed = false;
        Ok(())
    }
}
