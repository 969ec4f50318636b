//! The distributed runtime: real binaries, real iceoryx2 services between real processes,
//! each test in its own domain.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use system_tests::*;

/// Truth: the in-process simulator. The processes compute with the same `formation`
/// functions, and nothing is lost or reordered on the wire, so the recordings are identical
/// to the byte, camera noise, drops, latency, perturbation and topology switch included, and
/// (swap) the safety filter, which each agent applies against the scene of its frame.
#[test]
fn lockstep_run_reproduces_simulate_exactly() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("exact");
    for preset in ["set3-full-ring", "set4", "swap"] {
        run_ok(&["simulate", "-e", preset, "--out", "sim"], dir.path());
        run_ok(
            &["run", "-e", preset, "--domain", &d, "--out", "run"],
            dir.path(),
        );
        let a = std::fs::read(dir.path().join("sim/samples.csv")).unwrap();
        let b = std::fs::read(dir.path().join("run/samples.csv")).unwrap();
        assert!(
            a == b,
            "{preset}: samples.csv differs between run and simulate"
        );
        let (s, r) = (
            summary(&dir.path().join("sim")),
            summary(&dir.path().join("run")),
        );
        for k in [
            "mean_error_norm_m",
            "formation_error_m",
            "final_error_norm_m",
            "saturation_s",
            "recovery_time_s",
            "segments",
            "min_distance_m",
            "safety_active_s",
            "safety_infeasible_samples",
        ] {
            assert_eq!(s[k], r[k], "{preset}: {k}");
        }
        if preset == "swap" {
            let active = r["safety_active_s"].as_array().unwrap();
            assert!(
                active.iter().all(|a| a.as_f64().unwrap() > 0.0),
                "{active:?}"
            );
        }
        for m in r["messages"].as_array().unwrap() {
            assert_eq!(m["poses"], s["samples"]);
            assert_eq!(m["malformed_dropped"], 0);
            assert_eq!(m["samples_missing_neighbours"], 0);
        }
        assert!(
            shm_files(&d).is_empty(),
            "shared memory left: {:?}",
            shm_files(&d)
        );
    }
}

/// Killing agent 2 at 20 s: the run completes, robot 2 is stopped once its agent has been
/// silent for more than 200 ms of sample time, its neighbours (ring: 1 and 3) drop the link and keep converging.
#[test]
fn killed_agent_stops_its_robot_and_neighbours_carry_on() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("kill");
    run_ok(
        &[
            "run",
            "-e",
            "set1",
            "--topology",
            "ring",
            "--noise",
            "off",
            "--domain",
            &d,
            "--kill",
            "2@20",
            "--deadline-ms",
            "1000",
            "--out",
            "k",
        ],
        dir.path(),
    );
    let s = summary(&dir.path().join("k"));
    let lost = events(&s, "agent-lost");
    assert_eq!(lost.len(), 1);
    assert_eq!(lost[0]["robot"], 2);
    let stopped = events(&s, "robot-stopped");
    assert_eq!(stopped.len(), 1, "{}", s["events"]);
    // Truth: the plant stops a robot at the first sample its agent has been silent for more
    // than 200 ms, i.e. floor(0.2 * 30) + 1 = 7 samples after the last one it answered; in
    // lockstep agent 2 answered samples 0, 1, ..., commands - 1 (one command each). The
    // agent is lost at the first sample it did not answer, so the stop is 6 samples later.
    let rate = s["rate_hz"].as_f64().unwrap();
    let answered = s["messages"][1]["commands"].as_u64().unwrap();
    let last_heard = (answered - 1) as f64 / rate;
    let t_stop = stopped[0]["t"].as_f64().unwrap();
    let t_lost = lost[0]["t"].as_f64().unwrap();
    assert!(
        ((t_stop - last_heard) * rate - 7.0).abs() < 1e-6,
        "robot stopped at {t_stop} s, its agent last answered at {last_heard} s"
    );
    assert!(
        ((t_lost - last_heard) * rate - 1.0).abs() < 1e-6,
        "agent lost at {t_lost} s, it last answered at {last_heard} s"
    );
    let csv = std::fs::read_to_string(dir.path().join("k/samples.csv")).unwrap();
    robot_2_stands_from(&csv, t_stop);
    let msgs = s["messages"].as_array().unwrap();
    for r in [0, 2] {
        assert!(
            msgs[r]["samples_missing_neighbours"].as_u64().unwrap() > 1000,
            "robot {} {}",
            r + 1,
            msgs[r]
        );
    }
    assert_eq!(msgs[3]["samples_missing_neighbours"], 0); // robot 4 does not listen to 2
    robot_4_converges(&csv);
    assert!(shm_files(&d).is_empty());
}

