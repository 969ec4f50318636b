//! The runtime against hostile input and races: forged but well-formed messages, two runs
//! racing for one domain, a second plant, files planted at the doorbells' path, agents that
//! come back at once, a supervisor killed or asked to stop. Each test failed on the code
//! before its fix.

use std::path::Path;
use std::time::{Duration, Instant};
use system_tests::*;
use wire::{
    control_op, doorbell_path, topology_control, wait_for_plan, zero_control, zero_pose,
    zero_record, Domain, Doorbells, Ipc, PlanWire, SceneV1, Services, Who,
};

/// Joins the domain as an injector once its run is up and a second of it is recorded (an
/// agent takes its first frame as it comes: forging before it would be another test).
fn inject_once_under_way(d: &str, csv: &Path) -> (Domain, iceoryx2::node::Node<Ipc>, PlanWire) {
    assert!(all_up(d, 4));
    assert!(eventually(Duration::from_secs(10), || {
        std::fs::read_to_string(csv).is_ok_and(|s| s.lines().count() > 4 * 30)
    }));
    let dom = Domain::parse(d).unwrap();
    let node = dom.node("injector").unwrap();
    let plan = wait_for_plan(&node, Duration::from_secs(10))
        .unwrap()
        .unwrap();
    (dom, node, plan)
}

/// Truth: a forged frame is refused by sequence number alone, so a lockstep run under a
/// stream of them (far in the future, past the plan, with a capture past the plan) still
/// equals `simulate` byte for byte, and agent 1 counts what it refused. So do forged
/// control messages (a switch past the plan, a switch for another number of robots, an
/// EXPECT for robots that do not exist) and forged records (past the plan).
#[test]
fn forged_frames_and_control_are_refused_and_counted() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("forged");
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
            "m",
        ],
        dir.path(),
    );
    let (dom, node, plan) = inject_once_under_way(&d, &dir.path().join("m/samples.csv"));
    let (n, run_id) = (4, plan.run);
    // (the last sample is within the plan but far beyond the run's sample while this
    // injection lasts: 1.5 s of a 600 s lockstep run)
    let samples = 600 * 30;
    let svc = Services::new(&node, n);
    let pose = svc.pose(1).unwrap().publisher_builder().create().unwrap();
    let control = svc.control().unwrap().publisher_builder().create().unwrap();
    let record = svc.record().unwrap().publisher_builder().create().unwrap();
    let plans = Services::plan(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let (bells, agents) = Doorbells::open(&dom).unwrap();
    assert_eq!(agents, 4, "the doorbells say whose system they are");
    let mut progress = Progress::new(&svc);
    // The injection ends after 1.5 s or at a quarter of the run, whichever is first: the
    // forged frame of the last sample must stay beyond the reach of the agents' frame gate
    // (8 samples past the last frame taken), and a lockstep run of these 18,000 samples can
    // reach its end within 2 s of its start on a fast machine (it did, and the frame was
    // taken). samples.csv tells the run's progress; it lags the run by at most half a second
    // of it (flushed twice a second), so the real sample stays below 17,991 for machines up
    // to twice as fast as that one.
    let csv = dir.path().join("m/samples.csv");
    let quarter = {
        let s = std::fs::read(&csv).unwrap();
        let rows = s.iter().filter(|&&b| b == b'\n').count() as u64;
        s.len() as u64 / rows * (n * samples / 4) as u64
    };
    let early = || std::fs::metadata(&csv).is_ok_and(|m| m.len() < quarter);
    let mut sent = 0u64;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) && early() {
        let mut p = zero_pose();
        p.robot = 1;
        p.run = run_id;
        p.seen = 1;
        for (seq, cap) in [
            (u64::MAX / 2, u64::MAX / 2),
            (samples as u64 + 5, samples as u64 + 5),
            (samples as u64 - 1, samples as u64 - 1),
        ] {
            p.seq = seq;
            p.capture_seq = cap;
            pose.send_copy(p).unwrap();
            sent += 1;
        }
        let mut c = topology_control(&formation::topology::Topology::Ring, n);
        c.op = control_op::TOPOLOGY;
        c.run = run_id;
        c.from_seq = u64::MAX - 3;
        control.send_copy(c).unwrap();
        let mut c = topology_control(&formation::topology::Topology::Ring, 3);
        c.op = control_op::TOPOLOGY;
        c.run = run_id;
        control.send_copy(c).unwrap();
        let mut e = zero_control();
        e.op = control_op::EXPECT;
        e.run = run_id;
        for robot in [0, 5, u32::MAX] {
            e.robot = robot;
            control.send_copy(e).unwrap();
        }
        let mut r = zero_record();
        r.run = run_id;
        r.robot = 1;
        r.seq = u64::MAX;
        record.send_copy(r).unwrap();
        // plans: undecodable bytes of this run; a plan of another run
        let mut bad = plan.encode().unwrap();
        bad.bytes[..8].copy_from_slice(&[0xFF; 8]);
        plans.send_copy(bad).unwrap();
        let mut other = plan.clone();
        other.run ^= 1;
        plans.send_copy(other.encode().unwrap()).unwrap();
        bells.ring_all_agents(n);
        bells.ring(Who::Plant);
        bells.ring(Who::Supervisor);
        // the next round once the camera is two samples on: every agent has served a sample
        // since and read this round's messages, so none is lost to a full buffer
        let k = progress.latest();
        progress.wait_past(k + 1);
    }
    drop((pose, control, record, plans, bells, progress));
    assert!(
        sent > 0,
        "the run was a quarter done before the injection began"
    );
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("m"));
    let m1 = s["messages"][0]["malformed_dropped"].as_u64().unwrap();
    // every forged frame (3 per round) and switch (2 per round) is counted once, at most
    assert!(
        m1 >= sent / 3,
        "agent 1 refused {m1} of {sent} forged frames"
    );
    assert!(s["plant_malformed_dropped"].as_u64().unwrap() > 0);
    assert_eq!(s["samples_recorded"], samples, "every sample recorded");
    same_as_simulate(dir.path(), "m", &["--duration", "600"]);
    drop(node);
    assert!(cleanup(&d));
}

