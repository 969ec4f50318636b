//! What a user's signals and a crash leave behind: Ctrl-C at a terminal reaches the whole
//! process group of a lockstep run; a process killed while it writes its outputs leaves each
//! file as it was before or as it is after, never half of one.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::*;

/// Truth: a terminal's Ctrl-C is SIGINT to every process of the foreground group. Every
/// process of the run ends, the supervisor says it was interrupted (exit 1), and what it
/// wrote is whole: summary.json's `samples_recorded` is the number of complete samples in
/// samples.csv; the domain leaves nothing in /dev/shm.
#[test]
fn ctrl_c_to_the_process_group_of_a_lockstep_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("pgint");
    let run = Command::new(bin("supervisor"))
        .args([
            "run",
            "-e",
            "set1",
            "--duration",
            "600",
            "--domain",
            &d,
            "--out",
            "g",
        ])
        .current_dir(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let pgid = run.id() as i32;
    let needle = format!("--domain {d}");
    let csv = dir.path().join("g/samples.csv");
    let rows = || std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
    assert!(
        eventually(Duration::from_secs(30), || rows() > 4 * 60),
        "no sample recorded"
    );
    // SAFETY: kill(2) on a process group this test created.
    assert_eq!(unsafe { libc::kill(-pgid, libc::SIGINT) }, 0);
    let o = run.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("interrupted"), "{}", text(&o));
    assert!(
        eventually(Duration::from_secs(5), || pids_with(&needle).is_empty()),
        "still running: {:?}",
        pids_with(&needle)
    );
    let s = summary(&dir.path().join("g"));
    let recorded = s["samples_recorded"].as_u64().unwrap() as usize;
    assert!(recorded > 60 && recorded < 18_000, "{recorded}");
    assert_eq!(
        rows(),
        1 + 4 * recorded,
        "samples.csv holds what the summary says"
    );
    assert!(cleanup(&d), "left in /dev/shm: {:?}", shm_files(&d));
}

/// The bytes of `name` in `dir`, if it exists.
fn bytes(dir: &Path, name: &str) -> Option<Vec<u8>> {
    std::fs::read(dir.join(name)).ok()
}

/// Truth: every output is written under a temporary name and renamed into place, so at any
/// moment `dir/name` is the old file or the new one. A long simulation writing over the
/// outputs of a short one is killed (SIGKILL) at times spread over its writing; after each
/// kill every output is byte for byte the old or the new (from an uninterrupted run).
#[test]
fn a_crash_while_writing_leaves_each_output_old_or_new() {
    let dir = tempfile::tempdir().unwrap();
    let long = ["simulate", "-e", "set1", "--duration", "900"];
    run_ok(&[&long[..], &["--out", "new"]].concat(), dir.path());
    run_ok(
        &["simulate", "-e", "set1", "--duration", "2", "--out", "old"],
        dir.path(),
    );
    let names = [
        "summary.json",
        "samples.csv",
        "trajectories.png",
        "error.png",
    ];
    let (old, new) = (dir.path().join("old"), dir.path().join("new"));
    // How long the long run takes, to spread the kills over it.
    let t = Instant::now();
    run_ok(&[&long[..], &["--out", "timed"]].concat(), dir.path());
    let whole = t.elapsed();
    let mut saw_old = 0;
    let mut saw_new = 0;
    for k in 0..12u32 {
        let at = dir.path().join(format!("at{k}"));
        std::fs::create_dir_all(&at).unwrap();
        for n in names {
            std::fs::copy(old.join(n), at.join(n)).unwrap();
        }
        let mut c = Command::new(bin("supervisor"))
            .args(long)
            .args(["--out", at.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole * k / 10);
        let _ = c.kill();
        let _ = c.wait();
        for n in names {
            let b = bytes(&at, n);
            let is_old = b == bytes(&old, n);
            let is_new = b == bytes(&new, n);
            assert!(
                is_old || is_new,
                "kill {k} at {:?}: {n} is neither",
                whole * k / 10
            );
            saw_old += is_old as u32;
            saw_new += is_new as u32;
        }
    }
    assert!(
        saw_old > 0 && saw_new > 0,
        "the kills fell before and after the writes"
    );
}
