//! The safety filter against an independently written solution of the same QP.
//!
//! Truth: the constraints are rebuilt here from their definitions (projected points
//! p = x + d [cos, sin], h = |p_i - p_j|^2 - (radius + margin + 2 d)^2, dp . u >= dp . w - gamma h / (4 dt)
//! with w the pair's mean reference velocity; the wheels |wl|, |wr| <= w_max of
//! v = e1 . u, omega = e2 . u / d), and the QP min |u - u_nom|^2 is solved by enumerating its
//! KKT points (`safety::solve_by_enumeration`: in two dimensions the optimum is u_nom, the
//! projection onto one constraint's line, or the intersection of two lines, whichever is
//! feasible and closest). The filter itself clips a polygon: the two methods share no code.

use formation::plant::RobotParams;
use formation::safety::{
    min_distance, solve_by_enumeration, HalfPlane, Outcome, Pose, SafetyFilter, SafetyParams,
};
use proptest::prelude::*;

const DT: f64 = 1.0 / 30.0;
const ROBOT: RobotParams = RobotParams::LAB;
const S: SafetyParams = SafetyParams::LAB;

/// a . u >= b, from the definitions.
fn constraints(me: Pose, others: &[Pose]) -> Vec<([f64; 2], f64)> {
    let d = S.projection_m;
    let r = S.radius_m + S.margin_m + 2.0 * d;
    let point = |p: &Pose| [p.x + d * p.theta.cos(), p.y + d * p.theta.sin()];
    let pi = point(&me);
    let mut out = Vec::new();
    for o in others {
        if (me.x - o.x).hypot(me.y - o.y) > S.sensing_radius_m {
            continue;
        }
        let pj = point(o);
        let dp = [pi[0] - pj[0], pi[1] - pj[1]];
        let h = dp[0] * dp[0] + dp[1] * dp[1] - r * r;
        let w = [(me.vx + o.vx) / 2.0, (me.vy + o.vy) / 2.0];
        out.push((dp, dp[0] * w[0] + dp[1] * w[1] - S.gamma * h / (4.0 * DT)));
    }
    // wheels: (v -+ omega L / 2) / R within +-w_max, v = e1 . u, omega = e2 . u / d
    let (c, s) = (me.theta.cos(), me.theta.sin());
    let k = ROBOT.axle_length / (2.0 * d);
    let lim = ROBOT.max_wheel_speed * ROBOT.wheel_radius;
    for sign in [1.0, -1.0] {
        let a = [c - sign * k * s, s + sign * k * c]; // (v + sign omega L/2) in u
        out.push(([-a[0], -a[1]], -lim));
        out.push((a, -lim));
    }
    out
}

fn feasible(cs: &[([f64; 2], f64)], u: [f64; 2]) -> bool {
    cs.iter()
        .all(|(a, b)| a[0] * u[0] + a[1] * u[1] >= b - 1e-9 * (1.0 + b.abs()))
}

/// The peer: the KKT enumeration (`safety::solve_by_enumeration`) over the constraints
/// built here.
fn peer_solution(cs: &[([f64; 2], f64)], u0: [f64; 2]) -> Option<[f64; 2]> {
    let planes: Vec<HalfPlane> = cs.iter().map(|&(a, b)| HalfPlane { a, b }).collect();
    solve_by_enumeration(&planes, u0)
}

fn u_of(me: Pose, wl: f64, wr: f64) -> [f64; 2] {
    let v = ROBOT.wheel_radius * (wl + wr) / 2.0;
    let omega = ROBOT.wheel_radius * (wr - wl) / ROBOT.axle_length;
    let d = S.projection_m;
    let (c, s) = (me.theta.cos(), me.theta.sin());
    [v * c - d * omega * s, v * s + d * omega * c]
}

