//! The arguments of `supervisor run` and the checks of the pose source's options and files,
//! made before anything starts.

use crate::load::{ExperimentArgs, InputError};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use wire::PoseSource;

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
    /// frame will need, microseconds; 0: never (default: 300 up to 4 agents, 1000 up to 16,
    /// else 0)
    #[arg(long)]
    pub warm_up_us: Option<u64>,
    /// Pin robot i's agent to one processor, the (i - 1)th of those allowed modulo their
    /// number (agent `--pin`): a frame wakes every agent at once, and with more agents than
    /// cores the kernel's placement leaves a core idle while another has a queue
    #[arg(long)]
    pub pin_agents: bool,
    /// Who measures the robots: the plant's own camera model (`plant`); `vision-synthetic`:
    /// the vision process renders the plant's ground truth as the overhead camera would see
    /// it and detects the markers (the closed loop through real detection); `vision-replay`:
    /// the vision process detects the frames of a recorded run (--replay)
    #[arg(long, value_enum, default_value = "plant")]
    pub poses: Poses,
    /// Drive robots over serial links (robots.toml: each robot's port, protocol and
    /// wheels): `robot-link` sends them the command in force. With `--poses camera` they
    /// are the real robots; with `--poses plant` the plant hosts emulated robots at those
    /// ports (the serial stack in the loop). Needs --realtime
    #[arg(long)]
    pub robots: Option<PathBuf>,
    /// A system across hosts (hosts.toml: which robots' agents run on which other host,
    /// where this host's gateway listens): their agents are not started here, a gateway
    /// carries the domain to them over Zenoh, and the command lines for each host are printed
    #[arg(long)]
    pub hosts: Option<PathBuf>,
    /// The run as MCAP for Foxglove / Lichtblick (default <out>/run.mcap)
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Serve the run live over the Foxglove WebSocket protocol (open Foxglove or Lichtblick:
    /// "Open connection", ws://ADDR); ADDR default 127.0.0.1:8765, port 0 any free one
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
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
pub(super) fn check_pose_options(a: &RunArgs) -> Result<(), InputError> {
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

/// The files a pose source reads exist, checked before anything starts (a replay that
/// is not there must not cost a started system and an output folder). A camera device is
/// opened by `vision` itself, before it joins the domain.
pub(super) fn check_pose_files(a: &RunArgs) -> Result<(), InputError> {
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
