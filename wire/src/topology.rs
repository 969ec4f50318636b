//! The topology codec: a `formation` topology as a [`ControlV1`] and back.

use crate::msg::{zero_control, ControlV1, Malformed};
use crate::MAX_AGENTS;
use formation::topology::Topology;

/// The `kind` field of a topology on the wire: a named kind is its place in
/// `Topology::NAMED` plus one; a custom adjacency is `CUSTOM` (out of the named kinds' way).
pub mod topology_kind {
    /// a custom adjacency, in the message's `adjacency`
    pub const CUSTOM: u32 = 256;
}

/// The wire's kind of a named topology.
fn named_kind(t: &Topology) -> Option<u32> {
    Topology::NAMED
        .iter()
        .position(|k| k == t)
        .map(|p| p as u32 + 1)
}

/// The topology a [`ControlV1`] describes, for n robots (a custom one checked by
/// `Topology::custom`, as a file's is).
pub fn control_topology(c: &ControlV1) -> Result<Topology, Malformed> {
    let n = c.n as usize;
    if n == 0 || n > MAX_AGENTS {
        return Err(Malformed(format!("control: n = {n}")));
    }
    if c.kind == topology_kind::CUSTOM {
        let rows: Vec<Vec<f64>> = (0..n).map(|i| c.adjacency[i][..n].to_vec()).collect();
        return Topology::custom(&rows, Some(n))
            .map_err(|e| Malformed(format!("control: {}: {}", e.at, e.why)));
    }
    (c.kind as usize)
        .checked_sub(1)
        .and_then(|p| Topology::NAMED.get(p).cloned())
        .ok_or_else(|| Malformed(format!("control: unknown topology kind {}", c.kind)))
}

/// Encodes a topology into a [`ControlV1`].
pub fn topology_control(t: &Topology, n: usize) -> ControlV1 {
    let mut c = zero_control();
    c.n = n as u32;
    c.kind = match t {
        Topology::Custom(rows) => {
            for (i, r) in rows.iter().enumerate().take(MAX_AGENTS) {
                for (j, &w) in r.iter().enumerate().take(MAX_AGENTS) {
                    c.adjacency[i][j] = w;
                }
            }
            topology_kind::CUSTOM
        }
        named => named_kind(named).expect("every other kind is named"),
    };
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the topologies themselves; every named kind has its own code, none is CUSTOM's.
    #[test]
    fn topology_round_trips_through_control() {
        let custom = Topology::Custom(vec![
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 0.5],
            vec![2.0, 0.0, 0.0],
        ]);
        let mut kinds = Vec::new();
        for t in Topology::NAMED.into_iter().chain([custom]) {
            let c = topology_control(&t, 3);
            assert_eq!(control_topology(&c).unwrap(), t);
            kinds.push(c.kind);
        }
        kinds.sort_unstable();
        kinds.dedup();
        assert_eq!(kinds.len(), Topology::NAMED.len() + 1);
        // a forged custom adjacency breaks the rule a file keeps to: refused
        let mut c = topology_control(&Topology::Ring, 3);
        c.kind = topology_kind::CUSTOM;
        c.adjacency[1][1] = 1.0;
        assert!(control_topology(&c).is_err());
        c.kind = 0;
        assert!(control_topology(&c).is_err());
    }
}
