//! `vision`: the overhead camera as a process (`run`), its calibration (`calibrate`), the
//! replay of recorded frames to poses (`poses`) and the detection benchmark (`bench`).

mod bench;

use clap::{Args, Parser, Subcommand};
use vision::calib::Calibration;
use vision::capture::{calibration_beside, Capture};
use vision::live::Source;
use vision::{measure_sequence, Imperfections, Result};

#[derive(Parser)]
#[command(
    name = "vision",
    about = "Overhead camera and ArUco markers to robot poses"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
    #[command(flatten)]
    log: wire::LogArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fit the image -> floor map from a frame showing reference markers at known floor
    /// positions; writes the calibration file and prints the reprojection error
    Calibrate {
        /// The frame (an image file)
        #[arg(long)]
        frame: std::path::PathBuf,
        /// TOML: `dictionary`, `[[reference]] marker, floor = [x, y]` and/or `[[point]] pixel =
        /// [u, v], floor = [x, y]` (>= 4 in all), `[[robot]]`, optional `[lens]`
        #[arg(long)]
        reference: std::path::PathBuf,
        /// Where to write the calibration
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Measure a recorded image sequence or video (replay): one CSV row per frame and robot
    Poses {
        /// printf pattern of the frames (e.g. frames/%05d.png), or a video file
        #[arg(long)]
        input: String,
        #[arg(long)]
        calibration: std::path::PathBuf,
        /// CSV output (default: standard output)
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
    /// The camera as the system's pose source: in step with the plant (`--synthetic`,
    /// `--replay`) or free running (`--camera`, `--video`, `--input`)
    Run(RunArgs),
    /// Detection time and pose accuracy on rendered frames of 4 robots at random poses
    Bench(bench::BenchArgs),
}

#[derive(Args)]
struct RunArgs {
    /// Render frames from the plant's ground truth (camera in the loop)
    #[arg(long, group = "source")]
    synthetic: bool,
    /// Replay a recorded run's frames (video or printf pattern), frame k for sample k
    #[arg(long, group = "source")]
    replay: Option<String>,
    /// A V4L2 camera, free running (e.g. /dev/video0)
    #[arg(long, group = "source")]
    camera: Option<String>,
    /// A video file, free running at the plan's rate
    #[arg(long, group = "source")]
    video: Option<String>,
    /// An image sequence (printf pattern, e.g. frames/%05d.png), free running
    #[arg(long, group = "source")]
    input: Option<String>,
    /// Calibration file (TOML) for --replay / --camera / --video / --input (default for
    /// --replay: the one recorded beside the frames)
    #[arg(long)]
    calibration: Option<std::path::PathBuf>,
    #[command(flatten)]
    member: wire::MemberArgs,
    /// (synthetic) blur sigma, pixels
    #[arg(long, default_value_t = 0.8)]
    blur: f64,
    /// (synthetic) noise sigma, grey levels
    #[arg(long, default_value_t = 3.0)]
    noise: f64,
    /// (synthetic) through a typical webcam lens
    #[arg(long)]
    lens: bool,
    /// (synthetic) perspective: scale change per metre along x
    #[arg(long, default_value_t = 0.0)]
    tilt: f64,
    /// (synthetic) record the frames: a lossless video (.mkv/.avi, FFV1) or a printf
    /// pattern of PNG files; the camera's calibration is written beside them
    #[arg(long)]
    record: Option<String>,
    /// Write the pose error against ground truth here (JSON) at the end
    #[arg(long)]
    report: Option<std::path::PathBuf>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.log.init();
    match cli.command {
        Cmd::Run(a) => wire::run_member("vision", None, &a.member, |domain| {
            // The source is opened before anything else: a missing camera or file is refused
            // at once, and the running system never hears of this process.
            let source = open_source(&a).map_err(|e| wire::Refused(e.to_string()))?;
            let timeout = a.member.plan_timeout(30.0)?;
            vision::live::run(domain, source, timeout, a.report.as_deref())
        }),
        command => match tool(command) {
            Ok(()) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("vision: {e}");
                std::process::ExitCode::from(2)
            }
        },
    }
}

/// The commands that are tools, not members of a running system.
fn tool(command: Cmd) -> Result<()> {
    match command {
        Cmd::Calibrate {
            frame,
            reference,
            out,
        } => {
            let c = vision::calib::calibrate(&frame, &reference)?;
            c.save(&out)?;
            println!(
                "calibrated {}x{} from {}: reprojection error {:.3} mm; wrote {}",
                c.width,
                c.height,
                frame.display(),
                c.reprojection_error_m * 1e3,
                out.display()
            );
        }
        Cmd::Poses {
            input,
            calibration,
            out,
        } => {
            let cal = Calibration::load(&calibration)?;
            let csv = measure_sequence(&input, &cal)?;
            match out {
                Some(p) => std::fs::write(&p, csv).map_err(|e| format!("{}: {e}", p.display()))?,
                None => print!("{csv}"),
            }
        }
        Cmd::Run(_) => unreachable!("`main` runs a member process"),
        Cmd::Bench(a) => bench::bench(&a)?,
    }
    Ok(())
}

/// The camera's source, as `run`'s options name it.
fn open_source(a: &RunArgs) -> Result<Source> {
    let cal = |default: Option<std::path::PathBuf>| -> Result<Calibration> {
        let p = a
            .calibration
            .clone()
            .or(default)
            .ok_or("--calibration FILE is needed with --camera, --video and --input")?;
        Calibration::load(&p)
    };
    if a.record.is_some() && !a.synthetic {
        return Err(
            "--record is for --synthetic (a camera's own frames: record them with its tools)"
                .into(),
        );
    }
    Ok(if a.synthetic {
        Source::Synthetic {
            camera: vision::lab_camera(a.lens, a.tilt)?,
            imperfections: Imperfections {
                blur_sigma_px: a.blur,
                noise_sigma: a.noise,
            },
            record: a.record.clone(),
        }
    } else if let Some(r) = &a.replay {
        let cap = Capture::file(r)?;
        Source::Replay(cap, cal(Some(calibration_beside(r)))?)
    } else if let Some(dev) = &a.camera {
        let c = cal(None)?;
        let cap = Capture::camera(dev, c.width, c.height, 30.0)?;
        Source::Live(cap, c)
    } else if let Some(f) = a.video.as_ref().or(a.input.as_ref()) {
        let c = cal(None)?;
        Source::Live(Capture::file(f)?, c)
    } else {
        return Err(
            "run needs a source: --synthetic, --replay, --camera, --video or --input".into(),
        );
    })
}
