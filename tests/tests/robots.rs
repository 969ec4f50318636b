//! The robot link, end to end, on pseudo-terminals: `supervisor run --robots` with the
//! plant hosting emulated robots at the far end of each serial line (the closed loop through
//! `robot-link`, the protocol and the line), and with a live camera and `robot-link
//! emulate` as the robots (the faults: a port unplugged and back, a noisy line, a robot
//! that stops answering, a slow one, the link killed).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use system_tests::*;

/// robots.toml for set1's four robots (the experiment's own wheels: 5 cm, 20 cm axle), in
/// `dir`; robot 1 may be an e-puck2 (its own wheels: 20.5 mm, 53 mm axle, 1000 steps/rev).
fn robots_toml(dir: &Path, epuck_first: bool) -> String {
    let mut s = String::from("[link]\nttl_ms = 150\nlost_after_ms = 400\nreconnect_ms = 200\n");
    for i in 1..=4 {
        let port = dir.join(format!("robot{i}"));
        let body = if i == 1 && epuck_first {
            "protocol = \"epuck2\"\nwheel_radius = 0.0205\naxle_length = 0.053\nmax_wheel_speed = 6.283\npulses_per_rev = 1000\n"
        } else {
            "protocol = \"fm\"\nwheel_radius = 0.05\naxle_length = 0.20\nmax_wheel_speed = 6.9\n"
        };
        s += &format!(
            "\n[[robot]]\nnumber = {i}\nport = \"{}\"\n{body}",
            port.display()
        );
    }
    let path = dir.join("robots.toml");
    std::fs::write(&path, s).unwrap();
    path.to_string_lossy().into_owned()
}

fn final_error(out: &Path) -> f64 {
    summary(out)["final_error_norm_m"].as_f64().unwrap()
}

