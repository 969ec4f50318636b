//! The plants: the differential-drive robot (DDR) with dynamic extension (eq. 28, 34, 35) and
//! the double integrator (eq. 1). Written over [`Lane`] so that the simulator and the sweep
//! share every operation.

use crate::lane::{sinc, Lane};

/// Physical parameters of one DDR. The paper gives only the wheel limit (6.9 rad/s); the
/// defaults R = 0.05 m and L = 0.20 m are a choice (ARCHITECTURE.md's table).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// R, metres (default 0.05)
    #[serde(default = "RobotParams::default_wheel_radius")]
    pub wheel_radius: f64,
    /// L, distance between the wheels, metres (default 0.20)
    #[serde(default = "RobotParams::default_axle_length")]
    pub axle_length: f64,
    /// wheel speed limit, rad/s (paper: 6.9)
    #[serde(default = "RobotParams::default_max_wheel_speed")]
    pub max_wheel_speed: f64,
    /// v_min: the smallest speed magnitude the map (34) divides by, m/s (default 1e-3). The
    /// map is singular at v = 0; below v_min the division uses v_min with the sign of v
    /// (+v_min at v = 0), so omega stays finite and the wheel limits then bound it.
    #[serde(default = "RobotParams::default_min_speed")]
    pub min_speed: f64,
    /// the time constant of each wheel's first-order response to its speed command (the
    /// on-board PID), seconds; 0: the wheels take the commanded speed at once
    #[serde(default)]
    pub wheel_lag_s: f64,
    /// whole frames between the agent's command and the robot acting on it (the radio
    /// link); 0: the command acts over the sample it was computed in
    #[serde(default)]
    pub command_latency_frames: usize,
}

impl RobotParams {
    fn default_wheel_radius() -> f64 {
        0.05
    }
    fn default_axle_length() -> f64 {
        0.20
    }
    fn default_max_wheel_speed() -> f64 {
        6.9
    }
    fn default_min_speed() -> f64 {
        1e-3
    }
}

impl Default for RobotParams {
    fn default() -> Self {
        RobotParams {
            wheel_radius: 0.05,
            axle_length: 0.20,
            max_wheel_speed: 6.9,
            min_speed: 1e-3,
            wheel_lag_s: 0.0,
            command_latency_frames: 0,
        }
    }
}

impl RobotParams {
    /// The paper's robots (MitotianiV1) as the lab model has them (the presets' `[robot]`):
    /// - wheel lag 0.1 s: each wheel runs a PID on a 937-ppr encoder; at the presets' wheel
    ///   speeds (about 1.4 rad/s, 210 pulses/s) a speed good to 10 % needs about 50 ms of
    ///   pulses, and a speed loop cannot be faster than its measurement: about twice that;
    /// - one frame (33 ms) of command latency: the commands go by Bluetooth (a serial
    ///   profile's round of 10-40 ms), so a command computed at one frame acts from the next.
    pub const LAB: RobotParams = RobotParams {
        wheel_radius: 0.05,
        axle_length: 0.20,
        max_wheel_speed: 6.9,
        min_speed: 1e-3,
        wheel_lag_s: 0.1,
        command_latency_frames: 1,
    };
}

/// A first-order lag over one sample of length dt with its input held: from w0 toward w_cmd,
/// w(t) = w_cmd + (w0 - w_cmd) exp(-t / tau). `end` = exp(-dt / tau) gives the value at the
/// sample's end, `mean` = (tau / dt) (1 - exp(-dt / tau)) its mean over the sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LagFactors {
    /// exp(-dt / tau): the share of the gap w0 - w_cmd left at the sample's end
    pub end: f64,
    /// (tau / dt) (1 - exp(-dt / tau)): the gap's mean share over the sample
    pub mean: f64,
}

impl LagFactors {
    /// None for tau = 0 (no lag).
    pub fn of(tau: f64, dt: f64) -> Option<LagFactors> {
        (tau > 0.0).then(|| {
            let end = (-dt / tau).exp();
            LagFactors {
                end,
                mean: tau / dt * (1.0 - end),
            }
        })
    }

    /// (the mean over the sample, the value at its end) of a lagged wheel speed.
    #[inline(always)]
    pub fn step<R: Lane>(&self, w0: R, w_cmd: R) -> (R, R) {
        let gap = w0 - w_cmd;
        (
            w_cmd + gap * R::splat(self.mean),
            w_cmd + gap * R::splat(self.end),
        )
    }
}

/// Eq. 34 (the paper's (31)-(33) carry sign typos, settled here): the acceleration
/// along the heading and the turn rate that realise the planar acceleration (ux, uy):
/// a = ux cos th + uy sin th, omega = (uy cos th - ux sin th) / v, with v guarded by v_min.
#[inline(always)]
pub fn dynamic_extension<R: Lane>(ux: R, uy: R, cos_th: R, sin_th: R, v: R, v_min: f64) -> (R, R) {
    let a = ux * cos_th + uy * sin_th;
    let vmin = R::splat(v_min);
    let guarded = R::select(v.lt(R::splat(0.0)), -vmin, vmin);
    let v_div = R::select(v.abs().lt(vmin), guarded, v);
    let omega = (uy * cos_th - ux * sin_th) / v_div;
    (a, omega)
}

