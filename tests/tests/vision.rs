//! The closed loop through real detection: `supervisor run --poses vision-synthetic` renders
//! the plant's ground truth as the overhead camera would see it, detects the ArUco markers
//! with OpenCV and feeds the agents what it measured.

use system_tests::*;

/// The issue's figure: set1 with poses from the synthetic camera keeps the mean error norm
/// within 2 mm of the same run fed by the plant's noise-free poses.
#[test]
fn set1_through_the_synthetic_camera_stays_within_2_mm() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("vision");
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--noise",
            "off",
            "--poses",
            "vision-synthetic",
            "--domain",
            &d,
            "--out",
            "v",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = supervisor(
        &["simulate", "-e", "set1", "--noise", "off", "--out", "s"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let (v, s) = (
        summary(&dir.path().join("v")),
        summary(&dir.path().join("s")),
    );
    let (ev, es) = (
        v["mean_error_norm_m"].as_f64().unwrap(),
        s["mean_error_norm_m"].as_f64().unwrap(),
    );
    // Bounds at 1.5x what this camera measures (a regression of 2x fails): with the presets'
    // robots (wheel lag, radio latency) started on their slots, the camera adds 0.54 mm to
    // the mean error norm of perfect poses (0.087 mm), and its steady state (the last 10 s)
    // is 0.66 mm where perfect poses give under a micrometre.
    assert!(
        (ev - es).abs() < 0.8e-3,
        "through the camera {ev} m vs plant poses {es} m"
    );
    let last10 = |x: &serde_json::Value| {
        x["segments"][0]["last10s_mean_error_norm_m"]
            .as_f64()
            .unwrap()
    };
    assert!(last10(&s) < 1e-6, "perfect poses: {}", last10(&s));
    assert!(
        last10(&v) < 1.0e-3,
        "steady state through the camera: {} m",
        last10(&v)
    );
    assert_eq!(v["samples_recorded"], 1885);
    for m in v["messages"].as_array().unwrap() {
        assert_eq!(m["commands"], 1885, "every frame answered: {m}");
    }
    // Every marker was found in every frame: no sample was held for lack of a pose.
    let csv = std::fs::read_to_string(dir.path().join("v/samples.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let seen = head.iter().position(|h| *h == "seen").unwrap();
    let unseen = csv
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(seen) == Some("0"))
        .count();
    assert_eq!(unseen, 0, "{unseen} robot-samples without a detection");
    // The recording has the camera's pose error against the ground truth it rendered.
    let cam = &v["vision"];
    // (measured: 0.23 mm, 0.30 deg)
    assert!(cam["position_rms_m"].as_f64().unwrap() < 0.35e-3, "{cam}");
    assert!(cam["heading_rms_deg"].as_f64().unwrap() < 0.45, "{cam}");
    assert_eq!(cam["missed"], 0);
    assert_eq!(cam["found"], 4 * 1885);
    assert!(shm_files(&d).is_empty());
}

/// `vision poses` of a recording: its rows (frame, robot, seen, x, y, theta), as text.
fn measured_poses(input: &str, calibration: &str, cwd: &std::path::Path) -> Vec<Vec<String>> {
    let o = vision(
        &["poses", "--input", input, "--calibration", calibration],
        cwd,
    );
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn vision(args: &[&str], cwd: &std::path::Path) -> std::process::Output {
    std::process::Command::new(bin("vision"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("vision runs")
}

/// A run through the synthetic camera (webcam lens, perspective) records its frames as a
/// lossless video with the camera's calibration beside it. Truth: the recorded run itself.
/// Replaying the video through `vision` in step with the plant gives the same run again, byte
/// for byte, and the offline replay (`vision poses`) finds every marker in every frame.
#[test]
fn a_recorded_run_replays_from_its_video_to_the_same_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (d1, d2) = (domain("rec"), domain("replay"));
    let common = ["run", "-e", "set1", "--duration", "2", "--noise", "off"];
    let rec = [
        &common[..],
        &[
            "--poses",
            "vision-synthetic",
            "--camera-lens",
            "--record-frames",
            "cam.mkv",
            "--domain",
            &d1,
            "--out",
            "a",
        ],
    ]
    .concat();
    let o = supervisor(&rec, dir.path());
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.path().join("cam.toml").exists(), "calibration beside");
    let rep = [
        &common[..],
        &[
            "--poses",
            "vision-replay",
            "--replay",
            "cam.mkv",
            "--domain",
            &d2,
            "--out",
            "b",
        ],
    ]
    .concat();
    let o = supervisor(&rep, dir.path());
    assert!(o.status.success(), "{}", text(&o));
    let read = |p: &str| std::fs::read(dir.path().join(p)).unwrap();
    assert!(
        read("a/samples.csv") == read("b/samples.csv"),
        "replay differs"
    );
    let (a, b) = (
        summary(&dir.path().join("a")),
        summary(&dir.path().join("b")),
    );
    assert_eq!(a["vision"], b["vision"]);
    assert_eq!(a["vision"]["missed"], 0);
    assert!(a["vision"]["position_rms_m"].as_f64().unwrap() < 1.5e-3);
    // A replay longer than the recording: the samples without a frame have the robots
    // unseen (reported missing, never invented), and the run completes.
    let longer = [
        &common[..3],
        &[
            "--duration",
            "3",
            "--noise",
            "off",
            "--poses",
            "vision-replay",
            "--replay",
            "cam.mkv",
            "--domain",
            &d2,
            "--out",
            "c",
        ],
    ]
    .concat();
    let o = supervisor(&longer, dir.path());
    assert!(o.status.success(), "{}", text(&o));
    let c = summary(&dir.path().join("c"));
    let recorded = a["samples_recorded"].as_u64().unwrap();
    assert_eq!(c["vision"]["found"].as_u64().unwrap(), 4 * recorded);
    assert_eq!(
        c["vision"]["missed"].as_u64().unwrap(),
        4 * (c["samples_recorded"].as_u64().unwrap() - recorded)
    );
    let rows = measured_poses("cam.mkv", "cam.toml", dir.path());
    let frames = a["samples_recorded"].as_u64().unwrap() as usize;
    assert_eq!(rows.len(), 4 * frames, "4 robots x {frames} frames");
    assert!(
        rows.iter().all(|r| r[2] == "1"),
        "every marker in every frame"
    );
    assert!(shm_files(&d1).is_empty() && shm_files(&d2).is_empty());
}

/// A missing camera, a device that is not a camera, a corrupt video, a corrupt calibration:
/// each is a clear error naming it and a non-zero exit, while the system running in the
/// domain carries on untouched (every agent answers every sample, none is lost). A replay of
/// a missing recording stops `supervisor run` with the camera's error.
#[test]
fn bad_camera_sources_are_clear_errors_and_the_agents_carry_on() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("badcam");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "4",
            "--realtime",
            "--domain",
            &d,
            "--out",
            "r",
        ],
        dir.path(),
    );
    let p = dir.path();
    let cal = p.join("cal.toml");
    std::fs::write(
        &cal,
        "width = 1280\nheight = 720\ndictionary = \"DICT_4X4_50\"\n\
         image_to_floor = [[0.0032258, 0.0, -2.0645], [0.0, -0.0032258, 1.1613], [0.0, 0.0, 1.0]]\n\
         reprojection_error_m = 0.0\n\n[[robot]]\nrobot = 1\nmarker = 1\nside_m = 0.1\noffset = [0.02, 0.0]\n",
    )
    .unwrap();
    std::fs::write(p.join("corrupt.mkv"), vec![0x5au8; 4096]).unwrap();
    std::fs::write(p.join("bad.toml"), "width = 1280\nheight = \"tall\"\n").unwrap();
    // while the system runs (not after a guessed time)
    assert!(all_up(&d, 4));
    let cases: [(&[&str], &[&str]); 4] = [
        (
            &["--camera", "/dev/video99", "--calibration", "cal.toml"],
            &["/dev/video99", "no such device"],
        ),
        (
            &["--camera", "/dev/null", "--calibration", "cal.toml"],
            &["/dev/null", "cannot open"],
        ),
        (
            &["--video", "corrupt.mkv", "--calibration", "cal.toml"],
            &["corrupt.mkv", "cannot open"],
        ),
        (
            &["--video", "corrupt.mkv", "--calibration", "bad.toml"],
            &["bad.toml", "line 2"],
        ),
    ];
    for (args, needles) in cases {
        let a = [&["run", "--domain", &d][..], args].concat();
        let o = vision(&a, p);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        for n in needles {
            assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
        }
    }
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&p.join("r"));
    assert!(events(&s, "agent-lost").is_empty(), "{}", s["events"]);
    // The agents carried on: each answered (nearly) every sample, no robot was stopped.
    let samples = s["samples_recorded"].as_u64().unwrap();
    assert_eq!(samples, 4 * 30);
    for m in s["messages"].as_array().unwrap() {
        assert!(m["commands"].as_u64().unwrap() >= samples * 95 / 100, "{m}");
    }
    assert!(events(&s, "robot-stopped").is_empty(), "{}", s["events"]);
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--poses",
            "camera",
            "--camera",
            "/dev/video99",
            "--calibration",
            "cal.toml",
            "--domain",
            &d,
            "--out",
            "c",
        ],
        p,
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("/dev/video99") && err.contains("no such device"),
        "{err}"
    );
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--poses",
            "vision-replay",
            "--replay",
            "missing.mkv",
            "--domain",
            &d,
            "--out",
            "m",
        ],
        p,
    );
    // A missing replay is the user's mistake, seen before anything starts: exit 2, no output.
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--replay missing.mkv") && err.contains("No such file"),
        "{err}"
    );
    assert!(!p.join("m").exists(), "output written");
    assert!(shm_files(&d).is_empty(), "{:?}", shm_files(&d));
}

