//! The domain: the iceoryx2 prefix that isolates one system's files from another's on the
//! same machine, its nodes, and the clean-up of what dead processes left in it.

use crate::doorbell::doorbell_path;
use crate::Ipc;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// Where iceoryx2 keeps every domain's node and service metadata (its `nodes/` and
/// `services/` folders): on /dev/shm's tmpfs, not iceoryx2's default `/tmp/iceoryx2/`,
/// because iceoryx2 `fsync`s each static file it creates (a node, a service), which on a
/// disk-backed /tmp cost the supervisor's start-up ~55 ms and every process's a share of its
/// own; tmpfs makes it free. The folders are 0750 of the user who made them, as under /tmp.
pub const ICEORYX2_ROOT: &str = "/dev/shm/iceoryx2-fm/";

/// A domain: the iceoryx2 prefix of one system's files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain(pub String);

impl Domain {
    /// A domain name as given (`--domain`): 1 to 32 letters, digits, '-' or '_' (it becomes part
    /// of file names).
    pub fn parse(s: &str) -> Result<Domain, String> {
        let ok = !s.is_empty()
            && s.len() <= 32
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Domain(s.to_string()))
        } else {
            Err(format!(
                "domain `{s}`: use 1 to 32 letters, digits, '-' or '_'"
            ))
        }
    }

    /// File-name prefix of the domain's shared memory and metadata files.
    pub fn prefix(&self) -> String {
        format!("fm_{}_", self.0)
    }

    /// The domain whose [`prefix`](Self::prefix) this is (a node's config carries only that).
    pub fn of_prefix(prefix: &str) -> Option<Domain> {
        let name = prefix.strip_prefix("fm_")?.strip_suffix('_')?;
        Domain::parse(name).ok()
    }

    /// The iceoryx2 configuration of this domain: its prefix, and its folders under
    /// [`ICEORYX2_ROOT`].
    pub fn config(&self) -> Config {
        let mut c = Config::default();
        c.global.prefix = FileName::new(self.prefix().as_bytes())
            .expect("a validated domain is a valid file name");
        let root = iceoryx2::prelude::Path::new(ICEORYX2_ROOT.as_bytes());
        c.global
            .set_root_path(&root.expect("a valid absolute path"));
        c
    }

    /// A node of this domain.
    pub fn node(&self, name: &str) -> Result<Node<Ipc>, String> {
        // iceoryx2 warns each time it cleans up after a dead process (a killed agent, which
        // here is a test of the system, not a fault), in one line of several kB: errors only,
        // unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Error);
        let node_name = NodeName::new(name).map_err(|e| format!("node name {name}: {e:?}"))?;
        let create = || {
            NodeBuilder::new()
                .name(&node_name)
                .config(&self.config())
                .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
                .create::<Ipc>()
        };
        remove_unfinished_node_counter(self);
        match create() {
            // A process killed while it set up the domain's node counter leaves it unusable:
            // with nobody left in the domain it is removed (with the other leftovers) and
            // made anew.
            Err(iceoryx2::node::NodeCreationFailure::UnableToGenerateUniqueNodeId)
                if remove_domain_leftovers(self) =>
            {
                create()
            }
            r => r,
        }
        .map_err(|e| format!("cannot create an iceoryx2 node in domain {}: {e:?}", self.0))
    }
}

/// How long a segment may stay unfinished while its creator is alive (it finishes in
/// microseconds).
const UNFINISHED_GRACE: std::time::Duration = std::time::Duration::from_secs(1);

