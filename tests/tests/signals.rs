//! What a user's signals and a crash leave behind: Ctrl-C at a terminal reaches the whole
//! process group of a lockstep run; a process killed while it writes its outputs leaves each
//! file as it was before or as it is after, never half of one.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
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

/// When a kill of the crash test falls: read from the output folder as the run goes, so that
/// the kills cover before, during and after the writes whatever the machine's load.
#[derive(Clone, Copy, Debug)]
enum Moment {
    /// At once: nothing written yet.
    Start,
    /// This long after the first temporary file appeared (an output being written).
    Writing(Duration),
    /// Once this many of the outputs were renamed into place (their inode changed).
    Replaced(usize),
    /// After the run ended by itself.
    End,
}

/// Inode numbers of `dir`'s `names` (0 for a missing one).
fn inodes(dir: &Path, names: &[&str]) -> Vec<u64> {
    use std::os::unix::fs::MetadataExt;
    let ino = |n: &&str| std::fs::metadata(dir.join(n)).map_or(0, |m| m.ino());
    names.iter().map(ino).collect()
}

/// Whether a temporary output (`.name.tmp-pid`) is in `dir`.
fn writing(dir: &Path) -> bool {
    let tmp = |e: std::fs::DirEntry| e.file_name().to_string_lossy().contains(".tmp-");
    std::fs::read_dir(dir).unwrap().flatten().any(tmp)
}

/// Waits, polling every millisecond, until `moment` in the run `c` writing into `dir`, or
/// until the run ended.
fn wait_for(moment: Moment, c: &mut std::process::Child, dir: &Path, names: &[&str]) {
    let before = inodes(dir, names);
    let reached = |dir: &Path| match moment {
        Moment::Start => true,
        Moment::Writing(_) => writing(dir),
        Moment::Replaced(j) => {
            let now = inodes(dir, names);
            now.iter().zip(&before).filter(|(a, b)| a != b).count() >= j
        }
        Moment::End => false,
    };
    while !reached(dir) && c.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(1));
    }
    if let Moment::Writing(d) = moment {
        std::thread::sleep(d);
    }
}

/// Truth: every output is written under a temporary name and renamed into place, so at any
/// moment `dir/name` is the old file or the new one. A long simulation writing over the
/// outputs of a short one is killed (SIGKILL) at moments read from its folder (before it
/// wrote, while a temporary file is open, after each rename, after its end); after each kill
/// every output is byte for byte the old or the new (from an uninterrupted run). The first
/// kill must leave all old and the last all new, or the kills did not cover the writes.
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
    let ms = Duration::from_millis;
    let moments = [
        Moment::Start,
        Moment::Writing(ms(0)),
        Moment::Writing(ms(20)),
        Moment::Writing(ms(100)),
        Moment::Writing(ms(300)),
        Moment::Replaced(1),
        Moment::Replaced(2),
        Moment::Replaced(3),
        Moment::Replaced(4),
        Moment::End,
    ];
    let mut olds = Vec::new();
    let mut news = Vec::new();
    for (k, moment) in moments.into_iter().enumerate() {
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
        wait_for(moment, &mut c, &at, &names);
        let _ = c.kill();
        let _ = c.wait();
        let (mut o, mut w) = (0, 0);
        for n in names {
            let b = bytes(&at, n);
            let is_old = b == bytes(&old, n);
            let is_new = b == bytes(&new, n);
            assert!(is_old || is_new, "kill at {moment:?}: {n} is neither");
            o += is_old as usize;
            w += is_new as usize;
        }
        olds.push(o);
        news.push(w);
        eprintln!("kill at {moment:?}: {o} old, {w} new");
    }
    assert_eq!(olds[0], names.len(), "the first kill, before any write");
    assert_eq!(news[moments.len() - 1], names.len(), "after the run's end");
}
