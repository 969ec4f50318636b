//! The topology codec: a `formation` topology as a [`ControlV1`] and back.

use crate::msg::{zero_control, ControlV1, Malformed};
use crate::MAX_AGENTS;

pub mod topology_kind {
    pub const FULL: u32 = 1;
    pub const RING: u32 = 2;
    pub const TREE: u32 = 3;
    pub const STAR: u32 = 4;
    pub const NONE: u32 = 5;
    pub const CUSTOM: u32 = 6;
}

/// The topology a [`ControlV1`] describes, for n robots.
pub fn control_topology(c: &ControlV1) -> Result<formation::topology::Topology, Malformed> {
    use formation::topology::Topology;
    let n = c.n as usize;
    if n == 0 || n > MAX_AGENTS {
        return Err(Malformed(format!("control: n = {n}")));
    }
    Ok(match c.kind {
        topology_kind::FULL => Topology::Full,
        topology_kind::RING => Topology::Ring,
        topology_kind::TREE => Topology::Tree,
        topology_kind::STAR => Topology::Star,
        topology_kind::NONE => Topology::None,
        topology_kind::CUSTOM => {
            let rows: Vec<Vec<f64>> = (0..n).map(|i| c.adjacency[i][..n].to_vec()).collect();
            for (i, r) in rows.iter().enumerate() {
                for (j, &w) in r.iter().enumerate() {
                    let weight = formation::limits::ADJACENCY.check(w);
                    if weight.is_err() || (i == j && w != 0.0) {
                        return Err(Malformed(format!("control: adjacency[{i}][{j}] = {w}")));
                    }
                }
            }
            Topology::Custom(rows)
        }
        k => return Err(Malformed(format!("control: unknown topology kind {k}"))),
    })
}

/// Encodes a topology into a [`ControlV1`].
pub fn topology_control(t: &formation::topology::Topology, n: usize) -> ControlV1 {
    use formation::topology::Topology;
    let mut c = zero_control();
    c.n = n as u32;
    c.kind = match t {
        Topology::Full => topology_kind::FULL,
        Topology::Ring => topology_kind::RING,
        Topology::Tree => topology_kind::TREE,
        Topology::Star => topology_kind::STAR,
        Topology::None => topology_kind::NONE,
        Topology::Custom(rows) => {
            for (i, r) in rows.iter().enumerate().take(MAX_AGENTS) {
                for (j, &w) in r.iter().enumerate().take(MAX_AGENTS) {
                    c.adjacency[i][j] = w;
                }
            }
            topology_kind::CUSTOM
        }
    };
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topology_round_trips_through_control() {
        use formation::topology::Topology;
        for t in [
            Topology::Full,
            Topology::Ring,
            Topology::Custom(vec![
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 0.5],
                vec![2.0, 0.0, 0.0],
            ]),
        ] {
            let c = topology_control(&t, 3);
            assert_eq!(control_topology(&c).unwrap(), t);
        }
    }
}