/// Eq. 35: wheel speeds (rad/s) for body speeds v (m/s) and omega (rad/s).
#[inline(always)]
pub fn wheel_speeds<R: Lane>(v: R, omega: R, p: &RobotParams) -> (R, R) {
    // times 1 / (2 R), a constant of the robot, rather than divided by it: a vector division
    // ties up the divider for many cycles, and this is on the kernel's path twice per robot
    // and sample
    let per_two_r = R::splat(1.0 / (2.0 * p.wheel_radius));
    let wl = (R::splat(2.0) * v - omega * R::splat(p.axle_length)) * per_two_r;
    let wr = (R::splat(2.0) * v + omega * R::splat(p.axle_length)) * per_two_r;
    (wl, wr)
}

/// The inverse of eq. 35: body speeds of wheel speeds.
#[inline(always)]
pub fn body_speeds<R: Lane>(wl: R, wr: R, p: &RobotParams) -> (R, R) {
    let r = R::splat(p.wheel_radius);
    (
        r * (wr + wl) * R::splat(0.5),
        r * (wr - wl) * R::splat(1.0 / p.axle_length),
    )
}

/// What the robot is told: wheel speeds after the limit, and whether the limit bit.
///
/// Each wheel is clamped on its own, as a wheel's PID loop saturates on its own (this bends
/// the path; the alternative, scaling both, would keep the curvature; the paper does not
/// say). A non-finite request (never expected: v_min bounds omega) becomes wheels at zero.
#[inline(always)]
pub fn limit_wheels<R: Lane>(wl: R, wr: R, p: &RobotParams) -> (R, R, R::Mask) {
    let lim = R::splat(p.max_wheel_speed);
    let sat = R::mask_or(lim.lt(wl.abs()), lim.lt(wr.abs()));
    let inf = R::splat(f64::INFINITY);
    let finite_l = wl.abs().lt(inf);
    let finite_r = wr.abs().lt(inf);
    let wl = R::select(finite_l, wl.clamp_sym(lim), R::splat(0.0));
    let wr = R::select(finite_r, wr.clamp_sym(lim), R::splat(0.0));
    (wl, wr, sat)
}

/// Exact integration of the unicycle (eq. 28 with v' = 0) over dt at constant v, omega: the
/// robot moves along the chord of its arc, of length v dt sinc(omega dt / 2), in the
/// direction th + omega dt / 2. No case split at omega = 0.
///
/// `small_turns`: the caller guarantees |omega dt / 2| <= pi/4 in every lane.
#[inline(always)]
pub fn unicycle_exact<R: Lane>(
    x: R,
    y: R,
    th: R,
    v: R,
    omega: R,
    dt: f64,
    small_turns: bool,
) -> (R, R, R) {
    let h = omega * R::splat(0.5 * dt);
    let chord = v * R::splat(dt) * sinc(h, small_turns);
    let (s, c) = (th + h).sin_cos();
    (x + chord * c, y + chord * s, th + omega * R::splat(dt))
}

