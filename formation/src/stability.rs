//! Stability of the closed-loop error dynamics (paper sections 3-4).

use nalgebra::{Complex, DMatrix};

/// The proposed controller's gains (eq. 3, 4): alpha, beta > 0 tracking; gamma, delta >= 0
/// consensus.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// alpha > 0: the tracking gain on the position error, 1/s^2 (eq. 3)
    pub alpha: f64,
    /// beta > 0: the tracking gain on the velocity error, 1/s (eq. 3)
    pub beta: f64,
    /// gamma >= 0: the consensus gain on the position errors, 1/s^2 (eq. 4)
    pub gamma: f64,
    /// delta >= 0: the consensus gain on the velocity errors, 1/s (eq. 4)
    pub delta: f64,
}

impl Gains {
    /// The paper's gains from its search (section 5.1.2).
    pub const PAPER: Gains = Gains {
        alpha: 0.172,
        beta: 0.782,
        gamma: 0.172,
        delta: 0.782,
    };
}

/// Closed-loop error matrix (eq. 11):
/// E = [[0, I_n], [-alpha I_n - gamma L, -beta I_n - delta L]] (x) I_m,
/// acting on the stacked state [e_1..e_n, de_1..de_n] with each e_i in R^m.
pub fn error_matrix(g: &Gains, l: &DMatrix<f64>, m: usize) -> DMatrix<f64> {
    let n = l.nrows();
    let mut e0 = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        e0[(i, n + i)] = 1.0;
        for j in 0..n {
            let id = if i == j { 1.0 } else { 0.0 };
            e0[(n + i, j)] = -g.alpha * id - g.gamma * l[(i, j)];
            e0[(n + i, n + j)] = -g.beta * id - g.delta * l[(i, j)];
        }
    }
    e0.kronecker(&DMatrix::<f64>::identity(m, m))
}

/// Eigenvalues of a real square matrix (real Schur form), sorted by real then imaginary part.
/// Never NaN for a finite matrix (see `quasi_triangular_eigenvalues`).
///
/// nalgebra's `complex_eigenvalues` iterates until subdiagonals reach machine epsilon with no
/// iteration cap, which need not terminate on matrices with repeated eigenvalues (E has each
/// with multiplicity m); a deflation tolerance of 1e-14 x the matrix scale always does here,
/// and moves eigenvalues by about that much.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let scale = a.amax().max(1.0);
    let schur = [1e-14, 1e-12, 1e-10]
        .iter()
        .find_map(|&tol| nalgebra::linalg::Schur::try_new(a.clone(), tol * scale, 100_000))
        .expect("real Schur decomposition converges");
    let mut ev = quasi_triangular_eigenvalues(&schur.unpack().1);
    ev.sort_by(|x, y| {
        x.re.partial_cmp(&y.re)
            .unwrap()
            .then(x.im.partial_cmp(&y.im).unwrap())
    });
    ev
}

/// The eigenvalues of a real Schur form T: its 1x1 diagonal blocks, and the two roots of
/// each 2x2 block (where T's subdiagonal is not zero). nalgebra's own reading takes every
/// 2x2 block to have complex roots, which a block left undeflated by the tolerance need not
/// (it then returns NaN); the complex square root of the discriminant covers both cases.
fn quasi_triangular_eigenvalues(t: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = t.nrows();
    let mut out = Vec::with_capacity(n);
    let mut m = 0;
    while m < n {
        if m + 1 == n || t[(m + 1, m)] == 0.0 {
            out.push(Complex::new(t[(m, m)], 0.0));
            m += 1;
            continue;
        }
        let (a, b, c, d) = (t[(m, m)], t[(m, m + 1)], t[(m + 1, m)], t[(m + 1, m + 1)]);
        let half = (a - d) * 0.5;
        let root = Complex::new(half * half + b * c, 0.0).sqrt();
        let mid = Complex::new((a + d) * 0.5, 0.0);
        out.push(mid + root);
        out.push(mid - root);
        m += 2;
    }
    out
}

/// Largest real part: the error decays as exp(max_real_part t) (stable iff < 0).
pub fn max_real_part(ev: &[Complex<f64>]) -> f64 {
    ev.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
}

