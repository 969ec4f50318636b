//! The two protocols' bytes and the emulated robots behind them. Truth: the e-puck2's
//! binary commands as GCtronic's advanced sercom v2 documents them (negated ASCII letter,
//! 16-bit little-endian arguments, 0 ends a request; -'Q' answers two step counters, -'b'
//! the battery), worked by hand; the motor lag's closed form.

use robot_link::config::RobotsFile;
use robot_link::emulator::{Emulated, Motor};
use robot_link::protocol::{for_kind, Reply};
use std::f64::consts::TAU;

fn file() -> RobotsFile {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/robots.toml"
    ))
    .unwrap();
    RobotsFile::parse(&text, None).unwrap()
}

#[test]
fn an_e_puck2_request_is_the_documented_bytes() {
    let mut p = for_kind(robot_link::config::ProtocolKind::Epuck2);
    let mut out = vec![];
    // 500 and -250 steps/s (1000 steps per revolution)
    p.request(7, [TAU * 0.5, -TAU * 0.25], 150, &mut out);
    // -'D' = 256 - 68, 500 = 0x01F4, -250 = 0xFF06, -'Q' = 256 - 81, -'b' = 256 - 98, end
    assert_eq!(out, vec![188, 0xF4, 0x01, 0x06, 0xFF, 175, 158, 0]);
    // its answer: steps 16 and -16, battery 3600
    let mut got = None;
    for b in [0x10, 0x00, 0xF0, 0xFF, 0x10, 0x0E] {
        got = got.or(p.feed(b));
    }
    let want = Reply {
        seq: 7,
        counts: [16, -16],
        flags: 0,
        battery: 3600,
    };
    assert_eq!(got, Some(Ok(want)));
    // bytes nobody asked for are noise
    assert_eq!(p.feed(1), Some(Err(())));
    // the 16-bit counters wrap on the robot (32.768 turns) and are unwrapped here:
    // 32760 -> -32766 is 10 steps forward
    let mut q = for_kind(robot_link::config::ProtocolKind::Epuck2);
    let mut counts = vec![];
    for raw in [32760i16, -32766] {
        q.request(1, [0.0; 2], 150, &mut vec![]);
        let mut bytes = raw.to_le_bytes().to_vec();
        bytes.extend_from_slice(&0i16.to_le_bytes());
        bytes.extend_from_slice(&[0, 0]);
        for b in bytes {
            if let Some(Ok(r)) = q.feed(b) {
                counts.push(r.counts[0]);
            }
        }
    }
    assert_eq!(counts, vec![32760, 32770]);
    // speeds beyond the motors' 1000 steps/s are sent as the limit
    out.clear();
    p.request(8, [100.0, -100.0], 150, &mut out);
    assert_eq!(&out[1..5], &[0xE8, 0x03, 0x18, 0xFC]);
}

/// Host and emulated robot talk: what the host sends is what the robot's motors get, the
/// robot's counts come back.
fn round_trip(robot: usize) {
    let f = file();
    let cfg = f.robot(robot).unwrap();
    let mut host = for_kind(cfg.protocol);
    let mut emu = Emulated::new(cfg, 0.0);
    emu.motor.angle = [TAU, -TAU / 2.0]; // one turn forward, half a turn back
    let mut out = vec![];
    host.request(41, [2.0, -1.0], 150, &mut out);
    let mut reply = None;
    for &b in &out {
        if let Some(r) = emu.feed(b, 1000) {
            for b in r {
                reply = reply.or(host.feed(b));
            }
        }
    }
    let r = reply.expect("answered").unwrap();
    assert_eq!(r.seq, 41);
    // a counter counts whole pulses: floor(angle / 2 pi * ppr)
    let ppr = cfg.pulses_per_rev as f64;
    assert_eq!(r.counts, [ppr as i64, (-ppr / 2.0).floor() as i64]);
    // zero lag: the wheels are the command (e-puck2: to its 1-step/s resolution)
    let w = emu.advance(0.01, 1001);
    let tol = TAU / 1000.0;
    assert!(
        (w[0] - 2.0).abs() < tol && (w[1] + 1.0).abs() < tol,
        "{w:?}"
    );
}

#[test]
fn the_project_protocol_reaches_the_emulated_robot_and_back() {
    round_trip(1);
}

#[test]
fn the_e_puck2_protocol_reaches_the_emulated_robot_and_back() {
    round_trip(4);
}

#[test]
fn the_emulated_project_robot_stops_after_the_time_to_live_the_e_puck2_does_not() {
    let f = file();
    for (robot, stops) in [(1, true), (4, false)] {
        let cfg = f.robot(robot).unwrap();
        let mut host = for_kind(cfg.protocol);
        let mut emu = Emulated::new(cfg, 0.0);
        let mut out = vec![];
        host.request(1, [3.0, 3.0], 150, &mut out);
        for &b in &out {
            emu.feed(b, 0);
        }
        assert!(emu.advance(0.01, 149)[0] > 2.9);
        let late = emu.advance(0.01, 150)[0];
        assert_eq!(late == 0.0, stops, "robot {robot}: {late}");
    }
}

#[test]
fn the_motor_lag_is_the_first_order_closed_form() {
    // from rest towards T: w(t) = T (1 - e^(-t/tau)), angle(t) = T (t - tau (1 - e^(-t/tau)))
    let (tau, target, t) = (0.02, 4.0, 0.05);
    let mut fine = Motor::new(tau);
    for _ in 0..50 {
        fine.advance(t / 50.0, [target, -target]);
    }
    let mut one = Motor::new(tau);
    one.advance(t, [target, -target]);
    let e = (-t / tau).exp();
    for m in [&fine, &one] {
        assert!((m.w[0] - target * (1.0 - e)).abs() < 1e-12);
        assert!((m.angle[0] - target * (t - tau * (1.0 - e))).abs() < 1e-12);
        assert!((m.angle[1] + target * (t - tau * (1.0 - e))).abs() < 1e-12);
    }
    // 937 pulses per revolution: one turn is 937 counts, a hair less is 936
    let mut m = Motor::new(0.0);
    m.angle = [TAU, TAU * (1.0 - 1e-9)];
    assert_eq!(m.counts(937), [937, 936]);
}
