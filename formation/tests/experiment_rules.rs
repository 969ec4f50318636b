//! The experiment file's rules that a plausible bug would break silently: names the file
//! format uses, the presets the paper defines (Table 3's six switch pairs, not more), the
//! per-robot lists that must have one entry per robot, and which start state a plant takes.
//! The truth is the paper's experiment list and the file format docs/file-formats.md documents.

use formation::experiment::{
    parse, preset, to_toml, ControllerKind, InitialFile, PerturbationFile, PlantKind,
};
use formation::topology::Topology;

/// Truth: the names are the file format's (what `controller = "..."` and `plant = "..."`
/// take), and each reads back as itself.
#[test]
fn kinds_are_named_as_the_file_writes_them() {
    for (c, name) in [
        (ControllerKind::Proposed, "proposed"),
        (ControllerKind::Tracking, "tracking"),
        (ControllerKind::Ren, "ren"),
    ] {
        assert_eq!(c.name(), name);
        let mut f = preset("set1").unwrap();
        f.controller = c;
        let text = to_toml(&f);
        assert!(text.contains(&format!("controller = \"{name}\"")), "{text}");
        assert_eq!(parse(&text).unwrap().controller, c);
    }
    for (p, name) in [
        (PlantKind::Ddr, "ddr"),
        (PlantKind::DoubleIntegrator, "double-integrator"),
    ] {
        assert_eq!(p.name(), name);
    }
}

/// Truth: Table 3 has the six ordered pairs of distinct topologies among full, ring, tree,
/// each switching at 30 s with robot 1 held still over (29.5, 30.5); nothing else is a preset.
#[test]
fn the_switch_presets_are_table_3s_six_pairs() {
    let kinds = ["full", "ring", "tree"];
    for a in kinds {
        for b in kinds {
            let name = format!("set3-{a}-{b}");
            let Some(f) = preset(&name) else {
                assert_eq!(a, b, "{name} missing");
                continue;
            };
            assert_ne!(a, b, "{name} should not exist");
            let e = f.validate().unwrap();
            let seg = &e.schedule.segments;
            assert_eq!(seg.len(), 2, "{name}");
            assert_eq!((seg[0].start_s, seg[1].start_s), (0.0, 30.0), "{name}");
            assert_eq!(seg[0].topology, Topology::from_kind(a).unwrap(), "{name}");
            assert_eq!(seg[1].topology, Topology::from_kind(b).unwrap(), "{name}");
            let p = &e.perturbations;
            assert_eq!(p.len(), 1);
            assert_eq!(
                (p[0].robot, p[0].start_s, p[0].end_s),
                (0, 29.5, 30.5),
                "{name}"
            );
        }
    }
    for bad in [
        "set3-full-star",
        "set3-mesh-ring",
        "set3-full",
        "set3-",
        "set6",
        "Set1",
    ] {
        assert!(preset(bad).is_none(), "{bad}");
    }
    // set3 itself: Table 2's tree -> ring -> full
    let e = preset("set3").unwrap().validate().unwrap();
    let kinds: Vec<_> = e
        .schedule
        .segments
        .iter()
        .map(|s| (s.start_s, s.topology.name()))
        .collect();
    assert_eq!(kinds, [(0.0, "tree"), (20.94, "ring"), (41.88, "full")]);
}

/// Truth: `trajectory.slots` needs one angle per robot: n are taken as given, n - 1 are
/// refused by key, extra ones are ignored.
#[test]
fn slots_need_one_angle_per_robot() {
    let mut f = preset("set1").unwrap();
    let n = f.agents;
    f.trajectory.slots = Some(vec![0.1, 0.2, 0.3, 0.4]);
    let e = f.validate().unwrap();
    assert_eq!(e.reference.slots, [0.1, 0.2, 0.3, 0.4]);
    f.trajectory.slots = Some(vec![0.1; n - 1]);
    assert_eq!(f.validate().unwrap_err().key, "trajectory.slots");
    f.trajectory.slots = Some(vec![0.5; n + 2]);
    assert_eq!(f.validate().unwrap().reference.slots, vec![0.5; n]);
}