/// link.csv's rows as maps of column -> text.
fn link_rows(out: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(out.join("link.csv")).expect("link.csv");
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

/// The closed loop through the serial stack converges like the same run without it. Truth:
/// the run without `--robots` (same experiment, same machine): final error within 2 mm.
fn closed_loop(epuck_first: bool, tag: &str) {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let robots = robots_toml(p, epuck_first);
    let (d1, d2) = (domain(&format!("{tag}-a")), domain(&format!("{tag}-b")));
    let common = ["--realtime", "--duration", "10"];
    run_ok(&run_args("set1", &d1, "plain", &common), p);
    let mut with = common.to_vec();
    with.extend(["--robots", &robots]);
    run_ok(&run_args("set1", &d2, "linked", &with), p);
    let (plain, linked) = (
        final_error(&p.join("plain")),
        final_error(&p.join("linked")),
    );
    assert!(
        (plain - linked).abs() < 2e-3,
        "final error {linked} m through the link, {plain} m without"
    );
    // every robot, every sample it sent: all four robots, answered (the echo of a recent
    // frame), up. The link acts on the newest complete frame, so on a loaded machine it may
    // skip one (the robots hold the last command, well within its time-to-live): a few.
    let rows = link_rows(&p.join("linked"));
    let mut sent = std::collections::BTreeMap::<u64, usize>::new();
    for r in &rows {
        assert_eq!(r["link_state"], "up", "{r:?}");
        let (seq, echo): (u64, u64) = (r["seq"].parse().unwrap(), r["echo_seq"].parse().unwrap());
        assert!(
            seq < 5 || seq - echo <= 3,
            "robot {} answers late: {r:?}",
            r["robot"]
        );
        *sent.entry(seq).or_default() += 1;
    }
    assert!(
        sent.values().all(|&c| c == 4),
        "a frame is sent to all: {sent:?}"
    );
    let skipped: Vec<u64> = (0..300).filter(|k| !sent.contains_key(k)).collect();
    assert!(skipped.len() <= 10, "frames skipped: {skipped:?}");
    // samples.csv holds what was sent with the sample: the link's columns, every row; a
    // sample without them is one the link skipped (or recorded too late), and counted
    let csv = std::fs::read_to_string(p.join("linked/samples.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (state, sent_wl) = (col("link_state"), col("sent_wl"));
    assert_eq!(csv.lines().count(), 1 + 4 * 300);
    let mut empty = std::collections::BTreeSet::new();
    for line in csv.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        assert_eq!(c.len(), head.len(), "{line}");
        let k: u64 = ((c[0].parse::<f64>().unwrap()) * 30.0).round() as u64;
        if c[state].is_empty() {
            empty.insert(k);
            continue;
        }
        assert_eq!(c[state], "up", "{line}");
        let r = rows
            .iter()
            .find(|r| r["seq"] == k.to_string() && r["robot"] == c[1])
            .unwrap();
        assert_eq!(c[sent_wl], r["sent_wl"], "the same command in both files");
    }
    assert!(
        skipped.iter().all(|k| empty.contains(k)),
        "{skipped:?} {empty:?}"
    );
    assert!(
        empty.len() <= 10,
        "samples without the link's record: {empty:?}"
    );
    let counted = summary(&p.join("linked"))["link_unrecorded_samples"].as_u64();
    assert_eq!(counted, Some(empty.len() as u64), "{empty:?}");
    // the e-puck2's encoders are its motor steps: turning forward, they count up
    let last = rows.iter().rev().find(|r| r["robot"] == "1").unwrap();
    assert!(last["counts_l"].parse::<i64>().unwrap() > 100, "{last:?}");
    assert!(cleanup(&d1) && cleanup(&d2));
}

#[test]
fn the_closed_loop_through_the_serial_stack_converges_like_without_it() {
    closed_loop(false, "loop-fm");
}

#[test]
fn an_e_puck2_in_the_loop_converges_like_without_the_link() {
    closed_loop(true, "loop-epuck");
}

/// The link killed with SIGKILL mid-run: every emulated robot stops by its own watchdog
/// within its time-to-live (150 ms) plus the motors' lag. Truth: samples.csv's wheel speeds
/// (the hosted robots' own) after the link's last frame; before it they were driving.
#[test]
fn a_killed_link_leaves_every_robot_stopped_by_its_watchdog() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let robots = robots_toml(p, false);
    let d = domain("link-kill");
    let args = run_args(
        "set1",
        &d,
        "o",
        &["--realtime", "--duration", "6", "--robots", &robots],
    );
    let sup = spawn_supervisor(&args, p);
    // driving for a second and a half (recorded), whatever the start-up cost
    assert!(wait_recorded(&p.join("o/samples.csv"), 1.5));
    let link = pids_with(&format!("robot-link run --domain {d}"));
    assert_eq!(link.len(), 1, "one link: {link:?}");
    // SAFETY: kill(2) on the link's pid, found just now.
    unsafe { libc::kill(link[0] as i32, libc::SIGKILL) };
    let o = sup.wait_with_output().unwrap();
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("robot-link"),
        "the supervisor says the link failed"
    );
    let rows = link_rows(&p.join("o"));
    let last_sent: u64 = rows
        .iter()
        .map(|r| r["seq"].parse::<u64>().unwrap())
        .max()
        .unwrap();
    assert!(
        last_sent > 30 && last_sent < 170,
        "killed at sample {last_sent}"
    );
    let csv = std::fs::read_to_string(p.join("o/samples.csv")).unwrap();
    let rec: Vec<(u64, f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let k = (c[0].parse::<f64>().unwrap() * 30.0).round() as u64;
            (k, c[17].parse().unwrap(), c[18].parse().unwrap())
        })
        .collect();
    let driving = rec.iter().filter(|r| r.0 + 10 < last_sent && r.0 > 10);
    assert!(
        driving.clone().all(|r| r.1.abs() + r.2.abs() > 0.1),
        "driving before"
    );
    // 150 ms of time-to-live after the last frame, then 10 time constants of the motors
    // (20 ms): a wheel at its limit (6.9 rad/s, which the lab's noisy turn rates reach)
    // needs 6 of them to fall below 0.02 rad/s
    let stopped_from = last_sent + ((0.15 + 0.2) * 30.0_f64).ceil() as u64;
    let after: Vec<_> = rec.iter().filter(|r| r.0 >= stopped_from).collect();
    assert!(
        after.len() >= 4 * 30,
        "recorded on after the kill: {}",
        after.len()
    );
    for r in after {
        assert!(
            r.1.abs() < 0.02 && r.2.abs() < 0.02,
            "sample {} wheels {} {}",
            r.0,
            r.1,
            r.2
        );
    }
    assert!(cleanup(&d));
}