/// Eigenvalues of E in closed form from those of the Laplacian (eq. 17-21).
///
/// For each eigenvalue mu of -L, E has the two roots of
/// lambda^2 + (beta - delta mu) lambda + (alpha - gamma mu) = 0 (eq. 20), each m times.
/// Eq. 21 and 24 of the paper misprint the discriminant's delta^2 mu^2 term with a minus sign;
/// the roots of eq. 20 are used here. Valid for complex mu (directed graphs) too.
pub fn closed_form_eigenvalues(
    g: &Gains,
    laplacian_eigs: &[Complex<f64>],
    m: usize,
) -> Vec<Complex<f64>> {
    let mut out = Vec::with_capacity(2 * m * laplacian_eigs.len());
    for &lam_l in laplacian_eigs {
        let mu = -lam_l;
        let b = Complex::new(g.beta, 0.0) - mu * g.delta;
        let c = Complex::new(g.alpha, 0.0) - mu * g.gamma;
        let disc = (b * b - c * 4.0).sqrt();
        for _ in 0..m {
            out.push((-b + disc) * 0.5);
            out.push((-b - disc) * 0.5);
        }
    }
    out.sort_by(|x, y| {
        x.re.partial_cmp(&y.re)
            .unwrap()
            .then(x.im.partial_cmp(&y.im).unwrap())
    });
    out
}

/// A Gershgorin disc: every eigenvalue of a matrix lies in the union of its row discs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Disc {
    /// the disc's centre, on the real axis
    pub centre: f64,
    /// its radius
    pub radius: f64,
}

/// The Gershgorin discs of -L (the paper's Figure 1): centre -L_ii, radius sum_j |L_ij|.
/// For a Laplacian with non-negative weights each disc is tangent to the imaginary axis, so
/// Re(mu_i) <= 0 (eq. 22, 23).
pub fn gershgorin_discs_neg_laplacian(l: &DMatrix<f64>) -> Vec<Disc> {
    (0..l.nrows())
        .map(|i| Disc {
            centre: -l[(i, i)],
            radius: (0..l.ncols())
                .filter(|&j| j != i)
                .map(|j| l[(i, j)].abs())
                .sum(),
        })
        .collect()
}

/// Everything `supervisor stability` reports for one topology.
#[derive(Clone, Debug)]
pub struct StabilityReport {
    /// the eigenvalues of E (eq. 11), sorted by real then imaginary part
    pub eigenvalues: Vec<Complex<f64>>,
    /// the eigenvalues of the Laplacian L, sorted alike
    pub laplacian_eigenvalues: Vec<Complex<f64>>,
    /// the largest real part of E's eigenvalues, 1/s: the error decays as
    /// exp(max_real_part t)
    pub max_real_part: f64,
    /// whether every eigenvalue of E has a negative real part
    pub stable: bool,
    /// the Gershgorin discs of -L (the paper's Figure 1)
    pub gershgorin: Vec<Disc>,
}