/// The index of column `name` in samples.csv's header.
fn column(csv: &str, name: &str) -> usize {
    let header = csv.lines().next().unwrap();
    header.split(',').position(|x| x == name).unwrap()
}

/// From `t_stop` on robot 2's wheels are at zero in samples.csv (and it has over 1000 such
/// samples).
fn robot_2_stands_from(csv: &str, t_stop: f64) {
    let col = |c: &str| column(csv, c);
    let mut after = 0;
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let t: f64 = f[0].parse().unwrap();
        if f[1] == "2" && t >= t_stop {
            assert_eq!((f[col("wl")], f[col("wr")]), ("0", "0"), "t = {t}");
            after += 1;
        }
    }
    assert!(after > 1000);
}

/// The robots that do not listen to robot 2 keep converging: robot 4's error on the last row
/// of samples.csv is under 1 cm.
fn robot_4_converges(csv: &str) {
    let col = |c: &str| column(csv, c);
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    assert_eq!(last[1], "4");
    let (ex, ey): (f64, f64) = (
        last[col("ex")].parse().unwrap(),
        last[col("ey")].parse().unwrap(),
    );
    assert!(
        (ex * ex + ey * ey).sqrt() < 0.01,
        "robot 4 ends {ex}, {ey} off"
    );
}

/// With on-failure restart the killed agent comes back and its robot keeps being commanded;
/// a manual restart after a stop brings an agent-rejoined event within a few samples.
#[test]
fn restarted_agent_rejoins() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("restart");
    run_ok(
        &[
            "run",
            "-e",
            "set1",
            "--topology",
            "ring",
            "--domain",
            &d,
            "--kill",
            "3@10",
            "--restart-policy",
            "on-failure",
            "--out",
            "a",
        ],
        dir.path(),
    );
    let s = summary(&dir.path().join("a"));
    assert_eq!(events(&s, "agent-lost").len(), 1);
    let m3 = &s["messages"].as_array().unwrap()[2];
    assert!(m3["commands"].as_u64().unwrap() >= 1885 - 6, "{m3}");

    let d2 = domain("restart2");
    run_ok(
        &[
            "run",
            "-e",
            "set1",
            "--domain",
            &d2,
            "--kill",
            "2@10",
            "--restart",
            "2@15",
            "--deadline-ms",
            "1000",
            "--out",
            "b",
        ],
        dir.path(),
    );
    // The plant waits up to 20 s (its start-up patience) for a restarted agent; one that
    // subscribed after its frame went out is handed the frame again, not waited out: a run
    // that waited it out takes more than those 20 s, one that did not a few seconds.
    let s = summary(&dir.path().join("b"));
    let wall = s["wall_s"].as_f64().unwrap();
    assert!(wall < 19.0, "the restart stalled the run: {wall} s");
    let stopped = events(&s, "robot-stopped");
    let rejoined = events(&s, "agent-rejoined");
    assert_eq!(stopped.len(), 1, "{}", s["events"]);
    assert_eq!(rejoined.len(), 1, "{}", s["events"]);
    let t = rejoined[0]["t"].as_f64().unwrap();
    assert!((15.0..15.0 + 0.2).contains(&t), "rejoined at {t}");
    // Robot 2's wheels were at zero from the stop to the rejoin, and turn again after it.
    let t_stop = stopped[0]["t"].as_f64().unwrap();
    let wheels = robot_wheels(&dir.path().join("b/samples.csv"), 2);
    for &(at, wl, wr) in &wheels {
        if at >= t_stop && at < t {
            assert!(
                wl == 0.0 && wr == 0.0,
                "robot 2 drove at {at} s while stopped"
            );
        }
    }
    assert!(
        wheels
            .iter()
            .any(|&(at, wl, wr)| at > t + 1.0 && (wl != 0.0 || wr != 0.0)),
        "robot 2's wheels did not turn again after the rejoin at {t} s"
    );
}