fn pose() -> impl Strategy<Value = Pose> {
    (
        -0.6..0.6f64,
        -0.6..0.6f64,
        -4.0..4.0f64,
        -0.1..0.1f64,
        -0.1..0.1f64,
    )
        .prop_map(|(x, y, theta, vx, vy)| Pose {
            x,
            y,
            theta,
            vx,
            vy,
        })
}

fn wheels() -> impl Strategy<Value = (f64, f64)> {
    let w = ROBOT.max_wheel_speed;
    (-w..w, -w..w)
}

fn filtered(me: Pose, others: &[Pose], wh: (f64, f64)) -> formation::safety::Filtered {
    SafetyFilter::default().filter(&S, &ROBOT, DT, me, others.iter().copied(), wh)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Every output meets every constraint, and is the peer's solution (the same point, or
    /// both infeasible).
    #[test]
    fn the_output_is_the_qps_solution(
        me in pose(),
        others in proptest::collection::vec(pose(), 0..8),
        wh in wheels(),
    ) {
        let f = filtered(me, &others, wh);
        let cs = constraints(me, &others);
        let u0 = u_of(me, wh.0, wh.1);
        let peer = peer_solution(&cs, u0);
        match f.outcome {
            Outcome::Infeasible => {
                prop_assert!(peer.is_none(), "peer found {peer:?}");
                prop_assert_eq!((f.wl, f.wr, f.v, f.omega), (0.0, 0.0, 0.0, 0.0));
            }
            _ => {
                let u = u_of(me, f.wl, f.wr);
                prop_assert!(feasible(&cs, u), "{u:?} violates");
                let p = peer.expect("the peer finds a solution");
                prop_assert!((u[0] - p[0]).hypot(u[1] - p[1]) < 1e-6, "{u:?} vs {p:?}");
                prop_assert!(f.wl.abs() <= ROBOT.max_wheel_speed && f.wr.abs() <= ROBOT.max_wheel_speed);
            }
        }
    }

    /// The bench's peer solves the filter's own QP (`last_qp`: every pairwise plane, the four
    /// wheel planes, u_nom) to the filter's answer.
    #[test]
    fn the_last_qp_is_the_one_solved(
        me in pose(),
        others in proptest::collection::vec(pose(), 0..8),
        wh in wheels(),
    ) {
        let mut filter = SafetyFilter::default();
        let f = filter.filter(&S, &ROBOT, DT, me, others.iter().copied(), wh);
        let (planes, u0) = filter.last_qp(&S, &ROBOT, me.theta, wh);
        prop_assert_eq!(planes.len(), filter.planes().len() + 4);
        let nominal = u_of(me, wh.0, wh.1);
        prop_assert!((u0[0] - nominal[0]).hypot(u0[1] - nominal[1]) < 1e-12);
        match (f.outcome, solve_by_enumeration(&planes, u0)) {
            (Outcome::Infeasible, p) => prop_assert!(p.is_none()),
            (_, Some(p)) => {
                let u = u_of(me, f.wl, f.wr);
                prop_assert!((u[0] - p[0]).hypot(u[1] - p[1]) < 1e-6);
            }
            (o, None) => prop_assert!(false, "{o:?} but the peer finds nothing"),
        }
    }

    /// A command that already meets every constraint passes with the same wheel speeds.
    #[test]
    fn a_safe_command_passes_unchanged(
        me in pose(),
        others in proptest::collection::vec(pose(), 0..8),
        wh in wheels(),
    ) {
        let cs = constraints(me, &others);
        let f = filtered(me, &others, wh);
        if feasible(&cs, u_of(me, wh.0, wh.1)) {
            prop_assert_eq!(f.outcome, Outcome::Pass);
            prop_assert_eq!((f.wl, f.wr), wh);
        } else {
            prop_assert_ne!(f.outcome, Outcome::Pass);
        }
    }

    /// Filtering a filtered command changes nothing (within the constraints' tolerance).
    #[test]
    fn filtering_twice_changes_nothing(
        me in pose(),
        others in proptest::collection::vec(pose(), 0..8),
        wh in wheels(),
    ) {
        let once = filtered(me, &others, wh);
        prop_assume!(once.outcome != Outcome::Infeasible);
        let twice = filtered(me, &others, (once.wl, once.wr));
        prop_assert!((twice.wl - once.wl).abs() < 1e-9 && (twice.wr - once.wr).abs() < 1e-9,
            "{once:?} then {twice:?}");
    }

    /// The sweep along x finds the all-pairs minimum.
    #[test]
    fn min_distance_is_the_all_pairs_minimum(
        pts in proptest::collection::vec((-1.0..1.0f64, -1.0..1.0f64), 2..40),
    ) {
        let mut p: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
        let mut best = f64::INFINITY;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let (dx, dy) = (p[i][0] - p[j][0], p[i][1] - p[j][1]);
                best = best.min((dx * dx + dy * dy).sqrt());
            }
        }
        prop_assert_eq!(min_distance(&mut p), best);
    }
}

