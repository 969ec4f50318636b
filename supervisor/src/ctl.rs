//! `supervisor ctl`: talks to a running system directly over its services, so it works
//! whether or not the supervisor that started the system is still alive.

use crate::load::InputError;
use crate::Error;
use clap::Subcommand;
use formation::topology::Topology;
use iceoryx2::node::Node;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use wire::{
    control_op, now_ns, remove_domain_leftovers, status_kind, topology_control, zero_control,
    Domain, Doorbells, Existing, Ipc, OrWire, StatusV3, Who, WIRE_VERSION,
};

#[derive(Subcommand, Debug, Clone)]
pub enum CtlCommand {
    /// Each agent's latest status (sample, error norm, neighbours, message counts)
    Status {
        /// Print the statuses as JSON (one document)
        #[arg(long)]
        json: bool,
        /// Refresh the table every second until Ctrl-C or the system ends
        #[arg(long, conflicts_with = "json")]
        watch: bool,
    },
    /// Switch the topology (two samples on): a named kind (`supervisor ctl topology --help`
    /// lists them), or a TOML file with `kind = "custom"` and `adjacency = [[...], ...]`
    Topology { topology: String },
    /// Stop every process of the system
    Stop,
}

/// Listens to the status service for up to `wait`; returns the latest status per (kind, robot).
fn statuses(
    node: &iceoryx2::node::Node<Ipc>,
    wait: Duration,
) -> Result<BTreeMap<(u32, u32), StatusV3>, Error> {
    let ex = Existing { node };
    let mut seen: BTreeMap<(u32, u32), StatusV3> = BTreeMap::new();
    let Some(status) = ex.status()? else {
        return Ok(seen); // no system in the domain
    };
    let sub = status.subscriber_builder().create().or_wire("status")?;
    let t0 = Instant::now();
    while t0.elapsed() < wait {
        while let Ok(Some(s)) = sub.receive() {
            let st = *s;
            if st.version == WIRE_VERSION {
                seen.insert((st.kind, st.robot), st);
            }
        }
        let n = seen.values().map(|s| s.agents).max().unwrap_or(0);
        let agents = seen
            .keys()
            .filter(|(k, _)| *k == status_kind::AGENT)
            .count() as u32;
        if n > 0
            && agents >= n
            && seen.contains_key(&(status_kind::PLANT, 0))
            && t0.elapsed() > Duration::from_millis(300)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(seen)
}

fn parse_topology(s: &str) -> Result<Topology, InputError> {
    if let Some(t) = Topology::from_kind(s) {
        return Ok(t);
    }
    let text = std::fs::read_to_string(s).map_err(|e| {
        InputError(format!(
            "{s}: not a topology kind ({}) nor a readable file: {e}",
            Topology::kinds()
        ))
    })?;
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct F {
        kind: String,
        adjacency: Option<Vec<Vec<f64>>>,
    }
    let f: F = toml::from_str(&text).map_err(|e| InputError(format!("{s}: {}", e.message())))?;
    Topology::from_parts(&f.kind, f.adjacency.as_deref(), None)
        .map_err(|e| InputError(format!("{s}: key `{}`: {}", e.at, e.why)))
}

/// The statuses as JSON: the plant's and each agent's, with their units in the names.
fn status_json(seen: &BTreeMap<(u32, u32), StatusV3>) -> serde_json::Value {
    let agents: Vec<_> = seen
        .iter()
        .filter(|((kind, _), _)| *kind == status_kind::AGENT)
        .map(|((_, robot), s)| {
            serde_json::json!({
                "robot": robot,
                "pid": s.pid,
                "sample": s.seq,
                "error_norm_m": s.error_norm,
                "neighbours": s.neighbours,
                "poses": s.poses,
                "commands": s.commands,
                "samples_missing_neighbours": s.samples_missing_neighbours,
                "malformed_dropped": s.malformed,
                "exited": s.exiting == 1,
            })
        })
        .collect();
    let plant = seen.get(&(status_kind::PLANT, 0)).map(
        |p| serde_json::json!({"pid": p.pid, "sample": p.seq, "malformed_dropped": p.malformed}),
    );
    serde_json::json!({"agents": agents, "plant": plant})
}

pub fn run(domain: &str, cmd: &CtlCommand) -> Result<(), Error> {
    let domain = Domain::parse(domain).map_err(|e| InputError(format!("--domain: {e}")))?;
    let result = talk(&domain, cmd);
    // If this was the last process of the domain (after `stop`), leave no files behind.
    remove_domain_leftovers(&domain);
    result
}

fn missing(domain: &Domain) -> InputError {
    InputError(format!("no running system in domain `{}`", domain.0))
}

fn talk(domain: &Domain, cmd: &CtlCommand) -> Result<(), Error> {
    let node = domain.node(&format!("ctl-{}", std::process::id()))?;
    match cmd {
        CtlCommand::Status { json, watch: false } => status(domain, &node, *json),
        CtlCommand::Status { watch: true, .. } => watch(domain, &node),
        CtlCommand::Topology { topology } => switch(domain, &node, topology),
        CtlCommand::Stop => stop(domain, &node),
    }
}

/// `ctl status`: each agent's latest status, and the plant's.
fn status(domain: &Domain, node: &Node<Ipc>, json: bool) -> Result<(), Error> {
    let seen = statuses(node, Duration::from_millis(1500))?;
    if seen.is_empty() {
        return Err(Box::new(missing(domain)));
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&status_json(&seen))?);
        return Ok(());
    }
    print_table(&seen);
    Ok(())
}