/// Removes the domain's node counter (iceoryx2's global management segment) if a process
/// killed while creating it left it empty: iceoryx2 waits without end to open a segment of
/// size zero (every later process of the domain would hang in `Node` creation).
fn remove_unfinished_node_counter(domain: &Domain) {
    let prefix = domain.prefix();
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !(name.starts_with(&prefix) && name.ends_with("global_mgmt")) {
            continue;
        }
        let stale = e.metadata().is_ok_and(|m| {
            m.len() == 0
                && m.modified()
                    .is_ok_and(|t| t.elapsed().is_ok_and(|a| a > UNFINISHED_GRACE))
        });
        if stale {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The live nodes of the domain: (node name, pid), this host's iceoryx2 nodes and those its
/// gateway knows alive on other hosts (their pid is theirs there). An agent's node is
/// `agent-K` (one robot, one controller), the supervisor's `supervisor`.
pub fn alive_nodes(domain: &Domain) -> Vec<(String, i32)> {
    let mut nodes = local_nodes(domain);
    nodes.extend(
        crate::remote::remote_nodes(&domain.prefix())
            .into_iter()
            .map(|n| (n.name, n.pid)),
    );
    nodes.sort();
    nodes
}

/// The live iceoryx2 nodes of the domain on this host: (node name, pid).
pub fn local_nodes(domain: &Domain) -> Vec<(String, i32)> {
    let mut nodes = Vec::new();
    let _ = Node::<Ipc>::list(&domain.config(), |s| {
        if let NodeState::Alive(view) = s {
            if let (Some(d), Ok(pid)) = (view.details().as_ref(), view.id().pid::<Ipc>()) {
                nodes.push((d.name().as_str().to_string(), pid.value()));
            }
        }
        CallbackProgression::Continue
    });
    nodes.sort();
    nodes
}

/// Once no process of the domain is alive: removes dead nodes' stale resources and the
/// small node-counter segment iceoryx2 keeps per domain in /dev/shm, so that a stopped system
/// leaves no shared-memory files behind. Returns false (and removes nothing) while a process
/// of the domain is alive.
pub fn remove_domain_leftovers(domain: &Domain) -> bool {
    let cfg = domain.config();
    let mut alive = 0;
    let mut dead = Vec::new();
    let mut undefined = Vec::new();
    let _ = Node::<Ipc>::list(&cfg, |s| {
        match s {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(view) => dead.push(view),
            NodeState::Undefined(id) => undefined.push(id),
            NodeState::Inaccessible(_) => {}
        }
        CallbackProgression::Continue
    });
    // A node whose process was killed while it created (or removed) it has only some of its
    // files (no details: iceoryx2 finds nothing to clean and leaves them, or calls the node
    // undefined). A live process may be creating one right now: only a dead process's are
    // removed.
    for view in dead {
        let id = *view.id();
        if view.try_remove_stale_resources().is_err() {
            undefined.push(id);
        }
    }
    let creating = |id: &iceoryx2::identifiers::UniqueNodeId| {
        // SAFETY: kill(2) with signal 0 only checks that the process exists.
        id.pid::<Ipc>()
            .is_ok_and(|pid| unsafe { libc::kill(pid.value(), 0) } == 0)
    };
    if undefined.iter().any(creating) {
        return false;
    }
    let node_dir = std::path::PathBuf::from(cfg.global.node_dir().to_string());
    for id in &undefined {
        let stem = format!("{}{}.", domain.prefix(), id.value());
        remove_node_files(&node_dir, |name| name.starts_with(&stem));
    }
    if alive > 0 {
        return false;
    }
    // Some of a node's files without the rest are not even listed: with nobody left in the
    // domain, remove those too (not fresh ones, which a process joining now is writing).
    let prefix = domain.prefix();
    remove_node_dirs_of(&node_dir, &prefix);
    remove_node_files(&node_dir, |name| {
        name.strip_prefix(&prefix)
            .is_some_and(node_file_of_this_domain)
            && std::fs::metadata(node_dir.join(name))
                .and_then(|m| m.modified())
                .is_ok_and(|t| {
                    t.elapsed()
                        .is_ok_and(|a| a > std::time::Duration::from_secs(1))
                })
    });
    let _ = std::fs::remove_file(doorbell_path(domain));
    crate::remote::remove_remote_nodes(domain);
    // SAFETY: no process of this domain is alive (checked just above), which is the
    // function's precondition.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&cfg) }.is_ok()
}

/// Whether a supervisor lives in the domain of `node` (on this host or another).
pub(crate) fn supervisor_alive(node: &Node<Ipc>) -> bool {
    let prefix = node.config().global.prefix.to_string();
    let mut alive = crate::remote::remote_nodes(&prefix)
        .iter()
        .any(|n| n.name == "supervisor");
    let _ = Node::<Ipc>::list(node.config(), |s| {
        if let NodeState::Alive(view) = s {
            alive |= view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == "supervisor");
        }
        CallbackProgression::Continue
    });
    alive
}

/// Whether a node file name, after the domain's prefix, is this domain's (`<decimal id>.<kind>`)
/// and not one of a domain whose name extends it (`fm_a_` is also how `fm_a_1_...` starts).
fn node_file_of_this_domain(rest: &str) -> bool {
    rest.split_once('.')
        .is_some_and(|(id, _)| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
}

/// Removes the per-node folders (`<node dir>/<id>/`) that hold only files of this domain
/// (the node's details, `fm_<domain>_node.details`, and its services' tags,
/// `fm_<domain>_<hash>.service_tag`) and are not fresh.
fn remove_node_dirs_of(dir: &std::path::Path, prefix: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let ours = |name: &str| {
        name.strip_prefix(prefix).is_some_and(|rest| {
            rest == "node.details"
                || rest
                    .split_once('.')
                    .is_some_and(|(h, _)| h.len() == 40 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        })
    };
    // (age by the files inside: removing a file, as the clean-up of a dead node just did,
    // freshens its folder's own time)
    let old = |p: &std::path::Path| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .is_ok_and(|t| {
                t.elapsed()
                    .is_ok_and(|a| a > std::time::Duration::from_secs(1))
            })
    };
    for e in entries.flatten() {
        let path = e.path();
        if !path.is_dir() {
            continue;
        }
        let files: Vec<(String, std::path::PathBuf)> = std::fs::read_dir(&path)
            .map(|r| {
                r.flatten()
                    .map(|f| (f.file_name().to_string_lossy().into_owned(), f.path()))
                    .collect()
            })
            .unwrap_or_default();
        if !files.is_empty() && files.iter().all(|(n, p)| ours(n) && old(p)) {
            let _ = std::fs::remove_dir_all(&path);
        }
    }
}

/// Removes the files of a node directory whose names `pick` picks.
fn remove_node_files(dir: &std::path::Path, pick: impl Fn(&str) -> bool) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        if pick(&e.file_name().to_string_lossy()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: `of_prefix` inverts `prefix` for every valid name, `_` and `-` inside
    /// included, and refuses what no domain has as prefix.
    #[test]
    fn a_domain_is_read_back_from_its_prefix() {
        for name in ["lab", "a_1", "x-y_z", "fm_", "0"] {
            let d = Domain::parse(name).unwrap();
            assert_eq!(Domain::of_prefix(&d.prefix()), Some(d), "{name}");
        }
        for p in ["lab_", "fm_lab", "fm__", "iox2_lab_", "fm_a b_"] {
            assert_eq!(Domain::of_prefix(p), None, "{p}");
        }
    }

    /// Truth: what a process killed between creating the node counter's segment and sizing
    /// it leaves (an empty, write-only file, as found after `agents_killed_at_start_up`): the
    /// next node of the domain is created (it used to wait for it without end), and the
    /// segment is made anew.
    #[test]
    fn an_unfinished_node_counter_does_not_hang_the_domain() {
        use std::os::unix::fs::OpenOptionsExt;
        let d = Domain(format!("unfinished{}", std::process::id()));
        let name = format!(
            "{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            d.prefix()
        );
        let path = std::path::Path::new("/dev/shm").join(&name);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o200)
            .open(&path)
            .unwrap();
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(5);
        f.set_modified(old).unwrap();
        drop(f);
        let (tx, rx) = std::sync::mpsc::channel();
        let d2 = d.clone();
        std::thread::spawn(move || {
            let _ = tx.send(d2.node("t").map(|_| ()));
        });
        let got = rx.recv_timeout(std::time::Duration::from_secs(20));
        assert!(matches!(got, Ok(Ok(()))), "node creation: {got:?}");
        assert!(std::fs::metadata(&path).map_or(true, |m| m.len() > 0));
        remove_domain_leftovers(&d);
    }

    /// Truth: the names iceoryx2 gives node files (`<prefix><decimal id>.<kind>`); a domain
    /// `a` must not take the files of a domain `a_1`.
    #[test]
    fn node_files_are_told_apart_by_domain() {
        assert!(node_file_of_this_domain(
            "792282016604996326687959418643.node_monitor"
        ));
        assert!(!node_file_of_this_domain(
            "1_792282016604996326687959418643.node_monitor"
        ));
        assert!(!node_file_of_this_domain("doorbells"));
        assert!(!node_file_of_this_domain(".x"));
    }

    #[test]
    fn domains_are_file_name_safe() {
        assert!(Domain::parse("test-1_a").is_ok());
        assert!(Domain::parse("a/b").is_err());
        assert!(Domain::parse("").is_err());
        assert_eq!(Domain::parse("x").unwrap().prefix(), "fm_x_");
    }
}
