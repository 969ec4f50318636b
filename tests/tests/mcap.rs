//! Watching a run. run.mcap read back with the `mcap` crate (an independent reader of the format): every
//! channel with its schema, a message per sample and robot, time stamps increasing, the
//! content equal to samples.csv's and summary.json's (the truth: the same run's other
//! outputs), and a killed agent's liveness dropping at its agent-lost event.

use foxglove::messages::Log;
use prost::Message as _;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use system_tests::*;

struct Read {
    /// topic -> (schema name, schema encoding, message encoding)
    channels: BTreeMap<String, (String, String, String)>,
    /// topic -> (log time, data)
    messages: BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    attachments: Vec<(String, Vec<u8>)>,
    /// each chunk's compression
    compression: Vec<String>,
}

fn read(path: &Path) -> Read {
    let bytes = std::fs::read(path).expect("run.mcap");
    let mut r = Read {
        channels: BTreeMap::new(),
        messages: BTreeMap::new(),
        attachments: vec![],
        compression: vec![],
    };
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        r.channels.insert(
            m.channel.topic.clone(),
            (
                s.name.clone(),
                s.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        r.messages
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.to_vec()));
    }
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    r.compression = summary
        .chunk_indexes
        .iter()
        .map(|c| c.compression.clone())
        .collect();
    for a in summary.attachment_indexes {
        let at = mcap::read::attachment(&bytes, &a).unwrap();
        r.attachments.push((at.name, at.data.to_vec()));
    }
    r
}

