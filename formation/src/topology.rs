//! Communication topologies: adjacency A (row i = whom agent i listens to), Laplacian
//! L = D - A, and schedules of topologies over time (switching topologies, section 5.1.3).

use crate::limits;
use nalgebra::DMatrix;

/// A named topology or an explicit weighted, possibly directed adjacency.
#[derive(Clone, Debug, PartialEq)]
pub enum Topology {
    /// Every agent listens to every other.
    Full,
    /// Undirected cycle 1-2-...-n-1.
    Ring,
    /// Undirected path 1-2-...-n: the default spanning tree (the paper's Figure 7 is not in
    /// the text).
    Tree,
    /// Undirected star with robot 1 at the hub.
    Star,
    /// No links: the tracking controller alone.
    None,
    /// Row i lists a_ij >= 0 (a_ii = 0): weighted and possibly directed.
    Custom(Vec<Vec<f64>>),
}

impl Topology {
    /// The named kinds, in the order they are listed to users. Adding a kind: a variant, its
    /// name, its place here and its adjacency; the files, `ctl` and the wire follow.
    pub const NAMED: [Topology; 5] = [
        Topology::Full,
        Topology::Ring,
        Topology::Tree,
        Topology::Star,
        Topology::None,
    ];

    /// The kind's name as experiment files and `ctl` give it (`custom` for an explicit
    /// adjacency).
    pub fn name(&self) -> &'static str {
        match self {
            Topology::Full => "full",
            Topology::Ring => "ring",
            Topology::Tree => "tree",
            Topology::Star => "star",
            Topology::None => "none",
            Topology::Custom(_) => "custom",
        }
    }

    /// Parses the kind names used in experiment files and on the command line.
    pub fn from_kind(kind: &str) -> Option<Topology> {
        Self::NAMED.into_iter().find(|t| t.name() == kind)
    }

    /// The named kinds as a user reads them: "full, ring, tree, star, none".
    pub fn kinds() -> String {
        Self::NAMED.map(|t| t.name()).join(", ")
    }

    /// A topology as a file or `ctl` gives it: a kind, with an adjacency for `custom` only,
    /// checked by [`Topology::custom`] (`n`: the robots it must be for, if known).
    pub fn from_parts(
        kind: &str,
        adjacency: Option<&[Vec<f64>]>,
        n: Option<usize>,
    ) -> Result<Topology, TopologyError> {
        let bad = |at: &str, why: String| {
            Err(TopologyError {
                at: at.to_string(),
                why,
            })
        };
        match (kind, adjacency) {
            ("custom", Some(rows)) => Topology::custom(rows, n),
            ("custom", None) => bad(
                "adjacency",
                "missing: kind = \"custom\" needs an adjacency".into(),
            ),
            (kind, adj) => match Topology::from_kind(kind) {
                None => bad(
                    "kind",
                    format!(
                        "unknown topology `{kind}`; expected {} or custom",
                        Topology::kinds()
                    ),
                ),
                Some(_) if adj.is_some() => bad(
                    "adjacency",
                    "only kind = \"custom\" takes an adjacency".into(),
                ),
                Some(t) => Ok(t),
            },
        }
    }

    /// The custom-adjacency rule: n rows of n entries (n: the robots it is for, or the
    /// number of rows), each a weight a_ij in `limits::ADJACENCY`, 0 on the diagonal (a robot
    /// does not listen to itself).
    pub fn custom(rows: &[Vec<f64>], n: Option<usize>) -> Result<Topology, TopologyError> {
        let n = n.unwrap_or(rows.len());
        let bad = |at: String, why: String| Err(TopologyError { at, why });
        if rows.len() != n {
            let why = format!("needs {n} rows (one per robot), got {}", rows.len());
            return bad("adjacency".into(), why);
        }
        for (i, row) in rows.iter().enumerate() {
            if row.len() != n {
                let why = format!(
                    "needs {n} entries (the matrix must be square), got {}",
                    row.len()
                );
                return bad(format!("adjacency[{i}]"), why);
            }
            for (j, &w) in row.iter().enumerate() {
                let at = format!("adjacency[{i}][{j}]");
                if let Err(why) = limits::ADJACENCY.check(w) {
                    return bad(at, why);
                }
                if i == j && w != 0.0 {
                    let why = "a robot does not listen to itself: the diagonal must be 0";
                    return bad(at, why.into());
                }
            }
        }
        Ok(Topology::Custom(rows.to_vec()))
    }

    /// The n x n adjacency matrix.
    pub fn adjacency(&self, n: usize) -> DMatrix<f64> {
        let mut a = DMatrix::zeros(n, n);
        let mut link = |i: usize, j: usize| {
            if i != j {
                a[(i, j)] = 1.0;
                a[(j, i)] = 1.0;
            }
        };
        match self {
            Topology::Full => {
                for i in 0..n {
                    for j in 0..n {
                        link(i, j);
                    }
                }
            }
            Topology::Ring => {
                for i in 0..n {
                    link(i, (i + 1) % n);
                }
            }
            Topology::Tree => {
                for i in 1..n {
                    link(i - 1, i);
                }
            }
            Topology::Star => {
                for i in 1..n {
                    link(0, i);
                }
            }
            Topology::None => {}
            Topology::Custom(rows) => {
                for (i, row) in rows.iter().enumerate() {
                    for (j, &w) in row.iter().enumerate() {
                        a[(i, j)] = w;
                    }
                }
            }
        }
        a
    }

    /// Each agent's in-neighbours with their weights, in ascending order of j: the order in
    /// which every caller sums the consensus term, so that all of them round alike.
    pub fn neighbours(&self, n: usize) -> Vec<Vec<(usize, f64)>> {
        let a = self.adjacency(n);
        (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| j != i && a[(i, j)] != 0.0)
                    .map(|j| (j, a[(i, j)]))
                    .collect()
            })
            .collect()
    }
}