/// `robot-link run` by hand: refused (exit 2) while the run's own link holds the robots;
/// once that one is SIGKILLed, a hand-started one takes the robots over and drives them
/// again. Truth: link.csv's rows resume after the gap, and the hosted robots' wheels
/// (samples.csv) are stopped in the gap and turning after it.
#[test]
fn a_link_started_by_hand_takes_over_a_killed_one() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let robots = robots_toml(p, false);
    let d = domain("link-hand");
    let args = run_args(
        "set1",
        &d,
        "o",
        &["--realtime", "--duration", "10", "--robots", &robots],
    );
    let sup = spawn_supervisor(&args, p);
    assert!(wait_recorded(&p.join("o/samples.csv"), 1.5));
    let by_hand = || {
        Command::new(bin("robot-link"))
            .args(["run", "--domain", &d])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let second = by_hand().wait_with_output().unwrap();
    assert_eq!(
        second.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    assert!(String::from_utf8_lossy(&second.stderr).contains("one robots' side per domain"));
    let link = pids_with(&format!("robot-link run --domain {d}"));
    assert_eq!(link.len(), 1, "the run's link: {link:?}");
    // SAFETY: kill(2) on the link's pid, found just now.
    unsafe { libc::kill(link[0] as i32, libc::SIGKILL) };
    assert!(reaped(link[0]), "the killed link is still there");
    // a second with no link (the stimulus: the robots' watchdogs must stop them)
    std::thread::sleep(Duration::from_secs(1));
    let mut hand = by_hand();
    let o = sup.wait_with_output().unwrap();
    let _ = hand.wait();
    assert!(
        o.status.success(),
        "a link's failure is not the run's: {}",
        text(&o)
    );
    assert_eq!(events(&summary(&p.join("o")), "robot-link-failed").len(), 1);
    let rows = link_rows(&p.join("o"));
    let mut seqs: Vec<u64> = rows
        .iter()
        .filter(|r| r["robot"] == "1")
        .map(|r| r["seq"].parse().unwrap())
        .collect();
    seqs.dedup();
    let gap = seqs
        .windows(2)
        .position(|w| w[1] > w[0] + 15)
        .expect("a gap while no link ran");
    let (killed, back) = (seqs[gap], seqs[gap + 1]);
    assert!(
        seqs.last().unwrap() - back > 60,
        "the hand-started link drove {back}.. {seqs:?}"
    );
    let csv = std::fs::read_to_string(p.join("o/samples.csv")).unwrap();
    let wheels = |k: u64| -> f64 {
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|c| ((c[0].parse::<f64>().unwrap()) * 30.0).round() as u64 == k)
            .map(|c| c[17].parse::<f64>().unwrap().abs() + c[18].parse::<f64>().unwrap().abs())
            .sum()
    };
    assert!(wheels(killed + 10) < 0.02, "stopped in the gap");
    assert!(wheels(back + 15) > 0.1, "driving again");
    assert!(cleanup(&d));
}

/// `robot-link emulate --only K`: robot K of robots.toml on its port; its JSON lines.
fn emulator(robots: &str, k: usize, extra: &[&str]) -> Child {
    let mut a = vec!["emulate", "--robots", robots, "--report-ms", "20"];
    let ks = k.to_string();
    a.extend(["--only", &ks]);
    a.extend_from_slice(extra);
    Command::new(bin("robot-link"))
        .args(&a)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("emulator starts")
}