fn csv_rows(dir: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(dir.join("samples.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

/// Common checks: the channels and schemas, one message per sample on every per-robot
/// channel and on the scene, increasing non-zero time stamps; returns the read file.
fn check_layout(dir: &Path, n: usize, samples: usize) -> Read {
    let r = read(&dir.join("run.mcap"));
    for i in 1..=n {
        for (what, schema, enc) in [
            ("pose", "foxglove.PoseInFrame", "protobuf"),
            ("desired", "foxglove.PoseInFrame", "protobuf"),
            ("state", "fm.RobotState", "jsonschema"),
        ] {
            let topic = format!("/robot{i}/{what}");
            let (s, e, _) = &r.channels[&topic];
            assert_eq!((s.as_str(), e.as_str()), (schema, enc), "{topic}");
            let msgs = &r.messages[&topic];
            assert_eq!(msgs.len(), samples, "{topic}: one message per sample");
            assert!(msgs[0].0 > 0, "{topic}: a zero time stamp");
            assert!(
                msgs.windows(2).all(|w| w[1].0 > w[0].0),
                "{topic}: increasing times"
            );
        }
    }
    assert_eq!(r.channels["/scene"].0, "foxglove.SceneUpdate");
    assert_eq!(r.messages["/scene"].len(), samples);
    assert_eq!(r.channels["/events"].0, "foxglove.Log");
    assert_eq!(r.attachments[0].0, "experiment.toml");
    r
}

fn states(r: &Read, i: usize) -> Vec<Value> {
    r.messages[&format!("/robot{i}/state")]
        .iter()
        .map(|(_, d)| serde_json::from_slice(d).unwrap())
        .collect()
}

fn logs(r: &Read) -> Vec<Log> {
    r.messages
        .get("/events")
        .map(|v| {
            v.iter()
                .map(|(_, d)| Log::decode(d.as_slice()).unwrap())
                .collect()
        })
        .unwrap_or_default()
}

/// Truth: samples.csv's `safety` column (the outcome code of the command in force); the swap
/// preset makes every robot's filter act.
#[test]
fn the_live_view_shows_where_the_safety_filter_acts() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let o = supervisor(&["simulate", "-e", "swap", "--out", "o"], p);
    assert!(o.status.success(), "{}", text(&o));
    let r = read(&p.join("o/run.mcap"));
    let csv = std::fs::read_to_string(p.join("o/samples.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "safety").unwrap();
    let rows = csv_rows(&p.join("o"));
    for i in 1..=4 {
        let mut active = 0;
        for (k, st) in states(&r, i).iter().enumerate() {
            let want = match rows[k * 4 + i - 1][col].as_str() {
                "0" => "pass",
                "1" => "active",
                "2" => "stopped",
                other => panic!("safety code {other}"),
            };
            assert_eq!(st["safety"], want, "robot {i} sample {k}");
            active += (want == "active") as usize;
        }
        assert!(active > 0, "robot {i}: the filter acts in the swap");
    }
}

#[test]
fn a_simulation_opens_in_foxglove_with_what_samples_csv_holds() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let o = supervisor(
        &["simulate", "-e", "set3", "--duration", "30", "--out", "o"],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&p.join("o"));
    let samples = s["samples"].as_u64().unwrap() as usize;
    let r = check_layout(&p.join("o"), 4, samples);
    // every chunk zstd-compressed, and what it holds is what was written (below)
    assert!(!r.compression.is_empty() && r.compression.iter().all(|c| c == "zstd"));
    // the plot channel carries samples.csv's numbers (error norm from ex, ey; the wheels)
    let rows = csv_rows(&p.join("o"));
    for i in 1..=4 {
        for (k, st) in states(&r, i).iter().enumerate() {
            let row = &rows[k * 4 + i - 1];
            let f = |c: usize| row[c].parse::<f64>().unwrap();
            let norm = (f(10).powi(2) + f(11).powi(2)).sqrt();
            assert!((st["error_norm"].as_f64().unwrap() - norm).abs() < 1e-12);
            // (serde_json's reader is not exact to the last bit: 1e-12)
            assert!((st["wl"].as_f64().unwrap() - f(17)).abs() < 1e-12);
            assert_eq!(st["live"], true);
        }
    }
    // set3 switches topology at 20.94 s: one Log, at that time
    let l = logs(&r);
    assert_eq!(l.len(), 1, "{l:?}");
    assert!(l[0].message.starts_with("topology-switch"));
    let (t0, t_log) = (r.messages["/scene"][0].0, r.messages["/events"][0].0);
    assert!(((t_log - t0) as f64 / 1e9 - 20.94).abs() < 1e-6);
    // the attachment is the experiment as run (what --print-config prints)
    let cfg = supervisor(
        &[
            "simulate",
            "-e",
            "set3",
            "--duration",
            "30",
            "--print-config",
        ],
        p,
    );
    assert_eq!(r.attachments[0].1, cfg.stdout);
}

/// The sample of the run's one agent-lost event (summary.json's, at 30 Hz).
fn lost_at(s: &Value) -> usize {
    let lost = events(s, "agent-lost");
    assert_eq!(lost.len(), 1, "{}", s["events"]);
    (lost[0]["t"].as_f64().unwrap() * 30.0).round() as usize
}

/// Truth: robot `i` is live (its agent answered) in every sample before `k_lost` and in none
/// from it on.
fn live_until(r: &Read, i: usize, k_lost: usize, why: &str) {
    let live: Vec<bool> = states(r, i).iter().map(|v| v["live"] == true).collect();
    let silent: Vec<usize> = (0..live.len()).filter(|&k| !live[k]).collect();
    let why = format!("agent-lost at sample {k_lost}, silent {silent:?}, {why}");
    assert!(
        live[..k_lost].iter().all(|&l| l),
        "live before the loss: {why}"
    );
    assert!(
        live[k_lost..].iter().all(|&l| !l),
        "not live from the agent-lost sample on: {why}"
    );
}

/// In lockstep a scripted kill lands at its sample however far behind the supervisor's
/// recording (which decides the kill) runs: the plant holds that sample until the agent is
/// gone. The supervisor is stopped (SIGSTOP) for a second once the samples start: without
/// the hold, the 180 samples of the run are over by then and the kill comes after them.
/// Truth: `--kill 2@4.5` at 30 Hz is sample 135, the first whose time is >= 4.5 s.
#[test]
fn a_scripted_kill_lands_at_its_sample_however_late_the_supervisor_is() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let d = domain("mcap-late");
    let args = run_args("set1", &d, "o", &["--duration", "6", "--kill", "2@4.5"]);
    let run = spawn_supervisor(&args, p);
    let log = p.join("o/logs/plant-sim.log");
    let started = || std::fs::read_to_string(&log).is_ok_and(|t| t.contains("samples start"));
    assert!(eventually(std::time::Duration::from_secs(30), started));
    let pid = run.id() as libc::pid_t;
    // SAFETY: kill(2) on our child, which is not reaped before `wait` below.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(std::time::Duration::from_secs(1));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let s = summary(&p.join("o"));
    let k_lost = lost_at(&s);
    assert_eq!(k_lost, 135, "{}", s["events"]);
    let r = check_layout(&p.join("o"), 4, 180);
    live_until(&r, 2, k_lost, &s["events"].to_string());
    assert!(cleanup(&d));
}

#[test]
fn a_killed_agent_shows_in_the_recording_at_its_agent_lost_sample() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let d = domain("mcap-kill");
    run_ok(
        &run_args("set1", &d, "o", &["--duration", "4", "--kill", "2@1.5"]),
        p,
    );
    let s = summary(&p.join("o"));
    let samples = s["samples_recorded"].as_u64().unwrap() as usize;
    let r = check_layout(&p.join("o"), 4, samples);
    let k_lost = lost_at(&s);
    live_until(&r, 2, k_lost, &s["events"].to_string());
    assert!(states(&r, 1).iter().all(|v| v["live"] == true));
    // the scene draws robot 2's links red (missing) from then on, grey before: set1's full
    // graph has 3 links into and 3 out of robot 2, 12 in all, as segments of two line lists
    let red_links = |k: usize| -> usize {
        let u =
            foxglove::messages::SceneUpdate::decode(r.messages["/scene"][k].1.as_slice()).unwrap();
        let lines = &u.entities[0].lines;
        assert_eq!(lines.len(), 2);
        assert!(lines
            .iter()
            .all(|l| l.r#type == 2 && l.points.len() % 2 == 0));
        let segments = |l: &foxglove::messages::LinePrimitive| l.points.len() / 2;
        assert_eq!(lines.iter().map(segments).sum::<usize>(), 12);
        let (grey, red) = (&lines[0], &lines[1]);
        assert!(grey.color.unwrap().r < 0.8 && red.color.unwrap().r > 0.8);
        segments(red)
    };
    assert_eq!(red_links(k_lost - 1), 0);
    assert_eq!(red_links(k_lost), 6, "the links of robot 2 missing");
    assert_eq!(red_links(samples - 1), 6);
    // the events are summary.json's, each at its time
    let l = logs(&r);
    let all = s["events"].as_array().unwrap();
    assert_eq!(l.len(), all.len());
    for (log, e) in l.iter().zip(all) {
        assert!(
            log.message.starts_with(e["kind"].as_str().unwrap()),
            "{log:?} {e}"
        );
        let t = log.timestamp.unwrap();
        let t0 = r.messages["/scene"][0].0;
        let at = (t.sec() as u64 * 1_000_000_000 + t.nsec() as u64 - t0) as f64 / 1e9;
        assert!((at - e["t"].as_f64().unwrap()).abs() < 1e-6);
    }
    assert!(cleanup(&d));
}

/// The live view (`run --live`): a WebSocket client (tungstenite, speaking the Foxglove
/// protocol: advertise, subscribe, binary message data) receives robot 1's poses while the
/// run goes on. Truth: every pose received is one samples.csv recorded for robot 1.
#[test]
fn the_live_view_serves_the_poses_of_a_running_system() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let d = domain("live");
    let args = run_args(
        "set1",
        &d,
        "o",
        &["--realtime", "--duration", "6", "--live", "127.0.0.1:0"],
    );
    let mut sup = spawn_supervisor(&args, p);
    let (url, drain) = live_url(&mut sup);
    let poses = live_poses(&url, 60);
    assert!(sup.wait().unwrap().success());
    let _ = drain.join();
    assert!(poses.windows(2).all(|w| w[1].0 > w[0].0), "in order");
    let csv = csv_rows(&p.join("o"));
    for (_, x, y) in &poses {
        let recorded = csv.iter().any(|r| {
            r[1] == "1" && r[2].parse::<f64>().unwrap() == *x && r[3].parse::<f64>().unwrap() == *y
        });
        assert!(recorded, "a pose the run did not record: {x} {y}");
    }
    assert!(cleanup(&d));
}

/// The live view at `url` as a viewer sees it: connects (Foxglove protocol), subscribes to
/// /robot1/pose, and returns the first `count` poses (log time, x, y).
fn live_poses(url: &str, count: usize) -> Vec<(u64, f64, f64)> {
    let mut req = tungstenite::client::IntoClientRequest::into_client_request(url).unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).expect("the live view accepts a client");
    let mut poses = Vec::new();
    let mut subscribed = false;
    while poses.len() < count {
        match ws.read().expect("the live view goes on") {
            tungstenite::Message::Text(t) if !subscribed => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                let ch = v["channels"].as_array().into_iter().flatten();
                if let Some(c) = ch.clone().find(|c| c["topic"] == "/robot1/pose") {
                    assert_eq!(c["schemaName"], "foxglove.PoseInFrame");
                    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": c["id"]}]});
                    ws.send(tungstenite::Message::Text(sub.to_string().into()))
                        .unwrap();
                    subscribed = true;
                }
            }
            tungstenite::Message::Binary(b) if b[0] == 1 => {
                assert_eq!(
                    u32::from_le_bytes(b[1..5].try_into().unwrap()),
                    7,
                    "our subscription"
                );
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let m = foxglove::messages::PoseInFrame::decode(&b[13..]).unwrap();
                let pos = m.pose.unwrap().position.unwrap();
                poses.push((t, pos.x, pos.y));
            }
            _ => {}
        }
    }
    poses
}