/// `ctl status --watch`: the table, refreshed every second (the screen cleared), until
/// Ctrl-C or the system ends.
fn watch(domain: &Domain, node: &Node<Ipc>) -> Result<(), Error> {
    let mut shown = false;
    while !wire::termination_requested() {
        let seen = statuses(node, Duration::from_millis(1000))?;
        if seen.is_empty() {
            if !shown {
                return Err(Box::new(missing(domain)));
            }
            println!("the system in domain {} has ended", domain.0);
            return Ok(());
        }
        print!("\x1b[2J\x1b[H");
        println!("domain {} (Ctrl-C quits)", domain.0);
        print_table(&seen);
        shown = true;
    }
    Ok(())
}

fn print_table(seen: &BTreeMap<(u32, u32), StatusV3>) {
    println!("robot  pid      sample   |e| (mm)  nbrs  poses   commands  missing  malformed");
    for ((kind, robot), s) in seen {
        if *kind == status_kind::AGENT {
            println!(
                "{:<6} {:<8} {:<8} {:<9.3} {:<5} {:<7} {:<9} {:<8} {}{}",
                robot,
                s.pid,
                s.seq,
                s.error_norm * 1e3,
                s.neighbours,
                s.poses,
                s.commands,
                s.samples_missing_neighbours,
                s.malformed,
                if s.exiting == 1 { "  (exited)" } else { "" }
            );
        }
    }
    if let Some(p) = seen.get(&(status_kind::PLANT, 0)) {
        println!(
            "plant  {:<8} {:<8} malformed dropped: {}",
            p.pid, p.seq, p.malformed
        );
    }
}

/// `ctl topology`: asks the pose source for a switch and waits for its confirmation.
fn switch(domain: &Domain, node: &Node<Ipc>, topology: &str) -> Result<(), Error> {
    let t = parse_topology(topology)?;
    let seen = statuses(node, Duration::from_millis(1500))?;
    let n = seen.values().map(|s| s.agents).max().unwrap_or(0) as usize;
    if n == 0 {
        return Err(Box::new(missing(domain)));
    }
    if let Topology::Custom(rows) = &t {
        if rows.len() != n {
            return Err(Box::new(InputError(format!(
                "{topology}: {} rows for a system of {n} robots",
                rows.len()
            ))));
        }
    }
    let ex = Existing { node };
    let control = ex.control()?.ok_or_else(|| missing(domain))?;
    let sub = control.subscriber_builder().create().or_wire("control")?;
    let publ = control.publisher_builder().create().or_wire("control")?;
    let mut c = topology_control(&t, n);
    c.op = control_op::TOPOLOGY_REQUEST;
    c.request = (std::process::id() as u64) << 32 | (now_ns() & 0xffff_ffff);
    publ.send_copy(c).or_wire("control send")?;
    Doorbells::open(domain)?.0.ring(Who::Plant);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        while let Ok(Some(s)) = sub.receive() {
            if s.op == control_op::TOPOLOGY && s.request == c.request {
                println!("topology {} in force from sample {}", t.name(), s.from_seq);
                return Ok(());
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Err("the pose source did not confirm the switch within 3 s".into())
}

/// `ctl stop`: every process of the domain exits.
fn stop(domain: &Domain, node: &Node<Ipc>) -> Result<(), Error> {
    let seen = statuses(node, Duration::from_millis(600))?;
    let n = seen.values().map(|s| s.agents).max().unwrap_or(0) as usize;
    let ex = Existing { node };
    let control = ex.control()?.ok_or_else(|| missing(domain))?;
    let publ = control.publisher_builder().create().or_wire("control")?;
    let mut c = zero_control();
    c.op = control_op::STOP;
    c.run = seen.values().map(|s| s.run).max().unwrap_or(0);
    publ.send_copy(c).or_wire("control send")?;
    Doorbells::open(domain)?.0.ring_everyone(n);
    // Keep the message available a moment for processes that poll.
    std::thread::sleep(Duration::from_millis(300));
    println!("stop sent to domain {}", domain.0);
    Ok(())
}
