//! `gateway`: one host's link to the other hosts of a domain. It carries the domain's
//! services that cross hosts between this host's iceoryx2 and Zenoh, rings the bells here for
//! what arrives, and tells this host's processes which nodes live on the others.
//!
//! ```text
//! gateway --domain lab --host a --listen tcp/10.0.0.1:7447     # on the supervisor's host
//! gateway --domain lab --host b --connect tcp/10.0.0.1:7447    # on a robot's computer
//! ```

mod bridge;
mod carried;
mod lifetime;
mod routes;
mod transport;

use clap::Parser;
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use transport::{Endpoints, Transport, Zenoh};
use wire::{
    check_endpoint, claim, local_nodes, role, termination_requested, Bell, Domain, Error, Who,
};

/// Carries a domain's services between this host and the others (iceoryx2 here, Zenoh
/// between hosts).
#[derive(Parser, Debug)]
#[command(name = "gateway")]
struct Args {
    /// iceoryx2 domain (and the Zenoh key prefix `fm/<domain>`)
    #[arg(long, default_value = "main")]
    domain: String,
    /// This host's name, unique among the domain's hosts (default: the machine's host name)
    #[arg(long)]
    host: Option<String>,
    /// Zenoh endpoint to listen at, `tcp/ADDRESS:PORT` (repeatable)
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint of another host's gateway, `tcp/ADDRESS:PORT` (repeatable)
    #[arg(long)]
    connect: Vec<String>,
    /// Exit when the parent process dies (set by `supervisor run`)
    #[arg(long)]
    die_with_parent: bool,
    /// Exit once no agent of the domain is left on this host (set by `agent --connect`: the
    /// gateway serves every agent here, not only the one that started it)
    #[arg(long)]
    while_agents: bool,
    #[command(flatten)]
    log: wire::LogArgs,
}

/// How often this host's live nodes are announced to the others.
const ANNOUNCE: Duration = Duration::from_millis(100);

fn host_name(args: &Args) -> Result<String, String> {
    let h = match &args.host {
        Some(h) => h.clone(),
        None => std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|s| s.trim().to_string())
            .unwrap_or_default(),
    };
    if wire::plain_word(&h) {
        Ok(h)
    } else {
        Err(format!(
            "--host `{h}`: use 1 to 64 letters, digits, '-', '_' or '.'"
        ))
    }
}