/// The URL a child says its live view is at (`live view: ws://...` on stderr); the rest of
/// stderr drained on a thread.
fn live_url(child: &mut std::process::Child) -> (String, std::thread::JoinHandle<()>) {
    use std::io::BufRead;
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(
            err.read_line(&mut line).unwrap() > 0,
            "ended without a live view"
        );
        if let Some(u) = line.trim().strip_prefix("live view: ") {
            let url = u.split_whitespace().next().unwrap().to_string();
            let drain = std::thread::spawn(move || {
                let _ = std::io::copy(&mut err, &mut std::io::sink());
            });
            return (url, drain);
        }
    }
}

/// `supervisor replay`: a recording served again; a viewer that subscribes gets every
/// pose of robot 1, in order. Truth: samples.csv of the same simulation, row for row.
#[test]
fn a_recording_replays_to_the_live_view() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let o = supervisor(
        &["simulate", "-e", "set1", "--duration", "5", "--out", "o"],
        p,
    );
    assert!(o.status.success(), "{}", text(&o));
    let mut rep = std::process::Command::new(bin("supervisor"))
        .args([
            "replay",
            "o/run.mcap",
            "--live",
            "127.0.0.1:0",
            "--speed",
            "20",
        ])
        .current_dir(p)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (url, drain) = live_url(&mut rep);
    let poses = live_poses(&url, 150);
    assert!(rep.wait().unwrap().success());
    let _ = drain.join();
    let rows: Vec<_> = csv_rows(&p.join("o"))
        .into_iter()
        .filter(|r| r[1] == "1")
        .collect();
    assert_eq!(rows.len(), 150);
    for (k, (_, x, y)) in poses.iter().enumerate() {
        assert_eq!(
            (
                rows[k][2].parse::<f64>().unwrap(),
                rows[k][3].parse::<f64>().unwrap()
            ),
            (*x, *y),
            "sample {k}"
        );
    }
    // not a recording: exit 2, named
    std::fs::write(p.join("x.mcap"), b"not mcap").unwrap();
    let o = supervisor(&["replay", "x.mcap", "--live", "127.0.0.1:0"], p);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("x.mcap: not an MCAP file"),
        "{}",
        text(&o)
    );
}