/// Robot k's (t, wl, wr) in a samples.csv.
fn robot_wheels(csv: &Path, k: usize) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (robot, wl, wr) = (col("robot"), col("wl"), col("wr"));
    text.lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap())
                .collect::<Vec<f64>>()
        })
        .filter(|r| r[robot] == k as f64)
        .map(|r| (r[0], r[wl], r[wr]))
        .collect()
}

/// Truth: `simulate`. An agent killed and started again at once (on-failure) continues from
/// the command in force (the plant hints it in the pose; the agent's only state is its last
/// command), and in lockstep the plant holds the sample for it. The one difference a kill
/// makes is the sample it happened in, where the neighbours miss the dead agent's state (a
/// missing link, a_ij = 0, by design) and the new agent its neighbours' (sent before it
/// subscribed): one sample's accelerations, which leaves the paths within 0.07 mm and the
/// speeds within 0.15 mm/s of `simulate`'s (measured; bounds: 1 mm, 2 mm/s). On set2, whose
/// speeds change along the path, an agent that started from the plan's initial command
/// instead drives its robot 16 mm and 34 mm/s off (measured with that mutant). With a perfect
/// camera: the lab's camera noise turns that one sample into 0.7-1.6 mm by the end (the same
/// noise meets a slightly different state), which would hide the rule under test.
#[test]
fn a_restarted_agent_continues_from_the_command_in_force() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("inforce");
    let faults = [
        "--kill",
        "3@10",
        "--restart-policy",
        "on-failure",
        "--duration",
        "20",
        "--noise",
        "off",
    ];
    run_ok(&run_args("set2", &d, "r", &faults), dir.path());
    let s = summary(&dir.path().join("r"));
    assert_eq!(events(&s, "agent-lost").len(), 1, "{}", s["events"]);
    assert!(events(&s, "robot-stopped").is_empty(), "{}", s["events"]);
    let sim = [
        "simulate",
        "-e",
        "set2",
        "--duration",
        "20",
        "--noise",
        "off",
        "--out",
        "s",
    ];
    run_ok(&sim, dir.path());
    let rows = |p: &str| -> Vec<Vec<f64>> {
        let t = std::fs::read_to_string(dir.path().join(p).join("samples.csv")).unwrap();
        t.lines()
            .skip(1)
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect()
    };
    let (run, sim) = (rows("r"), rows("s"));
    assert_eq!(run.len(), sim.len());
    // columns: t, robot, x, y, theta, v, ...
    let (mut dp, mut dv) = (0.0f64, 0.0f64);
    for (a, b) in run.iter().zip(&sim) {
        assert_eq!((a[0], a[1]), (b[0], b[1]));
        dp = dp.max((a[2] - b[2]).hypot(a[3] - b[3]));
        dv = dv.max((a[5] - b[5]).abs());
    }
    assert!(dp < 1e-3, "the paths are {dp} m apart");
    assert!(dv < 2e-3, "the speeds are {dv} m/s apart");
    assert!(cleanup(&d));
}

