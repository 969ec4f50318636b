//! `vision bench`: detection time and pose accuracy on rendered frames with known poses, and
//! the same frames through the peer (OpenCV from Python, `bench/peers/detect_opencv.py`) in
//! the same run: its times, and whether it finds the same markers at the same poses.

use clap::Args;
use opencv::prelude::*;
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Instant;
use vision::{
    lab_camera, render, wrap, Detector, FloorMap, Imperfections, MarkerMount, Pose, Result,
};
use wire::say;

#[derive(Args)]
pub struct BenchArgs {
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
    /// Use OpenCV's default detector settings instead of ours (for comparison; the peer uses
    /// the same)
    #[arg(long)]
    opencv_defaults: bool,
    /// The peer script: the same frames through OpenCV from Python
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../bench/peers/detect_opencv.py"))]
    peer: PathBuf,
    /// Python with OpenCV for the peer (`apt-get install python3-opencv`; skipped with a note
    /// when it cannot run) [default: the first of python3 on the PATH and /usr/bin/python3
    /// that imports cv2]
    #[arg(long)]
    python: Option<String>,
    /// Do not run the peer
    #[arg(long)]
    no_peer: bool,
    /// Print the figures as one JSON document on stdout (the report goes to stderr)
    #[arg(long)]
    json: bool,
}

/// Where every robot's marker sits on it (the same for all, as the peer is told).
const MOUNT_OFFSET: (f64, f64) = (0.02, 0.0);

/// The rendered frames and the robots' true poses in each.
struct Frames {
    images: Vec<opencv::core::Mat>,
    robots: Vec<Vec<(Pose, MarkerMount)>>,
}

/// One measured marker: frame, id, pose.
type Found = (usize, i32, Pose);

/// What a detector measured over the frames.
#[derive(Default)]
struct Tally {
    /// detection + pose time per frame, ms
    times: Vec<f64>,
    found: Vec<Found>,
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
            let mount = MarkerMount {
                id,
                side_m: side,
                offset: MOUNT_OFFSET,
            };
            out.push((p, mount));
        }
    }
    out
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let k = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[k]
}

