//! robots.toml's rules, and the mapping of the controller's wheel speeds onto a robot's own
//! wheels. Truth: the closed forms of eq. 35 (v = R (wr + wl) / 2, omega = R (wr - wl) / L)
//! worked by hand, and the file's rules as docs/file-formats.md states them.

use robot_link::config::{ProtocolKind, RobotsFile};

fn example() -> String {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/robots.toml"
    ))
    .unwrap()
}

#[test]
fn the_example_file_is_valid_and_covers_four_robots() {
    let f = RobotsFile::parse(&example(), Some(4)).unwrap();
    assert_eq!(f.robot.len(), 4);
    assert_eq!(f.link.ttl_ms, 150);
    assert_eq!(f.robot(4).unwrap().protocol, ProtocolKind::Epuck2);
    assert_eq!(f.robot(2).unwrap().right_sign, -1);
    assert_eq!(f.robot(3).unwrap().pulses_per_rev, 937); // the default
    assert_eq!(f.robot(3).unwrap().baud, 115_200);
}

/// (text edit, the key the error must name)
#[test]
fn each_mistake_is_named_by_its_key() {
    let base = example();
    let cases: Vec<(String, &str)> = vec![
        (base.replace("ttl_ms = 150", "ttl_ms = 5"), "link.ttl_ms"),
        (base.replace("ttl_ms = 150", "ttl_ms = 150\nspeed = 3"), "link.speed"),
        (base.replace("number = 2", "number = 1"), "robot[1].number"),
        (base.replace("/dev/rfcomm1", "/dev/rfcomm0"), "robot[1].port"),
        (base.replace("right_sign = -1", "right_sign = 2"), "robot[1].right_sign"),
        (base.replace("baud = 115200", "baud = 0"), "robot[0].baud"),
        (base.replacen("wheel_radius = 0.05", "wheel_radius = 0.0", 1), "robot[0].wheel_radius"),
        (base.replace("pulses_per_rev = 1000", "pulses_per_rev = 937"), "robot[3].pulses_per_rev"),
        (base.replace("max_wheel_speed = 6.283", "max_wheel_speed = 9.0"), "robot[3].max_wheel_speed"),
        (base.replace("protocol = \"fm\"\nwheel_radius = 0.05\naxle_length = 0.20\nmax_wheel_speed = 6.9\n\n#", "protocol = \"serial\"\nwheel_radius = 0.05\naxle_length = 0.20\nmax_wheel_speed = 6.9\n\n#"), "robot[2].protocol"),
        ("[link]\nttl_ms = 100\n".to_string(), "robot"),
    ];
    for (text, key) in cases {
        assert_ne!(text, base, "the edit for {key} applies");
        let e = RobotsFile::parse(&text, None).unwrap_err();
        assert_eq!(e.key, key, "{e}");
    }
    // against the experiment: every robot 1..=n has a port, no other robot is listed
    assert_eq!(RobotsFile::parse(&base, Some(5)).unwrap_err().key, "robot");
    assert_eq!(
        RobotsFile::parse(&base, Some(3)).unwrap_err().key,
        "robot[3].number"
    );
}

#[test]
fn the_same_robot_gets_the_same_wheel_speeds() {
    let f = RobotsFile::parse(&example(), None).unwrap();
    let r = f.robot(1).unwrap();
    let (w, clipped) = r.wheels_for(1.5, 2.5, 0.05, 0.20);
    assert!(!clipped);
    assert!(
        (w[0] - 1.5).abs() < 1e-12 && (w[1] - 2.5).abs() < 1e-12,
        "{w:?}"
    );
}

#[test]
fn another_robot_drives_the_speed_and_turn_rate_meant() {
    let f = RobotsFile::parse(&example(), None).unwrap();
    let e = f.robot(4).unwrap(); // 20.5 mm wheels, 53 mm axle
                                 // meant: model R = 0.05, L = 0.2, wl = 1, wr = 2 -> v = 0.075 m/s, omega = 0.25 rad/s
    let (w, clipped) = e.wheels_for(1.0, 2.0, 0.05, 0.20);
    assert!(!clipped);
    // by hand: wl = (v - omega L'/2) / R' = (0.075 - 0.25*0.0265)/0.0205 = 3.335365...
    assert!((w[0] - (0.075 - 0.25 * 0.0265) / 0.0205).abs() < 1e-12);
    assert!((w[1] - (0.075 + 0.25 * 0.0265) / 0.0205).abs() < 1e-12);
    // and back again
    let m = e.model_wheels(w, 0.05, 0.20);
    assert!((m[0] - 1.0).abs() < 1e-12 && (m[1] - 2.0).abs() < 1e-12);
}

#[test]
fn beyond_the_motors_limit_both_wheels_scale_down_together_and_signs_apply() {
    let f = RobotsFile::parse(&example(), None).unwrap();
    let r = f.robot(2).unwrap(); // right motor reversed, limit 6.9
    let (w, clipped) = r.wheels_for(6.0, 12.0, 0.05, 0.20);
    assert!(clipped);
    // scaled by 6.9 / 12: the ratio (the path's curvature) is kept
    assert!((w[0] - 6.0 * 6.9 / 12.0).abs() < 1e-12);
    assert!((w[1] + 6.9).abs() < 1e-12);
}
