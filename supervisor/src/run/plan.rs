//! Everything a run decides before it starts anything: the checked experiment, the options
//! and files, the output folder, the deadline and warm-up, and the plan every process reads.

use super::args::{check_pose_files, check_pose_options, RunArgs};
use crate::load::InputError;
use crate::Error;
use formation::experiment::Experiment;
use std::path::PathBuf;
use wire::{Domain, HostsFile, PlanV1, PlanWire, PoseSource, MAX_AGENTS};

/// The longest deadline a user may ask for, ms.
const MAX_DEADLINE_MS: u64 = 3_600_000;

/// A run, checked and planned.
pub struct Prepared {
    pub exp: Experiment,
    pub n: usize,
    pub domain: Domain,
    pub lockstep: bool,
    pub poses: PoseSource,
    /// the output folder
    pub dir: PathBuf,
    /// run.mcap's path (`--mcap`, default in the output folder)
    pub mcap: PathBuf,
    pub plan: PlanWire,
    pub plan_msg: PlanV1,
    /// `--hosts`: the robots whose agents run on other hosts
    pub hosts: Option<HostsFile>,
}

impl Prepared {
    pub fn run_id(&self) -> u64 {
        self.plan.run
    }
}

/// Checks every input (in the order a user meets them) and encodes the plan; nothing is
/// started or written.
pub fn prepare(args: &RunArgs) -> Result<Prepared, Error> {
    let (file, exp) = args.exp.load()?;
    let n = exp.n;
    if n > MAX_AGENTS {
        return Err(Box::new(InputError(format!(
            "{}: key `agents`: the process runtime carries at most {MAX_AGENTS} robots, got {n}",
            args.exp.source()
        ))));
    }
    for &(k, t) in args.kill.iter().chain(&args.restart) {
        if k > n {
            return Err(Box::new(InputError(format!(
                "--kill/--restart {k}@{t}: robots are 1..={n}"
            ))));
        }
    }
    let hosts = hosts_file(args, n)?;
    let domain = Domain::parse(&args.domain).map_err(|e| InputError(format!("--domain: {e}")))?;
    let lockstep = !args.realtime;
    let deadline_ms = args.deadline_ms.unwrap_or(if lockstep { 5000 } else { 20 });
    if deadline_ms > MAX_DEADLINE_MS {
        return Err(InputError(format!(
            "--deadline-ms {deadline_ms}: at most {MAX_DEADLINE_MS} (an hour)"
        ))
        .into());
    }
    let run_id = (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_nanos() as u64)
        ^ ((std::process::id() as u64) << 40)
        | 1;
    let poses = args.poses.source();
    check_pose_options(args)?;
    check_pose_files(args)?;
    let robots = robots_file(args, &exp, lockstep, poses)?;
    children_found(poses, robots.is_some(), hosts.is_some())?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| args.exp.default_out(&exp, "-run"));
    crate::files::check_out_dir(&dir).map_err(InputError)?;
    crate::files::check_out_file("--mcap", args.mcap.as_deref()).map_err(InputError)?;
    // the plant and every agent hold the plan; the supervisor holds the recording
    crate::load::check_memory(&args.exp.source(), &exp, n as u64 + 1, true)?;
    crate::load::check_disk(&dir, &exp, true)?;
    check_timing(args, lockstep, 1e6 / exp.rate_hz)?;
    let plan = PlanWire {
        run: run_id,
        experiment_toml: formation::experiment::to_toml(&file),
        lockstep,
        deadline_us: deadline_ms * 1000, // <= 3.6e9: no overflow
        poses,
        warm_up_us: args
            .warm_up_us
            .unwrap_or_else(|| default_warm_up_us(exp.n, lockstep)),
        // the samples the supervisor starts and kills the agents at
        expect: scripted(&args.restart, exp.rate_hz),
        kills: scripted(&args.kill, exp.rate_hz),
        switches: Vec::new(),
        robots,
    };
    let plan_msg = plan
        .encode()
        .map_err(|e| InputError(format!("{}: {e}", args.exp.source())))?;
    Ok(Prepared {
        exp,
        n,
        domain,
        lockstep,
        poses,
        mcap: args.mcap.clone().unwrap_or_else(|| dir.join("run.mcap")),
        dir,
        plan,
        plan_msg,
        hosts,
    })
}

/// `--hosts`: hosts.toml read and checked against the experiment's n; a robot of another
/// host is neither killed nor restarted from here (its agent is not a child of this one).
fn hosts_file(args: &RunArgs, n: usize) -> Result<Option<HostsFile>, InputError> {
    let Some(path) = &args.hosts else {
        return Ok(None);
    };
    let f = HostsFile::load(path, n).map_err(InputError)?;
    for &(k, t) in args.kill.iter().chain(&args.restart) {
        if let Some(h) = f.remote_host_of(k) {
            return Err(InputError(format!(
                "--kill/--restart {k}@{t}: robot {k}'s agent runs on host {h} ({})",
                path.display()
            )));
        }
    }
    Ok(Some(f))
}

/// What to run on each other host (printed when the run starts): its gateway, connected to
/// this host's, and the agents of its robots (`pin`: each pinned, by its robot's number, to
/// one of that host's processors).
pub fn remote_commands(h: &HostsFile, domain: &Domain, pin: bool) -> String {
    let d = &domain.0;
    let pin = if pin { " --pin" } else { "" };
    let mut t = String::new();
    for r in &h.remote {
        t.push_str(&format!(
            "host {}: gateway --domain {d} --host {} --connect {}\n",
            r.name, r.name, h.listen
        ));
        for k in &r.robots {
            t.push_str(&format!(
                "host {}: agent --domain {d}{pin} --id {k}\n",
                r.name
            ));
        }
    }
    t
}