fn checked(args: &Args) -> Result<(Domain, String, Endpoints), String> {
    let domain = Domain::parse(&args.domain).map_err(|e| format!("--domain: {e}"))?;
    let host = host_name(args)?;
    for (flag, eps) in [("--listen", &args.listen), ("--connect", &args.connect)] {
        for e in eps {
            check_endpoint(e).map_err(|why| format!("{flag} {why}"))?;
        }
    }
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err("give --listen or --connect (or both)".into());
    }
    let ep = Endpoints {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
    };
    Ok((domain, host, ep))
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    args.log.init();
    let (domain, host, ep) = match checked(&args) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("gateway: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    if args.die_with_parent {
        wire::die_with_parent();
    }
    let Ok(_claim) = claim(&domain, role::GATEWAY) else {
        eprintln!(
            "gateway: domain {} already has a gateway on this host",
            domain.0
        );
        return std::process::ExitCode::from(2);
    };
    let mut lifetime = args
        .while_agents
        .then(|| lifetime::WhileAgents::new(Instant::now()));
    let mut result = serve(&domain, &host, &ep, lifetime.as_mut());
    for _ in 0..MAX_REJOINS {
        if !matches!(result, Ok(Served::NodeLost)) {
            break;
        }
        result = serve(&domain, &host, &ep, lifetime.as_mut());
    }
    wire::remove_remote_nodes(&domain);
    // the last process of a domain on this host to leave removes its files from /dev/shm
    wire::remove_domain_leftovers(&domain);
    match result {
        Ok(Served::NodeLost) => {
            eprintln!(
                "gateway: its iceoryx2 node was removed {} times over",
                MAX_REJOINS + 1
            );
            std::process::ExitCode::from(1)
        }
        Ok(Served::Ended(c)) => {
            tracing::info!(?c, "gateway exiting");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("gateway: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

/// How `serve` ended.
enum Served {
    /// asked to end, with what it carried
    Ended(routes::Counts),
    /// the plan's service no longer lists this gateway's publisher, or iceoryx2 no longer
    /// lists its node: another process of the domain took the node for dead and removed it
    /// (seen with agents joining by hand while the gateway started). What it published would
    /// reach nobody (this host's agents would wait for the plan for ever): it joins anew.
    NodeLost,
}

/// How often a gateway joins anew before it gives up.
const MAX_REJOINS: usize = 5;

/// The loop: wait at the gateway's bell (every ring of this host, and every arrival), carry
/// in what arrived, carry out what is new here, announce this host's nodes; until asked to
/// end, or (`lifetime`) until this host's agents are gone.
fn serve(
    domain: &Domain,
    host: &str,
    ep: &Endpoints,
    mut lifetime: Option<&mut lifetime::WhileAgents>,
) -> Result<Served, Error> {
    let node = domain.node(role::GATEWAY)?;
    // a gateway killed before this one left its ports in the services' limits
    let _ = node.try_cleanup_dead_nodes();
    let (tx, rx) = mpsc::channel();
    let wake_bells: bridge::WakeBells = Arc::new(Mutex::new(None));
    let wb = wake_bells.clone();
    let wake = Arc::new(move || {
        if let Some(b) = wb.lock().expect("not poisoned").as_ref() {
            b.ring_inbound(Who::Gateway);
        }
    });
    // the plan's service first (agents started after the gateway find it made), then this
    // host's processes are told a gateway is here (a process waiting for the plan waits on
    // while the other hosts are not reached yet), before Zenoh, which takes longer
    let words = wire::endpoint_words(&ep.listen, &ep.connect);
    let mut bridge = bridge::Bridge::new(&node, domain, words.clone(), wake_bells)?;
    wire::write_remote_nodes(domain, &words, &[]).map_err(|e| format!("remote nodes file: {e}"))?;
    let mut z = Zenoh::open(domain, host, ep, tx, wake)?;
    tracing::info!(domain = %domain.0, host, ?ep, "gateway up");
    let mut bell: Option<(Bell, u64)> = None;
    let mut announced = Instant::now() - ANNOUNCE;
    while !termination_requested() {
        match bell.as_mut() {
            Some((b, _)) => {
                b.wait(Duration::from_millis(20));
            }
            None => std::thread::sleep(Duration::from_millis(2)),
        }
        while let Ok(m) = rx.try_recv() {
            bridge.arrive(m)?;
        }
        bridge.carry_out(&mut z)?;
        if let Some((bells, run)) = bridge.bells() {
            if bell.as_ref().is_none_or(|(_, r)| *r != run) {
                bell = Some((bells.bell(Who::Gateway), run));
            }
        }
        if announced.elapsed() >= ANNOUNCE {
            let here = local_nodes(domain);
            if !bridge.plan_published() || !listed(&here) {
                tracing::warn!("this gateway's iceoryx2 node was removed: joining anew");
                // Their slots in the services may be other processes' ports by now: dropping
                // these would remove those, so they are left as they are.
                std::mem::forget(bridge);
                std::mem::forget(node);
                return Ok(Served::NodeLost);
            }
            z.announce(&here)?;
            bridge.publish_remote_nodes()?;
            announced = Instant::now();
            if lifetime.as_mut().is_some_and(|l| l.over(&here, announced)) {
                tracing::info!("no agent of the domain is left on this host");
                break;
            }
        }
    }
    Ok(Served::Ended(bridge.counts))
}

/// Whether this process's gateway node is among the domain's live nodes here with its
/// details (a node iceoryx2 took for dead has lost them, or is gone from the list).
fn listed(here: &[(String, i32)]) -> bool {
    let me = std::process::id() as i32;
    here.iter()
        .any(|(name, pid)| name == role::GATEWAY && *pid == me)
}
