//! The safety filter: a decentralised discrete-time control-barrier-function filter each
//! differential-drive robot's agent applies to its own command, in the manner of the
//! Robotarium's barrier certificates.
//!
//! - **The projected point.** A robot's point p = x + d [cos theta, sin theta], a distance
//!   d (`projection_m`) ahead of its axle, moves with u = dp/dt = v e1 + d omega e2
//!   (e1 = [cos, sin], e2 = [-sin, cos]): any u is reachable, so the filter works in u and
//!   maps back, v = e1 . u, omega = e2 . u / d.
//! - **The pairwise barrier.** Against each robot j within the sensing radius (centre to
//!   centre, as measured), h = |p_i - p_j|^2 - r^2 with r = radius_m + margin_m + 2 d: two
//!   centres are never closer than their projected points less 2 d (triangle inequality), so
//!   h >= 0 keeps the measured centres `radius_m + margin_m` apart whatever the headings, and
//!   the true ones `radius_m` while the camera errs by less than the margin.
//! - **Its discrete-time form** at the sample rate: h(k+1) >= (1 - gamma) h(k). With the
//!   points moving by u dt over a sample, h(k+1) = h + 2 dt dp . du + dt^2 |du|^2 >=
//!   h + 2 dt dp . du (du = u_i - u_j), so 2 dt dp . du >= -gamma h is sufficient. Robot i
//!   takes its half relative to a velocity w both robots of the pair know alike:
//!   dp . u_i >= dp . w - gamma h / (4 dt); robot j computes the same h and w with dp
//!   negated, and the two halves add up to the pair's condition, whatever w is. Here w is
//!   the mean of the two robots' reference velocities at the frame's time (the plan's, exact
//!   and the same in every agent): robots that move with their formation are not held back.
//!   (With w = 0 a formation translating faster than the barrier's allowance is held back;
//!   with the measured velocities, the camera's velocity noise, some 3 cm/s, triggers the
//!   filter at random: both measured worse on the paper's formations.)
//! - **The wheel limits** |v -+ omega L / 2| <= R w_max: in u a rhombus with vertices
//!   +-R w_max e1 and +-(2 R w_max d / L) e2.
//! - **The QP** min |u - u_nom|^2 over these half-planes, solved exactly: the feasible set is
//!   the rhombus clipped by every pairwise half-plane (a convex polygon); the answer is
//!   u_nom when it is feasible, else the closest point of the polygon's boundary. An empty
//!   polygon is infeasible: the wheels are stopped, and the sample counted.
//!
//! Choices the issue and the Robotarium leave open, made here: the filter reads the
//! camera frame's measured poses of every robot seen in it within the sensing radius (not only
//! the topology's neighbours: a robot must avoid every robot); a robot not seen in the frame
//! is not avoided for that sample; a constraint counts as met within `TOLERANCE` (relative), so
//! that a filtered command passes a second filter unchanged.

use crate::plant::{body_speeds, limit_wheels, wheel_speeds, RobotParams};
use serde::{Deserialize, Serialize};

/// `[safety]` of the experiment file: its presence turns the filter on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyParams {
    /// the closest two robot centres may come, m
    #[serde(default = "SafetyParams::default_radius")]
    pub radius_m: f64,
    /// d: how far ahead of the axle the controlled point sits, m
    #[serde(default = "SafetyParams::default_projection")]
    pub projection_m: f64,
    /// the barrier's decay per sample: h(k+1) >= (1 - gamma) h(k)
    #[serde(default = "SafetyParams::default_gamma")]
    pub gamma: f64,
    /// robots farther than this (centre to centre) are not considered, m
    #[serde(default = "SafetyParams::default_sensing")]
    pub sensing_radius_m: f64,
    /// kept beyond `radius_m` for the camera's error: the filter sees measured poses, the
    /// radius is promised for the true ones, m
    #[serde(default = "SafetyParams::default_margin")]
    pub margin_m: f64,
}

