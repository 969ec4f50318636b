//! The seam between the bridge and the network: [`Transport`] sends a message of a service to
//! the other hosts and says which nodes live here; what arrives from them comes back as
//! [`Inbound`] on a channel, with a wake-up call for the bridge's loop. [`Zenoh`] is the
//! implementation (peer to peer, explicit endpoints, no scouting: the traffic stays on the
//! addresses given).

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::sync::Arc;
use wire::{plain_word, Error, RemoteNode};
use zenoh::sample::{Locality, SampleKind};
use zenoh::Wait;

/// What arrives from the other hosts.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// a message of `service` (the name under `fm/`, as `pose/3`)
    Message {
        service: String,
        bytes: Vec<u8>,
    },
    NodeUp(RemoteNode),
    NodeDown(RemoteNode),
}

/// How the bridge reaches the other hosts.
pub trait Transport {
    /// Sends one message of `service` (the name under `fm/`) to every other host.
    fn send(&mut self, service: &str, bytes: &[u8]) -> Result<(), Error>;
    /// The live nodes of this host (the whole set): the other hosts hear what changed.
    fn announce(&mut self, nodes: &[(String, i32)]) -> Result<(), Error>;
}

/// Where the gateway listens and whom it connects to (Zenoh endpoints, `tcp/ADDR:PORT`).
#[derive(Debug, Clone, Default)]
pub struct Endpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

/// The session's configuration: a peer with the given endpoints, no multicast or gossip
/// scouting, a link lease of 1 s (a host cut off is gone for the others within about a
/// second, not Zenoh's default 10 s), reconnection tried every 100-500 ms.
fn config(ep: &Endpoints) -> Result<zenoh::Config, Error> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| Error::from(format!("zenoh config {k}: {e}")))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "listen/endpoints", &json_list(&ep.listen))?;
    set(&mut c, "connect/endpoints", &json_list(&ep.connect))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(&mut c, "transport/link/tx/lease", "1000")?;
    set(&mut c, "transport/link/tx/keep_alive", "4")?;
    set(
        &mut c,
        "connect/retry",
        "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}",
    )?;
    Ok(c)
}

fn json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("\"{s}\"")).collect();
    format!("[{}]", items.join(","))
}

/// The Zenoh transport of one host's gateway.
pub struct Zenoh {
    session: zenoh::Session,
    /// `fm/<domain>`
    root: String,
    host: String,
    publishers: BTreeMap<String, zenoh::pubsub::Publisher<'static>>,
    tokens: BTreeMap<(String, i32), zenoh::liveliness::LivelinessToken>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _nodes: zenoh::pubsub::Subscriber<()>,
}

impl Zenoh {
    /// Opens the session and subscribes to the domain's messages and nodes; each arrival is
    /// sent on `tx`, then `wake` is called.
    pub fn open(
        domain: &wire::Domain,
        host: &str,
        ep: &Endpoints,
        tx: mpsc::Sender<Inbound>,
        wake: Arc<dyn Fn() + Send + Sync>,
    ) -> Result<Zenoh, Error> {
        let session = zenoh::open(config(ep)?)
            .wait()
            .map_err(|e| format!("zenoh: {e}"))?;
        let root = format!("fm/{}", domain.0);
        let (tx2, wake2, root2) = (tx.clone(), wake.clone(), root.clone());
        let subscriber = session
            .declare_subscriber(format!("{root}/msg/**"))
            .allowed_origin(Locality::Remote)
            .callback(move |s| {
                let key = s.key_expr().as_str();
                if let Some(service) = key.strip_prefix(&format!("{root2}/msg/")) {
                    let bytes = s.payload().to_bytes().into_owned();
                    let _ = tx2.send(Inbound::Message {
                        service: service.to_string(),
                        bytes,
                    });
                    wake2();
                }
            })
            .wait()
            .map_err(|e| format!("zenoh subscriber: {e}"))?;
        let me = host.to_string();
        let root3 = root.clone();
        let nodes = session
            .liveliness()
            .declare_subscriber(format!("{root}/node/**"))
            .history(true)
            .callback(move |s| {
                let Some(n) = node_of_key(&root3, s.key_expr().as_str()) else {
                    return;
                };
                if n.host == me {
                    return;
                }
                let _ = tx.send(match s.kind() {
                    SampleKind::Put => Inbound::NodeUp(n),
                    SampleKind::Delete => Inbound::NodeDown(n),
                });
                wake();
            })
            .wait()
            .map_err(|e| format!("zenoh liveliness: {e}"))?;
        Ok(Zenoh {
            session,
            root,
            host: host.to_string(),
            publishers: BTreeMap::new(),
            tokens: BTreeMap::new(),
            _subscriber: subscriber,
            _nodes: nodes,
        })
    }
}

/// `fm/<domain>/node/<host>/<name>/<pid>` -> the node, if every word is plain.
fn node_of_key(root: &str, key: &str) -> Option<RemoteNode> {
    let rest = key.strip_prefix(root)?.strip_prefix("/node/")?;
    let mut w = rest.split('/');
    let (host, name, pid) = (w.next()?, w.next()?, w.next()?.parse().ok()?);
    (w.next().is_none() && plain_word(host) && plain_word(name)).then(|| RemoteNode {
        name: name.to_string(),
        pid,
        host: host.to_string(),
    })
}

impl Transport for Zenoh {
    fn send(&mut self, service: &str, bytes: &[u8]) -> Result<(), Error> {
        if !self.publishers.contains_key(service) {
            // express: sent at once, not batched with what follows (a sample's messages are
            // few and each one is waited for); blocking, never dropped under congestion (a
            // lockstep sample waits for every message, and a dropped command is a robot
            // stopped for nothing)
            let p = self
                .session
                .declare_publisher(format!("{}/msg/{service}", self.root))
                .express(true)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .allowed_destination(Locality::Remote)
                .wait()
                .map_err(|e| format!("zenoh publisher {service}: {e}"))?;
            self.publishers.insert(service.to_string(), p);
        }
        self.publishers[service]
            .put(bytes.to_vec())
            .wait()
            .map_err(|e| format!("zenoh put {service}: {e}").into())
    }

    fn announce(&mut self, nodes: &[(String, i32)]) -> Result<(), Error> {
        self.tokens.retain(|k, _| nodes.contains(k));
        for (name, pid) in nodes {
            let k = (name.clone(), *pid);
            if self.tokens.contains_key(&k) || !plain_word(name) {
                continue;
            }
            let key = format!("{}/node/{}/{name}/{pid}", self.root, self.host);
            let t = self
                .session
                .liveliness()
                .declare_token(key)
                .wait()
                .map_err(|e| format!("zenoh token: {e}"))?;
            self.tokens.insert(k, t);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the key layout written in `announce`, read back; foreign shapes refused.
    #[test]
    fn node_keys_are_read_back_and_odd_ones_refused() {
        let n = node_of_key("fm/d", "fm/d/node/b/agent-3/41").unwrap();
        assert_eq!(
            (n.name.as_str(), n.pid, n.host.as_str()),
            ("agent-3", 41, "b")
        );
        assert!(node_of_key("fm/d", "fm/d/node/b/agent-3/x").is_none());
        assert!(node_of_key("fm/d", "fm/d/node/b/agent-3/4/5").is_none());
        assert!(node_of_key("fm/d", "fm/e/node/b/agent-3/4").is_none());
    }
}