/// `supervisor watch`: an observer attached to a running lockstep system writes what it saw
/// (every sample from the first whole one to the end) and changes nothing. Truth: the same
/// lockstep run without an observer (samples.csv equal to the byte), and samples.csv's rows
/// for the poses watched.
#[test]
fn an_observer_attached_to_a_running_system_changes_nothing() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let (d1, d2) = (domain("watch-a"), domain("watch-b"));
    run_ok(&run_args("set1", &d1, "a", &["--duration", "600"]), p);
    let sup = spawn_supervisor(&run_args("set1", &d2, "b", &["--duration", "600"]), p);
    // once it records (its first flush, 0.5 s into the samples), not after a guessed time:
    // the run is then under way and has seconds to go
    started(&p.join("b/samples.csv"));
    let w = std::process::Command::new(bin("supervisor"))
        .args(["watch", "--domain", &d2, "--mcap", "w.mcap"])
        .current_dir(p)
        .output()
        .unwrap();
    assert!(w.status.success(), "{}", text(&w));
    assert!(sup.wait_with_output().unwrap().status.success());
    let (a, b) = (p.join("a/samples.csv"), p.join("b/samples.csv"));
    assert!(
        std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
        "the observer changed the run"
    );
    let r = read(&p.join("w.mcap"));
    let poses: Vec<(f64, f64)> = r.messages["/robot1/pose"]
        .iter()
        .map(|(_, d)| {
            let pos = foxglove::messages::PoseInFrame::decode(d.as_slice())
                .unwrap()
                .pose
                .unwrap()
                .position
                .unwrap();
            (pos.x, pos.y)
        })
        .collect();
    let rows: Vec<(f64, f64)> = csv_rows(&p.join("b"))
        .into_iter()
        .filter(|r| r[1] == "1")
        .map(|r| (r[2].parse().unwrap(), r[3].parse().unwrap()))
        .collect();
    assert!(
        !poses.is_empty() && poses.len() < rows.len(),
        "joined mid-run: {}",
        poses.len()
    );
    assert_eq!(
        &rows[rows.len() - poses.len()..],
        &poses[..],
        "the samples from the first whole one to the end"
    );
    assert!(cleanup(&d1) && cleanup(&d2));
}