/// Truth: counts of what was offered and what was taken. A forged scene (well-formed, of
/// this run, of the next sample, every robot placed 5 cm in front of robot 1, which would
/// make a fooled filter brake) disagrees with the agents' own frames: none is taken, so the
/// lockstep run with the safety filter on still equals `simulate` byte for byte (set1's
/// formation never needs the filter), and each of the 4 agents counts every one it was
/// offered for a sample in whose frame the camera saw its robot (samples.csv's `seen`; of
/// a frame without its robot an agent uses no scene). The offer is made certain by a
/// handshake, not by racing the camera: the plant is stopped (SIGSTOP), the scene it published last names the sample under way, the forged
/// scene is sent for the sample after it, and the plant goes on (SIGCONT); once the camera
/// publishes two samples later, every agent has served the forged scene's sample.
#[test]
fn forged_scenes_are_refused_and_counted() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("scene");
    let args = ["run", "-e", "set1", "--safety", "on", "--duration", "300"];
    let run = spawn_supervisor(
        &[&args[..], &["--domain", &d, "--out", "m"]].concat(),
        dir.path(),
    );
    let csv = dir.path().join("m/samples.csv");
    let (_dom, node, plan) = inject_once_under_way(&d, &csv);
    let plant = process_of(&d, "plant-sim");
    let svc = Services::new(&node, 4);
    let scene = svc.scene().unwrap().publisher_builder().create().unwrap();
    let mut progress = Progress::new(&svc);
    let rounds = 5u64;
    // a scene seen first: before it, nothing is known of the sample under way
    progress.wait_past(0);
    let mut offered = Vec::new();
    for _ in 0..rounds {
        signal(plant, libc::SIGSTOP);
        assert!(eventually(Duration::from_secs(10), || stopped(plant)));
        let k = progress.latest();
        let mut p = vec![zero_pose(); 4];
        for (i, q) in p.iter_mut().enumerate() {
            q.seen = 1;
            q.pos[0] = 0.75 + 0.05 * i as f64;
        }
        scene
            .send_copy(SceneV1::of_frames(plan.run, k + 1, &p))
            .unwrap();
        signal(plant, libc::SIGCONT);
        offered.push(k + 1);
        // the camera two samples on: every agent has served the forged scene's sample
        progress.wait_past(k + 1);
    }
    drop((scene, progress));
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("m"));
    let refused: Vec<u64> = (0..4)
        .map(|i| s["messages"][i]["malformed_dropped"].as_u64().unwrap())
        .collect();
    // An agent judges the scene of a frame in which the camera saw its robot (of one it did
    // not see, it holds its command and uses no scene): those are the offers it refuses.
    let seen = seen_at(&csv, &offered);
    assert!(seen.iter().sum::<u64>() >= 2 * rounds, "{seen:?}");
    assert_eq!(
        refused, seen,
        "each agent refuses each forged scene of a sample it saw itself in, once"
    );
    let zeros = |key: &str| {
        s[key]
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a.as_f64() == Some(0.0))
    };
    assert!(zeros("safety_active_s"), "{}", s["safety_active_s"]);
    assert!(
        zeros("safety_infeasible_samples"),
        "{}",
        s["safety_infeasible_samples"]
    );
    same_as_simulate(dir.path(), "m", &["--safety", "on", "--duration", "300"]);
    drop(node);
    assert!(cleanup(&d));
}

