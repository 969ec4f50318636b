//! Closed-loop truths a bug would break: a DDR placed exactly on a constant-curvature
//! reference follows it exactly, and the perturbation holds a robot over exactly the samples
//! the rule says.

use formation::experiment::{preset, InitialFile};
use formation::sensing::NoiseParams;
use formation::sim::{simulate, Plan};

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