/// The children's binaries, found before anything starts.
fn children_found(poses: PoseSource, robots: bool, hosts: bool) -> Result<(), InputError> {
    bin(robots_side(poses))?;
    bin("agent")?;
    if hosts {
        bin("gateway")?;
    }
    if robots {
        bin("robot-link")?;
    }
    if poses.from_vision() {
        bin("vision")?;
    }
    Ok(())
}

/// Who is the robots' side of the wire: with a live camera the robots are real and
/// `robot-link` is; otherwise the plant.
pub fn robots_side(poses: PoseSource) -> &'static str {
    match poses.simulated() {
        false => "robot-link",
        true => "plant-sim",
    }
}

/// `--robots`: robots.toml read and checked against the experiment (its text goes into the
/// plan). Serial links run in real time, on differential-drive robots, with the plant's
/// poses or a live camera's.
fn robots_file(
    args: &RunArgs,
    exp: &Experiment,
    lockstep: bool,
    poses: PoseSource,
) -> Result<Option<String>, InputError> {
    let Some(path) = &args.robots else {
        return Ok(None);
    };
    let at = path.display();
    if lockstep {
        return Err(InputError(format!(
            "--robots {at}: robots run in real time (--realtime)"
        )));
    }
    if poses.renders_truth() {
        return Err(InputError(format!(
            "--robots {at}: with --poses plant (emulated robots) or camera (real ones)"
        )));
    }
    if exp.plant != formation::experiment::PlantKind::Ddr {
        return Err(InputError(format!(
            "--robots {at}: the experiment's plant must be \"ddr\" (differential-drive robots)"
        )));
    }
    let (_, text) = robot_link::config::RobotsFile::load(path, Some(exp.n)).map_err(InputError)?;
    Ok(Some(text))
}

/// The deadline and the warm-up against the sample period (`period_us`).
fn check_timing(args: &RunArgs, lockstep: bool, period_us: f64) -> Result<(), InputError> {
    if args.deadline_ms == Some(0) {
        return Err(InputError("--deadline-ms 0: must be at least 1 ms".into()));
    }
    // Real time: the plant stops collecting when the next frame is due, so a longer deadline
    // would silently be the period.
    if let Some(d) = args
        .deadline_ms
        .filter(|&d| !lockstep && d as f64 * 1e3 >= period_us)
    {
        return Err(InputError(format!(
            "--deadline-ms {d}: in real time it must be shorter than the sample period ({:.1} ms)",
            period_us / 1e3
        )));
    }
    if let Some(w) = args
        .warm_up_us
        .filter(|&w| w as f64 >= period_us || w > u32::MAX as u64)
    {
        return Err(InputError(format!(
            "--warm-up-us {w}: must be shorter than the sample period ({period_us:.0} us)"
        )));
    }
    Ok(())
}

/// Scripted events `K@T` as (robot, the first sample whose time is >= T).
fn scripted(events: &[(usize, f64)], rate_hz: f64) -> Vec<(u32, u64)> {
    let at = |t| formation::sim::first_sample_at(t, rate_hz);
    events.iter().map(|&(k, t)| (k as u32, at(t))).collect()
}

/// The warm-up an agent does before each frame in real time (`PlanWire::warm_up_us`).
///
/// A thread woken after a whole period asleep runs late and finds cold caches; one woken
/// shortly before its frame does not. The closer the better, as long as the warm-ups of all
/// the agents are over before the frame (at 4 agents on 2 cores, 300 us ahead beat 1 ms and
/// 500 us, and 150 us was too late: docs/performance-notes.md). With many agents the warm-ups
/// themselves cost more CPU than they save: 300 us ahead for up to 4 agents, 1 ms up to
/// 16, none above; none in lockstep, where nothing is timed.
pub fn default_warm_up_us(n: usize, lockstep: bool) -> u64 {
    match (lockstep, n) {
        (true, _) | (false, 17..) => 0,
        (false, ..=4) => 300,
        (false, _) => 1000,
    }
}

/// Where the other binaries are: beside this one (a build's target/release, or the folder
/// `cargo install` put them in), else on the PATH.
pub fn bin(name: &str) -> Result<PathBuf, InputError> {
    wire::find_binary(name).ok_or_else(|| {
        InputError(format!(
            "cannot find `{name}` beside this supervisor or on the PATH: build every binary \
                 with `cargo build --release --workspace` (or install each with `cargo install \
                 --path {name}`)"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the hosts file's own lines (robots 3 and 4 on host b) and the agent's flags:
    /// each remote robot gets one agent line, with `--pin` exactly when the agents are pinned.
    #[test]
    fn remote_agents_are_told_to_pin_when_the_run_pins() {
        let text = "host = \"a\"\nlisten = \"tcp/10.0.0.1:7447\"\n\
                    [[remote]]\nname = \"b\"\nrobots = [3, 4]\n";
        let h = HostsFile::parse(text, 4).unwrap();
        let d = Domain("lab".into());
        let pinned = remote_commands(&h, &d, true);
        let free = remote_commands(&h, &d, false);
        for k in [3, 4] {
            let line = format!("host b: agent --domain lab --pin --id {k}\n");
            assert!(pinned.contains(&line), "{pinned}");
            let line = format!("host b: agent --domain lab --id {k}\n");
            assert!(free.contains(&line), "{free}");
        }
        assert_eq!(pinned.matches("agent --").count(), 2, "{pinned}");
        assert!(!free.contains("--pin"), "{free}");
        assert!(
            pinned.contains("host b: gateway --domain lab --host b --connect tcp/10.0.0.1:7447")
        );
    }
}
