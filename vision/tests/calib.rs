//! Calibration from a frame of reference markers, replay of an image sequence, bad inputs:
//! through the real `vision` binary and real files.

use std::path::Path;
use std::process::Command;
use vision::*;

const ROBOTS: &str = "[[robot]]\nrobot = 1\nmarker = 1\nside_m = 0.1\noffset = [0.02, 0.0]\n\n[[robot]]\nrobot = 2\nmarker = 2\nside_m = 0.1\noffset = [0.02, 0.0]\n";

fn write_frame(path: &Path, robots: &[(Pose, MarkerMount)], seed: i32) {
    write_frame_with(&FloorCamera::paper_lab(0.0), path, robots, seed)
}

fn write_frame_with(cam: &FloorCamera, path: &Path, robots: &[(Pose, MarkerMount)], seed: i32) {
    let det = Detector::new("DICT_4X4_50").unwrap();
    let img = render(
        cam,
        det.dictionary(),
        robots,
        &Imperfections {
            blur_sigma_px: 0.8,
            noise_sigma: 3.0,
        },
        seed,
    )
    .unwrap();
    assert!(
        opencv::imgcodecs::imwrite(path.to_str().unwrap(), &img, &opencv::core::Vector::new())
            .unwrap()
    );
}

fn vision(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vision"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn refs() -> Vec<(i32, (f64, f64))> {
    vec![
        (40, (-1.6, -0.8)),
        (41, (1.6, -0.8)),
        (42, (1.6, 0.8)),
        (43, (-1.6, 0.8)),
        (44, (0.0, 0.9)),
    ]
}

/// Two image -> floor maps agree (to `tol` metres) across the frame: corner, centre, corner.
fn assert_same_map(fit: &H3, truth: &H3, tol: f64) {
    for &(u, v) in &[(100.0, 100.0), (640.0, 360.0), (1200.0, 650.0)] {
        let (a, b) = (apply(fit, (u, v)), apply(truth, (u, v)));
        assert!(
            (a.0 - b.0).hypot(a.1 - b.1) < tol,
            "pixel ({u}, {v}): {a:?} vs {b:?}"
        );
    }
}

fn calibrate_in(dir: &Path) {
    calibrate_with(&FloorCamera::paper_lab(0.0), dir)
}