/// `supervisor top --plain`, attached to a running lockstep system for a second: it shows
/// every agent live, and changes nothing. Truth: the same run without it (samples.csv
/// equal to the byte).
#[test]
fn top_attached_to_a_running_system_shows_it_and_changes_nothing() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let (d1, d2) = (domain("top-a"), domain("top-b"));
    run_ok(&run_args("set1", &d1, "a", &["--duration", "1200"]), p);
    let sup = spawn_supervisor(&run_args("set1", &d2, "b", &["--duration", "1200"]), p);
    // once it records (its first flush, 0.5 s into the samples), not after a guessed time:
    // the run is then under way and has seconds to go
    started(&p.join("b/samples.csv"));
    let t = supervisor(&["top", "--domain", &d2, "--plain", "--for", "1"], p);
    assert!(t.status.success(), "{}", text(&t));
    let out = String::from_utf8_lossy(&t.stdout);
    let last = out.rsplit("formation top:").next().unwrap();
    for i in 1..=4 {
        assert!(
            last.contains(&format!("\n{i:<6} live")),
            "robot {i} not live in:\n{last}"
        );
    }
    assert!(
        last.contains("topology full"),
        "set1 runs the full graph: {last}"
    );
    assert!(sup.wait_with_output().unwrap().status.success());
    let (a, b) = (p.join("a/samples.csv"), p.join("b/samples.csv"));
    assert!(
        std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
        "top changed the run"
    );
    assert!(cleanup(&d1) && cleanup(&d2));
}

/// Waits until the run recording into `csv` has flushed its first samples.
fn started(csv: &Path) {
    assert!(
        eventually(std::time::Duration::from_secs(30), || {
            std::fs::read_to_string(csv).is_ok_and(|t| t.lines().count() > 1)
        }),
        "{} never got a sample",
        csv.display()
    );
}