/// The emulator's report lines: (t, wheels, accepted, bad frames).
fn reports(c: Child) -> Vec<serde_json::Value> {
    let mut c = c;
    // SAFETY: kill(2) on our child.
    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
    let out = c.stdout.take().unwrap();
    let lines: Vec<_> = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .filter_map(|l| serde_json::from_str(&l).ok())
        .collect();
    let _ = c.wait();
    lines
}

/// An emulator's report lines read as they come, each with when it was read.
struct LiveReports(LiveLines, std::time::Instant);

impl LiveReports {
    fn read(c: &mut Child, t0: std::time::Instant) -> LiveReports {
        LiveReports(LiveLines::read(c.stdout.take().unwrap()), t0)
    }

    /// The reports (the emulator stopped), and the emulator's clock's offset from `t0`'s
    /// (s): the least of (read - t).
    fn finish(self, mut c: Child) -> (Vec<serde_json::Value>, f64) {
        // SAFETY: kill(2) on our child.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let lines = self.0.finish();
        let _ = c.wait();
        let reports: Vec<(f64, serde_json::Value)> = lines
            .into_iter()
            .filter_map(|(at, l)| {
                Some((
                    at.duration_since(self.1).as_secs_f64(),
                    serde_json::from_str(&l).ok()?,
                ))
            })
            .collect();
        let offset = reports
            .iter()
            .map(|(read, v)| read - v["t"].as_f64().unwrap())
            .fold(f64::INFINITY, f64::min);
        (reports.into_iter().map(|(_, v)| v).collect(), offset)
    }
}

fn wait_for_path(p: &Path) {
    assert!(
        eventually(Duration::from_secs(5), || p.exists()),
        "{} never appeared",
        p.display()
    );
}

/// A camera for a live run: 2 s of the synthetic camera's frames recorded as PNGs, played
/// `secs` long (frame k is recorded frame k mod 60) through `--input`.
fn camera_frames(p: &Path, secs: usize) -> (String, String) {
    let d = domain("cam-rec");
    std::fs::create_dir_all(p.join("frames")).unwrap();
    run_ok(
        &run_args(
            "set1",
            &d,
            "rec",
            &[
                "--duration",
                "2",
                "--poses",
                "vision-synthetic",
                "--record-frames",
                "frames/%05d.png",
            ],
        ),
        p,
    );
    std::fs::create_dir_all(p.join("live")).unwrap();
    for k in 0..secs * 30 {
        let src = p.join(format!("frames/{:05}.png", k % 60));
        std::os::unix::fs::symlink(src, p.join(format!("live/{k:05}.png"))).unwrap();
    }
    assert!(cleanup(&d));
    (
        p.join("live/%05d.png").to_string_lossy().into_owned(),
        p.join("frames/calibration.toml")
            .to_string_lossy()
            .into_owned(),
    )
}

/// `supervisor run -e set1` in real time with the camera's frames and the robots of
/// robots.toml, started (out: `o`).
fn live_run(p: &Path, d: &str, input: &str, cal: &str, robots: &str) -> Child {
    let extra = [
        "--realtime",
        "--poses",
        "camera",
        "--input",
        input,
        "--calibration",
        cal,
        "--robots",
        robots,
    ];
    spawn_supervisor(&run_args("set1", d, "o", &extra), p)
}

fn signal(c: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(c.id() as i32, sig) };
}