/// Renders every frame before anything is timed.
fn render_all(a: &BenchArgs, cam: &vision::FloorCamera, det: &Detector) -> Result<Frames> {
    let imp = Imperfections {
        blur_sigma_px: a.blur,
        noise_sigma: a.noise,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut f = Frames {
        images: Vec::with_capacity(a.frames),
        robots: Vec::with_capacity(a.frames),
    };
    for k in 0..a.frames {
        let robots = random_robots(&mut rng, a.marker_side);
        let seed = (a.seed as i32).wrapping_add(k as i32);
        f.images
            .push(render(cam, det.dictionary(), &robots, &imp, seed)?);
        f.robots.push(robots);
    }
    Ok(f)
}

/// Our detection and pose, timed per frame (every detected marker is measured, as the peer
/// measures them).
fn measure_ours(det: &Detector, map: &FloorMap, frames: &Frames, side: f64) -> Result<Tally> {
    let mut t = Tally::default();
    let mount = |id| MarkerMount {
        id,
        side_m: side,
        offset: MOUNT_OFFSET,
    };
    for (k, img) in frames.images.iter().enumerate() {
        let t0 = Instant::now();
        let dets = det.detect(img)?;
        let mut poses = Vec::with_capacity(dets.len());
        for d in &dets {
            poses.push((k, d.id, map.pose(&d.corners, &mount(d.id))?));
        }
        t.times.push(t0.elapsed().as_secs_f64() * 1e3);
        t.found.extend(poses);
    }
    Ok(t)
}

/// Accuracy against the true poses: (position RMS m, heading RMS deg, found, missed, false).
fn accuracy(t: &Tally, frames: &Frames) -> (f64, f64, usize, usize, usize) {
    let (mut pos_sq, mut head_sq, mut found, mut missed) = (0.0, 0.0, 0, 0);
    // (frame, marker) -> the first pose measured for it
    let mut by_key = std::collections::HashMap::with_capacity(t.found.len());
    for (f, id, p) in &t.found {
        by_key.entry((*f, *id)).or_insert(p);
    }
    for (k, robots) in frames.robots.iter().enumerate() {
        for (truth, m) in robots {
            match by_key.get(&(k, m.id)) {
                Some(p) => {
                    found += 1;
                    pos_sq += (p.x - truth.x).powi(2) + (p.y - truth.y).powi(2);
                    head_sq += wrap(p.theta - truth.theta).powi(2);
                }
                None => missed += 1,
            }
        }
    }
    let false_ = t.found.len() - found;
    let n = found.max(1) as f64;
    let head_rms = (head_sq / n).sqrt().to_degrees();
    ((pos_sq / n).sqrt(), head_rms, found, missed, false_)
}

/// The peer's first line: what it needs to detect and measure as we do.
fn peer_header(a: &BenchArgs, map: &FloorMap, frames: &Frames) -> serde_json::Value {
    let (w, h) = frames
        .images
        .first()
        .map_or((0, 0), |m| (m.cols(), m.rows()));
    serde_json::json!({
        "width": w, "height": h, "frames": frames.images.len(),
        "dictionary": a.dictionary,
        "settings": if a.opencv_defaults { "defaults" } else { "ours" },
        "image_to_floor": map.image_to_floor,
        "lens": map.lens,
        "offset": [MOUNT_OFFSET.0, MOUNT_OFFSET.1],
    })
}

/// Runs the peer on the same frames: (its OpenCV version, its tally).
fn run_peer(
    a: &BenchArgs,
    map: &FloorMap,
    frames: &Frames,
) -> std::result::Result<(String, Tally), String> {
    let python = (a.python.as_deref())
        .or_else(|| wire::python_with("cv2"))
        .unwrap_or(wire::PYTHONS[0]);
    let mut child = Command::new(python)
        .arg(&a.peer)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {python}: {e}"))?;
    let mut input = child.stdin.take().expect("piped");
    let sent = (|| -> std::io::Result<()> {
        writeln!(input, "{}", peer_header(a, map, frames))?;
        for img in &frames.images {
            input.write_all(img.data_bytes().map_err(std::io::Error::other)?)?;
        }
        Ok(())
    })();
    drop(input);
    let mut out = Vec::new();
    let _ = child.stdout.take().expect("piped").read_to_end(&mut out);
    let status = child.wait().map_err(|e| e.to_string())?;
    if !status.success() || sent.is_err() {
        let mut err = String::new();
        let _ = child.stderr.take().expect("piped").read_to_string(&mut err);
        let last = err
            .trim()
            .lines()
            .last()
            .unwrap_or("no message")
            .to_string();
        return Err(format!("{} failed: {last}", a.peer.display()));
    }
    parse_peer(&out).map_err(|e| format!("{}: its output: {e}", a.peer.display()))
}

/// The peer's JSON document.
fn parse_peer(out: &[u8]) -> std::result::Result<(String, Tally), String> {
    #[derive(serde::Deserialize)]
    struct Peer {
        opencv: String,
        times_ms: Vec<f64>,
        poses: Vec<(usize, i32, f64, f64, f64)>,
    }
    let p: Peer = serde_json::from_slice(out).map_err(|e| e.to_string())?;
    let pose = |(k, id, x, y, theta)| (k, id, Pose { x, y, theta });
    let found = p.poses.into_iter().map(pose).collect();
    let t = Tally {
        times: p.times_ms,
        found,
    };
    Ok((p.opencv, t))
}

/// Whether the two found the same markers, and the largest pose difference (m, rad).
fn agreement(ours: &Tally, peer: &Tally) -> (bool, f64, f64) {
    let key = |f: &Found| (f.0, f.1);
    let mut a: Vec<&Found> = ours.found.iter().collect();
    let mut b: Vec<&Found> = peer.found.iter().collect();
    a.sort_by_key(|f| key(f));
    b.sort_by_key(|f| key(f));
    let same = a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| key(x) == key(y));
    let (mut dp, mut dh) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(&b).filter(|(x, y)| key(x) == key(y)) {
        dp = dp.max((x.2.x - y.2.x).hypot(x.2.y - y.2.y));
        dh = dh.max(wrap(x.2.theta - y.2.theta).abs());
    }
    (same, dp, dh)
}