/// Topology switching by schedule (set3) reproduces simulate, shown above; by `ctl`, in
/// lockstep: the switch is assigned a sample, and the recording equals simulate of the same
/// experiment with that switch written into its schedule.
#[test]
fn topology_switch_by_ctl_applies_at_the_assigned_sample() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("ctl");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--topology",
            "tree",
            "--duration",
            "2000",
            "--domain",
            &d,
            "--out",
            "r",
        ],
        dir.path(),
    );
    // once the system is up and recording (not after a guessed time)
    assert!(all_up(&d, 4));
    let csv = dir.path().join("r/samples.csv");
    assert!(eventually(Duration::from_secs(20), || {
        std::fs::read_to_string(&csv).is_ok_and(|t| t.lines().count() > 4 * 30)
    }));
    let o = supervisor(&["ctl", "--domain", &d, "topology", "ring"], dir.path());
    if !o.status.success() {
        let r = run.wait_with_output().unwrap();
        panic!("ctl: {}\nrun: {}", text(&o), text(&r));
    }
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let from: u64 = out
        .split("from sample ")
        .nth(1)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("r"));
    assert_eq!(s["late_agent_samples"], 0, "an agent missed a deadline");
    let sw = events(&s, "topology-switch");
    assert_eq!(sw.len(), 1);
    assert_eq!(sw[0]["topology"], "ring");
    assert_eq!(s["segments"].as_array().unwrap().len(), 2);
    // The same experiment with the switch in its schedule, simulated in process.
    let cfg = supervisor(
        &[
            "simulate",
            "-e",
            "set1",
            "--topology",
            "tree",
            "--duration",
            "2000",
            "--print-config",
        ],
        dir.path(),
    );
    let toml = String::from_utf8(cfg.stdout).unwrap();
    let start = from as f64 / 30.0;
    let toml = toml.replace(
        "kind = \"tree\"\n",
        &format!("kind = \"tree\"\n\n[[topology]]\nstart_s = {start}\nkind = \"ring\"\n"),
    );
    std::fs::write(dir.path().join("switched.toml"), toml).unwrap();
    run_ok(
        &["simulate", "-e", "switched.toml", "--out", "s"],
        dir.path(),
    );
    let a = std::fs::read(dir.path().join("s/samples.csv")).unwrap();
    let b = std::fs::read(dir.path().join("r/samples.csv")).unwrap();
    assert!(
        a == b,
        "the ctl switch did not apply exactly at sample {from}"
    );
}

/// `supervisor ctl --domain d ARGS`, which must succeed; its standard output.
fn ctl(d: &str, args: &[&str], cwd: &Path) -> String {
    let o = supervisor(&[&["ctl", "--domain", d][..], args].concat(), cwd);
    assert!(o.status.success(), "ctl {args:?}: {}", text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `supervisor run ARGS --realtime --domain d --out r`, once all its 4 agents are up.
fn start_realtime(d: &str, args: &[&str], cwd: &Path) -> std::process::Child {
    let tail = ["--realtime", "--domain", d, "--out", "r"];
    let run = spawn_supervisor(&[&["run"][..], args, &tail].concat(), cwd);
    assert!(all_up(d, 4));
    run
}

/// Real time, set3 (tree, then ring at 20.94 s): `ctl topology star` replaces the schedule
/// from its sample on and `ctl stop` ends the run early. The events say what happened: one
/// switch (star; the scheduled ring never came), and no agent lost (they exited as asked).
/// A second run in the same domain meanwhile is refused.
#[test]
fn ctl_switch_and_stop_in_real_time_leave_true_events() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("ctl-rt");
    let run = start_realtime(&d, &["-e", "set3"], dir.path());
    // One system per domain: a second run there is refused before it writes anything.
    let o = supervisor(
        &["run", "-e", "set1", "--domain", &d, "--out", "second"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("a system is running there"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("second").exists());
    // a second of driving, the switch, a second of it in force, the stop: waits on the
    // recording, not the clock, so a slow start-up on a loaded machine shortens nothing
    let csv = dir.path().join("r/samples.csv");
    assert!(wait_recorded(&csv, 1.0), "the run is not recording");
    ctl(&d, &["topology", "star"], dir.path());
    let switched_by = recorded_to(&csv) + 0.5; // at most one flush behind the plant
    assert!(wait_recorded(&csv, switched_by + 1.0));
    ctl(&d, &["stop"], dir.path());
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("r"));
    let sw = events(&s, "topology-switch");
    assert_eq!(sw.len(), 1, "{}", s["events"]);
    assert_eq!(sw[0]["topology"], "star");
    assert!(events(&s, "agent-lost").is_empty(), "{}", s["events"]);
    assert!(events(&s, "robot-stopped").is_empty(), "{}", s["events"]);
    let segs = s["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 2, "{segs:?}");
    assert!(s["duration_s"].as_f64().unwrap() < 20.0);
    assert!(cleanup(&d), "left in /dev/shm: {:?}", shm_files(&d));
}

/// Real time, set1 (full topology): after `ctl topology ring`, an agent killed and started
/// again by hand uses the ring too (the plan carries the switch), not the plan's schedule:
/// in the ring every robot has 2 neighbours, in the full topology 3.
#[test]
fn an_agent_started_after_a_ctl_switch_uses_the_switched_topology() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("ctl-restart");
    let run = start_realtime(&d, &["-e", "set1", "--duration", "30"], dir.path());
    ctl(&d, &["topology", "ring"], dir.path());
    let old = pids_with(&format!("--domain {d} --id 2"));
    assert_eq!(old.len(), 1, "{old:?}");
    sigkill(old[0]);
    assert!(eventually(Duration::from_secs(5), || pids_with(&format!(
        "--domain {d} --id 2"
    ))
    .is_empty()));
    let mut agent = Command::new(bin("agent"))
        .args(["--id", "2", "--domain", &d])
        .spawn()
        .unwrap();
    // robot -> neighbours, from `ctl status` (robot pid sample |e| nbrs ...)
    let nbrs = || -> Vec<(String, String, String)> {
        ctl(&d, &["status"], dir.path())
            .lines()
            .filter(|l| l.chars().next().is_some_and(|c| c.is_ascii_digit()))
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                let field = |k: usize| f.get(k).unwrap_or(&"?").to_string();
                (field(0), field(1), field(4))
            })
            .collect()
    };
    let new_pid = agent.id().to_string();
    let mut seen = Vec::new();
    let ok = eventually(Duration::from_secs(10), || {
        seen = nbrs();
        seen.iter().any(|(r, pid, _)| r == "2" && *pid == new_pid)
    });
    let _ = supervisor(&["ctl", "--domain", &d, "stop"], dir.path());
    let _ = run.wait_with_output();
    let _ = agent.wait();
    let clean = cleanup(&d);
    assert!(ok, "the new agent did not report: {seen:?}");
    assert_eq!(seen.len(), 4, "{seen:?}");
    for (robot, _, nb) in &seen {
        assert_eq!(nb, "2", "robot {robot} has {nb} neighbours: {seen:?}");
    }
    assert!(clean, "left in /dev/shm: {:?}", shm_files(&d));
}