fn at(x: f64, y: f64, theta: f64) -> Pose {
    Pose {
        x,
        y,
        theta,
        vx: 0.0,
        vy: 0.0,
    }
}

/// One robot straight ahead, both at rest in the reference, the nominal full speed at it:
/// the answer is the nominal projected onto the one pairwise line (closed form: u0 + (b -
/// a . u0) / |a|^2 a, with a along -x here, so only the forward speed changes), inside the
/// wheel rhombus.
#[test]
fn one_robot_ahead_slows_to_the_barriers_allowance() {
    let me = at(0.0, 0.0, 0.0);
    let other = at(0.30, 0.0, std::f64::consts::PI);
    let w = 0.5 * ROBOT.max_wheel_speed;
    let f = filtered(me, &[other], (w, w));
    assert_eq!(f.outcome, Outcome::Active);
    let d = S.projection_m;
    let gap = 0.30 - 2.0 * d; // the projected points: me at d ahead, the other d towards me
    let h = gap * gap - (S.radius_m + S.margin_m + 2.0 * d).powi(2);
    // dp = (-gap, 0): -gap u_x >= -gamma h / (4 dt)  =>  u_x <= gamma h / (4 dt gap)
    let v_allowed = S.gamma * h / (4.0 * DT * gap);
    assert!((f.v - v_allowed).abs() < 1e-12, "{} vs {v_allowed}", f.v);
    assert!(f.omega.abs() < 1e-12);
    assert!((f.wl - f.wr).abs() < 1e-12);
}

/// Squeezed between two robots closer than the radius on both sides: no command keeps both
/// barriers (each asks to move away from its robot), so the wheels stop.
#[test]
fn an_infeasible_configuration_stops_the_wheels() {
    let me = at(0.0, 0.0, 0.0);
    let left = at(-0.12, 0.0, 0.0);
    let right = at(0.12, 0.0, std::f64::consts::PI);
    let f = filtered(me, &[left, right], (3.0, 3.0));
    assert_eq!(f.outcome, Outcome::Infeasible);
    assert_eq!((f.wl, f.wr, f.v, f.omega), (0.0, 0.0, 0.0, 0.0));
    assert!(peer_solution(&constraints(me, &[left, right]), [0.0, 0.0]).is_none());
}