impl SafetyParams {
    /// For the paper's robot model (a 20 cm axle) in the paper's formations (28.3 cm between
    /// neighbouring slots): the projected points keep 19 cm, so that a robot in its slot has
    /// room, and the filter leaves the paper's runs as they are (set1, set2: the same
    /// figures); the point 2 cm ahead (the lateral freedom d w_max is small, but the
    /// point's velocity carries d omega, and the control law's omega is noisy at the camera's
    /// noise); gamma 0.1 per sample (a loop with some five frames of delay, camera, radio and
    /// wheel lag, overshoots a faster barrier).
    pub const LAB: SafetyParams = SafetyParams {
        radius_m: 0.15,
        projection_m: 0.02,
        gamma: 0.1,
        sensing_radius_m: 1.0,
        margin_m: 0.005,
    };
    fn default_radius() -> f64 {
        Self::LAB.radius_m
    }
    fn default_projection() -> f64 {
        Self::LAB.projection_m
    }
    fn default_gamma() -> f64 {
        Self::LAB.gamma
    }
    fn default_sensing() -> f64 {
        Self::LAB.sensing_radius_m
    }
    fn default_margin() -> f64 {
        Self::LAB.margin_m
    }

    /// r: the radius the projected points keep (the centres', the margin and twice the
    /// projection).
    pub fn point_radius(&self) -> f64 {
        self.radius_m + self.margin_m + 2.0 * self.projection_m
    }
}

/// A robot's measured pose in a frame, and its reference velocity at the frame's time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// measured x of the robot's centre, m
    pub x: f64,
    /// measured y of the robot's centre, m
    pub y: f64,
    /// measured heading, rad
    pub theta: f64,
    /// the formation reference's velocity of this robot (eq. 38's derivative), m/s
    pub vx: f64,
    /// the same velocity's y component, m/s
    pub vy: f64,
}

/// What the filter did to one command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// the nominal command met every constraint and passed unchanged
    Pass,
    /// the command was replaced by the closest one that meets them
    Active,
    /// no command meets them: the wheels are stopped
    Infeasible,
}

impl Outcome {
    /// The code recorded per sample (samples.csv's `safety`, the wire's).
    pub fn code(self) -> u32 {
        match self {
            Outcome::Pass => 0,
            Outcome::Active => 1,
            Outcome::Infeasible => 2,
        }
    }
    /// The outcome of a recorded code (the inverse of [`Outcome::code`]); a code it does not
    /// know reads as `Pass`.
    pub fn of_code(c: u32) -> Outcome {
        match c {
            1 => Outcome::Active,
            2 => Outcome::Infeasible,
            _ => Outcome::Pass,
        }
    }
}

/// The filtered command: body speeds, the limited wheel speeds, and the outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filtered {
    /// speed along the heading, m/s
    pub v: f64,
    /// turn rate, rad/s
    pub omega: f64,
    /// left wheel speed, rad/s, within the limit
    pub wl: f64,
    /// right wheel speed, rad/s, within the limit
    pub wr: f64,
    /// what the filter did to the command
    pub outcome: Outcome,
}

/// a . u >= b
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfPlane {
    /// a: the constraint's coefficients on u = (ux, uy)
    pub a: [f64; 2],
    /// b: the least a . u may be
    pub b: f64,
}

/// A constraint is met when a . u >= b - TOLERANCE * scale (scale: the magnitude of its terms).
pub const TOLERANCE: f64 = 1e-9;

impl HalfPlane {
    #[inline]
    fn slack(&self, u: [f64; 2]) -> f64 {
        self.a[0] * u[0] + self.a[1] * u[1] - self.b
    }
    /// Whether u meets the constraint within `TOLERANCE`.
    pub fn holds(&self, u: [f64; 2]) -> bool {
        let scale = 1.0 + self.b.abs() + (self.a[0] * u[0]).abs() + (self.a[1] * u[1]).abs();
        self.slack(u) >= -TOLERANCE * scale
    }
}