/// Real robots (emulated, one process each) under a live camera, with a fault on each
/// line: robot 1's robot is slow (reads its line every 100 ms), robot 2's port is unplugged
/// (its emulator killed) and plugged back, robot 3's robot stops answering (SIGSTOP) and
/// answers again, robot 4's line flips a bit in 3 % of the bytes. Truth: what each emulated
/// robot says it accepted, and the link's record and events.
#[test]
fn the_link_survives_a_fault_on_every_line() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let (input, cal) = camera_frames(p, 12);
    let robots = robots_toml(p, false);
    // The faults are 2 and 3 s long; a link lost after 1 s (not 400 ms) tells them from a
    // process held off its core for a few hundred ms on a loaded 2-core machine (the noisy
    // robot was once lost 0.4 s before the end of a CI run, never to come back: 12 replies
    // in a row corrupted at 3 % a byte would happen once in millions of runs).
    let toml = std::fs::read_to_string(&robots).unwrap();
    std::fs::write(
        &robots,
        toml.replace("lost_after_ms = 400", "lost_after_ms = 1000"),
    )
    .unwrap();
    let emu1 = emulator(&robots, 1, &["--slow-ms", "100"]);
    let emu2 = emulator(&robots, 2, &[]);
    let emu3 = emulator(&robots, 3, &[]);
    let emu4 = emulator(&robots, 4, &["--corrupt", "0.03"]);
    for i in 1..=4 {
        wait_for_path(&p.join(format!("robot{i}")));
    }
    let d = domain("faults");
    let sup = live_run(p, &d, &input, &cal, &robots);
    // the faults begin once the robots have been driving for 2 s (recorded); their lengths
    // (2 s silent, 3 s unplugged) are the stimulus, timed on the wall clock on purpose
    assert!(wait_recorded(&p.join("o/samples.csv"), 2.0));
    signal(&emu2, libc::SIGKILL); // unplugged
    signal(&emu3, libc::SIGSTOP); // silent
    std::thread::sleep(Duration::from_secs(2));
    signal(&emu3, libc::SIGCONT);
    std::thread::sleep(Duration::from_secs(1));
    let emu2b = emulator(&robots, 2, &[]); // plugged back
    let o = sup.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    std::thread::sleep(Duration::from_millis(300)); // the motors come to rest (tau 20 ms)
    let (r1, r2b, r3, r4) = (reports(emu1), reports(emu2b), reports(emu3), reports(emu4));
    let _ = reports(emu2);

    let s = summary(&p.join("o"));
    let lost = events(&s, "robot-link-lost");
    let back = events(&s, "robot-link-back");
    let robots_of = |v: &[serde_json::Value]| {
        let mut r: Vec<u64> = v.iter().map(|e| e["robot"].as_u64().unwrap()).collect();
        r.sort();
        r
    };
    assert_eq!(robots_of(&lost), vec![2, 3], "lost: {lost:?}");
    assert_eq!(robots_of(&back), vec![2, 3], "back: {back:?}");
    for (l, b) in lost.iter().zip(&back) {
        assert!(l["t"].as_f64() < b["t"].as_f64());
    }
    let rows = link_rows(&p.join("o"));
    let of = |i: &'static str| rows.iter().filter(move |r| r["robot"] == i);
    // the slow and the noisy robot were never lost; the others kept running meanwhile
    for i in ["1", "4"] {
        assert!(of(i).skip(10).all(|r| r["link_state"] == "up"), "robot {i}");
    }
    // a lost robot is told to stop: zero wheels while lost
    for i in ["2", "3"] {
        let lost_rows: Vec<_> = of(i).filter(|r| r["link_state"] == "lost").collect();
        assert!(
            lost_rows.len() >= 10,
            "robot {i} lost for {} samples",
            lost_rows.len()
        );
        for r in lost_rows {
            assert_eq!(
                (r["sent_wl"].as_str(), r["sent_wr"].as_str()),
                ("0", "0"),
                "{r:?}"
            );
        }
    }
    // the noisy line: frames dropped on both ends, and never a stale or forged command:
    // what the robot accepted only ever grows
    let last4 = of("4").next_back().unwrap();
    assert!(last4["bad_frames"].parse::<u32>().unwrap() > 0, "{last4:?}");
    assert!(r4.last().unwrap()["bad_frames"].as_u64().unwrap() > 0);
    let acc = |r: &[serde_json::Value]| {
        r.iter()
            .map(|l| l["accepted"].as_i64().unwrap())
            .collect::<Vec<_>>()
    };
    for a in [acc(&r1), acc(&r3), acc(&r4)] {
        assert!(
            a.windows(2).all(|w| w[0] <= w[1]),
            "accepted went back: {a:?}"
        );
    }
    // plugged back, robot 2 took commands again
    assert!(acc(&r2b).last().copied().unwrap_or(-1) > 0);
    // the slow robot ends on the newest frame: the link's last word (a stop, after its
    // last sample), and its wheels at rest
    let last_seq: i64 = of("1").next_back().unwrap()["seq"].parse().unwrap();
    let end = r1.last().unwrap();
    assert_eq!(end["accepted"].as_i64().unwrap(), last_seq + 1, "{end}");
    let w = end["w"][0].as_f64().unwrap().abs() + end["w"][1].as_f64().unwrap().abs();
    assert!(w < 1e-3, "{end}");
    assert!(cleanup(&d));
}

