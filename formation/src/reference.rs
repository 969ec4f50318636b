//! The formation reference: where each agent should be, how fast it should move, and its
//! desired acceleration (paper section 5.1.1, eq. 36-38, 40, 41).

/// Largest number of dimensions m an agent may have. The formation itself lives in the x-y
/// plane (coordinates 0 and 1); further coordinates carry the centre path only.
pub const MAX_DIMS: usize = 4;

/// A point or vector in up to [`MAX_DIMS`] dimensions; unused coordinates stay 0.
pub type Vector = [f64; MAX_DIMS];

/// Desired position, velocity and acceleration of one agent at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Desired {
    /// xi_iD (eq. 36)
    pub pos: Vector,
    /// zeta_iD (eq. 37)
    pub vel: Vector,
    /// dzeta_iD, the derivative of eq. 37 (the paper omits it)
    pub acc: Vector,
}

/// A scalar function of time with its first two derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet {
    /// the value at t
    pub value: f64,
    /// the first derivative, per s
    pub d1: f64,
    /// the second derivative, per s^2
    pub d2: f64,
}

/// Natural cubic spline through (t_k, y_k): C2, with zero second derivative at both ends, and
/// continued linearly outside [t_0, t_K] so that it stays C2 everywhere.
#[derive(Clone, Debug, PartialEq)]
pub struct NaturalSpline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// second derivatives at the knots
    m: Vec<f64>,
}

impl NaturalSpline {
    /// Needs at least two knots with strictly increasing times (checked by the caller).
    pub fn new(t: &[f64], y: &[f64]) -> Self {
        let n = t.len();
        assert!(n >= 2 && y.len() == n, "spline needs >= 2 knots");
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system for interior second derivatives (Thomas algorithm).
            let k = n - 2;
            let mut diag = vec![0.0; k];
            let mut upper = vec![0.0; k];
            let mut rhs = vec![0.0; k];
            for i in 1..n - 1 {
                let h0 = t[i] - t[i - 1];
                let h1 = t[i + 1] - t[i];
                diag[i - 1] = 2.0 * (h0 + h1);
                upper[i - 1] = h1;
                rhs[i - 1] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
            }
            for i in 1..k {
                let lower = t[i + 1] - t[i]; // h of the row's left neighbour
                let w = lower / diag[i - 1];
                diag[i] -= w * upper[i - 1];
                rhs[i] -= w * rhs[i - 1];
            }
            let mut sol = vec![0.0; k];
            sol[k - 1] = rhs[k - 1] / diag[k - 1];
            for i in (0..k - 1).rev() {
                sol[i] = (rhs[i] - upper[i] * sol[i + 1]) / diag[i];
            }
            m[1..n - 1].copy_from_slice(&sol);
        }
        Self {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// The spline's value and first two derivatives at time `x`, s (outside the knots the
    /// linear continuation).
    pub fn eval(&self, x: f64) -> Jet {
        let n = self.t.len();
        let (t, y, m) = (&self.t, &self.y, &self.m);
        if x <= t[0] || x >= t[n - 1] {
            // Linear continuation: value and slope of the end point, curvature 0 (natural end).
            // Equivalent mutant: the end's own moment's `+ 2.0 * m[..]` made `- 2.0 * m[..]`
            // cannot be killed: a natural spline's end moment is 0 (tests/by_hand.rs).
            let (i, j) = if x <= t[0] { (0, 1) } else { (n - 2, n - 1) };
            let h = t[j] - t[i];
            let end = if x <= t[0] { i } else { j };
            let slope = (y[j] - y[i]) / h
                + if end == i {
                    -h * (2.0 * m[i] + m[j]) / 6.0
                } else {
                    h * (m[i] + 2.0 * m[j]) / 6.0
                };
            return Jet {
                value: y[end] + slope * (x - t[end]),
                d1: slope,
                d2: 0.0,
            };
        }
        let i = match t.binary_search_by(|v| v.partial_cmp(&x).unwrap()) {
            // x < t[n - 1] here, so a knot it hits is at most n - 2
            Ok(k) => k,
            Err(k) => k - 1,
        };
        let h = t[i + 1] - t[i];
        let a = (t[i + 1] - x) / h;
        let b = (x - t[i]) / h;
        let value = a * y[i]
            + b * y[i + 1]
            + ((a * a * a - a) * m[i] + (b * b * b - b) * m[i + 1]) * h * h / 6.0;
        let d1 = (y[i + 1] - y[i]) / h - (3.0 * a * a - 1.0) * h * m[i] / 6.0
            + (3.0 * b * b - 1.0) * h * m[i + 1] / 6.0;
        let d2 = a * m[i] + b * m[i + 1];
        Jet { value, d1, d2 }
    }
}

/// The path of the formation's virtual centre c(t).
#[derive(Clone, Debug, PartialEq)]
pub enum CentrePath {
    /// c(t) = centre + radius [cos(rate t + phase), sin(rate t + phase)] (eq. 38 with
    /// centre 0, radius 0.7, rate 0.1); coordinates beyond the second stay at `centre`.
    Circle {
        /// the circle's centre, m (the paper: the origin)
        centre: Vector,
        /// the circle's radius, m (the paper: 0.7)
        radius: f64,
        /// the angular rate along the circle, rad/s (the paper: 0.1)
        rate: f64,
        /// the angle on the circle at t = 0, rad
        phase: f64,
    },
    /// A natural cubic spline per coordinate through user waypoints (the paper's future work:
    /// a smooth trajectory through given points, C2 so that dzeta_iD exists).
    Waypoints(Vec<NaturalSpline>),
}

/// theta(t) = theta0 + theta_rate t and r(t) = r0 + A cos(radius_rate t) (eq. 40, 41).
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// c(t), the path of the formation's virtual centre
    pub centre: CentrePath,
    /// m: coordinates per agent, 2 to [`MAX_DIMS`]
    pub dims: usize,
    /// theta at t = 0, rad (eq. 40)
    pub theta0: f64,
    /// the formation's turn rate dtheta/dt, rad/s (eq. 40)
    pub theta_rate: f64,
    /// r0, the radius about which r(t) oscillates, m (eq. 41)
    pub radius: f64,
    /// A, the amplitude of r(t)'s oscillation, m (eq. 41; 0: a constant radius)
    pub radius_amplitude: f64,
    /// the angular rate of r(t)'s oscillation, rad/s (eq. 41)
    pub radius_rate: f64,
    /// phi_i, one per agent (default 2 pi (i-1)/n)
    pub slots: Vec<f64>,
}