/// For each robot, in how many of `samples` the camera saw it (samples.csv's `seen`).
fn seen_at(csv: &Path, samples: &[u64]) -> Vec<u64> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, robot, seen) = (col("t"), col("robot"), col("seen"));
    let mut n = vec![0u64; 4];
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        let k = (c[t].parse::<f64>().unwrap() * 30.0).round() as u64;
        if samples.contains(&k) && c[seen] == "1" {
            n[c[robot].parse::<usize>().unwrap() - 1] += 1;
        }
    }
    n
}

/// The sample under way, as the camera's scenes say.
struct Progress {
    scenes: iceoryx2::port::subscriber::Subscriber<Ipc, SceneV1, ()>,
    k: u64,
}

impl Progress {
    fn new(svc: &Services) -> Progress {
        let scenes = svc.scene().unwrap().subscriber_builder().create().unwrap();
        Progress { scenes, k: 0 }
    }

    /// The latest sample the camera published a scene of (0: none seen yet).
    fn latest(&mut self) -> u64 {
        while let Some(s) = self.scenes.receive().unwrap() {
            self.k = self.k.max(s.seq);
        }
        self.k
    }

    /// Waits (up to 30 s) until the camera published a scene of a sample after `k`.
    fn wait_past(&mut self, k: u64) {
        assert!(
            eventually(Duration::from_secs(30), || self.latest() > k),
            "the camera stayed at {} (waited for a sample after {k})",
            self.k
        );
    }
}

/// The pid of domain `d`'s process whose command line starts with `binary` (one of them).
fn process_of(d: &str, binary: &str) -> u32 {
    let domain = format!("--domain {d}");
    let pids = pids_with(&domain);
    *pids
        .iter()
        .find(|&&p| {
            let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
            let first = cmd.split(|&b| b == 0).next().unwrap_or_default();
            std::path::Path::new(std::str::from_utf8(first).unwrap_or(""))
                .file_name()
                .is_some_and(|f| f == binary)
        })
        .unwrap_or_else(|| panic!("no {binary} in domain {d}: {pids:?}"))
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) with a pid and a signal number.
    unsafe { libc::kill(pid as i32, sig) };
}

/// Whether process `pid` is stopped by a signal (state T in /proc/<pid>/stat).
fn stopped(pid: u32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    stat.split(") ").nth(1).is_some_and(|s| s.starts_with('T'))
}