/// Real time: the plant SIGKILLed mid-run ends the run with an error that names it (exit 1,
/// not a quiet success), what was recorded written, every process gone, /dev/shm clean.
#[test]
fn a_killed_plant_is_an_error_and_the_recording_is_kept() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("plant-kill");
    let run = start_realtime(&d, &["-e", "set1", "--duration", "30"], dir.path());
    // once 10 samples are on disk (flushed every 0.5 s)
    let csv = dir.path().join("r/samples.csv");
    let rows = || std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
    assert!(eventually(Duration::from_secs(20), || rows() > 4 * 10));
    let plant = pids_with(&format!("plant-sim --domain {d}"));
    assert_eq!(plant.len(), 1, "{plant:?}");
    sigkill(plant[0]);
    let o = run.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("plant-sim exited (signal: 9"),
        "{}",
        text(&o)
    );
    let s = summary(&dir.path().join("r"));
    let recorded = s["samples_recorded"].as_u64().unwrap() as usize;
    assert!(recorded >= 10, "{s}");
    // every recorded sample is in the CSV: a header and one row per robot
    assert_eq!(rows(), 1 + 4 * recorded, "samples.csv against summary.json");
    assert!(eventually(Duration::from_secs(3), || pids_with(&format!(
        "--domain {d}"
    ))
    .is_empty()));
    // the system itself leaves nothing (checked before the test's own clean-up)
    assert!(
        eventually(Duration::from_secs(3), || shm_files(&d).is_empty()),
        "left in /dev/shm: {:?}",
        shm_files(&d)
    );
    assert!(cleanup(&d));
}