fn calibrate_with(cam: &FloorCamera, dir: &Path) {
    let robots: Vec<(Pose, MarkerMount)> = refs()
        .iter()
        .map(|&(id, (x, y))| {
            (
                Pose { x, y, theta: 0.3 },
                MarkerMount {
                    id,
                    side_m: 0.15,
                    offset: (0.0, 0.0),
                },
            )
        })
        .collect();
    write_frame_with(cam, &dir.join("ref.png"), &robots, 1);
    let mut r = String::from("dictionary = \"DICT_4X4_50\"\n\n");
    if let Some(l) = cam.lens() {
        r.push_str(&format!(
            "[lens]\ncamera_matrix = {:?}\ndistortion = {:?}\n\n",
            l.camera_matrix, l.distortion
        ));
    }
    for (id, (x, y)) in refs() {
        r.push_str(&format!(
            "[[reference]]\nmarker = {id}\nfloor = [{x}, {y}]\n\n"
        ));
    }
    r.push_str(ROBOTS);
    std::fs::write(dir.join("reference.toml"), r).unwrap();
    let o = vision(
        &[
            "calibrate",
            "--frame",
            "ref.png",
            "--reference",
            "reference.toml",
            "--out",
            "calib.toml",
        ],
        dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Truth: the synthetic camera's own map (floor -> image); calibration must find its inverse.
#[test]
fn calibration_from_reference_markers_recovers_the_camera_map() {
    let dir = tempfile::tempdir().unwrap();
    calibrate_in(dir.path());
    let cal = calib::Calibration::load(&dir.path().join("calib.toml")).unwrap();
    assert!(
        cal.reprojection_error_m < 1e-3,
        "{} m",
        cal.reprojection_error_m
    );
    let truth = invert(&FloorCamera::paper_lab(0.0).floor_to_image);
    assert_same_map(&cal.image_to_floor, &truth, 2e-3);
}

/// Truth: the map of a camera with a webcam lens and perspective. Given the lens (as
/// OpenCV's calibrateCamera reports it), calibration undoes it on the reference markers and
/// finds the ideal-pixel homography; the file keeps the lens for the measurement.
#[test]
fn calibration_through_a_lens_recovers_the_ideal_camera_map() {
    let dir = tempfile::tempdir().unwrap();
    let cam = FloorCamera::paper_lab(2e-2)
        .with_lens(Lens::typical_webcam())
        .unwrap();
    calibrate_with(&cam, dir.path());
    let cal = calib::Calibration::load(&dir.path().join("calib.toml")).unwrap();
    assert_eq!(cal.lens.as_ref(), cam.lens());
    assert!(
        cal.reprojection_error_m < 1e-3,
        "{}",
        cal.reprojection_error_m
    );
    assert_same_map(&cal.image_to_floor, &cam.floor_map().image_to_floor, 2e-3);
}

/// Truth: the synthetic camera's map. Floor points picked by hand (their pixels computed
/// through that map) calibrate it without any marker in the frame.
#[test]
fn calibration_from_picked_floor_points_recovers_the_camera_map() {
    let dir = tempfile::tempdir().unwrap();
    write_frame(&dir.path().join("empty.png"), &[], 2);
    let cam = FloorCamera::paper_lab(1e-2);
    let mut r = String::from("dictionary = \"DICT_4X4_50\"\n\n");
    for &(x, y) in &[
        (-1.8, -1.0),
        (1.8, -1.0),
        (1.8, 1.0),
        (-1.8, 1.0),
        (0.3, 0.2),
    ] {
        let (u, v) = apply(&cam.floor_to_image, (x, y));
        r.push_str(&format!(
            "[[point]]\npixel = [{u}, {v}]\nfloor = [{x}, {y}]\n\n"
        ));
    }
    r.push_str(ROBOTS);
    std::fs::write(dir.path().join("points.toml"), r).unwrap();
    let o = vision(
        &[
            "calibrate",
            "--frame",
            "empty.png",
            "--reference",
            "points.toml",
            "--out",
            "calib.toml",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cal = calib::Calibration::load(&dir.path().join("calib.toml")).unwrap();
    assert!(
        cal.reprojection_error_m < 1e-4,
        "{}",
        cal.reprojection_error_m
    );
    assert_same_map(&cal.image_to_floor, &cam.floor_map().image_to_floor, 1e-4);
    // Three points are not enough.
    let text = std::fs::read_to_string(dir.path().join("points.toml")).unwrap();
    let three: String = text
        .split("[[point]]")
        .take(4)
        .collect::<Vec<_>>()
        .join("[[point]]");
    std::fs::write(dir.path().join("three.toml"), format!("{three}\n{ROBOTS}")).unwrap();
    let o = vision(
        &[
            "calibrate",
            "--frame",
            "empty.png",
            "--reference",
            "three.toml",
            "--out",
            "x.toml",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("three.toml") && err.contains("at least 4"),
        "{err}"
    );
    assert!(!dir.path().join("x.toml").exists());
}

/// Replaying a recorded sequence gives the same poses every time, and they are the rendered
/// ones (truth) to within the accuracy of detection.
#[test]
fn replay_of_an_image_sequence_is_repeatable_and_accurate() {
    let dir = tempfile::tempdir().unwrap();
    calibrate_in(dir.path());
    std::fs::create_dir(dir.path().join("frames")).unwrap();
    let mount = |id| MarkerMount {
        id,
        side_m: 0.1,
        offset: (0.02, 0.0),
    };
    let truth: Vec<[Pose; 2]> = (0..4)
        .map(|k| {
            let t = k as f64 * 0.1;
            [
                Pose {
                    x: 0.3 + t,
                    y: -0.2,
                    theta: 0.1 + t,
                },
                Pose {
                    x: -0.8,
                    y: 0.4 - t,
                    theta: 3.1,
                },
            ]
        })
        .collect();
    for (k, p) in truth.iter().enumerate() {
        write_frame(
            &dir.path().join(format!("frames/{k:05}.png")),
            &[(p[0], mount(1)), (p[1], mount(2))],
            k as i32,
        );
    }
    let run = || {
        let o = vision(
            &[
                "poses",
                "--input",
                "frames/%05d.png",
                "--calibration",
                "calib.toml",
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let a = run();
    assert_eq!(a, run(), "replay differs");
    let rows: Vec<Vec<String>> = a
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 8);
    for r in rows {
        let (k, robot): (usize, usize) = (r[0].parse().unwrap(), r[1].parse().unwrap());
        assert_eq!(r[2], "1");
        let t = truth[k][robot - 1];
        let (x, y): (f64, f64) = (r[3].parse().unwrap(), r[4].parse().unwrap());
        assert!(
            (x - t.x).hypot(y - t.y) < 3e-3,
            "frame {k} robot {robot}: ({x}, {y}) vs {t:?}"
        );
        // the heading too, across the +-pi wrap (robot 2 faces 3.1 rad)
        let theta: f64 = r[5].parse().unwrap();
        let h = wrap(theta - t.theta).abs().to_degrees();
        assert!(
            h < 1.0,
            "frame {k} robot {robot}: heading off by {h:.3} deg"
        );
    }
}

/// A corrupt calibration file, a corrupt frame, a missing sequence: a clear error naming the
/// file, exit code 2, no crash.
#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    calibrate_in(dir.path());
    std::fs::write(
        dir.path().join("bad.toml"),
        "width = 1280\nheight = \"tall\"\n",
    )
    .unwrap();
    let o = vision(
        &[
            "poses",
            "--input",
            "f/%05d.png",
            "--calibration",
            "bad.toml",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("bad.toml") && e.contains("line 2"), "{e}");

    std::fs::create_dir(dir.path().join("f")).unwrap();
    std::fs::copy(dir.path().join("ref.png"), dir.path().join("f/00000.png")).unwrap();
    std::fs::write(dir.path().join("f/00001.png"), b"not a png at all").unwrap();
    let o = vision(
        &[
            "poses",
            "--input",
            "f/%05d.png",
            "--calibration",
            "calib.toml",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("f/00001.png") && e.contains("cannot decode"),
        "{e}"
    );

    let o = vision(
        &[
            "poses",
            "--input",
            "nothing/%05d.png",
            "--calibration",
            "calib.toml",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no frame"));

    let o = vision(
        &[
            "calibrate",
            "--frame",
            "missing.png",
            "--reference",
            "reference.toml",
            "--out",
            "x.toml",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.png"));
    assert!(!dir.path().join("x.toml").exists());
}

/// Truth: the paper's lab camera that drew the shipped example frame (310 px/m, no lens):
/// `examples/calibration` calibrates to its map within 2 mm across the frame.
#[test]
fn the_shipped_example_calibrates_to_the_camera_that_drew_it() {
    let dir = tempfile::tempdir().unwrap();
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/calibration");
    let o = vision(
        &[
            "calibrate",
            "--frame",
            ex.join("reference.png").to_str().unwrap(),
            "--reference",
            ex.join("reference.toml").to_str().unwrap(),
            "--out",
            "calib.toml",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cal = calib::Calibration::load(&dir.path().join("calib.toml")).unwrap();
    assert!(
        cal.reprojection_error_m < 1e-3,
        "{}",
        cal.reprojection_error_m
    );
    let truth = invert(&FloorCamera::paper_lab(0.0).floor_to_image);
    assert_same_map(&cal.image_to_floor, &truth, 2e-3);
}

/// Truth: the `--json` contract: stdout is one JSON document (the text report is on stderr),
/// and `--synthetic` is the default source of the benchmark; every marker of an easy frame is
/// found. The peer (`bench/peers/detect_opencv.py`: OpenCV from Python on the same frames,
/// its pose written from the definition in numpy) finds the same markers at the same poses
/// to rounding; a peer that cannot run is a note, not a failure.
#[test]
fn bench_json_is_one_document() {
    let dir = tempfile::tempdir().unwrap();
    let py = ["--python", "/usr/bin/python3"];
    let o = vision(
        &[&["bench", "--frames", "5", "--json"][..], &py].concat(),
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(v["found"], 20, "{v}");
    assert_eq!(v["false"], 0, "{v}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("detection + pose"));
    assert_eq!(v["peer_same_markers"], true, "the peer ran and agrees: {v}");
    assert!(
        v["peer_max_position_diff_m"].as_f64().unwrap() < 1e-9,
        "{v}"
    );
    assert!(
        v["peer_max_heading_diff_rad"].as_f64().unwrap() < 1e-9,
        "{v}"
    );
    assert!(v["ours_over_peer_p50"].as_f64().unwrap() > 0.0, "{v}");
    let args = [
        "bench",
        "--frames",
        "2",
        "--json",
        "--python",
        "/nonexistent/python3",
    ];
    let o = vision(&args, dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    let why = v["peer_skipped"].as_str().unwrap_or_default();
    assert!(why.contains("cannot start /nonexistent/python3"), "{v}");
}