/// Robots beyond the sensing radius are not considered, however they head.
#[test]
fn robots_beyond_the_sensing_radius_are_ignored() {
    let me = at(0.0, 0.0, 0.0);
    let far = at(S.sensing_radius_m + 0.01, 0.0, std::f64::consts::PI);
    let f = filtered(me, &[far], (ROBOT.max_wheel_speed, ROBOT.max_wheel_speed));
    assert_eq!(f.outcome, Outcome::Pass);
    let mut filter = SafetyFilter::default();
    let wh = (ROBOT.max_wheel_speed, ROBOT.max_wheel_speed);
    // beyond the radius along x alone, and along the diagonal (both coordinates count)
    let diagonal = (S.sensing_radius_m + 0.01) / 2f64.sqrt();
    for far in [
        far,
        at(diagonal, diagonal, 0.0),
        at(0.0, -S.sensing_radius_m - 0.01, 0.0),
    ] {
        filter.filter(&S, &ROBOT, DT, me, [far].into_iter(), wh);
        assert_eq!(filter.planes().len(), 0, "{far:?}");
    }
    let near = at(S.sensing_radius_m - 0.01, 0.0, std::f64::consts::PI);
    filter.filter(&S, &ROBOT, DT, me, [near].into_iter(), wh);
    assert_eq!(filter.planes().len(), 1);
}

/// Two robots ahead, mirror images of each other across my heading, the nominal full speed
/// straight on: by symmetry the answer keeps straight on (omega = 0) at the speed where both
/// barriers are tight at once, u_x = b / a_x of either (closed form below); it is a vertex
/// of the feasible polygon, where two constraints meet.
#[test]
fn two_mirrored_robots_ahead_meet_at_a_vertex() {
    let me = at(0.0, 0.0, 0.0);
    let (left, right) = (at(0.28, 0.12, -2.5), at(0.28, -0.12, 2.5));
    let w = ROBOT.max_wheel_speed;
    let f = filtered(me, &[left, right], (w, w));
    assert_eq!(f.outcome, Outcome::Active);
    let d = S.projection_m;
    let r = S.radius_m + S.margin_m + 2.0 * d;
    // my point (d, 0); the left robot's point (0.28 + d cos(-2.5), 0.12 + d sin(-2.5))
    let pj = [0.28 + d * (-2.5f64).cos(), 0.12 + d * (-2.5f64).sin()];
    let dp = [d - pj[0], -pj[1]];
    let h = dp[0] * dp[0] + dp[1] * dp[1] - r * r;
    let b = -S.gamma * h / (4.0 * DT);
    let v = b / dp[0]; // dp . (u_x, 0) = b
    assert!((f.v - v).abs() < 1e-9, "{} vs {v}", f.v);
    assert!(f.omega.abs() < 1e-9, "{}", f.omega);
}

/// Truth: samples.csv's `safety` column as docs/file-formats.md documents it (0 passed, 1 changed,
/// 2 stopped); each code reads back as its outcome, and a code no outcome has reads as a
/// pass (nothing to mark).
#[test]
fn outcome_codes_are_the_documented_ones() {
    for (o, c) in [
        (Outcome::Pass, 0),
        (Outcome::Active, 1),
        (Outcome::Infeasible, 2),
    ] {
        assert_eq!(o.code(), c, "{o:?}");
        assert_eq!(Outcome::of_code(c), o);
    }
    assert_eq!(Outcome::of_code(7), Outcome::Pass);
}

/// Truth: `HalfPlane::holds`' documented rule, a . u >= b - TOLERANCE * scale with scale =
/// 1 + |b| + |a0 u0| + |a1 u1|, worked by hand for terms of 1e6: scale = 2e6 + 1, so the
/// band is 2.000001e-3 below b. Each term counts: the same shortfalls against b alone
/// (scale 1e6 + 1) would fail both.
#[test]
fn a_constraint_holds_within_its_tolerance_scaled_by_its_terms() {
    use formation::safety::TOLERANCE;
    assert_eq!(TOLERANCE, 1e-9);
    for (a, u) in [([1.0, 0.0], [1e6, 0.0]), ([0.0, 2.0], [0.0, 5e5])] {
        let inside = HalfPlane { a, b: 1e6 + 1.9e-3 };
        let outside = HalfPlane { a, b: 1e6 + 2.1e-3 };
        assert!(inside.holds(u), "{a:?}: 1.9e-3 short holds");
        assert!(!outside.holds(u), "{a:?}: 2.1e-3 short fails");
    }
}
