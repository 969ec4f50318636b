//! Chaos: a real-time system whose agents are killed every few hundred ms (and restarted on
//! failure) and whose plant is killed once. Checked against the runtime's rules, not a
//! recording: the run ends with the plant's error (exit 1) having written what it recorded;
//! a robot whose agent stayed dead has both wheels at zero by the 7th sample after its last
//! command (6 after its agent-lost, the first sample it did not answer); every agent-lost is
//! followed by its agent-rejoined; no process and no shared-memory file of the domain is left.

use std::time::{Duration, Instant};
use system_tests::*;

/// A fixed pseudo-random sequence (the test is the same every time it runs).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

#[test]
fn random_kills_leave_no_robot_driving_and_nothing_behind() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("chaos");
    let mut rng = Lcg(2026);
    let mut kills = Vec::new();
    let mut t = 1.0;
    while t < 10.0 {
        kills.push(format!("{}@{t:.2}", 1 + rng.next() % 4));
        t += 0.3 + (rng.next() % 400) as f64 / 1000.0;
    }
    let mut args: Vec<String> = [
        "run",
        "-v", // info: the log says "agent rejoined" (the handshake below)
        "-e",
        "set1",
        "--realtime",
        "--duration",
        "30",
        "--restart-policy",
        "on-failure",
        "--domain",
        &d,
        "--out",
        "c",
    ]
    .map(String::from)
    .to_vec();
    for k in &kills {
        args.extend(["--kill".to_string(), k.clone()]);
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = spawn_supervisor(&a, dir.path());
    let log = LiveLines::read(run.stderr.take().unwrap());
    assert!(all_up(&d, 4));
    // The plant, once every kill has landed and each killed agent's restart has rejoined: a
    // handshake with the supervisor's log, not a time by which a loaded machine is done.
    let robots: Vec<usize> = kills.iter().map(|k| k[..1].parse().unwrap()).collect();
    assert!(
        eventually(Duration::from_secs(60), || every_kill_rejoined(
            &log.now(),
            &robots
        )),
        "{:#?}",
        log.now()
    );
    let plant = pids_with(&format!("plant-sim --domain {d}"));
    assert_eq!(plant.len(), 1, "{plant:?}");
    sigkill(plant[0]);
    let t0 = Instant::now();
    let o = run.wait_with_output().unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "the run ended with its plant"
    );
    let log = log.finish().into_iter().map(|(_, l)| l + "\n");
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &log.collect::<String>();
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("plant-sim exited"), "{text}");

    let s = summary(&dir.path().join("c"));
    let lost = events(&s, "agent-lost");
    let back = events(&s, "agent-rejoined");
    // each kill hits a live incarnation (one killed and not yet rejoined is waited for)
    assert_eq!(lost.len(), kills.len(), "{kills:?}: {}", s["events"]);
    let csv = dir.path().join("c/samples.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (wl, wr) = (col("wl"), col("wr"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let k_of = |e: &serde_json::Value| (e["t"].as_f64().unwrap() * 30.0).round() as usize;
    for l in &lost {
        let robot = l["robot"].as_u64().unwrap() as usize;
        let rejoin = back
            .iter()
            .filter(|b| b["robot"] == l["robot"] && b["t"].as_f64() >= l["t"].as_f64())
            .map(k_of)
            .min();
        let Some(k_back) = rejoin else {
            panic!("{l} has no agent-rejoined: {}", s["events"]);
        };
        let k_stop = k_of(l) + 6;
        if k_back > k_stop {
            let r = &rows[4 * k_stop + robot - 1];
            assert_eq!(r[1] as usize, robot);
            assert!(
                r[wl] == 0.0 && r[wr] == 0.0,
                "{l}: wheels {} {} at {k_stop}",
                r[wl],
                r[wr]
            );
        }
    }
    let needle = format!("--domain {d}");
    assert!(
        eventually(Duration::from_secs(5), || pids_with(&needle).is_empty()),
        "still running: {:?}",
        pids_with(&needle)
    );
    assert!(
        eventually(Duration::from_secs(5), || shm_files(&d).is_empty()),
        "left in /dev/shm: {:?}",
        shm_files(&d)
    );
}

/// Whether the supervisor's log has each robot's agent exit once per kill of it (`robots`:
/// the robot of each kill) and rejoin after its last exit.
fn every_kill_rejoined(log: &[String], robots: &[usize]) -> bool {
    (1..=4).all(|r| {
        let tag = format!("robot={r} ");
        let of_r: Vec<&String> = log.iter().filter(|l| l.contains(&tag)).collect();
        let exits = of_r.iter().filter(|l| l.contains("agent exited")).count();
        let last = of_r
            .iter()
            .rev()
            .find(|l| l.contains("agent exited") || l.contains("agent rejoined"));
        exits == robots.iter().filter(|&&k| k == r).count()
            && (exits == 0 || last.is_some_and(|l| l.contains("agent rejoined")))
    })
}