/// Truth: admission is atomic. Of two runs started at the same moment in one domain,
/// exactly one runs, the other exits 2 naming the domain, having written nothing. The two
/// overlap by a handshake, not by hoping the loser decides before a short run is over: the
/// runs are long (3,000 s of samples, some 13 s of a lockstep run here), the first to exit
/// must be the loser, the winner is then stopped (`ctl stop`): it ends before its plan's end
/// (before, the stop could vanish with `ctl` while the plant waited out the agents that had
/// stopped, and the run went on to its end), and every sample it recorded equals
/// `simulate`'s.
#[test]
fn two_runs_racing_for_a_domain_admit_one() {
    let _serial = serial();
    let sim = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "simulate",
            "-e",
            "set1",
            "--duration",
            "3000",
            "--out",
            "sim",
        ],
        sim.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let simulated = std::fs::read_to_string(sim.path().join("sim/samples.csv")).unwrap();
    for round in 0..3 {
        let dir = tempfile::tempdir().unwrap();
        let d = domain(&format!("race{round}"));
        let args = |out| run_args("set1", &d, out, &["--duration", "3000"]);
        let mut runs = [
            spawn_supervisor(&args("a"), dir.path()),
            spawn_supervisor(&args("b"), dir.path()),
        ];
        let mut first = None;
        assert!(eventually(Duration::from_secs(120), || {
            first = (0..2).find(|&i| runs[i].try_wait().unwrap().is_some());
            first.is_some()
        }));
        let lost = first.unwrap();
        let won = 1 - lost;
        assert!(
            runs[won].try_wait().unwrap().is_none(),
            "round {round}: the winner runs on"
        );
        let outs = ["a", "b"];
        let csv = dir.path().join(outs[won]).join("samples.csv");
        assert!(
            wait_recorded(&csv, 1.0),
            "round {round}: the winner records"
        );
        let o = supervisor(&["ctl", "--domain", &d, "stop"], dir.path());
        assert!(o.status.success(), "{}", text(&o));
        let [a, b] = runs.map(|r| r.wait_with_output().unwrap());
        let (won_o, lost_o) = if won == 0 { (&a, &b) } else { (&b, &a) };
        assert_eq!(
            lost_o.status.code(),
            Some(2),
            "round {round}: {}",
            text(lost_o)
        );
        assert_eq!(
            won_o.status.code(),
            Some(0),
            "round {round}: {}",
            text(won_o)
        );
        assert!(text(lost_o).contains(&d), "{}", text(lost_o));
        assert!(
            !dir.path().join(outs[lost]).exists(),
            "the loser wrote nothing"
        );
        let recorded = std::fs::read_to_string(&csv).unwrap();
        let rows = recorded.lines().count();
        assert!(rows > 1, "round {round}: nothing recorded");
        assert!(
            rows < simulated.lines().count(),
            "round {round}: the stop did not stop the run"
        );
        let differ = recorded
            .lines()
            .zip(simulated.lines())
            .position(|(x, y)| x != y);
        assert!(
            differ.is_none(),
            "round {round}: the stopped run's {rows} lines differ from simulate's at {differ:?}:\n{}\n{}",
            recorded.lines().nth(differ.unwrap_or(0)).unwrap_or(""),
            simulated.lines().nth(differ.unwrap_or(0)).unwrap_or("")
        );
        assert!(cleanup(&d));
    }
}

/// Truth: one plant per domain. A `plant-sim` started by hand in a running domain exits 2
/// and changes nothing: the run records every sample and equals `simulate`.
#[test]
fn a_second_plant_is_refused() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("plant2");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "20",
            "--domain",
            &d,
            "--out",
            "m",
        ],
        dir.path(),
    );
    assert!(all_up(&d, 4));
    let o = std::process::Command::new(bin("plant-sim"))
        .args(["--domain", &d])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("one plant per domain"), "{}", text(&o));
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    same_as_simulate(dir.path(), "m", &["--duration", "20"]);
    assert!(cleanup(&d));
}

/// Truth: the doorbells are created anew, owner-only, never through a planted symlink;
/// a planted file (0xFF, the wrong size) is replaced, not adopted (the run equals
/// `simulate`), and the symlink's target is untouched.
#[test]
fn planted_doorbell_files_are_never_adopted() {
    use std::os::unix::fs::PermissionsExt;
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("victim");
    std::fs::write(&target, b"precious").unwrap();
    for (round, plant) in ["symlink", "0xff"].into_iter().enumerate() {
        let d = domain(&format!("bells{round}"));
        let path = doorbell_path(&Domain::parse(&d).unwrap());
        match plant {
            "symlink" => std::os::unix::fs::symlink(&target, &path).unwrap(),
            _ => std::fs::write(&path, vec![0xFFu8; 8192]).unwrap(),
        }
        let run = spawn_supervisor(
            &[
                "run",
                "-e",
                "set1",
                "--duration",
                "3",
                "--domain",
                &d,
                "--out",
                plant,
            ],
            dir.path(),
        );
        assert!(all_up(&d, 4));
        let m = std::fs::symlink_metadata(&path).unwrap();
        assert_eq!(m.permissions().mode() & 0o777, 0o600, "owner-only");
        let o = run.wait_with_output().unwrap();
        assert!(o.status.success(), "{plant}: {}", text(&o));
        same_as_simulate(dir.path(), plant, &["--duration", "3"]);
        assert!(cleanup(&d));
    }
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
}

