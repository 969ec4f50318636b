//! `supervisor bench` runs the real processes and accounts for its figures: the invariants of
//! what it prints (no timing is asserted: speed is for the benchmark, not for tests).

use system_tests::*;

/// Samples of the run measured.
const SAMPLES: u64 = 180;

#[test]
fn bench_reports_consistent_figures() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "bench",
            "--agents",
            "4",
            "--samples",
            &SAMPLES.to_string(),
            "--json",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    // With --json, stdout is one JSON document and nothing else (the report is on stderr).
    let out = String::from_utf8(o.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(&out).expect("stdout is one JSON document");
    percentiles_are_ordered(&v);
    phases_partition_the_agents_cpu(&v);
    wake_ups_are_one_or_two_per_agent(&v);
    timeline_is_in_causal_order(&v);
    assert!(v["late_samples"].as_u64().is_some(), "{v}");
    // The run it measured is the one asked for: every sample recorded, 4 agents.
    assert_eq!(v["samples"], SAMPLES, "{v}");
    assert_eq!(v["agents"], 4, "{v}");
    wake_ups_of_the_three_kinds_are_measured(&v);
    the_shapes_are_measured_as_they_are(&v);
}

/// Each latency's percentiles are positive and ordered (p50 <= p99 <= p999 <= max).
fn percentiles_are_ordered(v: &serde_json::Value) {
    for k in ["iceoryx2_us", "udp_us"] {
        let f = |q: &str| v[k][q].as_f64().unwrap();
        assert!(f("p50") > 0.0, "{k}: {v}");
        assert!(
            f("p50") <= f("p99") && f("p99") <= f("p999") && f("p999") <= f("max"),
            "{k}: {v}"
        );
    }
}

/// The phases are a partition of the agent's CPU time per sample, estimated from one
/// sample in 8 (`agent/src/profile.rs`): ~90 profiled samples of the 4 agents. The estimate
/// leaves out the first samples' start-up (low), and a profiled sample carries six
/// CPU-clock reads the others do not: system calls on a virtual machine (0.6-2.2 us each
/// on the machines measured), of which the calibration removes one read's direct cost but
/// not what they disturb (caches, branch predictors), counted 8 times (high). Measured:
/// 0.95-1.03 of the total on a quiet and on a loaded 2-core machine, 1.21 once in CI, and
/// 0.65 once in CI on a host so contended that the agents' CPU per sample was 4x its usual
/// (319 us): ~22 profiled samples per agent are a small sample of so uneven a load.
/// `pose` (~3/4 of the sum) left out (~0.25) or counted twice (~1.75) is still outside the
/// bounds; the smaller phases are checked for being counted at all (none is zero).
fn phases_partition_the_agents_cpu(v: &serde_json::Value) {
    let cpu: Vec<f64> = v["agent_cpu_us_per_sample"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(cpu.len(), 4);
    let mean = cpu.iter().sum::<f64>() / 4.0;
    let ph = &v["agent_phase_cpu_us"];
    let phases: Vec<f64> = wire::phase::NAMES
        .iter()
        .map(|k| ph[k].as_f64().unwrap())
        .collect();
    assert!(phases.iter().all(|&p| p > 0.0), "{ph}");
    let sum: f64 = phases.iter().sum();
    assert!(
        sum <= mean * 1.5 && sum >= mean * 0.5,
        "phases {sum} us vs CPU {mean} us per sample"
    );
}

/// Every agent blocks at least once per sample (between samples: waiting for its pose),
/// and at most twice: once for its warm-up and once for its frame. It never waits for its
/// neighbours: their states for a sample were sent with their commands a period earlier,
/// and their errors it computes from the scene (three waits per agent before that).
fn wake_ups_are_one_or_two_per_agent(v: &serde_json::Value) {
    let wakes = v["agent_wakes_per_sample"].as_f64().unwrap();
    assert!((4.0 * 0.9..=4.0 * 2.1).contains(&wakes), "{v}");
    assert!(v["wake_hop_us"].as_f64().unwrap() > 0.0);
    let cold = &v["wake_hop_after_period_us"];
    assert!(cold["p50"].as_f64().unwrap() > 0.0, "{v}");
    assert!(cold["p50"].as_f64() <= cold["p99"].as_f64(), "{v}");
}

/// The timeline: in every sample the first frame is in before the last, an agent has its
/// neighbours' terms after it has its frame and sends its command after that, and the plant holds the
/// commands after they are sent; an order that holds sample by sample holds for every
/// percentile (up to the histogram's 3 significant digits).
fn timeline_is_in_causal_order(v: &serde_json::Value) {
    let tl = &v["timeline_us"];
    for q in ["p50", "p99"] {
        let at = |k: &str| tl[k][q].as_f64().unwrap();
        let chain = [
            at("first_frame_in"),
            at("last_frame_in"),
            at("last_neighbours_heard"),
            at("last_command_out"),
            v["iceoryx2_us"][q].as_f64().unwrap(),
        ];
        assert!(chain[0] > 0.0, "{v}");
        for w in chain.windows(2) {
            assert!(w[0] <= w[1] * 1.002, "{q}: {chain:?}");
        }
    }
}

/// The wake-ups compared: the three implementations, each measured (a round trip's half
/// is positive, its p50 below its p99).
fn wake_ups_of_the_three_kinds_are_measured(v: &serde_json::Value) {
    let kinds: Vec<&str> = v["wake_us"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            let (p50, p99) = (w["p50"].as_f64().unwrap(), w["p99"].as_f64().unwrap());
            assert!(p50 > 0.0 && p50 <= p99, "{w}");
            assert!(w["idle_ring_ns"].as_f64().unwrap() > 0.0, "{w}");
            w["kind"].as_str().unwrap()
        })
        .collect();
    assert_eq!(
        kinds,
        [
            "doorbell (futex)",
            "iceoryx2 event, socket",
            "iceoryx2 event, semaphore"
        ]
    );
}