/// The filter's working memory (kept between calls, so that a sample allocates nothing).
#[derive(Clone, Debug, Default)]
pub struct SafetyFilter {
    planes: Vec<HalfPlane>,
    poly: Vec<[f64; 2]>,
    next: Vec<[f64; 2]>,
}

impl SafetyFilter {
    /// Robot `me`'s nominal command, its wheel speeds (wl, wr) after the limit, filtered against
    /// the robots `others` (measured poses of the frame, `me` excluded) at `dt` s per sample.
    /// A command that passes comes back with the same wheel speeds.
    #[allow(clippy::too_many_arguments)]
    pub fn filter(
        &mut self,
        s: &SafetyParams,
        robot: &RobotParams,
        dt: f64,
        me: Pose,
        others: impl Iterator<Item = Pose>,
        (wl, wr): (f64, f64),
    ) -> Filtered {
        let (v, omega) = body_speeds(wl, wr, robot);
        let d = s.projection_m;
        let (sin, cos) = me.theta.sin_cos();
        let (e1, e2) = ([cos, sin], [-sin, cos]);
        let u_nom = [v * e1[0] + d * omega * e2[0], v * e1[1] + d * omega * e2[1]];
        self.pairwise_planes(s, dt, me, [cos, sin], others);
        let rhombus = wheel_rhombus(robot, d, e1, e2);
        let wheels = wheel_planes(&rhombus);
        let meets = |u: [f64; 2], planes: &[HalfPlane]| planes.iter().all(|p| p.holds(u));
        if meets(u_nom, &self.planes) && meets(u_nom, &wheels) {
            return Filtered {
                v,
                omega,
                wl,
                wr,
                outcome: Outcome::Pass,
            };
        }
        let Some(u) = self.closest_feasible(u_nom, &rhombus) else {
            return Filtered {
                v: 0.0,
                omega: 0.0,
                wl: 0.0,
                wr: 0.0,
                outcome: Outcome::Infeasible,
            };
        };
        let v = e1[0] * u[0] + e1[1] * u[1];
        let omega = (e2[0] * u[0] + e2[1] * u[1]) / d;
        let (wl, wr) = wheel_speeds(v, omega, robot);
        let (wl, wr, _) = limit_wheels(wl, wr, robot);
        let (v, omega) = body_speeds(wl, wr, robot);
        Filtered {
            v,
            omega,
            wl,
            wr,
            outcome: Outcome::Active,
        }
    }

    /// The half-planes of the last call's pairwise barriers (for tests and the bench).
    pub fn planes(&self) -> &[HalfPlane] {
        &self.planes
    }

    /// The last call's whole QP: every constraint (pairwise, then the wheels') and u_nom,
    /// for robot `me` at heading `theta` (for the bench's peer).
    pub fn last_qp(
        &self,
        s: &SafetyParams,
        robot: &RobotParams,
        theta: f64,
        (wl, wr): (f64, f64),
    ) -> (Vec<HalfPlane>, [f64; 2]) {
        let (v, omega) = body_speeds(wl, wr, robot);
        let d = s.projection_m;
        let (sin, cos) = theta.sin_cos();
        let (e1, e2) = ([cos, sin], [-sin, cos]);
        let u_nom = [v * e1[0] + d * omega * e2[0], v * e1[1] + d * omega * e2[1]];
        let mut planes = self.planes.clone();
        planes.extend(wheel_planes(&wheel_rhombus(robot, d, e1, e2)));
        (planes, u_nom)
    }

