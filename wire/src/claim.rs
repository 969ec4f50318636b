//! Exclusive roles in a domain: one supervisor, one plant (the simulated robots, or the
//! robots' side of a live run), one camera, one controller per robot. A role is claimed by binding a unix socket in Linux's abstract
//! namespace, `fm/<domain>/<role>`: the bind is atomic (of two processes racing for a role,
//! exactly one gets it), it is held for the life of the process that made it, and the kernel
//! releases it when that process dies however it dies (SIGKILL included). It is no file: no
//! symlink can be planted at it and nothing is left behind.
//!
//! (Any local user can bind a name in the abstract namespace of the network namespace, and
//! so keep a domain's role taken: a denial of service, never a way in; see
//! docs/security.md.)

use crate::Domain;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener};

/// A role held by this process until it is dropped (or the process ends).
#[derive(Debug)]
pub struct Claim {
    _socket: UnixListener,
}

/// The role `what` of a domain is held by another process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Taken(pub String);

impl std::fmt::Display for Taken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Taken {}

/// Names of the roles.
pub mod role {
    /// `supervisor run`: publishes the plan, starts the processes, records the run
    pub const SUPERVISOR: &str = "supervisor";
    /// `plant-sim`: the simulated robots, or the robots' side of a live run
    pub const PLANT: &str = "plant";
    /// `vision`: the synthetic camera in the loop, a replay, or the camera of a live run
    pub const CAMERA: &str = "camera";
    /// `robot-link` beside a simulated plant (with a live camera it claims PLANT)
    pub const LINK: &str = "link";
    /// `gateway`: the host's link to the domain's other hosts (one per host)
    pub const GATEWAY: &str = "gateway";

    /// robot k's controller
    pub fn agent(k: usize) -> String {
        format!("agent-{k}")
    }

    /// Whether a node name is a robot's controller's (`agent(k)` for some k).
    pub fn is_agent(name: &str) -> bool {
        name.strip_prefix("agent-")
            .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
    }
}

/// Claims `role` in `domain`; `Err(Taken)` if another live process holds it.
pub fn claim(domain: &Domain, role: &str) -> Result<Claim, Taken> {
    let name = format!("fm/{}/{role}", domain.0);
    let taken = |why: String| Taken(format!("domain `{}`: {role} {why}", domain.0));
    let addr = SocketAddr::from_abstract_name(name.as_bytes())
        .map_err(|e| taken(format!("cannot be claimed: {e}")))?;
    match UnixListener::bind_addr(&addr) {
        Ok(s) => Ok(Claim { _socket: s }),
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
            Err(taken("is held by another running process".into()))
        }
        Err(e) => Err(taken(format!("cannot be claimed: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: a role is exclusive while held, free again once dropped, and independent
    /// between roles and domains.
    #[test]
    fn a_role_is_held_by_one_at_a_time() {
        let d = Domain(format!("claim-{}", std::process::id()));
        let other = Domain(format!("claim2-{}", std::process::id()));
        let a = claim(&d, role::SUPERVISOR).unwrap();
        let e = claim(&d, role::SUPERVISOR).unwrap_err();
        assert!(e.0.contains("supervisor is held"), "{e}");
        let _b = claim(&d, role::PLANT).unwrap();
        let _c = claim(&other, role::SUPERVISOR).unwrap();
        drop(a);
        let _a2 = claim(&d, role::SUPERVISOR).unwrap();
    }

    /// Truth: of many threads racing for one role at the same moment, exactly one wins.
    #[test]
    fn a_race_for_a_role_has_one_winner() {
        let d = Domain(format!("race-{}", std::process::id()));
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(8));
        let got: Vec<_> = (0..8)
            .map(|_| {
                let (d, b) = (d.clone(), barrier.clone());
                std::thread::spawn(move || {
                    b.wait();
                    claim(&d, &role::agent(3)).ok()
                })
            })
            .collect::<Vec<_>>()
            .into_iter()
            .map(|h| h.join().unwrap())
            .collect();
        assert_eq!(got.iter().filter(|c| c.is_some()).count(), 1);
    }
}