/// Exact integration of the double integrator (eq. 1) over dt with u held (zero-order hold).
#[inline(always)]
pub fn double_integrator_exact<R: Lane>(p: R, v: R, u: R, dt: f64) -> (R, R) {
    (
        p + v * R::splat(dt) + u * R::splat(0.5 * dt * dt),
        v + u * R::splat(dt),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the closed forms of the held-input lag over one sample, end = exp(-dt / tau)
    /// and mean = (tau / dt)(1 - end), by hand for tau = dt (1/e and 1 - 1/e); tau = 0 is
    /// "no lag", None (the kernel then skips the lag, it does not multiply by 0).
    #[test]
    fn lag_factors_are_the_closed_forms_and_none_without_a_lag() {
        let dt = 1.0 / 30.0;
        let f = LagFactors::of(dt, dt).unwrap();
        let e = (-1.0f64).exp();
        assert!(
            (f.end - e).abs() < 1e-15 && (f.mean - (1.0 - e)).abs() < 1e-15,
            "{f:?}"
        );
        assert_eq!(LagFactors::of(0.0, dt), None);
        // a step from 0 to 1: the value at the end and the mean over the sample
        let (mean, end) = f.step(0.0, 1.0);
        assert!((end - (1.0 - e)).abs() < 1e-15 && (mean - e).abs() < 1e-15);
    }

    /// Truth: the DDR model (28) differentiated by hand, x'' = a cos th - v w sin th,
    /// y'' = a sin th + v w cos th; composed with the map (34) it must give back (ux, uy).
    #[test]
    fn dynamic_extension_reproduces_the_commanded_acceleration() {
        for &(ux, uy, th, v) in &[
            (0.3, -0.2, 0.4, 0.5),
            (-1.0, 0.7, 2.9, -0.3),
            (0.01, 0.02, -1.2, 0.05),
            (0.5, 0.5, 3.0, 1.2),
        ] {
            let (s, c) = f64::sin_cos(th);
            let (a, w) = dynamic_extension(ux, uy, c, s, v, 1e-3);
            let ddx = a * c - v * w * s;
            let ddy = a * s + v * w * c;
            assert!((ddx - ux).abs() < 1e-14 && (ddy - uy).abs() < 1e-14);
        }
    }

    /// Truth: finite differences. Drive the unicycle (28) with the turn rate of (34) and the
    /// speed ramped by its a for a short h: the velocity vector changes by u h + O(h^2).
    #[test]
    fn map_composed_with_the_unicycle_gives_u_by_finite_differences() {
        let (ux, uy, th, v) = (0.3, -0.25, 0.9, 0.4);
        let (s, c) = f64::sin_cos(th);
        let (a, w) = dynamic_extension(ux, uy, c, s, v, 1e-3);
        for h in [1e-4, 1e-5] {
            let (v1, th1) = (v + a * h, th + w * h);
            let dvx = (v1 * th1.cos() - v * th.cos()) / h;
            let dvy = (v1 * th1.sin() - v * th.sin()) / h;
            // O(h) forward difference: |u| * |w| * h bounds the truncation.
            assert!(
                (dvx - ux).abs() < 5.0 * h && (dvy - uy).abs() < 5.0 * h,
                "h={h}: ({dvx}, {dvy})"
            );
        }
    }

    /// Truth: finite differences of the unicycle trajectory integrated with many tiny Euler
    /// steps (error O(dt/steps)).
    #[test]
    fn exact_unicycle_matches_fine_euler_and_the_composition_reproduces_u() {
        let (x0, y0, th0, v, w, dt) = (0.1, -0.2, 0.7, 0.4, 1.3, 1.0 / 30.0);
        let (x1, y1, th1) = unicycle_exact(x0, y0, th0, v, w, dt, true);
        let steps = 200_000;
        let (mut x, mut y, mut th) = (x0, y0, th0);
        let h = dt / steps as f64;
        for _ in 0..steps {
            x += v * th.cos() * h;
            y += v * th.sin() * h;
            th += w * h;
        }
        assert!((x - x1).abs() < 1e-7 && (y - y1).abs() < 1e-7 && (th - th1).abs() < 1e-9);
        // Straight line at w = 0, no special case needed.
        let (xs, ys, _) = unicycle_exact(0.0, 0.0, 0.0, 1.0, 0.0, 0.5, true);
        assert_eq!((xs, ys), (0.5, 0.0));
        // Large turns take the general path and still agree with the closed form.
        let (xb, yb, _) = unicycle_exact(0.0, 0.0, 0.0, 1.0, 4.0, 1.0, false);
        assert!((xb - (4.0f64).sin() / 4.0).abs() < 1e-15);
        assert!((yb - (1.0 - (4.0f64).cos()) / 4.0).abs() < 1e-15);
    }

    /// Truth: eq. 35 and its inverse compose to the identity; the limit clamps each wheel.
    #[test]
    fn wheels_round_trip_and_limit() {
        let p = RobotParams::default();
        // Truth, eq. 35 by hand with R = 0.05 m, L = 0.20 m (the full axle, not its half):
        // w_r = (v + omega L / 2) / R = (0.2 + 0.05) / 0.05 = 5, w_l = (0.2 - 0.05) / 0.05 = 3.
        let (wl, wr) = wheel_speeds(0.2, 0.5, &p);
        assert!(
            (wl - 3.0).abs() < 1e-12 && (wr - 5.0).abs() < 1e-12,
            "{wl} {wr}"
        );
        // and back: v = R (w_r + w_l) / 2 = 0.2, omega = R (w_r - w_l) / L = 0.5
        let (v, w) = body_speeds(3.0, 5.0, &p);
        assert!(
            (v - 0.2).abs() < 1e-15 && (w - 0.5).abs() < 1e-15,
            "{v} {w}"
        );
        let (v, w) = body_speeds(wl, wr, &p);
        assert!((v - 0.2).abs() < 1e-15 && (w - 0.5).abs() < 1e-15);
        let (l, r, sat) = limit_wheels(8.0, -1.0, &p);
        assert!(sat && l == 6.9 && r == -1.0);
        let (l, r, sat) = limit_wheels(f64::NAN, 1.0, &p);
        assert!(!sat && l == 0.0 && r == 1.0);
    }

    #[test]
    fn singular_map_keeps_the_sign_of_v() {
        let (_, w_pos) = dynamic_extension(0.0, 1.0, 1.0, 0.0, 0.0, 1e-3);
        let (_, w_neg) = dynamic_extension(0.0, 1.0, 1.0, 0.0, -1e-6, 1e-3);
        assert_eq!(w_pos, 1000.0);
        assert_eq!(w_neg, -1000.0);
    }
}
