//! `--while-agents`: the lifetime of a gateway an agent started (`agent --connect`). It serves
//! every agent of the domain on this host, not only the one that started it, so it ends when
//! the last of them has gone, not with its starter.

use std::time::{Duration, Instant};

/// How long it waits for a first agent of this host.
pub const FIRST_AGENT: Duration = Duration::from_secs(10);
/// How long no agent of this host may be alive before it ends (an agent joining a moment
/// after the last one left finds it still here and is served).
pub const NO_AGENT: Duration = Duration::from_secs(1);

/// Whether a gateway serving this host's agents is done.
pub struct WhileAgents {
    started: Instant,
    /// since when no agent of this host has been alive (after a first one was seen)
    none_since: Option<Instant>,
    seen: bool,
}

impl WhileAgents {
    pub fn new(now: Instant) -> WhileAgents {
        WhileAgents {
            started: now,
            none_since: None,
            seen: false,
        }
    }

    /// Given this host's live nodes (name, pid) at `now`: true once the agents are gone (one
    /// was seen and none has been alive for `NO_AGENT`), or none came within `FIRST_AGENT`.
    pub fn over(&mut self, here: &[(String, i32)], now: Instant) -> bool {
        let any = here.iter().any(|(name, _)| wire::role::is_agent(name));
        self.seen |= any;
        if !self.seen {
            return now.duration_since(self.started) > FIRST_AGENT;
        }
        match (any, self.none_since) {
            (true, _) => {
                self.none_since = None;
                false
            }
            (false, None) => {
                self.none_since = Some(now);
                false
            }
            (false, Some(t)) => now.duration_since(t) >= NO_AGENT,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nodes(names: &[&str]) -> Vec<(String, i32)> {
        names.iter().map(|n| (n.to_string(), 1)).collect()
    }

    /// Truth: the rule as written above, on a clock stepped by hand: the starter gone and
    /// another agent alive is no end; no agent at all for NO_AGENT after one was seen is;
    /// an agent back within NO_AGENT restarts the wait; a gateway no agent ever joined
    /// ends after FIRST_AGENT; other nodes (the gateway's own, a plant) are no agents.
    #[test]
    fn it_ends_when_the_last_agent_here_has_gone() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut w = WhileAgents::new(t0);
        assert!(!w.over(&nodes(&["gateway"]), at(9.9)));
        assert!(!w.over(&nodes(&["gateway", "agent-3", "agent-4"]), at(10.0)));
        assert!(
            !w.over(&nodes(&["gateway", "agent-4"]), at(11.0)),
            "agent 4 is here"
        );
        assert!(!w.over(&nodes(&["gateway"]), at(12.0)));
        assert!(
            !w.over(&nodes(&["gateway", "agent-3"]), at(12.9)),
            "back in time"
        );
        assert!(!w.over(&nodes(&["gateway"]), at(13.0)));
        assert!(!w.over(&nodes(&["gateway", "plant"]), at(13.9)));
        assert!(w.over(&nodes(&["gateway"]), at(14.0)));
        let mut never = WhileAgents::new(t0);
        assert!(!never.over(&nodes(&["gateway"]), at(10.0)));
        assert!(never.over(&nodes(&["gateway"]), at(10.1)));
    }
}