/// An agent started by hand joins a running system; a second one for a robot that has one
/// is refused.
#[test]
fn agent_started_by_hand_joins() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("hand");
    // The plant gives the killed agent one deadline (1 s of wall time: long enough that no
    // stall of a loaded host stops a live robot, as a 100 ms deadline can), then
    // stops its robot; the hand-started agent arrives after that, while the run goes on.
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "3000",
            "--deadline-ms",
            "1000",
            "--domain",
            &d,
            "--kill",
            "3@5",
            "--out",
            "h",
        ],
        dir.path(),
    );
    // The robot is stopped at the latest at 5.2 s of sample time, and lockstep holds the
    // sample meanwhile: once the recording (flushed every 0.5 s) is past 10 s, it is stopped.
    let csv = dir.path().join("h/samples.csv");
    assert!(
        wait_recorded(&csv, 10.0),
        "the run did not get past the kill"
    );
    // One robot, one controller: a second agent for robot 2 (whose agent runs) is refused.
    let o = Command::new(bin("agent"))
        .args(["--id", "2", "--domain", &d])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("robot 2 already has an agent"),
        "{}",
        text(&o)
    );
    let started_after = recorded_to(&csv);
    let mut agent = Command::new(bin("agent"))
        .args(["--id", "3", "--domain", &d])
        .spawn()
        .unwrap();
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let _ = agent.wait(); // it exits on the supervisor's stop
    let s = summary(&dir.path().join("h"));
    let stopped = events(&s, "robot-stopped");
    let rejoined = events(&s, "agent-rejoined");
    assert_eq!(stopped.len(), 1, "{}", s["events"]);
    assert_eq!(rejoined.len(), 1, "{}", s["events"]);
    // It joins after it was started (the recording had reached `started_after` then), and
    // robot 3's wheels are at rest while it is stopped and turn again once its agent is back.
    let t_stop = stopped[0]["t"].as_f64().unwrap();
    let t_join = rejoined[0]["t"].as_f64().unwrap();
    assert!(
        t_join >= started_after,
        "joined at {t_join} s, started after {started_after} s"
    );
    let wheels = robot_wheels(&csv, 3);
    let mut still = wheels.iter().filter(|w| w.0 > t_stop + 0.1 && w.0 < t_join);
    assert!(
        still.clone().count() > 30,
        "robot 3 was stopped from {t_stop} to {t_join} s"
    );
    assert!(
        still.all(|w| w.1 == 0.0 && w.2 == 0.0),
        "robot 3 moved while stopped"
    );
    let mut turning = wheels.iter().filter(|w| w.0 > t_join + 1.0);
    assert!(
        turning.clone().count() > 30 && turning.all(|w| w.1 != 0.0 || w.2 != 0.0),
        "robot 3's wheels do not turn after it rejoined at {t_join} s"
    );
}

/// SIGKILL of the supervisor in real time: the agents and the plant carry on with the plan
/// they hold, and `ctl stop` still stops them; the recording up to the kill is on disk.
#[test]
fn supervisor_killed_in_real_time_leaves_the_run_to_ctl() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("svkill-rt");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--domain",
            &d,
            "--out",
            "rt",
        ],
        dir.path(),
    );
    // once the system is up and recording (not after a guessed time)
    assert!(all_up(&d, 4));
    let csv = dir.path().join("rt/samples.csv");
    assert!(eventually(Duration::from_secs(20), || {
        std::fs::read_to_string(&csv).is_ok_and(|t| t.lines().count() > 4 * 10)
    }));
    sigkill(run.id());
    let mut run = run;
    let _ = run.wait();
    let needle = format!("--domain {d}");
    assert_eq!(
        pids_with(&needle).len(),
        5,
        "plant and 4 agents still running"
    );
    let status = |dir: &Path| text(&supervisor(&["ctl", "--domain", &d, "status"], dir));
    let seq = |t: &str| -> u64 {
        t.lines()
            .find(|l| l.starts_with("plant"))
            .and_then(|l| l.split_whitespace().nth(2))
            .unwrap()
            .parse()
            .unwrap()
    };
    let s1 = seq(&status(dir.path()));
    std::thread::sleep(Duration::from_millis(500));
    let s2 = seq(&status(dir.path()));
    assert!(s2 > s1, "the plant stopped advancing ({s1} -> {s2})");
    let o = supervisor(&["ctl", "--domain", &d, "stop"], dir.path());
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        eventually(Duration::from_secs(3), || pids_with(&needle).is_empty()),
        "{:?}",
        pids_with(&needle)
    );
    // (the supervisor's files too: whoever leaves last cleans up after the dead; checked
    // before the test's own clean-up)
    assert!(
        eventually(Duration::from_secs(3), || shm_files(&d).is_empty()),
        "left in /dev/shm: {:?}",
        shm_files(&d)
    );
    assert!(cleanup(&d));
    // The recording up to the kill is on disk.
    let csv = std::fs::read_to_string(dir.path().join("rt/samples.csv")).unwrap();
    assert!(csv.lines().count() > 4 * 10);
}