/// Free running from an image sequence: `vision run --input` publishes, per frame, the same
/// pose messages the plant would (robot, run, sample = frame number, time = frame over the
/// rate), and what it publishes is what `vision poses` measures of the same frames (truth:
/// the offline replay, a separate code path over the same files).
#[test]
fn a_free_running_image_sequence_publishes_what_vision_poses_measures() {
    use std::time::{Duration, Instant};
    use wire::{
        status_kind, zero_status, Domain, Doorbells, PlanWire, PoseV1, Services, WIRE_VERSION,
    };
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    std::fs::create_dir(p.join("fr")).unwrap();
    let (d1, d2) = (domain("frames"), domain("free"));
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "1",
            "--poses",
            "vision-synthetic",
            "--record-frames",
            "fr/%05d.png",
            "--domain",
            &d1,
            "--out",
            "a",
        ],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let expected = measured_poses("fr/%05d.png", "fr/calibration.toml", p);
    // A plan of our own in a fresh domain: the camera is the pose source, nobody else.
    let o = supervisor(&["simulate", "-e", "set1", "--print-config"], p);
    assert!(o.status.success(), "{}", text(&o));
    let plan = PlanWire {
        run: 77,
        experiment_toml: String::from_utf8(o.stdout).unwrap(),
        lockstep: false,
        deadline_us: 20_000,
        poses: wire::PoseSource::Camera,
        warm_up_us: 0,
        expect: vec![],
        kills: vec![],
        switches: vec![],
        robots: None,
    }
    .encode()
    .unwrap();
    // This test is the supervisor: its node, and the doorbells it creates before the plan.
    let node = Domain::parse(&d2).unwrap().node("supervisor").unwrap();
    let _bells = Doorbells::create(&Domain::parse(&d2).unwrap(), 4).unwrap();
    let plan_pub = Services::plan(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    plan_pub.send_copy(plan).unwrap();
    let svc = Services::new(&node, 4);
    let subs: Vec<_> = (1..=4)
        .map(|i| svc.pose(i).unwrap().subscriber_builder().create().unwrap())
        .collect();
    let mut cam = std::process::Command::new(bin("vision"))
        .args([
            "run",
            "--input",
            "fr/%05d.png",
            "--calibration",
            "fr/calibration.toml",
            "--domain",
            &d2,
        ])
        .current_dir(p)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut got: Vec<PoseV1> = Vec::new();
    let t0 = Instant::now();
    // The robots' side says it is up (as plant-sim does): the camera starts on it.
    let status_pub = svc.status().unwrap().publisher_builder().create().unwrap();
    let mut ready = zero_status();
    ready.kind = status_kind::PLANT;
    ready.run = 77;
    ready.agents = 4;
    let status = loop {
        // As the supervisor does: late subscribers get the plan at the next send.
        plan_pub.send_copy(plan).unwrap();
        status_pub.send_copy(ready).unwrap();
        for s in &subs {
            while let Some(m) = s.receive().unwrap() {
                got.push(*m);
            }
        }
        if let Some(st) = cam.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = cam.kill();
            let o = cam.wait_with_output().unwrap();
            panic!(
                "vision did not end ({} poses received): {}",
                got.len(),
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    for s in &subs {
        while let Some(m) = s.receive().unwrap() {
            got.push(*m);
        }
    }
    assert!(status.success(), "vision exited {status}");
    assert_eq!(got.len(), expected.len(), "one message per frame and robot");
    for row in &expected {
        let (k, robot): (u64, u32) = (row[0].parse().unwrap(), row[1].parse().unwrap());
        let m = got
            .iter()
            .find(|m| m.seq == k && m.robot == robot)
            .unwrap_or_else(|| panic!("no pose of robot {robot} for frame {k}"));
        assert_eq!((m.version, m.run, m.seen), (WIRE_VERSION, 77, 1));
        assert_eq!(m.t, k as f64 / 30.0);
        let num = |i: usize| row[i].parse::<f64>().unwrap();
        assert_eq!((m.pos[0], m.pos[1], m.theta), (num(3), num(4), num(5)));
    }
    drop((subs, plan_pub, status_pub, svc));
    drop(node);
    assert!(cleanup(&d2), "left in /dev/shm: {:?}", shm_files(&d2));
    assert!(shm_files(&d1).is_empty());
}

/// A video played as the camera of a real-time run (`--poses camera --video`): no plant, the
/// robots' side records what the camera measured with the agents' commands. Truth: the
/// offline replay of the same video (`vision poses`): the recording holds exactly its poses,
/// every frame, and the agents answered (nearly) every one.
#[test]
fn a_video_plays_as_the_live_camera_of_a_real_time_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let (d1, d2) = (domain("vid-rec"), domain("vid-live"));
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "2",
            "--poses",
            "vision-synthetic",
            "--record-frames",
            "cam.mkv",
            "--domain",
            &d1,
            "--out",
            "a",
        ],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--poses",
            "camera",
            "--video",
            "cam.mkv",
            "--calibration",
            "cam.toml",
            "--domain",
            &d2,
            "--out",
            "live",
        ],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&p.join("live"));
    let frames = summary(&p.join("a"))["samples_recorded"].as_u64().unwrap();
    assert_eq!(
        s["samples_recorded"].as_u64().unwrap(),
        frames,
        "every frame recorded"
    );
    assert_eq!(s["vision"]["found"].as_u64().unwrap(), 4 * frames);
    assert!(
        s["vision"]["position_rms_m"].is_null(),
        "no ground truth with a camera"
    );
    for m in s["messages"].as_array().unwrap() {
        assert!(m["commands"].as_u64().unwrap() * 10 >= frames * 9, "{m}");
    }
    let poses = measured_poses("cam.mkv", "cam.toml", p);
    let csv = std::fs::read_to_string(p.join("live/samples.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), poses.len());
    for (rec, meas) in rows.iter().zip(&poses) {
        // samples.csv: t,robot,x,y,theta,...; vision poses: frame,robot,seen,x,y,theta
        assert_eq!(rec[1], meas[1]);
        for (a, b) in [(2, 3), (3, 4), (4, 5)] {
            assert_eq!(
                rec[a].parse::<f64>().unwrap(),
                meas[b].parse::<f64>().unwrap(),
                "frame {} robot {}",
                meas[0],
                meas[1]
            );
        }
    }
    // With real robots the safety rule is the same: an agent killed mid-run has its robot
    // stopped (wheels at zero in every later record) 200 ms of sample time after it is lost.
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--realtime",
            "--poses",
            "camera",
            "--video",
            "cam.mkv",
            "--calibration",
            "cam.toml",
            "--kill",
            "2@0.5",
            "--domain",
            &d2,
            "--out",
            "kill",
        ],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&p.join("kill"));
    let stopped = events(&s, "robot-stopped");
    assert_eq!(stopped.len(), 1, "{}", s["events"]);
    assert_eq!(stopped[0]["robot"], 2);
    let t_stop = stopped[0]["t"].as_f64().unwrap();
    // Truth: the agent is lost at the first frame it did not answer (at or after the kill at
    // 0.5 s) and the bridge stops the robot at the first frame with more than 200 ms of
    // silence since its last answer: floor(0.2 * 30) = 6 frames after it was lost.
    let lost = events(&s, "agent-lost");
    assert_eq!(lost.len(), 1, "{}", s["events"]);
    let t_lost = lost[0]["t"].as_f64().unwrap();
    assert!(t_lost >= 0.5 - 1e-9, "lost at {t_lost} s");
    assert!(
        ((t_stop - t_lost) * 30.0 - 6.0).abs() < 1e-6,
        "lost at {t_lost} s, stopped at {t_stop} s"
    );
    let csv = std::fs::read_to_string(p.join("kill/samples.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ct, cr, cwl, cwr) = (col("t"), col("robot"), col("wl"), col("wr"));
    let mut after = 0;
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f[cr] == "2" && f[ct].parse::<f64>().unwrap() >= t_stop {
            after += 1;
            assert_eq!((f[cwl], f[cwr]), ("0", "0"), "robot 2 still driving: {l}");
        }
    }
    assert!(after > 20, "{after} samples after the stop");
    assert!(shm_files(&d1).is_empty() && shm_files(&d2).is_empty());
}