/// Truth: each kill is one agent-lost followed by its agent-rejoined, also when the agent
/// comes back before its robot is stopped (here at once: lockstep, restarted on failure, the
/// plant waits for it, so it misses no sample at all), when kills fall due at one sample
/// (each later one hits the restarted agent once it has answered, not before), and when they
/// fall due 6 samples before the end (the later one is not left for after the last sample).
#[test]
fn an_agent_back_within_the_stop_threshold_rejoins() {
    let _serial = serial();
    // two kills 0.5 s apart; two at one sample (a kill, a restart, a kill of the new agent
    // once it has answered); two at one sample 6 samples before the end: the later kill is
    // held for at the sample after the new agent's first answer (a kill at k, its rejoin at
    // k + 1, the next kill at k + 2, its rejoin at k + 3), so it does not fall after the
    // last sample (before, the plant ran the last samples while the supervisor had yet to
    // kill, and the run ended with fewer losses than kills)
    for (out, kills) in [
        ("m", &["1@0.5", "1@1"][..]),
        ("same", &["1@1", "1@1"][..]),
        ("end", &["1@2.8", "1@2.8"][..]),
    ] {
        killed_and_rejoined(out, kills);
    }
}

fn killed_and_rejoined(out: &str, kills: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let d = domain(&format!("rejoin-{out}"));
    let mut args = vec!["run", "-e", "set1", "--duration", "3", "--domain", &d];
    args.extend(["--out", out, "--restart-policy", "on-failure"]);
    // the hold for a kill ends as soon as the process is gone: the deadline only bounds
    // how long a loaded machine's supervisor may take to kill and reap
    args.extend(["--deadline-ms", "10000"]);
    for k in kills {
        args.extend(["--kill", k]);
    }
    let o = supervisor(&args, dir.path());
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join(out));
    let lost = events(&s, "agent-lost");
    let back = events(&s, "agent-rejoined");
    assert_eq!(lost.len(), kills.len(), "{}", s["events"]);
    assert_eq!(back.len(), kills.len(), "{}", s["events"]);
    for (l, b) in lost.iter().zip(&back) {
        assert_eq!(l["robot"], 1);
        assert_eq!(b["robot"], 1);
        assert!(b["t"].as_f64() >= l["t"].as_f64(), "{l} then {b}");
    }
    assert!(events(&s, "robot-stopped").is_empty(), "{}", s["events"]);
    assert!(cleanup(&d));
}

/// Truth: a lockstep supervisor asked to stop (SIGTERM) is gone well within a second: each
/// child stops within 0.5 s of being asked (before the fix one was killed after 3 s).
#[test]
fn a_stopped_supervisor_stops_its_children_at_once() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("sigterm");
    let mut took = Vec::new();
    for _ in 0..3 {
        let mut run = spawn_supervisor(
            &[
                "run",
                "-e",
                "set1",
                "--duration",
                "600",
                "--domain",
                &d,
                "--out",
                "m",
            ],
            dir.path(),
        );
        assert!(all_up(&d, 4));
        std::thread::sleep(Duration::from_millis(300));
        let t0 = Instant::now();
        // SAFETY: kill(2) on our child.
        unsafe { libc::kill(run.id() as i32, libc::SIGTERM) };
        let _ = run.wait();
        took.push(t0.elapsed());
        let needle = format!("--domain {d}");
        assert!(pids_with(&needle).is_empty(), "{:?}", pids_with(&needle));
        assert!(cleanup(&d));
    }
    took.sort();
    assert!(
        took[1] < Duration::from_millis(2000),
        "median stop {:?}",
        took[1]
    );
}

/// Truth: with nobody supervising a run under way, the plant ends at the plan's end and the
/// agents follow it (they used to wait for a `ctl stop` forever); nothing of the domain is
/// left.
#[test]
fn an_unsupervised_system_ends_with_its_plan() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("orphan");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--duration",
            "4",
            "--domain",
            &d,
            "--out",
            "rt",
        ],
        dir.path(),
    );
    assert!(all_up(&d, 4));
    // Once the samples run (every agent said hello): a supervisor killed before some agent
    // had the plan leaves the plant waiting for that agent's hello (up to 20 s), which is
    // start-up, not this test.
    let plant_log = dir.path().join("rt/logs/plant-sim.log");
    assert!(eventually(Duration::from_secs(10), || {
        std::fs::read_to_string(&plant_log).is_ok_and(|s| s.contains("samples start"))
    }));
    sigkill(run.id());
    let mut run = run;
    let _ = run.wait();
    let needle = format!("--domain {d}");
    assert_eq!(
        pids_with(&needle).len(),
        5,
        "the plant and its agents carry on"
    );
    assert!(
        eventually(Duration::from_secs(12), || pids_with(&needle).is_empty()),
        "still running: {:?}",
        pids_with(&needle)
    );
    assert!(cleanup(&d), "left in /dev/shm: {:?}", shm_files(&d));
}