/// SIGKILL of the supervisor in lockstep: the children exit within a second and leave no
/// shared memory.
#[test]
fn supervisor_killed_in_lockstep_ends_its_children() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("svkill-ls");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "600",
            "--domain",
            &d,
            "--out",
            "ls",
        ],
        dir.path(),
    );
    let needle = format!("--domain {d}");
    assert!(all_up(&d, 4));
    std::thread::sleep(Duration::from_millis(300));
    sigkill(run.id());
    let mut run = run;
    let _ = run.wait();
    let gone = eventually(Duration::from_secs(1), || pids_with(&needle).is_empty());
    let clean = cleanup(&d);
    assert!(gone, "orphans: {:?}", pids_with(&needle));
    assert!(clean, "left in /dev/shm: {:?}", shm_files(&d));
}

/// Ctrl-C on the supervisor stops every child, keeps the recording, leaves no shared memory.
#[test]
fn ctrl_c_stops_everything_and_cleans_up() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("sigint");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set2",
            "--realtime",
            "--domain",
            &d,
            "--out",
            "c",
        ],
        dir.path(),
    );
    let needle = format!("--domain {d}");
    assert!(all_up(&d, 4));
    let csv = dir.path().join("c/samples.csv");
    let rows = || std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
    assert!(
        eventually(Duration::from_secs(20), || rows() > 4 * 20),
        "no sample recorded"
    );
    sigint(run.id());
    let o = run.wait_with_output().unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("interrupted"), "{}", text(&o));
    assert!(pids_with(&needle).is_empty());
    let s = summary(&dir.path().join("c"));
    assert!(s["samples_recorded"].as_u64().unwrap() > 10);
    assert!(shm_files(&d).is_empty(), "{:?}", shm_files(&d));
}

/// Two systems in two domains at once do not see each other: each reproduces its own
/// experiment exactly.
#[test]
fn two_domains_in_parallel() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (da, db) = (domain("para-a"), domain("para-b"));
    let a = spawn_supervisor(
        &["run", "-e", "set1", "--domain", &da, "--out", "a"],
        dir.path(),
    );
    let b = spawn_supervisor(
        &[
            "run", "-e", "set2", "--agents", "5", "--domain", &db, "--out", "b",
        ],
        dir.path(),
    );
    for c in [a, b] {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", text(&o));
    }
    run_ok(&["simulate", "-e", "set1", "--out", "sa"], dir.path());
    run_ok(
        &["simulate", "-e", "set2", "--agents", "5", "--out", "sb"],
        dir.path(),
    );
    for (x, y) in [("a", "sa"), ("b", "sb")] {
        let p = std::fs::read(dir.path().join(x).join("samples.csv")).unwrap();
        let q = std::fs::read(dir.path().join(y).join("samples.csv")).unwrap();
        assert!(p == q, "{x} differs from its simulation");
    }
}

/// Truth: `supervisor run` finds `agent` and `plant-sim` beside it or on the PATH (as after
/// `cargo install`), and says how to build them when it finds neither, before anything is
/// written; `run --json` prints summary.json and nothing else.
#[test]
fn the_children_are_found_beside_or_on_the_path() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let alone = dir.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(bin("supervisor"), alone.join("supervisor")).unwrap();
    let d = domain("path");
    let args = [
        "run",
        "-e",
        "set1",
        "--duration",
        "1",
        "--domain",
        &d,
        "--out",
        "p",
        "--json",
    ];
    let run = |path: &str| {
        std::process::Command::new(alone.join("supervisor"))
            .args(args)
            .current_dir(dir.path())
            .env("PATH", path)
            .output()
            .unwrap()
    };
    let o = run("/usr/bin:/bin");
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("cargo build --release --workspace"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("p").exists(), "nothing written");
    let o = run(&format!("{}:/usr/bin:/bin", bin_dir().display()));
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(v["samples_recorded"], 30);
    assert!(cleanup(&d));
}

