//! `vision`: the overhead camera as a process (`run`), its calibration (`calibrate`), the
//! replay of recorded frames to poses (`poses`) and the detection benchmark (`bench`).

use clap::{Args, Parser, Subcommand};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vision::calib::Calibration;
use vision::capture::{calibration_beside, Capture};
use vision::live::Source;
use vision::{
    measure_sequence, render, wrap, Detector, FloorCamera, FloorMap, Imperfections, Lens,
    MarkerMount, Pose, Result,
};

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
    Bench(BenchArgs),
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
    #[arg(long, default_value = "main")]
    domain: String,
    /// Exit when the parent process dies (set by `supervisor run` in lockstep mode)
    #[arg(long)]
    die_with_parent: bool,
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

#[derive(Args)]
struct BenchArgs {
    /// Render the frames (the only source of this benchmark, and the default: accepted
    /// for the scripts that name it)
    #[arg(long)]
    synthetic: bool,
    /// How many frames to render and measure
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// ArUco dictionary
    #[arg(long, default_value = "DICT_4X4_50")]
    dictionary: String,
    /// Marker side (black square), metres
    #[arg(long, default_value_t = 0.10)]
    marker_side: f64,
    /// Blur sigma, pixels
    #[arg(long, default_value_t = 0.8)]
    blur: f64,
    /// Noise sigma, grey levels
    #[arg(long, default_value_t = 3.0)]
    noise: f64,
    /// Seed of the robots' random poses and of the sensor noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Render through a typical webcam lens (barrel distortion, 70 degree field of view)
    /// and undo it in the measurement
    #[arg(long)]
    lens: bool,
    /// Perspective: scale change per metre along x (a camera not quite vertical)
    #[arg(long, default_value_t = 0.0)]
    tilt: f64,
    /// Use OpenCV's default detector settings instead of ours (for comparison)
    #[arg(long)]
    opencv_defaults: bool,
    /// Print the figures as one JSON document on stdout (the report goes to stderr)
    #[arg(long)]
    json: bool,
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// 4 robots at random poses on the floor, at least 0.35 m apart, inside the camera's view.
fn random_robots(rng: &mut ChaCha8Rng, side: f64) -> Vec<(Pose, MarkerMount)> {
    let mut out: Vec<(Pose, MarkerMount)> = Vec::new();
    while out.len() < 4 {
        let p = Pose {
            x: uniform(rng, -1.85, 1.85),
            y: uniform(rng, -0.95, 0.95),
            theta: uniform(rng, -std::f64::consts::PI, std::f64::consts::PI),
        };
        if out.iter().all(|(q, _)| (q.x - p.x).hypot(q.y - p.y) > 0.35) {
            let id = out.len() as i32 + 1;
            out.push((
                p,
                MarkerMount {
                    id,
                    side_m: side,
                    offset: (0.02, 0.0),
                },
            ));
        }
    }
    out
}

/// The paper's lab camera, optionally through a typical webcam lens and tilted.
fn synthetic_camera(lens: bool, tilt: f64) -> Result<FloorCamera> {
    if !tilt.is_finite() || tilt.abs() > 0.2 {
        return Err(format!("--tilt {tilt}: expected a number in [-0.2, 0.2] (1/m)").into());
    }
    let cam = FloorCamera::paper_lab(tilt);
    if lens {
        cam.with_lens(Lens::typical_webcam())
    } else {
        Ok(cam)
    }
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let k = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[k]
}

/// A line of the text report: on stdout, or on stderr with `--json` (whose stdout is one
/// JSON document and nothing else).
macro_rules! say {
    ($json:expr, $($t:tt)*) => {
        if $json {
            eprintln!($($t)*)
        } else {
            println!($($t)*)
        }
    };
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.log.init();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vision: {e}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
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
        Cmd::Run(a) => {
            // The source is opened before anything else: a missing camera or file is an error
            // at once, and the running system never hears of this process.
            let source = open_source(&a)?;
            if a.die_with_parent {
                wire::die_with_parent();
            }
            vision::live::run(&a.domain, source, a.report.as_deref())?;
        }
        Cmd::Bench(a) => bench(&a)?,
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
            camera: synthetic_camera(a.lens, a.tilt)?,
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

/// What `bench` measured over its frames.
#[derive(Default)]
struct Tally {
    /// detection + pose time per frame, ms
    times: Vec<f64>,
    pos_sq: f64,
    head_sq: f64,
    found: usize,
    missed: usize,
    /// detections of markers that are not there
    false_: usize,
}

impl Tally {
    /// Detects and measures one frame of `robots` (truth: their poses).
    fn frame(
        &mut self,
        det: &Detector,
        map: &FloorMap,
        img: &opencv::core::Mat,
        robots: &[(Pose, MarkerMount)],
    ) -> Result<()> {
        let t0 = Instant::now();
        let dets = det.detect(img)?;
        let mut poses: Vec<(i32, Pose)> = Vec::with_capacity(dets.len());
        for d in &dets {
            if let Some((_, m)) = robots.iter().find(|(_, m)| m.id == d.id) {
                poses.push((d.id, map.pose(&d.corners, m)?));
            }
        }
        self.times.push(t0.elapsed().as_secs_f64() * 1e3);
        self.false_ += dets
            .iter()
            .filter(|d| !robots.iter().any(|(_, m)| m.id == d.id))
            .count();
        for (truth, m) in robots {
            match poses.iter().find(|(id, _)| *id == m.id) {
                Some((_, p)) => {
                    self.found += 1;
                    self.pos_sq += (p.x - truth.x).powi(2) + (p.y - truth.y).powi(2);
                    self.head_sq += wrap(p.theta - truth.theta).powi(2);
                }
                None => self.missed += 1,
            }
        }
        Ok(())
    }
}

/// `vision bench`: detection time and pose accuracy on rendered frames.
fn bench(a: &BenchArgs) -> Result<()> {
    let _ = a.synthetic; // rendered frames with known poses: the only source
    let cam = synthetic_camera(a.lens, a.tilt)?;
    let map = cam.floor_map();
    let det = if a.opencv_defaults {
        Detector::with_opencv_defaults(&a.dictionary)?
    } else {
        Detector::new(&a.dictionary)?
    };
    let imp = Imperfections {
        blur_sigma_px: a.blur,
        noise_sigma: a.noise,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut t = Tally::default();
    for f in 0..a.frames {
        let robots = random_robots(&mut rng, a.marker_side);
        let seed = (a.seed as i32).wrapping_add(f as i32);
        let img = render(&cam, det.dictionary(), &robots, &imp, seed)?;
        t.frame(&det, &map, &img, &robots)?;
    }
    let n = t.found.max(1) as f64;
    let pos_rms = (t.pos_sq / n).sqrt();
    let head_rms = (t.head_sq / n).sqrt().to_degrees();
    let p50 = percentile(&mut t.times, 0.5);
    let p99 = percentile(&mut t.times, 0.99);
    let optics = match (a.lens, a.tilt) {
        (false, 0.0) => String::new(),
        (l, t) => format!(", lens {}, tilt {t}/m", if l { "webcam" } else { "none" }),
    };
    let (json, frames, (found, missed, false_)) = (a.json, a.frames, (t.found, t.missed, t.false_));
    say!(json, "{frames} synthetic 1280x720 frames, 4 markers each ({}, {} m, blur {} px, noise {}{optics}):", a.dictionary, a.marker_side, a.blur, a.noise);
    say!(json, "  detection + pose: p50 {p50:.2} ms, p99 {p99:.2} ms");
    say!(
        json,
        "  position RMS {:.3} mm, heading RMS {:.3} deg",
        pos_rms * 1e3,
        head_rms
    );
    say!(
        json,
        "  markers found {found}, missed {missed}, false {false_}"
    );
    if json {
        println!(
            "{}",
            serde_json::json!({
                "detect_ms_p50": p50, "detect_ms_p99": p99, "position_rms_m": pos_rms,
                "heading_rms_deg": head_rms, "found": found, "missed": missed, "false": false_
            })
        );
    }
    Ok(())
}