/// A camera that stalls (SIGSTOP: no frame, no exit) leaves the robots blind: the link tells
/// every robot to stop once no frame came for 200 ms. Truth: an e-puck2 (robot 1, no
/// watchdog of its own: it would hold its last speeds) reports its wheels at rest during the
/// stall, and driving before it. The stall's times are the test's clock; the reports' are the
/// emulator's, whose offset is the least of (when a report was read - its t) over the
/// reports read as they come (a report is read after it is written, so each difference is
/// the offset plus a lag, and the least lag of some hundred reads is a few ms).
#[test]
fn a_stalled_camera_stops_even_a_robot_without_a_watchdog() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let (input, cal) = camera_frames(p, 10);
    let robots = robots_toml(p, true);
    let t0 = std::time::Instant::now();
    let mut emus: Vec<Child> = (1..=4).map(|i| emulator(&robots, i, &[])).collect();
    let epuck = LiveReports::read(&mut emus[0], t0);
    for i in 1..=4 {
        wait_for_path(&p.join(format!("robot{i}")));
    }
    let d = domain("blind");
    let sup = live_run(p, &d, &input, &cal, &robots);
    assert!(wait_recorded(&p.join("o/samples.csv"), 2.0));
    let vision = pids_with(&format!("--domain {d}"))
        .into_iter()
        .filter(|&pid| {
            std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| {
                c.starts_with(b"/") && String::from_utf8_lossy(&c).contains("vision")
            })
        })
        .collect::<Vec<_>>();
    assert_eq!(vision.len(), 1, "one camera: {vision:?}");
    let stalled = t0.elapsed().as_secs_f64();
    // SAFETY: kill(2) on the camera's pid, found just now.
    unsafe { libc::kill(vision[0] as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(vision[0] as i32, libc::SIGCONT) };
    let _ = sup.wait_with_output().unwrap();
    let mut emus = emus.into_iter();
    let (epuck, offset) = epuck.finish(emus.next().unwrap());
    emus.for_each(|e| drop(reports(e)));
    let stalled = stalled - offset;
    let speed = |l: &serde_json::Value| {
        l["w"][0].as_f64().unwrap().abs() + l["w"][1].as_f64().unwrap().abs()
    };
    let at = |a: f64, b: f64| {
        epuck
            .iter()
            .filter(move |l| (a..b).contains(&l["t"].as_f64().unwrap()))
    };
    assert!(
        at(stalled - 1.0, stalled - 0.1).all(|l| speed(l) > 0.1),
        "driving before the stall"
    );
    // 200 ms without a frame, the stop's way down the line (the link's process too may wait
    // for a core), 5 motor time constants; to 0.1 s before the camera goes on
    let still: Vec<_> = at(stalled + 0.6, stalled + 1.4).collect();
    assert!(still.len() > 20, "{} reports in the stall", still.len());
    for l in still {
        assert!(
            speed(l) < 1e-3,
            "an e-puck2 left driving while the camera stalled: {l}"
        );
    }
    assert!(cleanup(&d));
}