/// Where a topology breaks the rules (`kind`, `adjacency`, `adjacency[i]`,
/// `adjacency[i][j]`) and why.
#[derive(Clone, Debug, PartialEq)]
pub struct TopologyError {
    /// where: `kind`, `adjacency`, `adjacency[i]` or `adjacency[i][j]`
    pub at: String,
    /// what is wrong, for the user to read
    pub why: String,
}

/// L = D - A with D the diagonal of row sums (in-degrees).
pub fn laplacian(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut l = -a.clone();
    for i in 0..n {
        l[(i, i)] = 0.0;
        let d: f64 = (0..n).filter(|&j| j != i).map(|j| a[(i, j)]).sum();
        l[(i, i)] = d;
    }
    l
}

/// One topology in force from `start_s` until the next segment starts (or the run ends).
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// when the segment comes into force, s from the start of the run
    pub start_s: f64,
    /// the topology in force
    pub topology: Topology,
}

/// Segments sorted by start time, the first starting at 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// in order of start time, the first at 0 s
    pub segments: Vec<Segment>,
}

impl Schedule {
    /// One topology for the whole run.
    pub fn constant(topology: Topology) -> Self {
        Schedule {
            segments: vec![Segment {
                start_s: 0.0,
                topology,
            }],
        }
    }

    /// Index of the segment in force at time t (a switch at t_s applies from t_s on).
    pub fn segment_at(&self, t: f64) -> usize {
        self.segments
            .iter()
            .rposition(|s| s.start_s <= t)
            .unwrap_or(0)
    }

