//! The supervisor binary as users run it: real files in, real files out.

use std::path::Path;
use std::process::{Command, Output};

fn supervisor(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_supervisor"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("supervisor runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn print_config(name: &str, dir: &Path) -> String {
    let o = supervisor(&["simulate", "-e", name, "--print-config"], dir);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn simulate_writes_the_four_outputs_with_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &["simulate", "-e", "set3-full-ring", "--out", "run"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let run = dir.path().join("run");
    for f in [
        "summary.json",
        "samples.csv",
        "trajectories.png",
        "error.png",
    ] {
        assert!(run.join(f).metadata().unwrap().len() > 100, "{f}");
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    for key in [
        "experiment",
        "controller",
        "plant",
        "agents",
        "duration_s",
        "rate_hz",
        "samples",
        "gains",
        "mean_error_norm_m",
        "formation_error_m",
        "final_error_norm_m",
        "saturation_s",
        "recovery_time_s",
        "segments",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["samples"], 1885);
    assert_eq!(s["saturation_s"].as_array().unwrap().len(), 4);
    assert!(s["recovery_time_s"].as_f64().unwrap() > 0.0);
    let segs = s["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 2);
    assert_eq!(segs[0]["topology"], "full");
    assert_eq!(segs[1]["start_s"], 30.0);
    for k in ["mean_error_norm_m", "last10s_mean_error_norm_m", "end_s"] {
        assert!(segs[1][k].as_f64().unwrap() > 0.0);
    }
    let csv = std::fs::read_to_string(run.join("samples.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t",
        "robot",
        "x",
        "y",
        "theta",
        "v",
        "xd",
        "yd",
        "vxd",
        "vyd",
        "ex",
        "ey",
        "dex",
        "dey",
        "ux",
        "uy",
        "omega",
        "wl",
        "wr",
        "saturated",
    ] {
        assert!(header.contains(&col), "samples.csv lacks {col}");
    }
    assert_eq!(csv.lines().count(), 1 + 1885 * 4);
    // The mean of the per-row error norms is the summary's eq. 39 figure.
    let (ex, ey) = (
        header.iter().position(|c| *c == "ex").unwrap(),
        header.iter().position(|c| *c == "ey").unwrap(),
    );
    let mut sum = 0.0;
    let mut rows = 0usize;
    for l in csv.lines().skip(1) {
        let f: Vec<f64> = l
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        sum += (f[ex] * f[ex] + f[ey] * f[ey]).sqrt();
        rows += 1;
    }
    let mean = sum / rows as f64;
    let want = s["mean_error_norm_m"].as_f64().unwrap();
    assert!(
        (mean - want).abs() < 1e-12 * want.max(1.0),
        "{mean} vs {want}"
    );
}

#[test]
fn same_seed_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    for out in ["a", "b"] {
        let o = supervisor(
            &["simulate", "-e", "set2", "--noise", "paper", "--out", out],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for f in [
        "summary.json",
        "samples.csv",
        "trajectories.png",
        "error.png",
    ] {
        let a = std::fs::read(dir.path().join("a").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("b").join(f)).unwrap();
        assert!(a == b, "{f} differs between two runs with the same seed");
    }
    let o = supervisor(
        &["simulate", "-e", "set2", "--seed", "2", "--out", "c"],
        dir.path(),
    );
    assert!(o.status.success());
    let a = std::fs::read(dir.path().join("a/samples.csv")).unwrap();
    let c = std::fs::read(dir.path().join("c/samples.csv")).unwrap();
    assert!(a != c, "another seed gives another camera");
}

/// Values that parse but no robot or lab has (they hung the plotting or gave NaN), names
/// that leave the output folder, files that are not experiment files, out-of-range numbers
/// of the command line, places that cannot hold the outputs: each is exit 2, with the key
/// (or flag) and reason named, a short message, and nothing written.
#[test]
fn absurd_but_valid_input_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let base = print_config("set1", dir.path());
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "radius",
            base.replace("\nradius = 0.2", "\nradius = 1e308"),
            &["trajectory.radius", "10000 m"],
        ),
        (
            "wheel",
            base.replace("wheel_radius = 0.05", "wheel_radius = 1e-320"),
            &["robot.wheel_radius", "0.0001 to 10 m"],
        ),
        (
            "rate",
            base.replace("centre_rate = 0.1", "centre_rate = 1e300"),
            &["trajectory.centre_rate", "rad/s"],
        ),
        (
            "escape",
            base.replace("name = \"set1\"", "name = \"../../x\""),
            &["key `name`", "plain file name"],
        ),
        (
            "absolute",
            base.replace("name = \"set1\"", "name = \"/tmp/x\""),
            &["key `name`"],
        ),
        (
            "longname",
            base.replace(
                "name = \"set1\"",
                &format!("name = \"{}\"", "n".repeat(100_000)),
            ),
            &["key `name`", "1 to 64 characters"],
        ),
        (
            "memory",
            // the figures' traces alone: 4096 x 1.8 million samples x 16 bytes = 118 GB
            base.replace("agents = 4", "agents = 4096")
                .replace("duration_s = 62.83185307179586", "duration_s = 60000"),
            &["GB of memory"],
        ),
    ];
    for (name, text, needles) in cases {
        assert_ne!(text, base, "{name}: the case changed nothing");
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let o = supervisor(&["simulate", "-e", file.to_str().unwrap()], dir.path());
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {msg}");
        assert!(msg.len() < 1000, "{name}: a {} byte message", msg.len());
        for n in needles {
            assert!(msg.contains(n), "{name}: `{n}` not in: {msg}");
        }
        assert!(!dir.path().join("out").exists(), "{name}: output written");
        assert!(!dir.path().join("x").exists() && !Path::new("/tmp/x").exists());
    }
    // Not experiment files: a device, a fifo, a huge file; a 1 MB preset name.
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo(3) on a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let big = dir.path().join("big.toml");
    std::fs::write(&big, vec![b'#'; 2 << 20]).unwrap();
    let long = "x".repeat(100_000); // (one argument is at most 128 kB)
    for (e, needle) in [
        ("/dev/zero", "not a regular file"),
        (fifo.to_str().unwrap(), "not a regular file"),
        (big.to_str().unwrap(), "at most 1048576 bytes"),
        (&long, "no such preset"),
    ] {
        let o = supervisor(&["simulate", "-e", e], dir.path());
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
        assert!(
            stderr(&o).len() < 1000,
            "a {} byte message",
            stderr(&o).len()
        );
    }
    // Where the outputs cannot go.
    let file = dir.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    for out in [
        "/dev/null",
        file.to_str().unwrap(),
        &format!("{}/sub", file.display()),
    ] {
        for cmd in ["simulate", "run"] {
            let o = supervisor(
                &[cmd, "-e", "set1", "--duration", "1", "--out", out],
                dir.path(),
            );
            assert_eq!(
                o.status.code(),
                Some(2),
                "{cmd} --out {out}: {}",
                stderr(&o)
            );
            assert!(stderr(&o).contains("not a directory"), "{}", stderr(&o));
        }
    }
    // A deadline that would overflow into a short one; a replay that is not there.
    for (args, needle) in [
        (
            &["--deadline-ms", "18446744073709552"][..],
            "--deadline-ms 18446744073709552",
        ),
        (
            &["--poses", "vision-replay", "--replay", "/missing.mkv"],
            "--replay /missing.mkv",
        ),
        (
            &["--poses", "vision-replay", "--replay", "/missing/%05d.png"],
            "--replay /missing/%05d.png",
        ),
    ] {
        let a = [&["run", "-e", "set1", "--out", "r"][..], args].concat();
        let o = supervisor(&a, dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(!dir.path().join("r").exists(), "{args:?}: output written");
    }
}

/// Each bad input: exit code 2, a message naming the file, the key and the reason, and no
/// output directory created.
#[test]
fn bad_input_is_reported_with_file_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let base = print_config("set1", dir.path());
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "mistyped",
            base.replace("alpha = 0.172", "alpah = 0.172"),
            &["gains", "alpah"],
        ),
        (
            "missing",
            base.replace("rate_hz = 30.0\n", ""),
            &["rate_hz", "missing"],
        ),
        (
            "negative",
            base.replace("beta = 0.782", "beta = -0.5"),
            &["gains.beta", "must be a number from"],
        ),
        (
            "nan",
            base.replace("gamma = 0.172", "gamma = nan"),
            &["gains.gamma", "got NaN"],
        ),
        (
            "rate",
            base.replace("rate_hz = 30.0", "rate_hz = 0.0"),
            &["rate_hz", "from 0.1"],
        ),
        (
            "nonsquare",
            base.replace(
                "kind = \"full\"",
                "kind = \"custom\"\nadjacency = [[0, 1, 0], [1, 0, 1], [0, 1, 0], [1, 1, 1]]",
            ),
            &["topology[0].adjacency[0]", "square"],
        ),
        (
            "wrongsize",
            base.replace(
                "kind = \"full\"",
                "kind = \"custom\"\nadjacency = [[0, 1], [1, 0]]",
            ),
            &["topology[0].adjacency", "4 rows"],
        ),
        (
            "kind",
            base.replace("kind = \"full\"", "kind = \"mesh\""),
            &["topology[0].kind", "mesh"],
        ),
        ("syntax", base.replace("[gains]", "[gains"), &["TOML"]),
        (
            "safety_gamma",
            format!("{base}\n[safety]\ngamma = 1.5\n"),
            &["safety.gamma", "1.5"],
        ),
        (
            "safety_sensing",
            format!("{base}\n[safety]\nradius_m = 0.3\nsensing_radius_m = 0.3\n"),
            &["safety.sensing_radius_m", "must exceed"],
        ),
        (
            "safety_key",
            format!("{base}\n[safety]\nradius = 0.3\n"),
            &["safety", "radius"],
        ),
        (
            "safety_plant",
            format!("{base}\n[safety]\n")
                .replace("plant = \"ddr\"", "plant = \"double-integrator\""),
            &["safety", "differential-drive"],
        ),
    ];
    for (name, text, needles) in cases {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = format!("out-{name}");
        let o = supervisor(
            &["simulate", "-e", file.to_str().unwrap(), "--out", &out],
            dir.path(),
        );
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {msg}");
        assert!(
            msg.contains(&format!("{name}.toml")),
            "{name}: file not named: {msg}"
        );
        for n in needles {
            assert!(msg.contains(n), "{name}: `{n}` not in: {msg}");
        }
        assert!(!dir.path().join(&out).exists(), "{name}: output written");
    }
    let o = supervisor(&["simulate", "-e", "set9", "--out", "x"], dir.path());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("set9") && stderr(&o).contains("no such preset"));
    assert!(!dir.path().join("x").exists());
    for cmd in ["stability", "sweep"] {
        let file = dir.path().join("negative.toml");
        let o = supervisor(&[cmd, "-e", file.to_str().unwrap()], dir.path());
        assert_eq!(o.status.code(), Some(2), "{cmd}");
    }
    // Options of the pose sources that do not go together: refused before anything starts.
    let cases: [(&[&str], &str); 8] = [
        (
            &[
                "--poses",
                "camera",
                "--video",
                "v.mkv",
                "--calibration",
                "c.toml",
            ],
            "--realtime",
        ),
        (
            &["--realtime", "--poses", "camera", "--video", "v.mkv"],
            "--calibration",
        ),
        (&["--replay", "v.mkv"], "--poses vision-replay"),
        (&["--poses", "vision-replay"], "--replay FRAMES"),
        (&["--camera-lens"], "--poses vision-synthetic"),
        // a warm-up as long as the 33 ms period would be no warm-up
        (
            &["--realtime", "--warm-up-us", "40000"],
            "--warm-up-us 40000",
        ),
        // no deadline at all; a real-time deadline past the next frame (33 ms)
        (&["--deadline-ms", "0"], "--deadline-ms 0"),
        (&["--realtime", "--deadline-ms", "50"], "--deadline-ms 50"),
    ];
    for (args, needle) in cases {
        let a = [&["run", "-e", "set1", "--out", "r"][..], args].concat();
        let o = supervisor(&a, dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(!dir.path().join("r").exists(), "{args:?}: output written");
    }
    // The bench's options are named, not the experiment file it writes for itself.
    for (args, needle) in [
        (&["--agents", "0"][..], "--agents 0"),
        (&["--agents", "65"], "--agents 65: must be 1 to 64"),
        (&["--samples", "0"], "--samples 0"),
        (&["--rate", "0"], "--rate 0"),
    ] {
        let o = supervisor(&[&["bench"][..], args].concat(), dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    // `ctl` where nothing runs says so, for each command.
    for cmd in [&["status"][..], &["topology", "ring"], &["stop"]] {
        let a = [&["ctl", "--domain", "cli-test-nothing-here"][..], cmd].concat();
        let o = supervisor(&a, dir.path());
        assert_eq!(o.status.code(), Some(2), "{cmd:?}");
        assert!(
            stderr(&o).contains("no running system in domain `cli-test-nothing-here`"),
            "{cmd:?}: {}",
            stderr(&o)
        );
    }
}

#[test]
fn stability_json_has_one_entry_per_segment() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(&["stability", "-e", "set3", "--json"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let segs = v["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 3);
    for s in segs {
        assert_eq!(s["eigenvalues"].as_array().unwrap().len(), 16); // 2 n m
        assert_eq!(s["laplacian_eigenvalues"].as_array().unwrap().len(), 4);
        assert!(s["max_real_part"].as_f64().unwrap() < 0.0);
        assert_eq!(s["stable"], true);
    }
    // Truth: the path graph P4 has Laplacian eigenvalues 2 - 2 cos(k pi / 4), k = 0..3.
    let mut l: Vec<f64> = segs[0]["laplacian_eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|z| z[0].as_f64().unwrap())
        .collect();
    l.sort_by(|a, b| a.partial_cmp(b).unwrap());
    for (k, x) in l.iter().enumerate() {
        let want = 2.0 - 2.0 * (k as f64 * std::f64::consts::PI / 4.0).cos();
        assert!((x - want).abs() < 1e-9, "{x} vs {want}");
    }
}

/// The sampled loop's verdict is a status scripts can check: `stability` exits 0 when every
/// segment's sampled loop is stable and 1 when one is not, with the report (one JSON
/// document with `--json`) either way. Truth for the margin: the report's own delay margin L,
/// checked both ways: the same experiment with L frames of camera latency exits 0, with
/// L + 1 exits 1 (the margin's agreement with the simulated loop is formation's test).
#[test]
fn stability_exit_status_follows_the_sampled_loop_and_its_margin() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(&["stability", "-e", "set1", "--json"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["stable"], true);
    let seg = &v["segments"][0];
    let r = seg["spectral_radius"].as_f64().unwrap();
    assert!(r > 0.9 && r < 1.0, "{r}");
    assert_eq!(
        seg["modes"].as_array().unwrap().len(),
        2,
        "full K4: mu = 0 and 4"
    );
    let margin = seg["delay_margin_frames"].as_u64().unwrap();
    let config = supervisor(&["simulate", "-e", "set1", "--print-config"], dir.path());
    let text = String::from_utf8(config.stdout).unwrap();
    for (latency, code) in [(margin, 0), (margin + 1, 1)] {
        let file = dir.path().join(format!("l{latency}.toml"));
        let edited = text.replace(
            "\nlatency_frames = 1\n",
            &format!("\nlatency_frames = {latency}\n"),
        );
        assert_ne!(edited, text);
        std::fs::write(&file, edited).unwrap();
        let o = supervisor(
            &["stability", "-e", file.to_str().unwrap(), "--json"],
            dir.path(),
        );
        assert_eq!(
            o.status.code(),
            Some(code),
            "latency {latency}: {}",
            stderr(&o)
        );
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["stable"], code == 0);
        assert_eq!(v["segments"][0]["delay_margin_frames"], margin);
        let o = supervisor(&["stability", "-e", file.to_str().unwrap()], dir.path());
        assert_eq!(o.status.code(), Some(code));
        let out = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(
            out.contains(if code == 0 {
                "-> stable;"
            } else {
                "-> NOT stable;"
            }),
            "{out}"
        );
    }
}

/// The sweep simulates the model `simulate` runs: the best combination it reports, written
/// into an experiment file and simulated, gives the same mean error norm and saturation.
#[test]
fn sweep_best_equals_simulate_with_those_gains() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "sweep",
            "-e",
            "set1",
            "--topology",
            "ring",
            "--values",
            "3",
            "--top",
            "3",
            "--out",
            "sw",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.path().join("sw/sweep.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    let base = print_config("set1", dir.path());
    for (k, r) in rows.iter().enumerate() {
        let text = base
            .replace("alpha = 0.172", &format!("alpha = {}", r[1]))
            .replace("beta = 0.782", &format!("beta = {}", r[2]))
            .replace("gamma = 0.172", &format!("gamma = {}", r[3]))
            .replace("delta = 0.782", &format!("delta = {}", r[4]))
            .replace("kind = \"full\"", "kind = \"ring\"");
        let file = dir.path().join(format!("best{k}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = format!("best{k}");
        let o = supervisor(
            &["simulate", "-e", file.to_str().unwrap(), "--out", &out],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let s: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.path().join(&out).join("summary.json")).unwrap(),
        )
        .unwrap();
        let sweep_mean: f64 = r[6].parse().unwrap();
        assert_eq!(
            sweep_mean,
            s["mean_error_norm_m"].as_f64().unwrap(),
            "rank {}",
            k + 1
        );
        let sweep_sat: f64 = r[7].parse().unwrap();
        assert_eq!(sweep_sat, s["saturation_any_s"].as_f64().unwrap());
    }
}

/// The user + system CPU seconds process `pid` has used so far (all its threads), from
/// /proc/PID/stat's utime and stime (fields 14 and 15, in clock ticks).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // the fields after the command name, which is in parentheses and may hold spaces
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    // SAFETY: sysconf with a valid name.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    // after ')' the fields are numbered from 3 (state): utime is the 12th, stime the 13th
    f.get(11)
        .zip(f.get(12))
        .map_or(0.0, |(u, s)| (u + s) / ticks)
}

/// Ctrl-C during a sweep: it stops, prints the best found so far, writes the CSV, and exits
/// non-zero (the result is partial).
#[test]
fn sweep_cancelled_with_sigint_prints_the_best_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_supervisor"))
        .args(["sweep", "-e", "set2", "--values", "40", "--out", "sw"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupted once it has spent 0.3 s of CPU: its handler is set before any work (the
    // experiment and plan take milliseconds) and its bundles take milliseconds each, so by
    // then the sweep is running and has results, however loaded the machine.
    let t0 = std::time::Instant::now();
    while cpu_seconds(child.id()) < 0.3 {
        assert!(t0.elapsed().as_secs() < 60, "the sweep never got going");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    // SAFETY: kill(2) with our child's pid and a signal number.
    let rc = unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert_eq!(rc, 0, "SIGINT not delivered");
    let o = child.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        !o.status.success(),
        "a cancelled sweep is not a success: {out}"
    );
    assert!(out.contains("cancelled, best so far"), "{out}");
    assert!(out.contains("best: alpha"), "{out}");
    let csv = std::fs::read_to_string(dir.path().join("sw/sweep.csv")).unwrap();
    assert!(csv.lines().count() > 1);
    // Truth: the printed best is the best row the file holds (rank 1), to the printed digits.
    let row: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let printed = format!(
        "best: alpha = {:.4}, beta = {:.4}, gamma = {:.4}, delta = {:.4}: summed error norm {:.6} m",
        row[1], row[2], row[3], row[4], row[5]
    );
    assert!(out.contains(&printed), "{printed} not in: {out}");
}

/// Truth: the contract of `--json` (stdout parses as one JSON document, nothing else) and of
/// the default output folders (variants of one experiment do not overwrite each other);
/// `--domain` of `ctl` goes before or after its command.
#[test]
fn json_is_one_document_and_variants_get_their_own_folders() {
    let dir = tempfile::tempdir().unwrap();
    let one_doc = |args: &[&str]| -> serde_json::Value {
        let o = supervisor(args, dir.path());
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{args:?}: stdout is not one JSON document: {e}"))
    };
    for topology in ["full", "tree"] {
        let v = one_doc(&[
            "simulate",
            "-e",
            "set1",
            "--duration",
            "2",
            "--topology",
            topology,
            "--json",
        ]);
        assert_eq!(v["samples"], 60);
        let folder = dir.path().join(format!("out/set1-{topology}"));
        let on_disk: serde_json::Value =
            serde_json::from_slice(&std::fs::read(folder.join("summary.json")).unwrap()).unwrap();
        assert_eq!(on_disk, v, "stdout is summary.json");
    }
    let o = supervisor(
        &[
            "simulate",
            "-e",
            "set1",
            "--duration",
            "2",
            "--noise",
            "off",
            "--agents",
            "5",
        ],
        dir.path(),
    );
    assert!(o.status.success());
    assert!(dir
        .path()
        .join("out/set1-noise-off-n5/summary.json")
        .exists());
    let presets = one_doc(&["presets", "--json"]);
    assert!(presets
        .as_array()
        .unwrap()
        .iter()
        .any(|p| p["name"] == "set3-full-ring"));
    let sweep = one_doc(&[
        "sweep",
        "-e",
        "set1",
        "--duration",
        "2",
        "--values",
        "2",
        "--range",
        "0.1,0.9",
        "--json",
    ]);
    assert_eq!(sweep["combinations"], 16);
    assert!(sweep["best"].as_array().is_some_and(|b| !b.is_empty()));
    // `ctl`'s --domain after the command: parsed (the domain is empty, which it says)
    let o = supervisor(
        &["ctl", "status", "--domain", "cli-json-nothing", "--json"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no running system in domain `cli-json-nothing`"));
}

/// Truth: a grid whose best value is its largest is on the edge of the search: the sweep says
/// so and names a wider range (here every gain's best is 0.9, the top of a 0.1..0.9 grid of 2
/// values, for some gain).
#[test]
fn a_best_gain_on_the_edge_of_the_grid_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "sweep",
            "-e",
            "set1",
            "--duration",
            "5",
            "--values",
            "2",
            "--range",
            "0.01,0.2",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.path().join("out/set1-sweep/sweep.csv")).unwrap();
    let best: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .skip(1)
        .take(4)
        .map(|x| x.parse().unwrap())
        .collect();
    let grid = [0.01 + 0.19 / 3.0, 0.01 + 2.0 * 0.19 / 3.0];
    let top = best.iter().filter(|&&g| (g - grid[1]).abs() < 1e-6).count();
    let warned = stderr(&o).matches("is the largest value searched").count();
    // (on this low grid the best gains are its top values: the case is not vacuous)
    assert!(top > 0, "{best:?}");
    assert_eq!(warned, top, "{best:?}: {}", stderr(&o));
    assert!(stderr(&o).contains("--range"), "{}", stderr(&o));
}

/// Truth: the shipped example experiment validates and runs as docs/getting-started.md says,
/// and its custom topology and perturbation are what the summary reports.
#[test]
fn the_shipped_example_experiment_runs() {
    let dir = tempfile::tempdir().unwrap();
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/waypoints.toml");
    let o = supervisor(
        &["simulate", "-e", ex.to_str().unwrap(), "--json"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["experiment"], "waypoints");
    assert_eq!(v["samples"], 40 * 30);
    assert!(dir.path().join("out/waypoints/trajectories.png").exists());
}

/// Truth: an independently written peer, the numpy gain search in `bench/peers` (its own
/// loop over the same equations). On the same reduced grid it finds the same best gains and
/// the same summed error norm as our kernel, and `bench-sim --json` is one JSON document.
#[test]
fn the_gain_search_agrees_with_the_numpy_peer() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &[
            "bench-sim",
            "--values",
            "4",
            "--repeats",
            "1",
            "--python",
            "/usr/bin/python3",
            "--json",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    let line = v["peer_line"]
        .as_str()
        .unwrap_or_else(|| panic!("the peer did not run: {}", stderr(&o)));
    let ours = &v["sweep_best"];
    let g = &ours["gains"];
    let want = format!(
        "best alpha, beta, gamma, delta = [{}, {}, {}, {}]",
        round4(g["alpha"].as_f64().unwrap()),
        round4(g["beta"].as_f64().unwrap()),
        round4(g["gamma"].as_f64().unwrap()),
        round4(g["delta"].as_f64().unwrap())
    );
    assert!(line.contains(&want), "ours {want}; peer: {line}");
    let peer_sum: f64 = line
        .split("summed error norm ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    let our_sum = ours["summed_error_norm"].as_f64().unwrap();
    assert!(
        (peer_sum - our_sum).abs() < 2e-6,
        "peer {peer_sum} vs ours {our_sum}"
    );
    // The kernel against the peak: the kernel selects instead of branching on lane values,
    // so every step does the same operations and the count per step is a whole number; the
    // rate is that count times the steps per second.
    let k = &v["kernel_vs_peak"];
    let f = |key: &str| k[key].as_f64().unwrap_or_else(|| panic!("{key}: {k}"));
    for key in ["arith_per_step", "other_per_step"] {
        assert!(f(key) > 100.0 && f(key).fract() == 0.0, "{key}: {k}");
    }
    let gf = f("arith_per_step") * f("steps_per_s") / 1e9;
    assert!((f("gflops") - gf).abs() <= 1e-12 * gf, "{k}");
    assert!([2.0, 4.0, 8.0].contains(&f("lanes")), "{k}");
    // every instruction set the CPU has is timed, the build's first; the sweep's (the
    // widest) is the one reported at the top, and each rate is its count times its steps
    let per = k["per_isa"].as_array().expect("per_isa");
    assert!(!per.is_empty(), "{k}");
    for p in per {
        let g = p["arith_per_step"].as_f64().unwrap() * p["steps_per_s"].as_f64().unwrap() / 1e9;
        assert!(
            (p["gflops"].as_f64().unwrap() - g).abs() <= 1e-12 * g,
            "{p}"
        );
    }
    assert_eq!(per.last().unwrap()["lanes"], k["lanes"], "{k}");
    // lockstep against simulate: set1's 1885 samples, the ratio the quotient of the two
    // commands' per-sample wall times
    let l = &v["lockstep_set1"];
    assert_eq!(l["samples"], 1885, "{l}");
    let wall = |c: &str| {
        l[c]["wall_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("{c}: {l}"))
    };
    let ratio = l["ratio"].as_f64().unwrap();
    assert!(
        (ratio - wall("run_per_sample") / wall("simulate_per_sample")).abs() <= 1e-12 * ratio,
        "{l}"
    );
}

/// numpy's `round(x, 4)` as Python prints it.
fn round4(x: f64) -> String {
    let r = (x * 1e4).round() / 1e4;
    let s = format!("{r}");
    if s.contains('.') {
        s
    } else {
        format!("{s}.0")
    }
}

/// Truth: the experiments' table (docs/experiments.md) is what the code computes: each row's
/// command, run with the lab model over 5 seeds (`--seeds 5`: mean ± standard deviation) and
/// with a perfect camera (`--noise off`), gives the mean error norm (eq. 39) printed there, to
/// the digits printed. A change that moves a figure fails here until the table says the new one.
#[test]
fn the_experiments_table_is_what_the_code_computes() {
    let dir = tempfile::tempdir().unwrap();
    let readme = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/experiments.md"),
    )
    .unwrap();
    let shown = |x: f64, like: &str| {
        let decimals = like.split('.').nth(1).map_or(0, str::len);
        format!("{:.decimals$}", x * 1e3)
    };
    let mut checked = 0;
    for line in readme.lines().filter(|l| l.starts_with("| set ")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let Some(cmd) = cells[2]
            .strip_prefix("`supervisor simulate ")
            .and_then(|c| c.strip_suffix('`'))
        else {
            continue;
        };
        for (cell, extra) in [(cells[4], ["--seeds", "5"]), (cells[5], ["--noise", "off"])] {
            let Some(figure) = cell.strip_suffix(" mm") else {
                continue; // (the rows whose figures are per segment or recovery times)
            };
            let mut args: Vec<&str> = vec!["simulate"];
            args.extend(cmd.split_whitespace());
            args.extend(extra);
            args.extend(["--json", "--out", "t"]);
            let o = supervisor(&args, dir.path());
            assert!(o.status.success(), "{args:?}: {}", stderr(&o));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            match figure.split_once(" ± ") {
                Some((mean, std)) => {
                    let m = &v["seeds"]["mean_error_norm_m"];
                    assert_eq!(shown(m["mean"].as_f64().unwrap(), mean), mean, "{args:?}");
                    assert_eq!(shown(m["std"].as_f64().unwrap(), std), std, "{args:?}");
                }
                None => {
                    let mm = v["mean_error_norm_m"].as_f64().unwrap();
                    assert_eq!(shown(mm, figure), figure, "{args:?}");
                }
            }
            checked += 1;
        }
    }
    assert_eq!(
        checked, 20,
        "the table's 10 rows with figures, two columns each"
    );
}

/// `run --robots`: robots.toml is checked like the experiment file before anything starts:
/// exit 2, the file and the key named, nothing written.
#[test]
fn a_bad_robots_file_is_refused_by_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let example = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/robots.toml"
    ))
    .unwrap();
    let write = |name: &str, text: &str| {
        std::fs::write(p.join(name), text).unwrap();
        name.to_string()
    };
    let good = write("good.toml", &example);
    let bad_baud = write("baud.toml", &example.replace("baud = 115200", "baud = 0"));
    let five = write("five.toml", &example.replace("number = 4", "number = 5"));
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--robots", &good],
            vec!["--robots good.toml", "--realtime"],
        ),
        (
            vec![
                "--realtime",
                "--poses",
                "vision-synthetic",
                "--robots",
                &good,
            ],
            vec!["--poses plant", "camera"],
        ),
        (
            vec!["--realtime", "--robots", &bad_baud],
            vec!["baud.toml", "key `robot[0].baud`"],
        ),
        (
            vec!["--realtime", "--robots", &five],
            vec!["five.toml", "key `robot[3].number`", "not 5"],
        ),
        (
            vec!["--realtime", "--robots", "/dev/zero"],
            vec!["/dev/zero", "not a regular file"],
        ),
        (
            vec!["--realtime", "--robots", "none.toml"],
            vec!["none.toml", "cannot read"],
        ),
    ];
    for (extra, needles) in cases {
        let mut args = vec!["run", "-e", "set1", "--domain", "cli-robots", "--out", "o"];
        args.extend(&extra);
        let o = supervisor(&args, p);
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{extra:?}: `{n}` not in: {msg}");
        }
        assert!(!p.join("o").exists(), "{extra:?}: output written");
    }
}

/// `simulate --seeds K`: each metric over K seeds. Truth: K separate runs with `--seed s`,
/// `s+1`, ... (their summary.json values, exactly), and their mean and sample standard
/// deviation computed here.
#[test]
fn seeds_report_the_spread_of_separate_runs() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let json = |args: &[&str]| -> serde_json::Value {
        let o = supervisor(args, p);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let base = [
        "simulate",
        "-e",
        "set1",
        "--duration",
        "8",
        "--noise",
        "paper",
        "--json",
    ];
    let mut with = base.to_vec();
    with.extend(["--seeds", "3", "--seed", "40", "--out", "k"]);
    let s = json(&with)["seeds"].clone();
    assert_eq!(
        (s["count"].as_u64(), s["first_seed"].as_u64()),
        (Some(3), Some(40))
    );
    let mut singles = vec![];
    for seed in ["40", "41", "42"] {
        let mut a = base.to_vec();
        a.extend(["--seed", seed, "--out", seed]);
        singles.push(json(&a)["mean_error_norm_m"].as_f64().unwrap());
    }
    let got: Vec<f64> = s["mean_error_norm_m"]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(got, singles);
    let mean = singles.iter().sum::<f64>() / 3.0;
    let std = (singles.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 2.0).sqrt();
    assert!((s["mean_error_norm_m"]["mean"].as_f64().unwrap() - mean).abs() < 1e-15);
    assert!((s["mean_error_norm_m"]["std"].as_f64().unwrap() - std).abs() < 1e-15);
    assert!(std > 0.0, "different seeds, different noise");
    let o = supervisor(&["simulate", "-e", "set1", "--seeds", "0"], p);
    assert_eq!(o.status.code(), Some(2));
}

/// Truth: the parameters a recording was simulated with. `fit` on a 3^4 grid that holds
/// them (and neighbours on every side) ranks them first, for two recordings of different
/// parameters, topologies and seeds (the candidates' own seeds are not the recording's).
#[test]
fn fit_recovers_the_parameters_of_a_simulated_recording() {
    let dir = tempfile::tempdir().unwrap();
    let config = supervisor(&["simulate", "-e", "set1", "--print-config"], dir.path());
    let base = String::from_utf8(config.stdout).unwrap();
    let set = |text: &str, key: &str, value: &str| {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{key} = ")))
            .unwrap_or_else(|| panic!("{key} in the preset"));
        text.replacen(line, &format!("{key} = {value}"), 1)
    };
    for (topology, sigma, filter, lag, latency, seed) in [
        ("full", 0.002, 0.1, 0.05, 2, "7"),
        ("ring", 0.001, 0.05, 0.1, 1, "3"),
    ] {
        let mut t = set(&base, "position_sigma_m", &sigma.to_string());
        t = set(&t, "velocity_filter_s", &filter.to_string());
        t = set(&t, "wheel_lag_s", &lag.to_string());
        t = set(&t, "latency_frames", &latency.to_string());
        t = set(&t, "seed", seed);
        std::fs::write(dir.path().join("rec.toml"), t).unwrap();
        let o = supervisor(
            &[
                "simulate",
                "-e",
                "rec.toml",
                "--topology",
                topology,
                "--out",
                "rec",
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let o = supervisor(
            &[
                "fit",
                "-e",
                "set1",
                "--topology",
                topology,
                "--recording",
                "rec",
                "--sigma",
                "0.001,0.002,0.003",
                "--filter",
                "0.05,0.1,0.2",
                "--lag",
                "0,0.05,0.1",
                "--latency",
                "1,2,3",
                "--json",
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["candidates"], 81);
        let best = &v["best"][0]["parameters"];
        assert_eq!(best["position_sigma_m"], sigma, "{topology}: {}", v["best"]);
        assert_eq!(
            best["velocity_filter_s"], filter,
            "{topology}: {}",
            v["best"]
        );
        assert_eq!(best["wheel_lag_s"], lag, "{topology}: {}", v["best"]);
        assert_eq!(best["latency_frames"], latency, "{topology}: {}", v["best"]);
        let d = |k: usize| v["best"][k]["distance"].as_f64().unwrap();
        assert!(d(0) < d(1), "ranked by distance");
    }
}

/// `fit`'s bad input: no recording, a recording of another number of robots, a candidate
/// value outside the file's bounds: exit 2, the file or option named.
#[test]
fn fit_refuses_bad_input_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let o = supervisor(&["fit", "-e", "set1", "--recording", "nothere"], p);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nothere/samples.csv"), "{}", stderr(&o));
    let o = supervisor(
        &["simulate", "-e", "set1", "--agents", "3", "--out", "three"],
        p,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = supervisor(&["fit", "-e", "set1", "--recording", "three"], p);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("robot 1 where robot 4 of 4"),
        "{}",
        stderr(&o)
    );
    let o = supervisor(
        &["fit", "-e", "set1", "--recording", "three", "--sigma=-1"],
        p,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--sigma -1"), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
}

/// Truth: a robot started on its slot with the slot's velocity, under a perfect camera, has
/// no error to correct: the mean error norm is what the wheel lag and radio latency leave
/// (0.087 mm for the 4 robots of set1). With `--agents 6` the slots are respaced, and the
/// preset's robots must start on the new ones (they started on the old four, centimetres
/// off, and the extra two 4 cm off: 20 mm).
#[test]
fn a_presets_robots_start_on_their_respaced_slots() {
    let dir = tempfile::tempdir().unwrap();
    let mm = |args: &[&str]| {
        let mut a = vec![
            "simulate", "-e", "set1", "--noise", "off", "--json", "--out", "t",
        ];
        a.extend_from_slice(args);
        let o = supervisor(&a, dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["mean_error_norm_m"].as_f64().unwrap() * 1e3
    };
    let six = mm(&["--agents", "6"]);
    assert!(six < 0.5, "6 robots on their slots: {six} mm");
    let off = mm(&["--agents", "6", "--start", "offsets"]);
    assert!(
        off > 10.0 * six,
        "--start offsets still moves them off: {off} mm"
    );
}

/// Truth: samples.csv's `safety` column (the outcome of the command in force, per robot and
/// sample) counted here, and the closest distance recomputed from its x, y columns.
#[test]
fn the_swap_reports_its_safety_filter_and_closest_distance() {
    let dir = tempfile::tempdir().unwrap();
    let o = supervisor(
        &["simulate", "-e", "swap", "--json", "--out", "o"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is one JSON");
    assert_eq!(s["safety"]["radius_m"], 0.15);
    let csv = std::fs::read_to_string(dir.path().join("o/samples.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |c: &str| head.iter().position(|h| *h == c).unwrap();
    let (cx, cy, cs) = (col("x"), col("y"), col("safety"));
    let mut active = [0usize; 4];
    let mut closest = f64::INFINITY;
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    for sample in rows.chunks(4) {
        for (i, r) in sample.iter().enumerate() {
            active[i] += (r[cs] == "1") as usize;
            for q in &sample[i + 1..] {
                let d = |r: &Vec<String>, c: usize| r[c].parse::<f64>().unwrap();
                let (dx, dy) = (d(r, cx) - d(q, cx), d(r, cy) - d(q, cy));
                closest = closest.min((dx * dx + dy * dy).sqrt());
            }
        }
    }
    for i in 0..4 {
        let want = active[i] as f64 / 30.0;
        assert!((s["safety_active_s"][i].as_f64().unwrap() - want).abs() < 1e-12);
        assert!(active[i] > 0);
        assert_eq!(s["safety_infeasible_samples"][i], 0);
    }
    assert!((s["min_distance_m"].as_f64().unwrap() - closest).abs() < 1e-9);
    assert!(closest >= 0.15, "{closest}");
    let o = supervisor(
        &["simulate", "-e", "swap", "--safety", "off", "--out", "p"],
        dir.path(),
    );
    let table = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(table.contains("closest two robots"), "{table}");
    assert!(!table.contains("safety filter"), "{table}");
    let off: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("p/summary.json")).unwrap()).unwrap();
    assert!(
        off["min_distance_m"].as_f64().unwrap() < 0.15,
        "without the filter they meet"
    );
    assert!(off["safety"].is_null());
}

/// Truth: `--no-mcap` writes every output but run.mcap, and the same samples.csv and
/// summary.json as a run with it (the recording only watches); with `--mcap` as well it is a
/// user's mistake: exit 2, nothing written.
#[test]
fn no_mcap_leaves_only_the_recording_out() {
    let dir = tempfile::tempdir().unwrap();
    let base = ["simulate", "-e", "set1", "--duration", "3", "--out"];
    for (out, more) in [("with", None), ("without", Some("--no-mcap"))] {
        let mut args = base.to_vec();
        args.push(out);
        args.extend(more);
        let o = supervisor(&args, dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    assert!(with.join("run.mcap").is_file());
    assert!(!without.join("run.mcap").exists());
    for f in [
        "samples.csv",
        "summary.json",
        "trajectories.png",
        "error.png",
    ] {
        let a = std::fs::read(with.join(f)).unwrap();
        let b = std::fs::read(without.join(f)).unwrap();
        assert!(a == b, "{f} differs");
    }
    let o = supervisor(
        &[&base[..], &["both", "--no-mcap", "--mcap", "x.mcap"]].concat(),
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!dir.path().join("both").exists() && !dir.path().join("x.mcap").exists());
}