/// Truth: a DDR starts from heading and speed, a double integrator from velocity; giving one
/// the other's start is refused by key, not ignored.
#[test]
fn each_plant_takes_its_own_start_state() {
    let mut f = preset("set1").unwrap();
    f.initial = vec![InitialFile {
        position: vec![0.9, 0.0],
        velocity: None,
        heading: None,
        speed: Some(0.05),
    }];
    let e = f.validate().unwrap();
    assert_eq!(e.initial[0].speed, 0.05);
    // (a DDR's velocity is its speed along its heading)
    let (sn, cs) = e.initial[0].heading.sin_cos();
    assert!((e.initial[0].velocity[0] - 0.05 * cs).abs() < 1e-15);
    assert!((e.initial[0].velocity[1] - 0.05 * sn).abs() < 1e-15);
    // and with a heading of its own (the default is tangent: pi/2 here)
    let mut g = f.clone();
    g.initial[0].heading = Some(0.7);
    let e = g.validate().unwrap();
    let want = [0.05 * 0.7f64.cos(), 0.05 * 0.7f64.sin()];
    assert_eq!(e.initial[0].heading, 0.7);
    assert!((e.initial[0].velocity[0] - want[0]).abs() < 1e-15);
    assert!((e.initial[0].velocity[1] - want[1]).abs() < 1e-15);
    f.plant = PlantKind::DoubleIntegrator;
    assert_eq!(f.validate().unwrap_err().key, "initial[0].heading");
    f.initial[0].speed = None;
    f.initial[0].heading = Some(1.0);
    assert_eq!(f.validate().unwrap_err().key, "initial[0].heading");
    f.initial[0].heading = None;
    f.initial[0].velocity = Some(vec![0.01, 0.02]);
    let e = f.validate().unwrap();
    assert_eq!(
        (e.initial[0].velocity[0], e.initial[0].velocity[1]),
        (0.01, 0.02)
    );
    f.plant = PlantKind::Ddr;
    assert_eq!(f.validate().unwrap_err().key, "initial[0].velocity");
}

