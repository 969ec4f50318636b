//! The nodes of a domain that live on other hosts, as this host's gateway last heard of them
//! (Zenoh liveliness): one small file, `/dev/shm/fm_<domain>_remote_nodes`, that the gateway
//! rewrites (atomically, by rename) whenever the set changes. A process that asks which nodes
//! of its domain are alive ([`crate::alive_nodes`]) sees them beside its host's own iceoryx2
//! nodes, so that "is the supervisor still there", "has the plant gone" and "does robot k
//! already have an agent" hold across hosts.
//!
//! Its nodes are believed only while the gateway that wrote it (its first line) lives: a
//! gateway killed mid-run leaves a file that names nobody, but says a gateway joined the host
//! ([`gateway_joined`]: the other hosts are out of reach until it is restarted, not gone). A
//! file that is not a regular file of this user, or a symlink, is ignored.

use crate::Domain;
use std::io::Write;
use std::path::PathBuf;

/// Largest file read (64 agents' nodes and a few more fit many times over).
const MAX_BYTES: u64 = 64 * 1024;

/// A node on another host: its iceoryx2 node name, its pid there, the host's name.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct RemoteNode {
    /// its iceoryx2 node name
    pub name: String,
    /// its process id on its host
    pub pid: i32,
    /// the host's name (as hosts.toml names it)
    pub host: String,
}

/// The file of a domain's remote nodes, by the domain's file prefix (`fm_<domain>_`).
pub fn remote_nodes_path(prefix: &str) -> PathBuf {
    PathBuf::from("/dev/shm").join(format!("{prefix}remote_nodes"))
}

