//! The agents on other hosts (`--hosts`): not children of this supervisor, so their loss is
//! seen in the domain's live nodes (what this host's gateway heard of the other hosts), not
//! in an exit status.

use super::recorder::Events;
use std::time::{Duration, Instant};
use wire::{Domain, HostsFile};

/// How often the live nodes are looked at (the gateway rewrites them at most every 100 ms).
const LOOK: Duration = Duration::from_millis(100);

pub struct RemoteAgents {
    /// (robot index, its host)
    robots: Vec<(usize, String)>,
    /// whether each was alive at the last look
    alive: Vec<bool>,
    looked: Instant,
}

impl RemoteAgents {
    pub fn new(hosts: Option<&HostsFile>, n: usize) -> RemoteAgents {
        let robots: Vec<(usize, String)> = (1..=n)
            .filter_map(|k| {
                let h = hosts?.remote_host_of(k)?;
                Some((k - 1, h.to_string()))
            })
            .collect();
        RemoteAgents {
            alive: vec![false; robots.len()],
            robots,
            looked: Instant::now(),
        }
    }

    /// An agent of another host that was alive at the last look and is not now is lost
    /// (the event takes the time of its robot's first unanswered sample).
    pub fn tend(&mut self, domain: &Domain, events: &mut Events) {
        if self.robots.is_empty() || self.looked.elapsed() < LOOK {
            return;
        }
        self.looked = Instant::now();
        let nodes = wire::remote_nodes(&domain.prefix());
        for ((i, host), was) in self.robots.iter().zip(self.alive.iter_mut()) {
            let name = wire::role::agent(i + 1);
            // by name: a gateway started by `agent --connect` names its host after the machine
            let now = nodes.iter().any(|n| n.name == name);
            if *was && !now {
                events.agent_unreachable(*i, host);
            }
            *was = now;
        }
    }
}