/// The shapes compared: the UDP peer's threads report a CPU time per sample for each of the
/// 4 agents; the bare rounds of wake-ups ran as threads of one process (one pid, the
/// supervisor's) and as 4 processes (4 pids, none of them the supervisor's), and in each
/// the kernel counted about one blocking wait per waiter and round (the truth of "each ring
/// woke each waiter once": a waiter blocks after each answer, and the next ring comes only
/// when every answer is in; a few more come from its start and end).
fn the_shapes_are_measured_as_they_are(v: &serde_json::Value) {
    let udp_cpu = v["udp_cpu_us_per_sample"].as_array().unwrap();
    assert_eq!(udp_cpu.len(), 4, "{v}");
    assert!(udp_cpu.iter().all(|c| c.as_f64().unwrap() > 0.0), "{v}");
    let floor = v["floor_round_us"].as_array().unwrap();
    let shapes: Vec<&str> = floor.iter().map(|f| f["shape"].as_str().unwrap()).collect();
    assert_eq!(shapes, ["threads", "processes"]);
    let pids = |f: &serde_json::Value| -> Vec<u64> {
        let (p50, p99) = (f["p50"].as_f64().unwrap(), f["p99"].as_f64().unwrap());
        assert!(p50 > 0.0 && p50 <= p99, "{f}");
        let waits = f["waits_per_round"].as_f64().unwrap();
        assert!((0.9..=1.5).contains(&waits), "{f}");
        f["pids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_u64().unwrap())
            .collect()
    };
    let (threads, processes) = (pids(&floor[0]), pids(&floor[1]));
    assert!(
        threads.len() == 4 && threads.iter().all(|&p| p == threads[0]),
        "{v}"
    );
    let mut distinct = processes.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), 4, "{v}");
    assert!(!processes.contains(&threads[0]), "{v}");
}

/// With `--pin-agents` the peer runs twice, unpinned and pinned as the agents are: both
/// figures are there and ordered (p50 <= p99 <= max), the report says the agents were
/// pinned, and the kernel's account of each pinned peer thread (its affinity read back at its
/// end) is the one processor `--pin-agents` gives agent i.
#[test]
fn bench_with_pinned_agents_reports_the_peer_both_ways() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "bench",
            "--agents",
            "4",
            "--samples",
            "90",
            "--pin-agents",
            "--json",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(v["pin_agents"], true, "{v}");
    for k in ["iceoryx2_us", "udp_us", "udp_pinned_us"] {
        let f = |q: &str| v[k][q].as_f64().unwrap();
        assert!(
            f("p50") > 0.0 && f("p50") <= f("p99") && f("p99") <= f("max"),
            "{k}: {v}"
        );
    }
    // The peer's threads as the kernel had them at their end: thread i on the (i mod m)th
    // of the m processors this test (and so the supervisor it started) may use, alone.
    let mine = allowed_cpus(&std::fs::read_to_string("/proc/self/status").unwrap());
    let cpus = v["udp_pinned_cpus"].as_array().expect("udp_pinned_cpus");
    assert_eq!(cpus.len(), 4, "{v}");
    for (i, c) in cpus.iter().enumerate() {
        let want = serde_json::json!([mine[i % mine.len()]]);
        assert_eq!(c, &want, "UDP thread {i}: {v}");
    }
    let report = String::from_utf8_lossy(&o.stderr);
    assert!(report.contains("each pinned to one processor"), "{report}");
    assert!(report.contains("UDP pinned"), "{report}");
}