/// Default slot angles phi_i = 2 pi (i - 1) / n (robots numbered from 1).
pub fn default_slots(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 2.0 * std::f64::consts::PI * i as f64 / n as f64)
        .collect()
}

impl Reference {
    /// The virtual centre and its first two derivatives.
    pub fn centre(&self, t: f64) -> (Vector, Vector, Vector) {
        let mut c = [0.0; MAX_DIMS];
        let mut dc = [0.0; MAX_DIMS];
        let mut ddc = [0.0; MAX_DIMS];
        match &self.centre {
            CentrePath::Circle {
                centre,
                radius,
                rate,
                phase,
            } => {
                let a = rate * t + phase;
                let (s, co) = a.sin_cos();
                c = *centre;
                c[0] += radius * co;
                c[1] += radius * s;
                dc[0] = -radius * rate * s;
                dc[1] = radius * rate * co;
                ddc[0] = -radius * rate * rate * co;
                ddc[1] = -radius * rate * rate * s;
            }
            CentrePath::Waypoints(splines) => {
                for (k, sp) in splines.iter().enumerate() {
                    let j = sp.eval(t);
                    c[k] = j.value;
                    dc[k] = j.d1;
                    ddc[k] = j.d2;
                }
            }
        }
        (c, dc, ddc)
    }

    /// theta(t): the formation's orientation.
    pub fn theta(&self, t: f64) -> Jet {
        Jet {
            value: self.theta0 + self.theta_rate * t,
            d1: self.theta_rate,
            d2: 0.0,
        }
    }

    /// r(t): the formation's radius (scale).
    pub fn radius(&self, t: f64) -> Jet {
        let (s, c) = (self.radius_rate * t).sin_cos();
        let (a, w) = (self.radius_amplitude, self.radius_rate);
        Jet {
            value: self.radius + a * c,
            d1: -a * w * s,
            d2: -a * w * w * c,
        }
    }

