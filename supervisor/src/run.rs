//! `supervisor run`: the system of the design card, one process per robot.
//!
//! Publishes the plan, spawns `plant-sim` and the n agents, watches them, records every
//! sample the plant reports (streamed into samples.csv as it arrives, so a crash loses
//! nothing recorded), applies scripted faults, and writes the outputs `simulate` writes plus
//! the run's events and message counts.

use crate::load::{ExperimentArgs, InputError};
use crate::output;
use clap::{Args, ValueEnum};
use formation::experiment::{Experiment, PlantKind};
use formation::metrics;
use formation::sim::{sample_time, Record, RobotSample};
use formation::topology::Segment;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use wire::{
    alive_nodes, claim, control_op, control_topology, record_flag, remove_domain_leftovers, role,
    status_kind, termination_requested, zero_control, ControlV1, Domain, Doorbells, Ipc, OrWire,
    PlanWire, PoseSource, Services, StatusV2, Who, MAX_AGENTS, WIRE_VERSION,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RestartPolicy {
    /// a dead agent stays dead (its robot is stopped)
    Never,
    /// an agent that dies (killed, or exits with an error) is started again
    OnFailure,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Poses {
    Plant,
    VisionSynthetic,
    VisionReplay,
    /// a live camera, a video or an image sequence (`--camera`, `--video`, `--input`)
    Camera,
}

impl Poses {
    /// Who publishes the poses, as the plan tells the processes.
    pub fn source(self) -> PoseSource {
        match self {
            Poses::Plant => PoseSource::Plant,
            Poses::VisionSynthetic | Poses::VisionReplay => PoseSource::Vision,
            Poses::Camera => PoseSource::Camera,
        }
    }
}

#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub exp: ExperimentArgs,
    /// Output directory (default out/<experiment>-run)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A fixed 30 Hz clock (the rate of the plan) instead of lockstep
    #[arg(long)]
    pub realtime: bool,
    /// iceoryx2 domain: independent systems on one machine use different domains
    #[arg(long, default_value = "main")]
    pub domain: String,
    /// Kill agent K (SIGKILL) at sample time T seconds: K@T (repeatable)
    #[arg(long, value_parser = parse_fault)]
    pub kill: Vec<(usize, f64)>,
    /// Start agent K again at sample time T seconds: K@T (repeatable)
    #[arg(long, value_parser = parse_fault)]
    pub restart: Vec<(usize, f64)>,
    /// What to do when an agent dies
    #[arg(long, value_enum, default_value = "never")]
    pub restart_policy: RestartPolicy,
    /// Wall-time deadline for a live agent's command, ms; an agent waits half of it for a
    /// neighbour's state (default: 5000 in lockstep, where exactness must not depend on the
    /// machine's load; 20 in real time, where it must be shorter than the sample period)
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// Real time: each agent wakes this long before its next frame is due to touch what the
    /// frame will need, microseconds; 0: never (default: 1000 up to 16 agents, else 0)
    #[arg(long)]
    pub warm_up_us: Option<u64>,
    /// Who measures the robots: the plant's own camera model (`plant`); `vision-synthetic`:
    /// the vision process renders the plant's ground truth as the overhead camera would see
    /// it and detects the markers (the closed loop through real detection); `vision-replay`:
    /// the vision process detects the frames of a recorded run (--replay)
    #[arg(long, value_enum, default_value = "plant")]
    pub poses: Poses,
    /// (vision-synthetic) see the floor through a typical webcam lens, tilted 2e-2/m
    #[arg(long)]
    pub camera_lens: bool,
    /// (vision-synthetic) record the camera's frames: a lossless video (.mkv/.avi) or a printf
    /// pattern of PNG files, with the camera's calibration beside them
    #[arg(long)]
    pub record_frames: Option<String>,
    /// (vision-replay) the recorded frames to replay
    #[arg(long)]
    pub replay: Option<String>,
    /// (camera) a V4L2 camera, e.g. /dev/video0
    #[arg(long)]
    pub camera: Option<String>,
    /// (camera) a video file played as the camera, at the plan's rate
    #[arg(long)]
    pub video: Option<String>,
    /// (camera) an image sequence (printf pattern) played as the camera
    #[arg(long)]
    pub input: Option<String>,
    /// (camera) the calibration file (TOML: image -> floor map, markers, lens)
    #[arg(long)]
    pub calibration: Option<String>,
    /// Print summary.json on stdout instead of the table
    #[arg(long)]
    pub json: bool,
    /// (for `bench`) print nothing
    #[arg(skip)]
    pub quiet: bool,
}

/// What a run measured of itself, for `bench`.
pub struct RunReport {
    /// per sample: wall time from publishing the poses to holding every live agent's command
    pub loop_ns: Vec<u64>,
    /// samples in which a live agent missed the plant's deadline
    pub late_samples: u64,
    /// samples in which an agent missed a neighbour's state
    pub missing_neighbour_samples: u64,
    /// per agent: CPU time of its control loop per sample, ns
    pub agent_cpu_ns_per_sample: Vec<f64>,
    /// per agent: that CPU time per phase of the sample (`wire::phase`), ns
    pub agent_phase_ns_per_sample: Vec<[f64; 4]>,
    /// per agent: blocking waits that returned, per sample
    pub agent_wakes_per_sample: Vec<f64>,
    /// per sample, over the agents that answered it: wall time from publishing the poses to
    /// the first agent having its frame, the last having its frame, the last having sent its
    /// state, the last having sent its command, ns (`None`: nobody answered)
    pub hops_ns: Vec<Option<[u64; 4]>>,
    /// the agents' warm-up before each frame the run used (`PlanWire::warm_up_us`), us
    pub warm_up_us: u64,
    pub samples: usize,
}

fn parse_fault(s: &str) -> Result<(usize, f64), String> {
    let (k, t) = s.split_once('@').ok_or("expected K@T, e.g. 2@30")?;
    let k: usize = k.parse().map_err(|e| format!("robot `{k}`: {e}"))?;
    let t: f64 = t.parse().map_err(|e| format!("time `{t}`: {e}"))?;
    if k == 0 || !t.is_finite() || t < 0.0 {
        return Err(format!("need a robot >= 1 and a time >= 0, got {s}"));
    }
    Ok((k, t))
}

/// The options each pose source takes, checked before anything starts.
fn check_pose_options(a: &RunArgs) -> Result<(), InputError> {
    let bad = |m: &str| Err(InputError(m.to_string()));
    let live = [&a.camera, &a.video, &a.input]
        .iter()
        .filter(|s| s.is_some())
        .count();
    if (a.record_frames.is_some() || a.camera_lens) && a.poses != Poses::VisionSynthetic {
        return bad("--record-frames and --camera-lens are for --poses vision-synthetic");
    }
    if a.replay.is_some() != (a.poses == Poses::VisionReplay) {
        return bad("--poses vision-replay takes --replay FRAMES (and only it does)");
    }
    if a.poses == Poses::Camera {
        if !a.realtime {
            return bad(
                "--poses camera runs in real time (a camera does not wait): add --realtime",
            );
        }
        if live != 1 || a.calibration.is_none() {
            return bad(
                "--poses camera needs one of --camera, --video, --input and --calibration FILE",
            );
        }
    } else if live > 0 || a.calibration.is_some() {
        return bad("--camera, --video, --input and --calibration are for --poses camera");
    }
    Ok(())
}

/// The warm-up an agent does before each frame in real time (`PlanWire::warm_up_us`).
///
/// A thread woken after a whole period asleep runs late and finds cold caches; one woken
/// shortly before its frame does not. With many agents the warm-ups themselves cost more
/// CPU than they save (README, Speed): 1 ms ahead for up to 16 agents, none above; none in
/// lockstep, where nothing is timed.
pub fn default_warm_up_us(n: usize, lockstep: bool) -> u64 {
    if lockstep || n > 16 {
        0
    } else {
        1000
    }
}

/// The longest deadline a user may ask for, ms.
const MAX_DEADLINE_MS: u64 = 3_600_000;

/// The files a pose source reads exist, checked before anything starts (a replay that
/// is not there must not cost a started system and an output folder). A camera device is
/// opened by `vision` itself, before it joins the domain.
fn check_pose_files(a: &RunArgs) -> Result<(), InputError> {
    let shown = crate::load::shown;
    let file = |flag: &str, p: &str| -> Result<(), InputError> {
        // an image sequence (printf pattern): its folder must exist
        let at = if p.contains('%') {
            Path::new(p)
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."))
                .to_path_buf()
        } else {
            PathBuf::from(p)
        };
        match std::fs::metadata(&at) {
            Ok(_) => Ok(()),
            Err(e) => Err(InputError(format!("{flag} {}: {e}", shown(p)))),
        }
    };
    for (flag, v) in [
        ("--replay", &a.replay),
        ("--video", &a.video),
        ("--input", &a.input),
        ("--calibration", &a.calibration),
    ] {
        if let Some(p) = v {
            file(flag, p)?;
        }
    }
    if let Some(r) = &a.record_frames {
        let parent = Path::new(r).parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(d) = parent.filter(|d| !d.is_dir()) {
            return Err(InputError(format!(
                "--record-frames {}: {} is not a directory",
                shown(r),
                d.display()
            )));
        }
    }
    Ok(())
}

/// The last line a child wrote to its log (its error, when it failed).
fn last_line(log: &Path) -> String {
    std::fs::read_to_string(log)
        .ok()
        .and_then(|s| {
            s.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_else(|| format!("see {}", log.display()))
}

/// A path as the children (which run elsewhere) must be given it.
fn absolute(p: &str) -> String {
    match std::path::absolute(p) {
        Ok(a) => a.to_string_lossy().into_owned(),
        Err(_) => p.to_string(),
    }
}

/// Where the other binaries are: beside this one (a build's target/release, or the folder
/// `cargo install` put them in), else on the PATH.
fn bin(name: &str) -> Result<PathBuf, InputError> {
    let beside = std::env::current_exe()
        .ok()
        .and_then(|me| me.parent().map(|d| d.join(name)));
    let on_path = std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|d| d.join(name));
    beside
        .into_iter()
        .chain(on_path)
        .find(|p| p.is_file())
        .ok_or_else(|| {
            InputError(format!(
                "cannot find `{name}` beside this supervisor or on the PATH: build every binary \
                 with `cargo build --release --workspace` (or install each with `cargo install \
                 --path {name}`)"
            ))
        })
}

struct Proc {
    name: String,
    child: Child,
}

fn spawn(name: &str, args: &[String], logs: &Path) -> Result<Proc, Box<dyn std::error::Error>> {
    let exe = match name {
        "plant-sim" => bin("plant-sim")?,
        "vision" => bin("vision")?,
        _ => bin("agent")?,
    };
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join(format!("{name}.log")))?;
    let child = Command::new(&exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    Ok(Proc {
        name: name.to_string(),
        child,
    })
}

/// Per-robot message counts, from the plant's records (so a crash of an agent loses none).
#[derive(Default, Clone, Copy)]
struct Counts {
    poses: u64,
    commands: u64,
    missing: u64,
}

/// Keeps the last status of every agent incarnation (pid: malformed messages dropped, CPU
/// time) and the plant's malformed count.
fn note_status(
    st: &StatusV2,
    run: u64,
    n: usize,
    incarnation: &mut [BTreeMap<u32, StatusV2>],
    malformed: &mut [u64],
    plant: &mut u64,
) {
    if st.version != WIRE_VERSION || st.run != run {
        return;
    }
    if st.kind == status_kind::PLANT {
        *plant = (*plant).max(st.malformed);
    } else if st.kind == status_kind::AGENT && st.robot >= 1 && st.robot as usize <= n {
        let i = st.robot as usize - 1;
        incarnation[i].insert(st.pid, *st);
        malformed[i] = incarnation[i].values().map(|v| v.malformed).sum();
    }
}

pub fn run(args: &RunArgs) -> Result<RunReport, Box<dyn std::error::Error>> {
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
    let domain = Domain::parse(&args.domain).map_err(|e| InputError(format!("--domain: {e}")))?;
    let lockstep = !args.realtime;
    let deadline_ms = args.deadline_ms.unwrap_or(if lockstep { 5000 } else { 20 });
    if deadline_ms > MAX_DEADLINE_MS {
        return Err(InputError(format!(
            "--deadline-ms {deadline_ms}: at most {MAX_DEADLINE_MS} (an hour)"
        ))
        .into());
    }
    let deadline_us = deadline_ms * 1000; // <= 3.6e9: no overflow
    let run_id = (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_nanos() as u64)
        ^ ((std::process::id() as u64) << 40)
        | 1;
    let poses = args.poses.source();
    check_pose_options(args)?;
    check_pose_files(args)?;
    // the children's binaries, found before anything starts
    bin("plant-sim")?;
    bin("agent")?;
    if poses != PoseSource::Plant {
        bin("vision")?;
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| args.exp.default_out(&exp, "-run"));
    output::check_out_dir(&dir).map_err(InputError)?;
    // the plant and every agent hold the plan; the supervisor holds the recording
    crate::load::check_memory(&args.exp.source(), &exp, n as u64 + 1)?;
    let period_us = 1e6 / exp.rate_hz;
    if args.deadline_ms == Some(0) {
        return Err(InputError("--deadline-ms 0: must be at least 1 ms".into()).into());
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
        ))
        .into());
    }
    if let Some(w) = args
        .warm_up_us
        .filter(|&w| w as f64 >= period_us || w > u32::MAX as u64)
    {
        return Err(InputError(format!(
            "--warm-up-us {w}: must be shorter than the sample period ({period_us:.0} us)"
        ))
        .into());
    }
    let mut plan_wire = PlanWire {
        run: run_id,
        experiment_toml: formation::experiment::to_toml(&file),
        lockstep,
        deadline_us,
        poses,
        warm_up_us: args
            .warm_up_us
            .unwrap_or_else(|| default_warm_up_us(exp.n, lockstep)),
        // the sample the supervisor starts the agent at: the first whose time is >= T
        expect: args
            .restart
            .iter()
            .map(|&(k, t)| (k as u32, (t * exp.rate_hz - 1e-9).ceil().max(0.0) as u64))
            .collect(),
        switches: Vec::new(),
    };
    let mut plan_msg = plan_wire
        .encode()
        .map_err(|e| InputError(format!("{}: {e}", args.exp.source())))?;

    // One system per domain: a second one would read and drive the first one's robots. The
    // supervisor's claim makes the admission atomic (of two runs started at once, one gets
    // it); the live nodes are those of a system whose supervisor died.
    let _claim = claim(&domain, role::SUPERVISOR).map_err(|e| {
        InputError(format!(
            "--domain {}: {e}: a system is running there; stop it with `supervisor ctl \
             --domain {} stop` or choose another domain",
            domain.0, domain.0
        ))
    })?;
    let live = alive_nodes(&domain);
    if !live.is_empty() {
        let who: Vec<String> = live
            .iter()
            .take(6)
            .map(|(name, pid)| format!("{name} (pid {pid})"))
            .collect();
        return Err(InputError(format!(
            "--domain {}: a system is running there ({}{}); stop it with `supervisor ctl \
             --domain {} stop` or choose another domain",
            domain.0,
            who.join(", "),
            if live.len() > 6 { ", ..." } else { "" },
            domain.0
        ))
        .into());
    }
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| InputError(format!("{}: {e}", logs.display())))?;
    // Before the plan is out: every process that reads the plan finds the doorbells.
    let bells = Doorbells::create(&domain, n)?;

    // The node's creation removes the resources of dead nodes of this domain.
    let node = domain.node("supervisor")?;
    let _ = node.try_cleanup_dead_nodes();
    let svc = Services::new(&node, n);
    let plan_pub = Services::plan(&node)?
        .publisher_builder()
        .create()
        .or_wire("plan")?;
    plan_pub.send_copy(plan_msg).or_wire("plan send")?;
    let record_sub = svc
        .record()?
        .subscriber_builder()
        .create()
        .or_wire("record")?;
    let status_sub = svc
        .status()?
        .subscriber_builder()
        .create()
        .or_wire("status")?;
    let control = svc.control()?;
    let control_sub = control.subscriber_builder().create().or_wire("control")?;
    let control_pub = control.publisher_builder().create().or_wire("control")?;
    let mut wake = bells.bell(Who::Supervisor);

    let common = |extra: &[String]| -> Vec<String> {
        let mut v = vec!["--domain".to_string(), domain.0.clone()];
        if lockstep {
            v.push("--die-with-parent".into());
        }
        v.extend_from_slice(extra);
        v
    };
    let mut plant = Some(spawn("plant-sim", &common(&[]), &logs)?);
    let mut vision = if poses != PoseSource::Plant {
        let mut a = vec![
            "run".to_string(),
            "--report".to_string(),
            dir.join("vision.json").to_string_lossy().into_owned(),
        ];
        let live = [
            ("--camera", &args.camera),
            ("--video", &args.video),
            ("--input", &args.input),
        ];
        match (&args.replay, live.iter().find(|(_, v)| v.is_some())) {
            (Some(r), _) => a.extend(["--replay".to_string(), absolute(r)]),
            (None, Some((flag, Some(src)))) => {
                let src = if *flag == "--camera" {
                    src.clone()
                } else {
                    absolute(src)
                };
                let cal = absolute(args.calibration.as_deref().unwrap_or_default());
                a.extend([flag.to_string(), src, "--calibration".into(), cal]);
            }
            _ => a.push("--synthetic".into()),
        }
        if let Some(r) = &args.record_frames {
            a.extend(["--record".to_string(), absolute(r)]);
        }
        if args.camera_lens {
            a.extend(["--lens", "--tilt", "0.02"].map(String::from));
        }
        a.extend(common(&[]));
        Some(spawn("vision", &a, &logs)?)
    } else {
        None
    };
    let mut agents: Vec<Option<Proc>> = Vec::with_capacity(n);
    for k in 1..=n {
        agents.push(Some(spawn(
            &format!("agent-{k}"),
            &common(&["--id".into(), k.to_string()]),
            &logs,
        )?));
    }

    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("samples.csv"))?);
    csv.write_all(output::csv_header(&exp).as_bytes())?;
    let mut last_flush = Instant::now();
    let mut row = String::new();

    let empty = RobotSample::zero();
    let mut samples: Vec<RobotSample<f64>> = Vec::with_capacity(n * exp.samples);
    let mut pending: BTreeMap<u64, Vec<Option<RobotSample<f64>>>> = BTreeMap::new();
    let mut sat = vec![0.0f64; n];
    let mut any_sat = 0.0f64;
    let mut events: Vec<Value> = Vec::new();
    // An agent-lost event waiting for its time: the first sample its robot's record shows
    // unanswered (the supervisor sees the exit by its recording, which may lag the plant).
    let mut lost_pending: Vec<Option<usize>> = vec![None; n];
    let mut stopped = vec![false; n];
    let mut awaiting_rejoin = vec![false; n];
    let mut switches: Vec<(u64, formation::topology::Topology)> = Vec::new();
    let mut counts = vec![Counts::default(); n];
    let mut incarnation: Vec<BTreeMap<u32, StatusV2>> = vec![BTreeMap::new(); n];
    let mut malformed = vec![0u64; n];
    let mut plant_malformed = 0u64;
    let mut loop_ns: Vec<u64> = Vec::with_capacity(exp.samples);
    let mut hops_ns: Vec<Option<[u64; 4]>> = vec![None; exp.samples];
    let mut late_total = 0u64;
    let mut kills: Vec<(usize, f64, bool)> =
        args.kill.iter().map(|&(k, t)| (k, t, false)).collect();
    let mut restarts: Vec<(usize, f64, bool)> =
        args.restart.iter().map(|&(k, t)| (k, t, false)).collect();
    let mut last_plan = Instant::now();
    let mut interrupted = false;
    let mut stopping = false;
    let mut child_failed: Option<String> = None;
    let mut plant_done_at: Option<Instant> = None;
    let t_wall = Instant::now();
    let mut request = 0u64;
    let mut pace = Pace::default();

    let now_t = |samples: &Vec<RobotSample<f64>>| sample_time(samples.len() / n, exp.rate_hz);

    loop {
        if termination_requested() {
            interrupted = true;
            break;
        }
        wake.wait(Duration::from_millis(20));
        // Records, in order; a sample is complete when all n robots are in.
        while let Some(s) = record_sub.receive().or_wire("record")? {
            let r = *s;
            if r.version != WIRE_VERSION
                || r.run != run_id
                || r.robot < 1
                || r.robot as usize > n
                || r.seq >= exp.samples as u64
            {
                plant_malformed += 1;
                continue;
            }
            let i = r.robot as usize - 1;
            let slot = pending.entry(r.seq).or_insert_with(|| vec![None; n]);
            slot[i] = Some(RobotSample {
                pos: r.pos,
                vel: r.vel,
                th: r.theta,
                v: r.v,
                err: r.err,
                derr: r.derr,
                err_norm: r.err_norm,
                u: r.u,
                omega: r.omega,
                wl: r.wl,
                wr: r.wr,
                saturated: r.saturated as f64,
                seen: r.flags & record_flag::SEEN != 0,
            });
            let t = sample_time(r.seq as usize, exp.rate_hz);
            counts[i].poses += 1;
            counts[i].commands += (r.flags & record_flag::ANSWERED != 0) as u64;
            if r.flags & record_flag::ANSWERED == 0 {
                if let Some(e) = lost_pending[i].take() {
                    events[e]["t"] = json!(t);
                }
            }
            counts[i].missing += (r.missing_neighbours > 0) as u64;
            if r.flags & record_flag::STOPPED != 0 && !stopped[i] {
                stopped[i] = true;
                events.push(json!({"t": t, "kind": "robot-stopped", "robot": i + 1}));
            }
            // (the plant flags a rejoin after a stop and at a new agent's first answer, which
            // may be the same one: one event)
            if r.flags & record_flag::REJOINED != 0 && (stopped[i] || awaiting_rejoin[i]) {
                stopped[i] = false;
                awaiting_rejoin[i] = false;
                // lost without missing a sample (restarted within the plant's deadline)
                if let Some(e) = lost_pending[i].take() {
                    let lost_t = events[e]["t"].as_f64().unwrap_or(t);
                    events[e]["t"] = json!(lost_t.min(t));
                }
                events.push(json!({"t": t, "kind": "agent-rejoined", "robot": i + 1}));
            }
            if let Some(h) = hops_ns.get_mut(r.seq as usize) {
                let [frame, state, command] = r.hop_ns;
                if r.flags & record_flag::ANSWERED != 0 && frame > 0 {
                    let h = h.get_or_insert([u64::MAX, 0, 0, 0]);
                    *h = [
                        h[0].min(frame),
                        h[1].max(frame),
                        h[2].max(state),
                        h[3].max(command),
                    ];
                }
            }
            if i == 0 {
                loop_ns.push(r.loop_ns);
                late_total += (r.late_agents > 0) as u64;
            }
            plant_malformed = plant_malformed.max(r.malformed as u64);
        }
        while let Some((&seq, slot)) = pending.iter().next() {
            if seq as usize != samples.len() / n || slot.iter().any(|s| s.is_none()) {
                break;
            }
            let slot = pending.remove(&seq).expect("present");
            let k = seq as usize;
            let rs: Vec<RobotSample<f64>> = slot.into_iter().map(|s| s.unwrap_or(empty)).collect();
            let mut any = false;
            if exp.plant == PlantKind::Ddr {
                for (i, r) in rs.iter().enumerate() {
                    sat[i] += r.saturated;
                    any |= r.saturated != 0.0;
                }
            }
            any_sat += any as u8 as f64;
            row.clear();
            output::csv_rows(&mut row, &exp, k, &rs);
            csv.write_all(row.as_bytes())?;
            samples.extend(rs);
            if !lockstep {
                pace.sample(k, exp.rate_hz, Instant::now());
            }
        }
        if last_flush.elapsed() > Duration::from_millis(500) {
            csv.flush()?;
            last_flush = Instant::now();
        }
        // Status: malformed messages each agent incarnation dropped.
        while let Some(s) = status_sub.receive().or_wire("status")? {
            note_status(
                &s,
                run_id,
                n,
                &mut incarnation,
                &mut malformed,
                &mut plant_malformed,
            );
        }
        // Topology switches the pose source assigned.
        while let Some(s) = control_sub.receive().or_wire("control")? {
            let c = *s;
            if c.version != WIRE_VERSION {
                continue;
            }
            if c.op == control_op::STOP && (c.run == run_id || c.run == 0) {
                // `ctl stop`: the processes exit as asked; none of them is lost.
                stopping = true;
            }
            if c.op == control_op::TOPOLOGY && c.run == run_id {
                if let Ok(t) = control_topology(&c) {
                    events.push(json!({
                        "t": sample_time(c.from_seq as usize, exp.rate_hz),
                        "kind": "topology-switch",
                        "robot": null,
                        "topology": t.name(),
                    }));
                    switches.push((c.from_seq, t));
                    // The plan carries it from now on: an agent (re)started later uses it.
                    match plan_wire.with_switch(&c) {
                        Ok(m) => {
                            plan_msg = m;
                            let _ = plan_pub.send_copy(plan_msg);
                        }
                        Err(e) => eprintln!(
                            "warning: the topology switch at sample {} does not fit the plan \
                             ({e}); an agent started from now on uses the schedule",
                            c.from_seq
                        ),
                    }
                }
            }
        }
        // Children.
        let t = now_t(&samples);
        for (k, at, done) in kills.iter_mut() {
            if !*done && t >= *at {
                *done = true;
                if let Some(p) = agents[*k - 1].as_mut() {
                    let _ = p.child.kill();
                }
            }
        }
        #[allow(clippy::needless_range_loop)] // agents[i] is replaced inside the loop
        for i in 0..n {
            let exited = match agents[i].as_mut() {
                Some(p) => p.child.try_wait()?.map(|st| (st, p.name.clone())),
                None => None,
            };
            if let Some((st, _)) = exited {
                agents[i] = None;
                if stopping && st.success() {
                    continue; // it exited on the stop, as asked
                }
                lost_pending[i] = Some(events.len());
                awaiting_rejoin[i] = true;
                events.push(
                    json!({"t": t, "kind": "agent-lost", "robot": i + 1, "exit": format!("{st}")}),
                );
                if args.restart_policy == RestartPolicy::OnFailure && !st.success() {
                    agents[i] = Some(restart_agent(
                        i,
                        &common,
                        &logs,
                        &control_pub,
                        &bells,
                        &mut request,
                    )?);
                }
            }
        }
        for (k, at, done) in restarts.iter_mut() {
            if !*done && t >= *at {
                *done = true;
                if agents[*k - 1].is_none() {
                    agents[*k - 1] = Some(restart_agent(
                        *k - 1,
                        &common,
                        &logs,
                        &control_pub,
                        &bells,
                        &mut request,
                    )?);
                }
            }
        }
        if last_plan.elapsed() > Duration::from_millis(200) {
            // Republished so that agents started by hand find it.
            let _ = plan_pub.send_copy(plan_msg);
            last_plan = Instant::now();
        }
        if samples.len() >= n * exp.samples {
            break;
        }
        if let Some(v) = vision.as_mut() {
            // The camera is the only pose source: without it the run cannot go on.
            if let Some(st) = v.child.try_wait()? {
                vision = None;
                if poses == PoseSource::Camera && st.success() {
                    break; // the video or image sequence ended: so does the run
                }
                child_failed = Some(format!(
                    "vision exited ({st}) at sample time {t:.2} s: {}",
                    last_line(&logs.join("vision.log"))
                ));
                break;
            }
        }
        if let Some(p) = plant.as_mut() {
            if let Some(st) = p.child.try_wait()? {
                plant = None;
                plant_done_at = Some(Instant::now());
                // It exits 0 at the end of the run and on a stop; anything else is a failure
                // the user must see (what it sent is still recorded).
                if !st.success() {
                    child_failed = Some(format!(
                        "plant-sim exited ({st}) at sample time {t:.2} s: {}",
                        last_line(&logs.join("plant-sim.log"))
                    ));
                }
            }
        }
        if plant_done_at.is_some_and(|t| t.elapsed() > Duration::from_millis(500)) {
            break; // the plant ended; what it sent is in
        }
    }
    let wall_s = t_wall.elapsed().as_secs_f64();

    // Stop every process of the run, politely first.
    let mut stop = zero_control();
    stop.op = control_op::STOP;
    stop.run = run_id;
    let _ = control_pub.send_copy(stop);
    bells.ring_everyone(n);
    let mut procs: Vec<Proc> = agents
        .into_iter()
        .flatten()
        .chain(plant)
        .chain(vision)
        .collect();
    stop_children(
        &mut procs,
        || while let Ok(Some(_)) = record_sub.receive() {},
    );
    // Drain what the agents said on their way out.
    std::thread::sleep(Duration::from_millis(50));
    while let Ok(Some(s)) = status_sub.receive() {
        note_status(
            &s,
            run_id,
            n,
            &mut incarnation,
            &mut malformed,
            &mut plant_malformed,
        );
    }
    csv.flush()?;
    csv.get_ref().sync_all()?;
    drop(csv);

    let k_done = samples.len() / n;
    let mut exp_out: Experiment = exp.clone();
    // Metrics over what was recorded, with the topology switches made during the run.
    if k_done < exp.samples {
        exp_out.samples = k_done;
        exp_out.duration_s = k_done as f64 / exp.rate_hz;
    }
    // A `ctl` switch replaces the schedule from its sample on: the scheduled segments that
    // start before the first one stay; those that started before the run ended are events.
    let first_ctl = switches.first().map(|(from, _)| *from as f64 / exp.rate_hz);
    let scheduled_kept = |s: &Segment| first_ctl.is_none_or(|f| s.start_s < f);
    exp_out.schedule.segments.retain(scheduled_kept);
    for (from, t) in &switches {
        exp_out.schedule.segments.push(Segment {
            start_s: *from as f64 / exp.rate_hz,
            topology: t.clone(),
        });
    }
    for (k, s) in exp.schedule.segments.iter().enumerate().skip(1) {
        if scheduled_kept(s) && s.start_s < exp_out.duration_s {
            events.push(json!({"t": s.start_s, "kind": "topology-switch", "robot": null, "topology": s.topology.name(), "scheduled": k}));
        }
    }
    events.sort_by(|a, b| {
        a["t"]
            .as_f64()
            .partial_cmp(&b["t"].as_f64())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let rec = Record {
        n,
        dims: exp.dims,
        rate_hz: exp.rate_hz,
        samples,
        saturated_samples: sat,
        any_saturated_samples: any_sat,
    };
    let mut extra = serde_json::Map::new();
    extra.insert(
        "mode".into(),
        json!(if lockstep { "lockstep" } else { "realtime" }),
    );
    extra.insert("domain".into(), json!(domain.0));
    extra.insert("events".into(), Value::Array(events));
    extra.insert(
        "messages".into(),
        json!((0..n)
            .map(|i| json!({
                "robot": i + 1,
                "poses": counts[i].poses,
                "commands": counts[i].commands,
                "samples_missing_neighbours": counts[i].missing,
                "malformed_dropped": malformed[i],
            }))
            .collect::<Vec<_>>()),
    );
    extra.insert("plant_malformed_dropped".into(), json!(plant_malformed));
    extra.insert("samples_recorded".into(), json!(k_done));
    extra.insert("late_agent_samples".into(), json!(late_total));
    extra.insert("wall_s".into(), json!(wall_s));
    if !lockstep {
        // how far the recording fell behind the plan's clock (0: it kept up)
        extra.insert("realtime_lag_s".into(), json!(pace.lag_s));
        if pace.lag_s > LAG_WARNING_S && !args.quiet {
            eprintln!("{}", pace.summary());
        }
    }
    if poses != PoseSource::Plant {
        // The camera's pose error against the ground truth it rendered (null with a live
        // camera: there is none), markers found and missed.
        let v = std::fs::read(dir.join("vision.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok());
        extra.insert("vision".into(), v.unwrap_or(Value::Null));
    }
    drop((
        plan_pub,
        record_sub,
        status_sub,
        control_sub,
        control_pub,
        control,
        wake,
        bells,
    ));
    drop(node);
    remove_domain_leftovers(&domain);
    if k_done == 0 {
        return Err(match child_failed {
            Some(v) => v,
            None => format!("no sample was recorded (see {}/)", logs.display()),
        }
        .into());
    }
    let m = metrics::compute(&exp_out, &rec);
    let summary = output::write_run(&dir, &exp_out, &rec, &m, Some(extra), true)
        .map_err(|err| format!("{}: cannot write outputs: {err}", dir.display()))?;
    if args.json && !args.quiet {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    let quiet = args.quiet || args.json;
    hops_ns.truncate(k_done);
    let report = RunReport {
        loop_ns: loop_ns.clone(),
        hops_ns,
        warm_up_us: plan_wire.warm_up_us,
        late_samples: late_total,
        missing_neighbour_samples: counts.iter().map(|c| c.missing).sum(),
        agent_cpu_ns_per_sample: incarnation
            .iter()
            .map(|m| m.values().map(|v| v.cpu_ns).sum::<u64>() as f64 / k_done as f64)
            .collect(),
        agent_phase_ns_per_sample: incarnation
            .iter()
            .map(|m| {
                let mut ph = [0.0; 4];
                for v in m.values() {
                    for (p, x) in ph.iter_mut().zip(v.phase_cpu_ns) {
                        *p += x as f64 / k_done as f64;
                    }
                }
                ph
            })
            .collect(),
        agent_wakes_per_sample: incarnation
            .iter()
            .map(|m| m.values().map(|v| v.wakes).sum::<u64>() as f64 / k_done as f64)
            .collect(),
        samples: k_done,
    };
    let mut sorted = loop_ns.clone();
    sorted.sort_unstable();
    if !quiet {
        output::print_table(&exp_out, &m);
    }
    if !sorted.is_empty() && !quiet {
        println!(
            "  {} samples in {:.2} s wall ({}), loop p50 {:.1} us",
            k_done,
            wall_s,
            if lockstep { "lockstep" } else { "real time" },
            sorted[sorted.len() / 2] as f64 / 1e3
        );
    }
    if !quiet {
        println!(
            "  wrote {}/{{summary.json, samples.csv, trajectories.png, error.png, logs/}}",
            dir.display()
        );
    }
    if interrupted {
        return Err("interrupted: stopped every process and wrote what was recorded".into());
    }
    if let Some(v) = child_failed {
        return Err(format!("{v} (wrote what was recorded)").into());
    }
    Ok(report)
}

/// How far behind the plan's clock a real-time run may fall before it is said, s.
const LAG_WARNING_S: f64 = 0.5;

/// Whether a real-time run keeps up with its clock: the wall time from the first sample
/// recorded to sample k against k periods.
#[derive(Default)]
struct Pace {
    first: Option<(usize, Instant)>,
    last_k: usize,
    /// the largest lag seen, s
    lag_s: f64,
    warned: bool,
}

impl Pace {
    /// Sample k was recorded at `now`.
    fn sample(&mut self, k: usize, rate_hz: f64, now: Instant) {
        let (k0, t0) = *self.first.get_or_insert((k, now));
        let lag = (now - t0).as_secs_f64() - (k - k0) as f64 / rate_hz;
        self.lag_s = self.lag_s.max(lag);
        self.last_k = k;
        if self.lag_s > 2.0 * LAG_WARNING_S && !self.warned {
            self.warned = true;
            eprintln!(
                "warning: the run is {:.1} s behind real time at sample {k}: the camera (or \
                 the machine) cannot keep {rate_hz} Hz",
                self.lag_s
            );
        }
    }

    fn summary(&self) -> String {
        format!(
            "warning: the run fell behind real time by up to {:.2} s (by sample {}): what was \
             recorded is right, but the robots were driven late",
            self.lag_s, self.last_k
        )
    }
}

/// How long a child has to stop once asked before it is killed (the camera: to close its
/// recording of the frames, which a kill would cut short).
const STOP_GRACE: Duration = Duration::from_millis(500);
const CAMERA_STOP_GRACE: Duration = Duration::from_secs(10);

/// Stops the children: they have been sent the domain's stop; each is also sent SIGTERM
/// (which ends any wait of theirs) and, if still running after [`STOP_GRACE`], SIGKILL.
/// `drain` empties the record queue meanwhile (a lockstep plant blocks on a full one).
fn stop_children(procs: &mut Vec<Proc>, drain: impl Fn()) {
    for p in procs.iter() {
        // SAFETY: kill(2) on the pid of a child not yet reaped (so not reused).
        unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM) };
    }
    let t_stop = Instant::now();
    let grace = |p: &Proc| match p.name.as_str() {
        "vision" => CAMERA_STOP_GRACE,
        _ => STOP_GRACE,
    };
    while procs.iter().any(|p| t_stop.elapsed() < grace(p)) {
        procs.retain_mut(|p| matches!(p.child.try_wait(), Ok(None)));
        drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    for p in procs.iter_mut() {
        let _ = p.child.kill();
        let _ = p.child.wait();
    }
}

fn restart_agent(
    i: usize,
    common: &dyn Fn(&[String]) -> Vec<String>,
    logs: &Path,
    control: &iceoryx2::port::publisher::Publisher<Ipc, ControlV1, ()>,
    bells: &Doorbells,
    request: &mut u64,
) -> Result<Proc, Box<dyn std::error::Error>> {
    // Tell the plant to wait for it (in lockstep the run would otherwise race ahead).
    *request += 1;
    let mut c = zero_control();
    c.op = control_op::EXPECT;
    c.run = 0;
    c.request = *request;
    c.robot = (i + 1) as u32;
    let _ = control.send_copy(c);
    bells.ring(Who::Plant);
    spawn(
        &format!("agent-{}", i + 1),
        &common(&["--id".into(), (i + 1).to_string()]),
        logs,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: samples recorded every 50 ms of a 30 Hz plan fall behind by k (50 - 33.3) ms
    /// at sample k; a run on time has no lag.
    #[test]
    fn the_lag_of_a_slow_run_is_its_wall_time_less_its_sample_time() {
        let t0 = Instant::now();
        let (mut slow, mut on_time) = (Pace::default(), Pace::default());
        for k in 0..=90 {
            slow.sample(k, 30.0, t0 + Duration::from_millis(50 * k as u64));
            on_time.sample(k, 30.0, t0 + Duration::from_secs_f64(k as f64 / 30.0));
        }
        let want = 90.0 * (0.050 - 1.0 / 30.0);
        assert!((slow.lag_s - want).abs() < 1e-9, "{} vs {want}", slow.lag_s);
        assert!(slow.warned, "1 s behind: said during the run");
        assert!(on_time.lag_s.abs() < 1e-9 && !on_time.warned);
        assert!(slow.summary().contains("behind real time by up to 1.50 s"));
    }
}