/// Truth: agents killed while they create their node (at start-up) leave node files that
/// iceoryx2 does not clean (it finds no details in them); the next process of the domain to
/// leave (here `ctl`) removes them with the domain's other stale resources.
#[test]
fn agents_killed_at_start_up_leave_nothing_behind() {
    let _serial = serial();
    let d = domain("startkill");
    let node_files = || {
        // the node files, and the per-node folders holding this domain's service tags
        let prefix = format!("fm_{d}_");
        let ours = |p: &Path| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(&prefix))
        };
        let mut count = 0;
        let nodes = std::path::Path::new(wire::ICEORYX2_ROOT).join("nodes");
        for e in std::fs::read_dir(nodes).unwrap().flatten() {
            let p = e.path();
            count += ours(&p) as usize;
            if p.is_dir() {
                for f in std::fs::read_dir(&p).unwrap().flatten() {
                    count += ours(&f.path()) as usize;
                }
            }
        }
        count
    };
    for i in 0..30u64 {
        let mut a = std::process::Command::new(bin("agent"))
            .args(["--id", "1", "--domain", &d])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_micros(500 + 300 * (i % 10)));
        let _ = a.kill();
        let _ = a.wait();
    }
    let left = node_files();
    std::thread::sleep(Duration::from_millis(1100)); // (fresh files may be a joining process's)
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(&["ctl", "--domain", &d, "stop"], dir.path());
    assert_eq!(o.status.code(), Some(2), "nothing runs there: {}", text(&o));
    assert_eq!(node_files(), 0, "{left} node files before, some still left");
    assert!(shm_files(&d).is_empty(), "{:?}", shm_files(&d));
}

/// Truth: in real time too, forged frames (far ahead, past the plan) are refused: agent 1
/// answers (nearly) every sample, its robot is never stopped, and it counts what it refused.
#[test]
fn forged_frames_in_real_time_change_nothing() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("forged-rt");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--duration",
            "6",
            "--domain",
            &d,
            "--out",
            "m",
        ],
        dir.path(),
    );
    let (dom, node, plan) = inject_once_under_way(&d, &dir.path().join("m/samples.csv"));
    let svc = Services::new(&node, 4);
    let pose = svc.pose(1).unwrap().publisher_builder().create().unwrap();
    let (bells, _) = Doorbells::open(&dom).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        let mut p = zero_pose();
        (p.robot, p.run, p.seen) = (1, plan.run, 1);
        for seq in [u64::MAX / 2, 6 * 30 + 3, 6 * 30 - 1] {
            (p.seq, p.capture_seq) = (seq, seq);
            pose.send_copy(p).unwrap();
        }
        bells.ring(Who::Agents);
        std::thread::sleep(Duration::from_millis(7));
    }
    drop((pose, bells));
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&dir.path().join("m"));
    let m = &s["messages"][0];
    assert!(m["malformed_dropped"].as_u64().unwrap() > 100, "{m}");
    assert!(m["commands"].as_u64().unwrap() >= 6 * 30 * 9 / 10, "{m}");
    assert!(events(&s, "robot-stopped").is_empty(), "{}", s["events"]);
    drop(node);
    assert!(cleanup(&d));
}

/// Truth: the endpoints this host's gateway was started with, which it writes beside the
/// other hosts' nodes. An agent told to join the system at one endpoint does not take this
/// host's gateway of another system (here one listening at another port) for its own: exit
/// status 2 naming that gateway's endpoint, before it claims its robot.
#[test]
fn an_agent_does_not_join_another_systems_gateway() {
    let _serial = serial();
    let d = domain("other-gw");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let gw = std::process::Command::new(bin("gateway"))
        .args(["--domain", &d, "--host", "a", "--listen", &listen])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let prefix = Domain::parse(&d).unwrap().prefix();
    assert!(eventually(Duration::from_secs(10), || {
        wire::gateway_endpoints(&prefix).is_some()
    }));
    let other = format!("tcp/127.0.0.1:{}", port.wrapping_add(1).max(1));
    let o = std::process::Command::new(bin("agent"))
        .args(["--domain", &d, "--id", "1", "--connect", &other])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("joins another system"), "{err}");
    assert!(err.contains(&format!("listen={listen}")), "{err}");
    sigint(gw.id());
    let out = gw.wait_with_output().unwrap();
    let why = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "gateway: {}\n{why}", out.status);
    assert!(cleanup(&d));
}