/// `ctl status --watch`: the table again every second while the system runs, until Ctrl-C
/// (exit 0); with `--json` it is refused (one JSON document is what --json promises).
#[test]
fn ctl_status_watch_refreshes_until_interrupted() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("watch");
    let o = supervisor(
        &["ctl", "--domain", &d, "status", "--watch", "--json"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let sup = spawn_supervisor(
        &run_args("set1", &d, "o", &["--realtime", "--duration", "6"]),
        dir.path(),
    );
    assert!(all_up(&d, 4));
    let w = Command::new(bin("supervisor"))
        .args(["ctl", "--domain", &d, "status", "--watch"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(3500));
    // SAFETY: kill(2) on our child.
    unsafe { libc::kill(w.id() as i32, libc::SIGINT) };
    let out = w.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let tables = text.matches("robot  pid").count();
    assert!(tables >= 2, "refreshed {tables} times:\n{text}");
    assert!(text.contains(&format!("domain {d}")));
    assert!(sup.wait_with_output().unwrap().status.success());
    assert!(cleanup(&d));
}

/// Every process logs its life through `tracing` (level, process, what): started, plan
/// received, exiting; and each run's logs are its own (a second run into the same folder
/// does not append). `RUST_LOG` reaches the children. Truth: the log files.
#[test]
fn each_run_logs_its_lifecycle_in_fresh_files() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("logs");
    for _ in 0..2 {
        run_ok(&run_args("set1", &d, "o", &["--duration", "1"]), dir.path());
    }
    let log = |name: &str| {
        std::fs::read_to_string(dir.path().join(format!("o/logs/{name}.log"))).unwrap()
    };
    let agent = log("agent-1");
    assert_eq!(
        agent.matches("agent started").count(),
        1,
        "fresh per run:\n{agent}"
    );
    for line in [
        "INFO agent: agent started robot=1",
        "plan received robot=1",
        "agent exiting robot=1 ok=true",
    ] {
        assert!(agent.contains(line), "`{line}` not in:\n{agent}");
    }
    assert!(log("plant-sim").contains("every agent said hello"));
    // RUST_LOG=warn: the children's info lines are gone
    let o = Command::new(bin("supervisor"))
        .args(run_args("set1", &d, "o", &["--duration", "1"]))
        .current_dir(dir.path())
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!log("agent-1").contains("INFO"), "{}", log("agent-1"));
    assert!(cleanup(&d));
}

/// Truth: the rule `--pin-agents` states, read back from the kernel's own account of each
/// process (/proc/<pid>/status, not the call that set it): robot i's agent may run on one
/// processor only, the (i - 1)th of those this test (and so the supervisor) may use, modulo
/// their number; and the run goes on, agents pinned, to its end.
#[test]
fn pinned_agents_each_run_on_their_one_processor() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("pin");
    let mine = allowed_cpus(&std::fs::read_to_string("/proc/self/status").unwrap());
    let run = start_realtime(
        &d,
        &["-e", "set1", "--duration", "3", "--pin-agents"],
        dir.path(),
    );
    for i in 1..=4usize {
        let pids = pids_with(&format!("--domain {d} --pin --id {i}"));
        assert_eq!(pids.len(), 1, "agent {i}: {pids:?}");
        let status = std::fs::read_to_string(format!("/proc/{}/status", pids[0])).unwrap();
        let want = mine[(i - 1) % mine.len()];
        assert_eq!(allowed_cpus(&status), vec![want], "agent {i}");
    }
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("r"));
    assert_eq!(events(&s, "agent-lost").len(), 0, "{s}");
    assert!(cleanup(&d));
}