/// The stability of gains `g` on the topology of `adjacency` for agents in `m` dimensions:
/// E's spectrum (eq. 11), L's, and the Gershgorin discs of -L.
pub fn analyse(g: &Gains, adjacency: &DMatrix<f64>, m: usize) -> StabilityReport {
    let l = crate::topology::laplacian(adjacency);
    let ev = eigenvalues(&error_matrix(g, &l, m));
    let mre = max_real_part(&ev);
    StabilityReport {
        laplacian_eigenvalues: eigenvalues(&l),
        max_real_part: mre,
        stable: mre < 0.0,
        gershgorin: gershgorin_discs_neg_laplacian(&l),
        eigenvalues: ev,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::{laplacian, Topology};
    use std::f64::consts::PI;

    fn assert_same_spectrum(a: &[Complex<f64>], b: &[Complex<f64>], tol: f64) {
        assert_eq!(a.len(), b.len());
        // Match greedily (sorting alone can pair conjugates differently at ties).
        let mut used = vec![false; b.len()];
        for z in a {
            let (k, d) = b
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, w)| (k, (z - w).norm()))
                .min_by(|x, y| x.1.partial_cmp(&y.1).unwrap())
                .unwrap();
            assert!(d < tol, "eigenvalue {z} unmatched (nearest at {d:e})");
            used[k] = true;
        }
    }

    /// Truth: the complete graph K_n has Laplacian spectrum {0, n (n-1 times)}; the cycle C_n
    /// has {2 - 2 cos(2 pi k / n)}. Eq. 20 then gives E's spectrum in closed form.
    #[test]
    fn eigenvalues_of_e_match_eq_20_on_complete_and_cycle_graphs() {
        let g = Gains::PAPER;
        for n in [3usize, 4, 6, 7] {
            for m in [1usize, 2, 3] {
                let complete: Vec<Complex<f64>> = (0..n)
                    .map(|k| Complex::new(if k == 0 { 0.0 } else { n as f64 }, 0.0))
                    .collect();
                let cycle: Vec<Complex<f64>> = (0..n)
                    .map(|k| Complex::new(2.0 - 2.0 * (2.0 * PI * k as f64 / n as f64).cos(), 0.0))
                    .collect();
                for (topo, spec) in [(Topology::Full, complete), (Topology::Ring, cycle)] {
                    let l = laplacian(&topo.adjacency(n));
                    let got = eigenvalues(&error_matrix(&g, &l, m));
                    let want = closed_form_eigenvalues(&g, &spec, m);
                    // Repeated eigenvalues (multiplicity m, and n-1 for K_n) are computed to
                    // about sqrt(eps) * |E| by any backward-stable method when defective;
                    // here E is diagonalisable, so 1e-7 is generous.
                    assert_same_spectrum(&got, &want, 1e-7);
                    assert!(max_real_part(&got) < 0.0);
                }
            }
        }
    }

    /// Truth: the spectrum of c E is c times E's (eq. 20's closed form, scaled), whatever the
    /// scale of the matrix: the deflation tolerance follows the matrix's scale, so that a
    /// matrix of large entries (gains in the thousands) converges as one of small entries does.
    #[test]
    fn eigenvalues_scale_with_the_matrix() {
        let g = Gains::PAPER;
        let n = 6;
        let cycle: Vec<Complex<f64>> = (0..n)
            .map(|k| Complex::new(2.0 - 2.0 * (2.0 * PI * k as f64 / n as f64).cos(), 0.0))
            .collect();
        let e = error_matrix(&g, &laplacian(&Topology::Ring.adjacency(n)), 2);
        let want = closed_form_eigenvalues(&g, &cycle, 2);
        for c in [1e-3, 1.0, 1e3, 1e6] {
            let got = eigenvalues(&(&e * c));
            let scaled: Vec<Complex<f64>> = want.iter().map(|z| z * c).collect();
            assert_same_spectrum(&got, &scaled, 1e-7 * c.max(1.0));
        }
    }

    #[test]
    fn gershgorin_discs_are_tangent_to_the_imaginary_axis() {
        // Truth: -L of the ring of 4 has -2 on its diagonal and two 1s off it in each row:
        // every disc is centred at -2 with radius 2 (tangent at 0, not degenerate there).
        let l = laplacian(&Topology::Ring.adjacency(4));
        for d in gershgorin_discs_neg_laplacian(&l) {
            assert_eq!((d.centre, d.radius), (-2.0, 2.0));
        }
        // a weighted directed graph: row i's disc is (-sum_j a_ij, sum_j a_ij)
        let c = Topology::Custom(vec![
            vec![0.0, 0.5, 0.0],
            vec![0.0, 0.0, 2.0],
            vec![1.0, 3.0, 0.0],
        ]);
        let discs = gershgorin_discs_neg_laplacian(&laplacian(&c.adjacency(3)));
        let got: Vec<_> = discs.iter().map(|d| (d.centre, d.radius)).collect();
        assert_eq!(got, [(-0.5, 0.5), (-2.0, 2.0), (-4.0, 4.0)]);
    }

    /// Truth: with alpha > 0 and beta > 0 but no consensus, each e_i obeys
    /// e'' + beta e' + alpha e = 0, stable for any graph (eq. 27).
    #[test]
    fn tracking_alone_is_stable_with_no_links() {
        let g = Gains {
            alpha: 0.3,
            beta: 0.1,
            gamma: 0.0,
            delta: 0.0,
        };
        let r = analyse(&g, &Topology::None.adjacency(4), 2);
        assert!(r.stable);
        assert!((r.max_real_part - (-0.05)).abs() < 1e-12);
    }
}