    /// Agent i's (0-based) desired position, velocity, acceleration at time t.
    ///
    /// With a = theta + phi_i, u = [cos a, sin a], n = [-sin a, cos a]:
    /// xi_iD = c + r u (eq. 36); zeta_iD = dc + dr u + r dtheta n (eq. 37);
    /// dzeta_iD = ddc + (ddr - r dtheta^2) u + (2 dr dtheta + r ddtheta) n.
    pub fn desired(&self, i: usize, t: f64) -> Desired {
        let (c, dc, ddc) = self.centre(t);
        self.desired_with_centre(i, t, (c, dc, ddc))
    }

    /// [`Reference::desired`] for every agent at once (the centre is evaluated once).
    pub fn desired_all(&self, t: f64, out: &mut [Desired]) {
        let cen = self.centre(t);
        for (i, d) in out.iter_mut().enumerate() {
            *d = self.desired_with_centre(i, t, cen);
        }
    }

    fn desired_with_centre(
        &self,
        i: usize,
        t: f64,
        (c, dc, ddc): (Vector, Vector, Vector),
    ) -> Desired {
        let th = self.theta(t);
        let r = self.radius(t);
        let (s, co) = (th.value + self.slots[i]).sin_cos();
        let u = [co, s];
        let n = [-s, co];
        let mut d = Desired {
            pos: c,
            vel: dc,
            acc: ddc,
        };
        for k in 0..2 {
            d.pos[k] += r.value * u[k];
            d.vel[k] += r.d1 * u[k] + r.value * th.d1 * n[k];
            d.acc[k] += (r.d2 - r.value * th.d1 * th.d1) * u[k]
                + (2.0 * r.d1 * th.d1 + r.value * th.d2) * n[k];
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Equivalent mutant (cargo-mutants), which no test can kill: the normal acceleration's
    // `2 r' theta' + r theta''` made `2 r' theta' - r theta''` in `desired_with_centre`.
    // theta(t) is linear in t, so theta'' is 0 and the term adds or subtracts a zero. The
    // general form stays so that the derivative of the frame holds for any theta(t).

    /// Truth: the definition phi_i = 2 pi (i - 1) / n.
    #[test]
    fn default_slots_are_evenly_spread_from_zero() {
        let want = [0.0, 0.5, 1.0, 1.5].map(|x| x * std::f64::consts::PI);
        let got = default_slots(4);
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-15, "{got:?}");
        }
    }

    /// Truth: finite differences and continuity. Beyond its end knots the spline continues as
    /// the straight line of the end's value and slope (C1 at the knot, no curvature after),
    /// on knots where the end pieces are curved (their m are not zero inside); 4 and 5 knots
    /// (the last piece's first knot n - 2 is n / 2 for 4 knots, not for 5).
    #[test]
    fn the_spline_continues_straight_with_the_end_slope() {
        let four = (&[0.0, 1.0, 2.5, 4.0][..], &[0.0, 2.0, -1.0, 3.0][..]);
        let five = (
            &[0.0, 1.0, 2.5, 4.0, 5.0][..],
            &[0.0, 2.0, -1.0, 3.0, 1.0][..],
        );
        for (t, y) in [four, five] {
            continues_straight(&NaturalSpline::new(t, y), t[t.len() - 1]);
        }
    }

    fn continues_straight(s: &NaturalSpline, last: f64) {
        for (knot, out) in [(0.0, -1.0), (last, 1.0)] {
            let eps = 1e-6;
            let inside = s.eval(knot - out * eps);
            let at = s.eval(knot);
            let beyond = s.eval(knot + out * 0.5);
            // slope inside by a central difference, against the continuation's
            let x0 = knot - out * 2.0 * eps;
            let fd = (s.eval(x0 + eps).value - s.eval(x0 - eps).value) / (2.0 * eps);
            assert!((fd - beyond.d1).abs() < 1e-4, "slope {fd} vs {}", beyond.d1);
            assert!((inside.d1 - beyond.d1).abs() < 1e-4);
            assert!((beyond.value - (at.value + out * 0.5 * beyond.d1)).abs() < 1e-12);
            assert_eq!(beyond.d2, 0.0);
        }
    }

    fn set2() -> Reference {
        Reference {
            centre: CentrePath::Circle {
                centre: [0.0; MAX_DIMS],
                radius: 0.7,
                rate: 0.1,
                phase: 0.0,
            },
            dims: 2,
            theta0: 0.0,
            theta_rate: 0.3,
            radius: 0.4,
            radius_amplitude: 0.2,
            radius_rate: 0.2,
            slots: default_slots(4),
        }
    }

