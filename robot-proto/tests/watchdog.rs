//! The firmware's rules, each from its statement in docs/robot-protocol.md: obey the newest
//! valid command for its time-to-live and no longer; ignore an old or repeated sequence
//! (unless the watchdog fired: then the host may have restarted); clip to the motors' limit.

use robot_proto::{encode, flags, Command, Decoder, Firmware, Report, Wheels, MAX_FRAME};

fn cmd(seq: u32, l: i32, r: i32, ttl: u16) -> Command {
    Command {
        seq,
        left_mrad_s: l,
        right_mrad_s: r,
        ttl_ms: ttl,
    }
}

/// Feeds one command's frame at `now`; the report it answered with, if any.
fn send(fw: &mut Firmware, c: &Command, now: u32) -> Option<Report> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(c, &mut out);
    let mut reply = None;
    for &b in &out[..n] {
        if let Some((f, m)) = fw.feed(b, now, || (11, -11), 3900) {
            let mut d = Decoder::<Report>::new();
            reply = f[..m].iter().find_map(|&b| d.push(b)).map(|r| r.unwrap());
        }
    }
    reply
}

fn w(l: i32, r: i32) -> Wheels {
    Wheels {
        left_mrad_s: l,
        right_mrad_s: r,
    }
}

#[test]
fn a_command_holds_for_its_time_to_live_then_the_wheels_stop() {
    let mut fw = Firmware::new(10_000);
    let r = send(&mut fw, &cmd(1, 500, 600, 100), 1000).expect("answered");
    assert_eq!(
        (r.seq, r.left_counts, r.right_counts, r.battery_mv),
        (1, 11, -11, 3900)
    );
    assert_eq!(r.flags, 0);
    assert_eq!(fw.wheels(1000), w(500, 600));
    assert_eq!(fw.wheels(1099), w(500, 600));
    assert_eq!(fw.wheels(1100), w(0, 0));
    // the next report says the watchdog stopped the wheels
    let r = send(&mut fw, &cmd(2, 1, 1, 100), 1200).unwrap();
    assert_eq!(r.flags & flags::WATCHDOG, flags::WATCHDOG);
}

#[test]
fn the_watchdog_fires_without_the_motor_loop_asking() {
    // no wheels() call in between: the lapse is judged when the next frame comes
    let mut fw = Firmware::new(10_000);
    send(&mut fw, &cmd(5, 500, 500, 50), 0).unwrap();
    let r = send(&mut fw, &cmd(6, 1, 1, 50), 80).unwrap();
    assert_eq!(r.flags & flags::WATCHDOG, flags::WATCHDOG);
}

#[test]
fn an_older_or_repeated_sequence_is_ignored_while_a_command_holds() {
    let mut fw = Firmware::new(10_000);
    send(&mut fw, &cmd(10, 500, 500, 100), 0).unwrap();
    assert!(send(&mut fw, &cmd(10, -500, -500, 100), 10).is_none());
    assert!(send(&mut fw, &cmd(9, -500, -500, 100), 20).is_none());
    assert_eq!(fw.wheels(30), w(500, 500));
    // wrapping: u32::MAX is older than 10 ... but 11 is newer
    assert!(send(&mut fw, &cmd(u32::MAX, 0, 0, 100), 40).is_none());
    assert!(send(&mut fw, &cmd(11, 7, 7, 100), 50).is_some());
    assert_eq!(fw.wheels(60), w(7, 7));
}

#[test]
fn after_the_watchdog_any_sequence_is_taken_but_not_after_a_stop() {
    let mut fw = Firmware::new(10_000);
    send(&mut fw, &cmd(100, 500, 500, 100), 0).unwrap();
    // the host restarted and counts from 0: refused while the old command holds ...
    assert!(send(&mut fw, &cmd(0, 300, 300, 100), 50).is_none());
    // ... taken once it lapsed
    assert!(send(&mut fw, &cmd(1, 300, 300, 100), 150).is_some());
    assert_eq!(fw.wheels(160), w(300, 300));
    // a deliberate stop (time-to-live 0) stops at once, and an older frame stays refused
    assert!(send(&mut fw, &cmd(2, 0, 0, 0), 170).is_some());
    assert_eq!(fw.wheels(170), w(0, 0));
    assert!(send(&mut fw, &cmd(1, 300, 300, 100), 400).is_none());
    assert_eq!(fw.wheels(400), w(0, 0));
}

#[test]
fn time_to_live_is_capped_and_speeds_are_clipped() {
    let mut fw = Firmware::new(1_000);
    let r = send(&mut fw, &cmd(1, 5_000, -5_000, u16::MAX), 0).unwrap();
    assert_eq!(r.flags & flags::CLIPPED, flags::CLIPPED);
    assert_eq!(fw.wheels(999), w(1_000, -1_000));
    assert_eq!(fw.wheels(1_000), w(0, 0)); // MAX_TTL_MS = 1000
}

#[test]
fn bad_frames_are_counted_and_reported_once() {
    let mut fw = Firmware::new(1_000);
    for b in [1u8, 2, 3, 0, 9, 9, 0] {
        assert!(fw.feed(b, 0, || (0, 0), 0).is_none());
    }
    assert_eq!(fw.bad_frames(), 2);
    let r = send(&mut fw, &cmd(1, 0, 0, 10), 0).unwrap();
    assert_eq!(r.flags, flags::BAD_FRAMES);
    let r = send(&mut fw, &cmd(2, 0, 0, 10), 1).unwrap();
    assert_eq!(r.flags, 0);
}

#[test]
fn the_clock_wraps() {
    let mut fw = Firmware::new(1_000);
    let t0 = u32::MAX - 10;
    send(&mut fw, &cmd(1, 100, 100, 50), t0).unwrap();
    assert_eq!(fw.wheels(t0.wrapping_add(49)), w(100, 100));
    assert_eq!(fw.wheels(t0.wrapping_add(50)), w(0, 0));
}