    /// Index of the segment in force at sample k of a run at `rate_hz`. Decided on the sample
    /// index (k >= ceil(start * rate - 1e-9)) so that a switch at 20.94 s lands on the same
    /// sample whatever rounding the sample time carries.
    pub fn segment_at_sample(&self, k: usize, rate_hz: f64) -> usize {
        self.segments
            .iter()
            .rposition(|s| (k as f64) >= (s.start_s * rate_hz - 1e-9).ceil())
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the rule as the experiment-file section states it (square, n x n, weights in
    /// `limits::ADJACENCY`, zero diagonal), and the names as users type them.
    #[test]
    fn kinds_and_the_custom_rule() {
        assert_eq!(Topology::kinds(), "full, ring, tree, star, none");
        for t in Topology::NAMED {
            assert_eq!(Topology::from_kind(t.name()), Some(t.clone()));
            assert_eq!(Topology::from_parts(t.name(), None, Some(3)), Ok(t));
        }
        assert_eq!(Topology::from_kind("custom"), None);
        let ok = vec![vec![0.0, 1.0], vec![0.5, 0.0]];
        assert_eq!(
            Topology::from_parts("custom", Some(&ok), Some(2)),
            Ok(Topology::Custom(ok.clone()))
        );
        let at = |kind: &str, rows: Option<&[Vec<f64>]>, n: Option<usize>| {
            Topology::from_parts(kind, rows, n).unwrap_err().at
        };
        assert_eq!(at("custom", Some(&ok), Some(3)), "adjacency");
        assert_eq!(at("custom", None, Some(2)), "adjacency");
        assert_eq!(at("ring", Some(&ok), Some(2)), "adjacency");
        assert_eq!(at("rign", None, Some(2)), "kind");
        let ragged = vec![vec![0.0, 1.0], vec![0.5]];
        assert_eq!(at("custom", Some(&ragged), None), "adjacency[1]");
        let selfish = vec![vec![0.0, 1.0], vec![0.5, 1.0]];
        assert_eq!(at("custom", Some(&selfish), None), "adjacency[1][1]");
        for w in [-1.0, f64::NAN, limits::ADJACENCY.hi * 2.0] {
            let bad = vec![vec![0.0, w], vec![0.5, 0.0]];
            assert_eq!(at("custom", Some(&bad), None), "adjacency[0][1]");
        }
    }

    #[test]
    fn named_topologies_have_expected_degrees() {
        let n = 5;
        let deg = |t: Topology| -> Vec<f64> {
            let l = laplacian(&t.adjacency(n));
            (0..n).map(|i| l[(i, i)]).collect()
        };
        assert_eq!(deg(Topology::Full), vec![4.0; 5]);
        assert_eq!(deg(Topology::Ring), vec![2.0; 5]);
        assert_eq!(deg(Topology::Tree), vec![1.0, 2.0, 2.0, 2.0, 1.0]);
        assert_eq!(deg(Topology::Star), vec![4.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(deg(Topology::None), vec![0.0; 5]);
        // Truth: the edges themselves, not only the degrees (a ring and a random 2-regular
        // graph have the same ones): a_ij by hand for n = 4, robot 1 the star's centre,
        // the tree the path 1-2-3-4.
        let rows = |t: Topology| -> Vec<Vec<f64>> {
            let a = t.adjacency(4);
            (0..4)
                .map(|i| (0..4).map(|j| a[(i, j)]).collect())
                .collect()
        };
        let m = |r: [[u8; 4]; 4]| -> Vec<Vec<f64>> {
            r.iter()
                .map(|row| row.iter().map(|&x| x as f64).collect())
                .collect()
        };
        assert_eq!(
            rows(Topology::Ring),
            m([[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]])
        );
        assert_eq!(
            rows(Topology::Tree),
            m([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]])
        );
        assert_eq!(
            rows(Topology::Star),
            m([[0, 1, 1, 1], [1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]])
        );
        assert_eq!(
            rows(Topology::Full),
            m([[0, 1, 1, 1], [1, 0, 1, 1], [1, 1, 0, 1], [1, 1, 1, 0]])
        );
        assert_eq!(rows(Topology::None), m([[0; 4]; 4]));
        // Laplacian rows sum to zero (L 1 = 0) for any graph, directed included.
        let c = Topology::Custom(vec![
            vec![0.0, 0.5, 0.0],
            vec![0.0, 0.0, 2.0],
            vec![1.0, 0.0, 0.0],
        ]);
        let l = laplacian(&c.adjacency(3));
        for i in 0..3 {
            assert!(l.row(i).sum().abs() < 1e-15);
        }
    }

    #[test]
    fn schedule_switches_on_the_sample_at_or_after_the_start() {
        let s = Schedule {
            segments: vec![
                Segment {
                    start_s: 0.0,
                    topology: Topology::Tree,
                },
                Segment {
                    start_s: 20.94,
                    topology: Topology::Ring,
                },
            ],
        };
        // 20.94 * 30 = 628.2 -> first sample of the ring is k = 629.
        assert_eq!(s.segment_at_sample(628, 30.0), 0);
        assert_eq!(s.segment_at_sample(629, 30.0), 1);
        // 30 s * 30 Hz = 900 exactly: sample 900 is the first of the new segment.
        let s2 = Schedule {
            segments: vec![
                Segment {
                    start_s: 0.0,
                    topology: Topology::Full,
                },
                Segment {
                    start_s: 30.0,
                    topology: Topology::Ring,
                },
            ],
        };
        assert_eq!(s2.segment_at_sample(899, 30.0), 0);
        assert_eq!(s2.segment_at_sample(900, 30.0), 1);
    }
}