    /// Truth: central finite differences, O(h^2) accurate; h = 1e-5 gives ~1e-9 here.
    fn check_derivatives(r: &Reference, ts: &[f64]) {
        let h = 1e-5;
        for &t in ts {
            for i in 0..r.slots.len() {
                let d = r.desired(i, t);
                let p = r.desired(i, t + h);
                let m = r.desired(i, t - h);
                for k in 0..r.dims {
                    let fd_vel = (p.pos[k] - m.pos[k]) / (2.0 * h);
                    let fd_acc = (p.vel[k] - m.vel[k]) / (2.0 * h);
                    assert!((fd_vel - d.vel[k]).abs() < 1e-8, "vel t={t} i={i} k={k}");
                    assert!((fd_acc - d.acc[k]).abs() < 1e-8, "acc t={t} i={i} k={k}");
                }
            }
        }
    }

    #[test]
    fn closed_form_derivatives_match_finite_differences() {
        check_derivatives(&set2(), &[0.0, 1.7, 20.94, 41.88, 62.0]);
    }

    #[test]
    fn waypoint_spline_is_c2_and_interpolates() {
        let t = [0.0, 5.0, 9.0, 15.0, 22.0];
        let x = [0.0, 0.5, 0.2, -0.4, 0.1];
        let y = [0.0, 0.3, 0.9, 0.4, -0.2];
        let z = [0.1, 0.1, 0.3, 0.2, 0.0];
        let mut r = set2();
        r.dims = 3;
        r.centre = CentrePath::Waypoints(vec![
            NaturalSpline::new(&t, &x),
            NaturalSpline::new(&t, &y),
            NaturalSpline::new(&t, &z),
        ]);
        for (k, &tk) in t.iter().enumerate() {
            let (c, _, _) = r.centre(tk);
            assert!((c[0] - x[k]).abs() < 1e-12 && (c[1] - y[k]).abs() < 1e-12);
        }
        // Derivatives away from and across the knots and beyond the ends.
        check_derivatives(&r, &[-3.0, 1.0, 7.3, 12.0, 21.0, 30.0]);
        // C2 at a knot: second derivative continuous from both sides.
        let sp = NaturalSpline::new(&t, &x);
        let l = sp.eval(9.0 - 1e-9).d2;
        let rr = sp.eval(9.0 + 1e-9).d2;
        assert!((l - rr).abs() < 1e-6);
        // Natural ends: curvature 0, so the linear continuation is C2.
        assert!(sp.eval(0.0).d2.abs() < 1e-12 && sp.eval(22.0).d2.abs() < 1e-12);
    }

    /// Truth: a natural spline through points of a line is that line, inside and beyond its
    /// ends; through any points it continues beyond the ends as the straight line of its end
    /// value and slope (zero curvature, by the natural end condition).
    #[test]
    fn the_spline_is_exact_on_a_line_and_linear_beyond_its_ends() {
        let t = [0.0, 2.0, 3.0, 7.0];
        let line = NaturalSpline::new(&t, &t.map(|x| 0.5 - 1.5 * x));
        for x in [-4.0, 0.0, 1.0, 2.5, 5.0, 7.0, 11.0] {
            let j = line.eval(x);
            assert!(
                (j.value - (0.5 - 1.5 * x)).abs() < 1e-12,
                "x = {x}: {}",
                j.value
            );
            assert!((j.d1 + 1.5).abs() < 1e-12 && j.d2.abs() < 1e-12, "x = {x}");
        }
        let sp = NaturalSpline::new(&t, &[0.0, 1.0, -1.0, 2.0]);
        for (end, dir) in [(0.0, -1.0), (7.0, 1.0)] {
            let at = sp.eval(end);
            for s in [0.5, 3.0] {
                let x = end + dir * s;
                let j = sp.eval(x);
                let want = at.value + at.d1 * (x - end);
                assert!(
                    (j.value - want).abs() < 1e-12,
                    "x = {x}: {} vs {want}",
                    j.value
                );
                assert!((j.d1 - at.d1).abs() < 1e-12 && j.d2 == 0.0, "x = {x}");
            }
        }
    }
}
