//! Closed-loop truths a bug would break: a DDR placed exactly on a constant-curvature
//! reference follows it exactly, and the perturbation holds a robot over exactly the samples
//! the rule says.

use formation::experiment::{preset, InitialFile};
use formation::plant::RobotParams;
use formation::sensing::NoiseParams;
use formation::sim::{plant_advance, simulate, Plan, PlantRobot};

/// Truth: a static formation (theta_rate = 0) whose centre circles at rate w with radius
/// r_c: each slot moves on a circle of radius r_c at speed r_c w, curvature 1 / r_c. A DDR
/// started on its slot with that speed and heading has e = 0, so u is the reference's
/// centripetal acceleration; the dynamic extension (eq. 34) gives a = 0 and omega = w, the
/// wheels (eq. 35) hold them, and the exact unicycle stays on the circle: the error stays at
/// rounding level for a whole revolution.
#[test]
fn a_ddr_on_a_circle_stays_on_it() {
    let mut f = preset("set1").unwrap();
    f.noise = NoiseParams::OFF;
    f.robot = RobotParams::default(); // wheels that take their command at once, no latency
    f.trajectory.theta_rate = 0.0;
    f.trajectory.centre_radius = Some(0.5);
    f.trajectory.centre_rate = Some(0.2);
    f.duration_s = 2.0 * std::f64::consts::PI / 0.2;
    let e0 = {
        let mut g = f.clone();
        g.initial.clear();
        g.validate().unwrap()
    };
    f.initial = (0..e0.n)
        .map(|i| {
            let d = e0.reference.desired(i, 0.0);
            InitialFile {
                position: vec![d.pos[0], d.pos[1]],
                velocity: None,
                heading: Some(d.vel[1].atan2(d.vel[0])),
                speed: Some(d.vel[0].hypot(d.vel[1])),
            }
        })
        .collect();
    let exp = f.validate().unwrap();
    assert!(
        (exp.initial[0].speed - 0.1).abs() < 1e-12,
        "r_c w = 0.1 m/s"
    );
    let rec = simulate(&exp);
    let worst = (0..rec.len())
        .flat_map(|k| rec.at(k).iter().map(|r| r.err_norm))
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-9, "left the circle by {worst} m");
    // and it turned at omega = w all along
    for k in [1, rec.len() / 2, rec.len() - 1] {
        for r in rec.at(k) {
            assert!(
                (r.omega - 0.2).abs() < 1e-9,
                "omega {} at sample {k}",
                r.omega
            );
        }
    }
}

/// Truth: eq. 42 holds robot 1 still over every sampling interval whose t_k lies in the open
/// interval (29.5, 30.5): at 30 Hz, samples 886 (29.533 s) to 914 (30.467 s); 885 (29.5 s)
/// and 915 (30.5 s) are not held. No other robot is.
#[test]
fn the_perturbation_holds_exactly_the_samples_inside_its_interval() {
    let exp = preset("set3-full-ring").unwrap().validate().unwrap();
    let plan = Plan::new(&exp);
    let n = plan.n;
    for k in 0..plan.samples {
        let want = (886..=914).contains(&k);
        assert_eq!(plan.held[k * n], want, "robot 1, sample {k}");
        for i in 1..n {
            assert!(!plan.held[k * n + i], "robot {}, sample {k}", i + 1);
        }
    }
}

/// Truth: a wheel whose command steps from w0 to w_c follows w(t) = w_c + (w0 - w_c)
/// exp(-t / tau) (the first-order lag, solved by hand), so over t it turns through
/// w_c t + (w0 - w_c) tau (1 - exp(-t / tau)) radians. Wheels commanded alike drive straight:
/// the robot covers R times that; wheels commanded opposite spin it in place by
/// (R / L) (wr - wl) integrated the same way. The plant must give both at every sample.
#[test]
fn lagged_wheels_cover_the_closed_form_distance_and_angle() {
    let mut f = preset("set1").unwrap();
    f.robot.wheel_lag_s = 0.15;
    let exp = f.validate().unwrap();
    let plan = Plan::new(&exp);
    let (rw, axle, tau, dt) = (
        plan.robot.wheel_radius,
        plan.robot.axle_length,
        0.15,
        plan.dt,
    );
    let turned = |w0: f64, wc: f64, t: f64| wc * t + (w0 - wc) * tau * (1.0 - (-t / tau).exp());
    for (wl, wr) in [(3.0, 3.0), (-2.0, 2.0)] {
        let mut r = PlantRobot::<f64>::initial(&plan, 0);
        let (x0, y0, th0) = (r.pos[0], r.pos[1], r.th);
        let (w0l, w0r) = (r.wl, r.wr);
        r.cmd.wl = wl;
        r.cmd.wr = wr;
        for k in 1..=60 {
            plant_advance(&plan, &mut r, false);
            let t = k as f64 * dt;
            let (al, ar) = (turned(w0l, wl, t), turned(w0r, wr, t));
            let angle = rw * (ar - al) / axle;
            assert!((r.th - th0 - angle).abs() < 1e-12, "sample {k}: heading");
            if wl == wr {
                let dist = rw * 0.5 * (al + ar);
                let moved = (r.pos[0] - x0).hypot(r.pos[1] - y0);
                assert!(
                    (moved - dist).abs() < 1e-12,
                    "sample {k}: {moved} vs {dist}"
                );
                assert!((r.wl - (wl + (w0l - wl) * (-t / tau).exp())).abs() < 1e-12);
            }
        }
    }
}

/// Truth: one frame of camera latency plus one of command latency is the same loop as two
/// frames of camera latency (either way the command acting over [t_k, t_k+1) comes from the
/// frame captured at k - 2, against the reference of that frame's time): every true pose
/// equal to the bit, with the lab's noise, drops and camera velocity. (Not across a topology
/// switch: the topology is the one of the sample the agent computes in, one sample apart.)
#[test]
fn camera_and_radio_latency_add_up() {
    let mut a = preset("set1").unwrap();
    a.noise.latency_frames = 1;
    a.robot.command_latency_frames = 1;
    let mut b = a.clone();
    b.noise.latency_frames = 2;
    b.robot.command_latency_frames = 0;
    let (ra, rb) = (
        simulate(&a.validate().unwrap()),
        simulate(&b.validate().unwrap()),
    );
    for (x, y) in ra.samples.iter().zip(&rb.samples) {
        assert_eq!(x.pos, y.pos);
        assert_eq!(x.th, y.th);
    }
    let mut c = a.clone();
    c.robot.command_latency_frames = 2;
    let rc = simulate(&c.validate().unwrap());
    assert_ne!(
        ra.samples.last().unwrap().pos,
        rc.samples.last().unwrap().pos
    );
}
