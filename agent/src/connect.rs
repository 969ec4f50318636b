//! `agent --connect tcp/ADDR:PORT`: an agent that joins a system from another machine by
//! hand. Unless a gateway of the domain already runs on this host, it starts one (connected
//! to the supervisor's host's gateway) and waits until it is up. That gateway serves every
//! agent of the domain on this host and ends once none is left (`gateway --while-agents`),
//! not with the agent that started it: killing that agent leaves the others connected.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use wire::{gateway_alive, gateway_endpoints, joins, Domain, Error, Refused};

/// How long the gateway has to come up (it makes the plan's service and says it is here).
const GATEWAY_UP: Duration = Duration::from_secs(5);

/// This host's gateway to `endpoint`: the one already running (None), or one started now.
/// A running gateway that joins another system (it connects elsewhere, or is not the host
/// listening at `endpoint`) is [`Refused`] (exit status 2): its robots are another system's.
pub fn join(domain: &Domain, endpoint: &str) -> Result<Option<Child>, Error> {
    if gateway_endpoints(&domain.prefix()).is_none() {
        let started = start(domain, endpoint)?;
        if started.is_some() {
            return Ok(started);
        }
    }
    // a gateway another process started (before this agent, or at the same moment)
    match gateway_endpoints(&domain.prefix()) {
        Some(words) if joins(&words, endpoint) => Ok(None),
        Some(words) => Err(Refused(format!(
            "--connect {endpoint}: this host's gateway of domain {} joins another system \
             ({}); stop it, or give its endpoint",
            domain.0,
            words.join(" ")
        ))
        .into()),
        None => Err(format!(
            "--connect: this host's gateway of domain {} went away",
            domain.0
        )
        .into()),
    }
}

/// Starts this host's gateway to `endpoint` and waits until it is up.
fn start(domain: &Domain, endpoint: &str) -> Result<Option<Child>, String> {
    let exe = wire::find_binary("gateway")
        .ok_or("--connect: cannot find `gateway` beside this agent or on the PATH")?;
    let mut child = Some(
        Command::new(&exe)
            .args([
                "--domain",
                &domain.0,
                "--connect",
                endpoint,
                "--while-agents",
            ])
            .stdin(Stdio::null())
            .spawn()
            .map_err(|e| format!("--connect: cannot start {}: {e}", exe.display()))?,
    );
    let t0 = Instant::now();
    while !gateway_alive(&domain.prefix()) {
        // one that exits lost the host's gateway claim to another agent's, started at the
        // same moment: that one will do
        if let Some(Ok(Some(_))) = child.as_mut().map(|c| c.try_wait()) {
            child = None;
        }
        if t0.elapsed() > GATEWAY_UP {
            if let Some(c) = child.as_mut() {
                let _ = c.kill();
            }
            return Err(format!(
                "--connect: no gateway was up within {GATEWAY_UP:?}"
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    tracing::info!(started = child.is_some(), endpoint, "gateway up");
    Ok(child)
}