/// One word of the file: a node name, a host name (what Zenoh keys and iceoryx2 names allow,
/// no blanks or line breaks).
pub fn plain_word(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// How a gateway reaches the other hosts, as its file's first line names it after its pid:
/// `listen=ENDPOINT` or `connect=ENDPOINT` words (an endpoint has no blanks).
pub fn endpoint_words(listen: &[String], connect: &[String]) -> Vec<String> {
    let l = listen.iter().map(|e| format!("listen={e}"));
    l.chain(connect.iter().map(|e| format!("connect={e}")))
        .collect()
}

/// Whether a gateway of endpoint words `words` joins the system at `endpoint`: it connects
/// there, or it is the host that listens there.
pub fn joins(words: &[String], endpoint: &str) -> bool {
    words.iter().any(|w| {
        w.strip_prefix("connect=")
            .or_else(|| w.strip_prefix("listen="))
            == Some(endpoint)
    })
}

fn text(gateway_pid: u32, endpoints: &[String], nodes: &[RemoteNode]) -> String {
    let mut t = format!("gateway {gateway_pid}");
    for e in endpoints {
        t.push(' ');
        t.push_str(e);
    }
    t.push('\n');
    for n in nodes {
        t.push_str(&format!("{} {} {}\n", n.name, n.pid, n.host));
    }
    t
}

/// The file's gateway: its pid and endpoint words.
struct Gateway {
    pid: i32,
    endpoints: Vec<String>,
}

fn parse(t: &str) -> Option<(Gateway, Vec<RemoteNode>)> {
    let mut lines = t.lines();
    let mut first = lines.next()?.strip_prefix("gateway ")?.split(' ');
    let pid = first.next()?.parse().ok()?;
    let endpoints = first.map(String::from).collect();
    let nodes = lines
        .filter_map(|l| {
            let mut w = l.split(' ');
            let (name, pid, host) = (w.next()?, w.next()?.parse().ok()?, w.next()?);
            (plain_word(name) && plain_word(host) && w.next().is_none()).then(|| RemoteNode {
                name: name.into(),
                pid,
                host: host.into(),
            })
        })
        .collect();
    Some((Gateway { pid, endpoints }, nodes))
}

/// Writes the domain's remote nodes (the gateway's only): under a temporary name of this
/// process, created anew (never through a planted file), then renamed over the old.
pub fn write_remote_nodes(
    domain: &Domain,
    endpoints: &[String],
    nodes: &[RemoteNode],
) -> std::io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let path = remote_nodes_path(&domain.prefix());
    let tmp = path.with_extension(format!("{}.tmp", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&tmp)?;
    f.write_all(text(std::process::id(), endpoints, nodes).as_bytes())?;
    drop(f);
    std::fs::rename(&tmp, &path)
}

/// Removes the file (the gateway, leaving).
pub fn remove_remote_nodes(domain: &Domain) {
    let _ = std::fs::remove_file(remote_nodes_path(&domain.prefix()));
}

/// The remote nodes of the domain of file prefix `prefix`: none without a file, or when its
/// gateway is gone.
pub fn remote_nodes(prefix: &str) -> Vec<RemoteNode> {
    read(prefix).unwrap_or_default()
}

/// Whether a gateway of the domain of file prefix `prefix` lives on this host now.
pub fn gateway_alive(prefix: &str) -> bool {
    read(prefix).is_some()
}

/// Whether a gateway of the domain of file prefix `prefix` joined this host: its file is
/// there (written, empty at first, as it starts; removed when it leaves), whether or not it
/// lives now: a killed gateway is one that may be restarted, and until it is the other
/// hosts are out of reach, not gone.
pub fn gateway_joined(prefix: &str) -> bool {
    read_file(prefix).is_some_and(|t| parse(&t).is_some())
}

/// The file's text, if it is a regular file of this user of at most `MAX_BYTES`.
fn read_file(prefix: &str) -> Option<String> {
    use std::io::Read;
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(remote_nodes_path(prefix))
        .ok()?;
    // SAFETY: geteuid cannot fail.
    let me = unsafe { libc::geteuid() };
    let ok = f
        .metadata()
        .is_ok_and(|m| m.is_file() && m.uid() == me && m.len() <= MAX_BYTES);
    let mut t = String::new();
    (ok && f.take(MAX_BYTES).read_to_string(&mut t).is_ok()).then_some(t)
}

/// The file's gateway and nodes, if it is a good file of a live gateway.
fn read_live(prefix: &str) -> Option<(Gateway, Vec<RemoteNode>)> {
    let (g, nodes) = parse(&read_file(prefix)?)?;
    // SAFETY: kill(2) with signal 0 only checks that the process exists.
    (g.pid > 0 && unsafe { libc::kill(g.pid, 0) } == 0).then_some((g, nodes))
}

/// The file's nodes, if it is a good file of a live gateway.
fn read(prefix: &str) -> Option<Vec<RemoteNode>> {
    read_live(prefix).map(|(_, nodes)| nodes)
}

/// The endpoint words of the live gateway of the domain of file prefix `prefix`, if any.
pub fn gateway_endpoints(prefix: &str) -> Option<Vec<String>> {
    read_live(prefix).map(|(g, _)| g.endpoints)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(name: &str, pid: i32, host: &str) -> RemoteNode {
        RemoteNode {
            name: name.into(),
            pid,
            host: host.into(),
        }
    }

    /// Truth: what is written is read back, while its writer (this process) lives.
    #[test]
    fn written_nodes_are_read_back() {
        let d = Domain::parse(&format!("remote_t{}", std::process::id())).unwrap();
        let nodes = vec![node("agent-3", 41, "b"), node("supervisor", 7, "a")];
        assert!(!gateway_joined(&d.prefix()));
        write_remote_nodes(&d, &[], &[]).unwrap();
        assert!(gateway_joined(&d.prefix()));
        write_remote_nodes(&d, &[], &nodes).unwrap();
        assert_eq!(remote_nodes(&d.prefix()), nodes);
        remove_remote_nodes(&d);
        assert!(remote_nodes(&d.prefix()).is_empty());
        assert!(!gateway_joined(&d.prefix()));
    }

    /// Truth: a file whose gateway pid is not a live process names no nodes (but says a
    /// gateway joined, which may be restarted); a symlink to a good file says nothing; odd
    /// words are dropped.
    #[test]
    fn a_dead_gateway_or_a_planted_link_says_nothing() {
        let d = Domain::parse(&format!("remote_u{}", std::process::id())).unwrap();
        let path = remote_nodes_path(&d.prefix());
        // pid 2^22 + 1 is above Linux's largest pid
        std::fs::write(&path, "gateway 4194305\nagent-1 5 b\n").unwrap();
        assert!(remote_nodes(&d.prefix()).is_empty());
        assert!(gateway_joined(&d.prefix()));
        let me = std::process::id();
        std::fs::write(
            &path,
            format!("gateway {me}\nagent-1 5 b\nbad name 5 b\nx 1 \n"),
        )
        .unwrap();
        assert_eq!(remote_nodes(&d.prefix()), vec![node("agent-1", 5, "b")]);
        let good = path.with_extension("good");
        std::fs::rename(&path, &good).unwrap();
        std::os::unix::fs::symlink(&good, &path).unwrap();
        assert!(remote_nodes(&d.prefix()).is_empty());
        assert!(!gateway_joined(&d.prefix()));
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_file(&good);
    }

    /// Truth: the words as written, read back while their writer (this process) lives;
    /// the rule by hand: a gateway joins the system where it connects or that it is.
    #[test]
    fn a_gateway_says_which_system_it_joins() {
        let d = Domain::parse(&format!("remote_e{}", std::process::id())).unwrap();
        let words = endpoint_words(&[], &["tcp/10.0.0.1:7447".to_string()]);
        assert_eq!(words, ["connect=tcp/10.0.0.1:7447"]);
        write_remote_nodes(&d, &words, &[node("agent-3", 41, "b")]).unwrap();
        assert_eq!(gateway_endpoints(&d.prefix()), Some(words.clone()));
        assert_eq!(remote_nodes(&d.prefix()), [node("agent-3", 41, "b")]);
        remove_remote_nodes(&d);
        assert_eq!(gateway_endpoints(&d.prefix()), None);
        assert!(joins(&words, "tcp/10.0.0.1:7447"));
        assert!(!joins(&words, "tcp/10.0.0.2:7447"));
        assert!(!joins(&words, "tcp/10.0.0.1:744"));
        let host_a = endpoint_words(&["tcp/10.0.0.1:7447".to_string()], &[]);
        assert!(joins(&host_a, "tcp/10.0.0.1:7447"));
        assert!(!joins(&[], "tcp/10.0.0.1:7447"));
    }
}