/// `vision bench`.
pub fn bench(a: &BenchArgs) -> Result<()> {
    let _ = a.synthetic; // rendered frames with known poses: the only source
    let cam = lab_camera(a.lens, a.tilt)?;
    let map = cam.floor_map();
    let det = if a.opencv_defaults {
        Detector::with_opencv_defaults(&a.dictionary)?
    } else {
        Detector::new(&a.dictionary)?
    };
    let frames = render_all(a, &cam, &det)?;
    let ours = measure_ours(&det, &map, &frames, a.marker_side)?;
    let peer = (!a.no_peer).then(|| run_peer(a, &map, &frames));
    let mut report = report_ours(a, &ours, &frames);
    match peer {
        None => {}
        Some(Err(why)) => {
            say!(a.json, "  peer skipped: {why}");
            report.insert("peer_skipped".into(), why.into());
        }
        Some(Ok((version, p))) => report_peer(a.json, &ours, &p, &version, &mut report),
    }
    if a.json {
        println!("{}", serde_json::Value::Object(report));
    }
    Ok(())
}

type Report = serde_json::Map<String, serde_json::Value>;

/// Our figures: printed, and as the JSON report's fields.
fn report_ours(a: &BenchArgs, t: &Tally, frames: &Frames) -> Report {
    let (pos_rms, head_rms, found, missed, false_) = accuracy(t, frames);
    let (p50, p99) = (percentile(&t.times, 0.5), percentile(&t.times, 0.99));
    let optics = match (a.lens, a.tilt) {
        (false, 0.0) => String::new(),
        (l, t) => format!(", lens {}, tilt {t}/m", if l { "webcam" } else { "none" }),
    };
    let json = a.json;
    say!(
        json,
        "{} synthetic 1280x720 frames, 4 markers each ({}, {} m, blur {} px, noise {}{optics}):",
        a.frames,
        a.dictionary,
        a.marker_side,
        a.blur,
        a.noise
    );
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
    let v = serde_json::json!({
        "detect_ms_p50": p50, "detect_ms_p99": p99, "position_rms_m": pos_rms,
        "heading_rms_deg": head_rms, "found": found, "missed": missed, "false": false_
    });
    v.as_object().cloned().expect("an object")
}

/// The peer's figures beside ours.
fn report_peer(json: bool, ours: &Tally, peer: &Tally, version: &str, report: &mut Report) {
    let (p50, p99) = (percentile(&peer.times, 0.5), percentile(&peer.times, 0.99));
    let (o50, o99) = (percentile(&ours.times, 0.5), percentile(&ours.times, 0.99));
    let (same, dp, dh) = agreement(ours, peer);
    say!(
        json,
        "  peer (OpenCV {version} from Python, the same frames and settings): p50 {p50:.2} ms, p99 {p99:.2} ms; ours / peer: p50 {:.2}x, p99 {:.2}x",
        o50 / p50,
        o99 / p99
    );
    say!(
        json,
        "  peer found {} markers, {}; poses within {:.1e} m, {:.1e} rad of ours",
        peer.found.len(),
        if same {
            "the same as ours"
        } else {
            "NOT the same as ours"
        },
        dp,
        dh
    );
    let fields = serde_json::json!({
        "peer_opencv": version, "peer_detect_ms_p50": p50, "peer_detect_ms_p99": p99,
        "ours_over_peer_p50": o50 / p50, "ours_over_peer_p99": o99 / p99,
        "peer_same_markers": same, "peer_max_position_diff_m": dp,
        "peer_max_heading_diff_rad": dh,
    });
    report.extend(fields.as_object().cloned().expect("an object"));
}