/// Truth by hand: set1's slot 1 at t = 0 is (0.7 + 0.2, 0) moving at 0.1 rad/s, so at
/// (0, 0.09) m/s. Starting on the slots gives each plant that state in its own form: a DDR
/// heading pi/2 at 0.09 m/s, a double integrator the velocity itself (before, a double
/// integrator was given a heading and refused its own start).
#[test]
fn a_start_on_the_slots_takes_each_plants_form() {
    for plant in [PlantKind::Ddr, PlantKind::DoubleIntegrator] {
        let mut f = preset("set1").unwrap();
        f.plant = plant;
        f.start_at_slots(false).unwrap();
        let e = f.validate().unwrap_or_else(|e| panic!("{plant:?}: {e:?}"));
        let i = &e.initial[0];
        assert!((i.position[0] - 0.9).abs() < 1e-15 && i.position[1].abs() < 1e-15);
        assert!(i.velocity[0].abs() < 1e-15 && (i.velocity[1] - 0.09).abs() < 1e-15);
        if plant == PlantKind::Ddr {
            assert!((i.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
            assert!((i.speed - 0.09).abs() < 1e-15);
        }
    }
}

/// Truth: docs/file-formats.md's experiment.toml: a robot the file gives no `[[initial]]` starts
/// 4 cm off its slot at 2.4 i rad from +x (robot i, 1-based), with the slot's velocity;
/// slot i of set1 at t = 0 is 0.7 (1, 0) + 0.2 (cos phi_i, sin phi_i), phi_i = pi (i - 1) / 2.
#[test]
fn a_robot_left_out_of_initial_starts_4_cm_off_its_slot() {
    let mut f = preset("set1").unwrap();
    f.initial.clear();
    let e = f.validate().unwrap();
    for (k, st) in e.initial.iter().enumerate() {
        let (i, phi) = ((k + 1) as f64, std::f64::consts::FRAC_PI_2 * k as f64);
        let slot = [0.7 + 0.2 * phi.cos(), 0.2 * phi.sin()];
        let want = [
            slot[0] + 0.04 * (2.4 * i).cos(),
            slot[1] + 0.04 * (2.4 * i).sin(),
        ];
        let off = (st.position[0] - want[0]).hypot(st.position[1] - want[1]);
        assert!(off < 1e-12, "robot {i}: {:?} vs {want:?}", st.position);
        // moving as its slot moves at t = 0: the slot's velocity by a central difference
        // of its positions (error O(h^2), ~1e-11 here)
        let h = 1e-4;
        let (a, b) = (
            e.reference.desired(k, h).pos,
            e.reference.desired(k, -h).pos,
        );
        let v = [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)];
        assert!(
            (st.speed - v[0].hypot(v[1])).abs() < 1e-9,
            "robot {i}: {st:?} {v:?}"
        );
        assert!(
            (st.heading - v[1].atan2(v[0])).abs() < 1e-8,
            "robot {i}: {st:?}"
        );
        for d in 0..2 {
            assert!(
                (st.velocity[d] - v[d]).abs() < 1e-9,
                "robot {i}: {st:?} {v:?}"
            );
        }
    }
}

/// Truth: docs/file-formats.md's experiment.toml: 1 to 4096 robots; 0 and 4097 are refused
/// naming `agents`, before anything else is looked at.
#[test]
fn the_number_of_robots_is_bounded_on_both_sides() {
    for (n, ok) in [(0usize, false), (1, true), (4096, true), (4097, false)] {
        let mut f = preset("set1").unwrap();
        f.set_agents(n);
        match f.validate() {
            Ok(e) => assert!(ok && e.n == n, "{n} robots taken"),
            Err(err) => {
                assert!(!ok, "{n} robots refused: {err}");
                assert!(err.to_string().contains("agents"), "{n}: {err}");
            }
        }
    }
}

/// Truth: docs/file-formats.md's experiment.toml: a `[robot]` key left out takes its documented
/// default (wheel radius 0.05 m, axle 0.20 m, wheel limit 6.9 rad/s, v_min 0.001 m/s).
#[test]
fn robot_keys_left_out_take_their_documented_defaults() {
    let full = to_toml(&preset("set1").unwrap());
    for (key, want) in [
        ("wheel_radius", 0.05),
        ("axle_length", 0.20),
        ("max_wheel_speed", 6.9),
        ("min_speed", 1e-3),
    ] {
        let text: String = full
            .lines()
            .filter(|l| !l.trim_start().starts_with(&format!("{key} =")))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(text.len(), full.len(), "{key} was in the file");
        let e = parse(&text).unwrap().validate().unwrap();
        let got = match key {
            "wheel_radius" => e.robot.wheel_radius,
            "axle_length" => e.robot.axle_length,
            "max_wheel_speed" => e.robot.max_wheel_speed,
            _ => e.robot.min_speed,
        };
        assert_eq!(got, want, "{key}");
    }
}

/// Truth: docs/file-formats.md's controllers: `proposed` is eq. 2-4 with the file's four gains; `tracking`
/// is eq. 3 alone, so its consensus gains are zero whatever the file says.
#[test]
fn the_gains_reach_the_experiment_and_tracking_drops_the_consensus() {
    let mut f = preset("set1").unwrap();
    f.gains.alpha = 0.11;
    f.gains.beta = 0.22;
    f.gains.gamma = 0.33;
    f.gains.delta = 0.44;
    let e = f.validate().unwrap();
    let g = e.gains;
    assert_eq!(
        (g.alpha, g.beta, g.gamma, g.delta),
        (0.11, 0.22, 0.33, 0.44)
    );
    f.controller = ControllerKind::Tracking;
    let g = f.validate().unwrap().gains;
    assert_eq!((g.alpha, g.beta, g.gamma, g.delta), (0.11, 0.22, 0.0, 0.0));
}

/// Truth: robots are numbered 1..=n: a perturbation of robot n is taken, of robot 0 or n + 1
/// refused by its key.
#[test]
fn a_perturbation_names_a_robot_of_the_experiment() {
    let mut f = preset("set1").unwrap();
    let n = f.validate().unwrap().n;
    for (robot, ok) in [(0, false), (1, true), (n, true), (n + 1, false)] {
        f.perturbation = vec![PerturbationFile {
            robot,
            start_s: 1.0,
            end_s: 2.0,
        }];
        match f.validate() {
            Ok(e) => assert!(ok, "robot {robot} taken: {:?}", e.n),
            Err(e) => {
                assert!(!ok, "robot {robot} refused: {e:?}");
                assert_eq!(e.key, "perturbation[0].robot");
            }
        }
    }
}

/// Truth: `[safety]` with no keys is the documented defaults (`SafetyParams::LAB`, docs/file-formats.md's
/// experiment file), and it turns the filter on; without the section it is off.
#[test]
fn an_empty_safety_section_takes_the_defaults() {
    let base = formation::experiment::to_toml(&formation::experiment::preset("set1").unwrap());
    let off = formation::experiment::parse(&base)
        .unwrap()
        .validate()
        .unwrap();
    assert!(off.safety.is_none());
    let on = formation::experiment::parse(&format!("{base}\n[safety]\n")).unwrap();
    let lab = formation::safety::SafetyParams::LAB;
    assert_eq!(on.validate().unwrap().safety, Some(lab));
    assert_eq!(
        (
            lab.radius_m,
            lab.projection_m,
            lab.gamma,
            lab.sensing_radius_m,
            lab.margin_m
        ),
        (0.15, 0.02, 0.1, 1.0, 0.005)
    );
}

/// Truth: the topology schedule's segments must start in strictly increasing order (the
/// file format's rule): a segment starting with or before the one before it is refused by
/// its own key, whichever segment it is.
#[test]
fn topology_segments_must_start_in_increasing_order() {
    let seg = |start_s: f64, kind: &str| formation::experiment::TopologyFile {
        start_s,
        kind: kind.into(),
        adjacency: None,
    };
    for (starts, bad) in [
        ([0.0, 10.0, 10.0], 2),
        ([0.0, 10.0, 5.0], 2),
        ([0.0, 0.0, 20.0], 1),
    ] {
        let mut f = preset("set1").unwrap();
        f.topology = vec![
            seg(starts[0], "ring"),
            seg(starts[1], "full"),
            seg(starts[2], "tree"),
        ];
        let e = f.validate().unwrap_err();
        assert_eq!(e.key, format!("topology[{bad}].start_s"), "{starts:?}");
        assert!(
            e.reason.contains("increasing order"),
            "{starts:?}: {}",
            e.reason
        );
    }
    let mut f = preset("set1").unwrap();
    f.topology = vec![seg(0.0, "ring"), seg(10.0, "full"), seg(20.0, "tree")];
    assert_eq!(f.validate().unwrap().schedule.segments.len(), 3);
}

/// Truth: a TOML syntax error names the line and column of the offending character, both
/// counted from 1 by hand in the text (`@` is the 5th character of `b = @`, the 12th of
/// `long_key = @`).
#[test]
fn a_syntax_error_names_its_line_and_column() {
    type Any = std::collections::BTreeMap<String, i64>;
    for (text, at) in [
        ("a = 1\nb = @\n", "at line 2, column 5"),
        ("a = 1\n\nlong_key = @\n", "at line 3, column 12"),
        ("a = @\n", "at line 1, column 5"),
    ] {
        let e = formation::experiment::parse_toml::<Any>(text).unwrap_err();
        assert_eq!(e.key, "(file)");
        assert!(e.reason.contains(at), "{text:?}: {}", e.reason);
    }
}

/// Truth: docs/file-formats.md's rule, a centre either through waypoints or on a circle: waypoints with
/// the circle's radius, or its rate, or both, are refused by the waypoints' key; waypoints
/// alone are taken.
#[test]
fn waypoints_take_no_circle_key() {
    let mut f = preset("set1").unwrap();
    f.trajectory.waypoints = Some(vec![vec![0.0, 0.0, 0.0], vec![1.0, 1.0, 1.0]]);
    for (radius, rate, ok) in [
        (None, None, true),
        (Some(0.5), None, false),
        (None, Some(0.3), false),
        (Some(0.5), Some(0.3), false),
    ] {
        f.trajectory.centre_radius = radius;
        f.trajectory.centre_rate = rate;
        match f.validate() {
            Ok(_) => assert!(ok, "{radius:?} {rate:?} taken"),
            Err(e) => {
                assert!(!ok, "{radius:?} {rate:?} refused: {e:?}");
                assert_eq!(e.key, "trajectory.waypoints");
            }
        }
    }
}

/// Truth: docs/file-formats.md's rule that the waypoints' times increase strictly (a spline through them
/// is a function of time): a time going back, or repeated, is refused by the row that breaks
/// the order; increasing times are taken.
#[test]
fn waypoint_times_must_increase_strictly() {
    let mut f = preset("set1").unwrap();
    f.trajectory.centre_radius = None;
    f.trajectory.centre_rate = None;
    for (times, bad_row) in [
        ([0.0, 1.0, 2.0], None),
        ([0.0, 2.0, 1.0], Some(2)),
        ([0.0, 1.0, 1.0], Some(2)),
        ([1.0, 0.5, 2.0], Some(1)),
    ] {
        let rows = times.iter().map(|&t| vec![t, t, -t]).collect();
        f.trajectory.waypoints = Some(rows);
        match (f.validate(), bad_row) {
            (Ok(_), None) => {}
            (Err(e), Some(k)) => {
                assert_eq!(e.key, format!("trajectory.waypoints[{k}]"), "{times:?}");
                assert!(e.reason.contains("increase"), "{times:?}: {}", e.reason);
            }
            (r, want) => panic!("{times:?}: {r:?}, wanted the refusal of row {want:?}"),
        }
    }
}

/// Truth: the `swap` preset as its documentation states it, from its own trajectory keys:
/// a fixed centre c (the circle's radius is 0), radius r = radius + radius_amplitude at
/// t = 0, default slots at theta0 + 2 pi j / 4; robot i starts at rest on slot i + 2 (mod 4),
/// the one opposite its own, facing c: its heading's direction is (c - p) / |c - p|.
#[test]
fn the_swap_starts_each_robot_opposite_its_slot_facing_the_centre() {
    let f = preset("swap").unwrap();
    let tr = &f.trajectory;
    assert_eq!(tr.centre_radius, Some(0.0));
    assert!(tr.slots.is_none(), "the truth below is the default slots");
    let c = tr.centre.clone().unwrap_or(vec![0.0, 0.0]);
    let r = tr.radius + tr.radius_amplitude;
    assert_eq!(f.initial.len(), 4);
    for (i, ini) in f.initial.iter().enumerate() {
        let a = tr.theta0 + std::f64::consts::FRAC_PI_2 * ((i + 2) % 4) as f64;
        let p = &ini.position;
        let want = [c[0] + r * a.cos(), c[1] + r * a.sin()];
        assert!(
            (p[0] - want[0]).abs() < 1e-12 && (p[1] - want[1]).abs() < 1e-12,
            "robot {i}: at {p:?}, wanted {want:?}"
        );
        let h = ini.heading.expect("a DDR start has a heading");
        let to_c = [(c[0] - p[0]) / r, (c[1] - p[1]) / r];
        assert!(
            (h.cos() - to_c[0]).abs() < 1e-12 && (h.sin() - to_c[1]).abs() < 1e-12,
            "robot {i}: heading {h} does not face the centre"
        );
        assert_eq!(ini.speed, Some(0.0), "robot {i}");
    }
}
