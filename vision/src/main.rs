//! `vision`: the overhead camera as a process. This slice: the synthetic camera benchmark
//! (`vision bench --synthetic`). Publishing poses over the wire is the next slice.

use clap::{Parser, Subcommand};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vision::*;

#[derive(Parser)]
#[command(
    name = "vision",
    about = "Overhead camera and ArUco markers to robot poses"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fit the image -> floor map from a frame showing reference markers at known floor
    /// positions; writes the calibration file and prints the reprojection error
    Calibrate {
        /// The frame (an image file)
        #[arg(long)]
        frame: std::path::PathBuf,
        /// TOML: `dictionary`, `[[reference]] marker, floor = [x, y]` (>= 4), `[[robot]]`
        #[arg(long)]
        reference: std::path::PathBuf,
        /// Where to write the calibration
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Measure a recorded image sequence (replay): one CSV row per frame and robot
    Poses {
        /// printf pattern of the frames, e.g. frames/%05d.png
        #[arg(long)]
        input: String,
        #[arg(long)]
        calibration: std::path::PathBuf,
        /// CSV output (default: standard output)
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
    /// The camera in the loop: render the plant's ground truth, detect, publish the poses
    Run {
        /// Render frames from the plant's ground truth (the only source of this slice)
        #[arg(long)]
        synthetic: bool,
        #[arg(long, default_value = "main")]
        domain: String,
        /// Exit when the parent process dies (set by `supervisor run` in lockstep mode)
        #[arg(long)]
        die_with_parent: bool,
        #[arg(long, default_value_t = 0.8)]
        blur: f64,
        #[arg(long, default_value_t = 3.0)]
        noise: f64,
        /// Write the pose error against ground truth here (JSON) at the end
        #[arg(long)]
        report: Option<std::path::PathBuf>,
    },
    /// Detection time and pose accuracy on rendered frames of 4 robots at random poses
    Bench {
        /// Render the frames (the only source of this benchmark)
        #[arg(long)]
        synthetic: bool,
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
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Use OpenCV's default detector settings instead of ours (for comparison)
        #[arg(long)]
        opencv_defaults: bool,
        #[arg(long)]
        json: bool,
    },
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

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let k = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[k]
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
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
            let cal = vision::calib::Calibration::load(&calibration)?;
            let csv = measure_sequence(&input, &cal)?;
            match out {
                Some(p) => std::fs::write(&p, csv).map_err(|e| format!("{}: {e}", p.display()))?,
                None => print!("{csv}"),
            }
        }
        Cmd::Run {
            synthetic,
            domain,
            die_with_parent,
            blur,
            noise,
            report,
        } => {
            if !synthetic {
                return Err("run needs --synthetic (camera sources come in a later slice)".into());
            }
            if die_with_parent {
                wire::die_with_parent();
            }
            vision::live::run(
                &domain,
                Imperfections {
                    blur_sigma_px: blur,
                    noise_sigma: noise,
                },
                report.as_deref(),
            )?;
        }
        Cmd::Bench {
            synthetic,
            frames,
            dictionary,
            marker_side,
            blur,
            noise,
            seed,
            opencv_defaults,
            json,
        } => {
            if !synthetic {
                return Err("bench needs --synthetic (rendered frames with known poses)".into());
            }
            let cam = FloorCamera::paper_lab(0.0);
            let inv = invert(&cam.floor_to_image);
            let det = if opencv_defaults {
                Detector::with_opencv_defaults(&dictionary)?
            } else {
                Detector::new(&dictionary)?
            };
            let imp = Imperfections {
                blur_sigma_px: blur,
                noise_sigma: noise,
            };
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let (mut times, mut pos_sq, mut head_sq) = (Vec::new(), 0.0, 0.0);
            let (mut found, mut missed, mut false_) = (0usize, 0usize, 0usize);
            for f in 0..frames {
                let robots = random_robots(&mut rng, marker_side);
                let img = render(
                    &cam,
                    det.dictionary(),
                    &robots,
                    &imp,
                    (seed as i32).wrapping_add(f as i32),
                )?;
                let t0 = Instant::now();
                let dets = det.detect(&img)?;
                let poses: Vec<(i32, Pose)> = dets
                    .iter()
                    .filter_map(|d| {
                        robots
                            .iter()
                            .find(|(_, m)| m.id == d.id)
                            .map(|(_, m)| (d.id, pose_from_corners(&inv, &d.corners, m)))
                    })
                    .collect();
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                false_ += dets
                    .iter()
                    .filter(|d| !robots.iter().any(|(_, m)| m.id == d.id))
                    .count();
                for (truth, m) in &robots {
                    match poses.iter().find(|(id, _)| *id == m.id) {
                        Some((_, p)) => {
                            found += 1;
                            pos_sq += (p.x - truth.x).powi(2) + (p.y - truth.y).powi(2);
                            head_sq += wrap(p.theta - truth.theta).powi(2);
                        }
                        None => missed += 1,
                    }
                }
            }
            let n = found.max(1) as f64;
            let pos_rms = (pos_sq / n).sqrt();
            let head_rms = (head_sq / n).sqrt().to_degrees();
            let p50 = percentile(&mut times, 0.5);
            let p99 = percentile(&mut times, 0.99);
            println!("{frames} synthetic 1280x720 frames, 4 markers each ({dictionary}, {marker_side} m, blur {blur} px, noise {noise}):");
            println!("  detection + pose: p50 {p50:.2} ms, p99 {p99:.2} ms");
            println!(
                "  position RMS {:.3} mm, heading RMS {:.3} deg",
                pos_rms * 1e3,
                head_rms
            );
            println!("  markers found {found}, missed {missed}, false {false_}");
            if json {
                println!(
                    "{}",
                    serde_json::json!({
                        "detect_ms_p50": p50, "detect_ms_p99": p99, "position_rms_m": pos_rms,
                        "heading_rms_deg": head_rms, "found": found, "missed": missed, "false": false_
                    })
                );
            }
        }
    }
    Ok(())
}