    /// One half-plane per robot within the sensing radius: dp . u >= dp . w - gamma h / (4 dt).
    fn pairwise_planes(
        &mut self,
        s: &SafetyParams,
        dt: f64,
        me: Pose,
        heading: [f64; 2],
        others: impl Iterator<Item = Pose>,
    ) {
        self.planes.clear();
        let d = s.projection_m;
        let r = s.point_radius();
        let pi = [me.x + d * heading[0], me.y + d * heading[1]];
        for o in others {
            let (cx, cy) = (me.x - o.x, me.y - o.y);
            if cx * cx + cy * cy > s.sensing_radius_m * s.sensing_radius_m {
                continue;
            }
            let (so, co) = o.theta.sin_cos();
            let dp = [pi[0] - (o.x + d * co), pi[1] - (o.y + d * so)];
            let h = dp[0] * dp[0] + dp[1] * dp[1] - r * r;
            let w = [0.5 * (me.vx + o.vx), 0.5 * (me.vy + o.vy)];
            self.planes.push(HalfPlane {
                a: dp,
                b: dp[0] * w[0] + dp[1] * w[1] - s.gamma * h / (4.0 * dt),
            });
        }
    }

    /// The point of the rhombus clipped by every pairwise plane closest to `u_nom` (which is
    /// outside it), or None when nothing is left.
    fn closest_feasible(&mut self, u_nom: [f64; 2], rhombus: &[[f64; 2]; 4]) -> Option<[f64; 2]> {
        self.poly.clear();
        self.poly.extend_from_slice(rhombus);
        for k in 0..self.planes.len() {
            let plane = self.planes[k];
            clip(&self.poly, &plane, &mut self.next);
            std::mem::swap(&mut self.poly, &mut self.next);
            if self.poly.is_empty() {
                return None;
            }
        }
        Some(closest_on_boundary(&self.poly, u_nom))
    }
}

/// The wheel limits' rhombus in u, counter-clockwise: +-R w e1 (straight on at full speed),
/// +-(2 R w d / L) e2 (turning on the spot at full speed).
fn wheel_rhombus(robot: &RobotParams, d: f64, e1: [f64; 2], e2: [f64; 2]) -> [[f64; 2]; 4] {
    let v_max = robot.wheel_radius * robot.max_wheel_speed;
    let side = 2.0 * v_max * d / robot.axle_length;
    [
        [v_max * e1[0], v_max * e1[1]],
        [side * e2[0], side * e2[1]],
        [-v_max * e1[0], -v_max * e1[1]],
        [-side * e2[0], -side * e2[1]],
    ]
}

/// The rhombus's four edges as half-planes (inside on the left of each counter-clockwise edge).
fn wheel_planes(rhombus: &[[f64; 2]; 4]) -> [HalfPlane; 4] {
    std::array::from_fn(|k| {
        let (p, q) = (rhombus[k], rhombus[(k + 1) % 4]);
        let a = [-(q[1] - p[1]), q[0] - p[0]];
        HalfPlane {
            a,
            b: a[0] * p[0] + a[1] * p[1],
        }
    })
}

/// Sutherland-Hodgman: the convex polygon `poly` cut by `plane` into `out`.
fn clip(poly: &[[f64; 2]], plane: &HalfPlane, out: &mut Vec<[f64; 2]>) {
    out.clear();
    let m = poly.len();
    for k in 0..m {
        let (p, q) = (poly[k], poly[(k + 1) % m]);
        let (sp, sq) = (plane.slack(p), plane.slack(q));
        if sp >= 0.0 {
            out.push(p);
        }
        if (sp >= 0.0) != (sq >= 0.0) {
            let t = sp / (sp - sq);
            out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
        }
    }
}

/// The point of the polygon's edges (a single vertex counts) closest to `u`; ties go to the
/// first edge, so the answer is deterministic.
fn closest_on_boundary(poly: &[[f64; 2]], u: [f64; 2]) -> [f64; 2] {
    let m = poly.len();
    let mut best = poly[0];
    let mut best_d = f64::INFINITY;
    for k in 0..m {
        let (p, q) = (poly[k], poly[(k + 1) % m]);
        let e = [q[0] - p[0], q[1] - p[1]];
        let ee = e[0] * e[0] + e[1] * e[1];
        let t = if ee > 0.0 {
            (((u[0] - p[0]) * e[0] + (u[1] - p[1]) * e[1]) / ee).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = [p[0] + t * e[0], p[1] + t * e[1]];
        let dd = (c[0] - u[0]).powi(2) + (c[1] - u[1]).powi(2);
        if dd < best_d {
            (best, best_d) = (c, dd);
        }
    }
    best
}

/// The same QP solved another way, for the tests and the bench: by enumerating its KKT
/// points. In two dimensions the optimum is u_nom, the projection onto one constraint's line,
/// or the intersection of two lines, whichever meets every constraint and is closest:
/// O(m^3) for m constraints, against the clipping's O(m v). None: nothing is feasible.
pub fn solve_by_enumeration(planes: &[HalfPlane], u_nom: [f64; 2]) -> Option<[f64; 2]> {
    let dot = |a: [f64; 2], u: [f64; 2]| a[0] * u[0] + a[1] * u[1];
    let feasible = |u: &[f64; 2]| planes.iter().all(|p| p.holds(*u));
    let dist = |u: &[f64; 2]| (u[0] - u_nom[0]).powi(2) + (u[1] - u_nom[1]).powi(2);
    let mut best: Option<[f64; 2]> = None;
    let mut consider = |u: [f64; 2]| {
        if feasible(&u) && best.is_none_or(|b| dist(&u) < dist(&b)) {
            best = Some(u);
        }
    };
    consider(u_nom);
    for p in planes {
        let t = (p.b - dot(p.a, u_nom)) / dot(p.a, p.a);
        consider([u_nom[0] + t * p.a[0], u_nom[1] + t * p.a[1]]);
    }
    for (i, p) in planes.iter().enumerate() {
        for q in &planes[i + 1..] {
            let det = p.a[0] * q.a[1] - p.a[1] * q.a[0];
            if det.abs() > 1e-12 {
                let x = (p.b * q.a[1] - p.a[1] * q.b) / det;
                let y = (p.a[0] * q.b - p.b * q.a[0]) / det;
                consider([x, y]);
            }
        }
    }
    best
}

/// The smallest distance between two of the points (x, y), by a sweep along x: O(n log n)
/// for robots spread over the floor. Infinity for fewer than two.
pub fn min_distance(points: &mut [[f64; 2]]) -> f64 {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let mut best = f64::INFINITY;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            let dx = points[j][0] - points[i][0];
            if dx >= best {
                break;
            }
            let dy = points[j][1] - points[i][1];
            best = best.min((dx * dx + dy * dy).sqrt());
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    // Equivalent mutant (cargo-mutants), which no test can kill: `closest_on_boundary`'s
    // `ee > 0.0` made `>=` skips a degenerate edge (a repeated vertex p: 0 / 0 makes its
    // point NaN) instead of offering p; but p is where the next edge starts, whose closest
    // point is then p itself (t clamped to 0, exactly p) or closer in exact arithmetic (so
    // the two can differ only by the rounding of a point on the next edge as close as p),
    // and a single vertex is the initial answer already.

    /// Truth: from the centre of the rhombus (1, 0), (0, 1), (-1, 0), (0, -1) every edge's
    /// closest point, its midpoint, is 1/sqrt(2) away: the tie goes to the first edge's,
    /// (0.5, 0.5), as the function promises.
    #[test]
    fn a_tie_goes_to_the_first_edge() {
        let rhombus = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];
        assert_eq!(closest_on_boundary(&rhombus, [0.0, 0.0]), [0.5, 0.5]);
        // and from outside, the one closest point: (2, 2) projects onto the first edge's
        // midpoint as well
        assert_eq!(closest_on_boundary(&rhombus, [2.0, 2.0]), [0.5, 0.5]);
    }
}
