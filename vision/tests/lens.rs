//! The lens and perspective of the synthetic camera, and their undoing in the measurement.

use vision::*;

/// Truth: the closed-form Brown-Conrady forward model (`Lens::distort`). OpenCV's iterative
/// inverse (`Lens::undistort`) must invert it everywhere in the frame, corners included.
#[test]
fn undistort_inverts_the_closed_form_distortion() {
    let mut lens = Lens::typical_webcam();
    lens.distortion = vec![-0.12, 0.05, 1e-3, -5e-4, 0.01];
    let mut pts = Vec::new();
    for v in (0..=720).step_by(60) {
        for u in (0..=1280).step_by(80) {
            pts.push((u as f64, v as f64));
        }
    }
    let ideal = lens.undistort(&pts).unwrap();
    for (p, q) in pts.iter().zip(&ideal) {
        let back = lens.distort(*q);
        assert!(
            (back.0 - p.0).hypot(back.1 - p.1) < 2e-3,
            "pixel {p:?}: undistorted {q:?}, distorted back {back:?}"
        );
    }
    // The corner moves by tens of pixels: the test is not vacuous.
    let c = lens.distort((0.0, 0.0));
    assert!(c.0.hypot(c.1) > 30.0, "{c:?}");
}

/// Truth: the poses the frames were rendered from, through a webcam lens and a tilted camera.
/// Measured with the camera's own map (lens undone), the error stays at the figures of the
/// issue; measured as if the lens were an ideal pinhole, markers near the image border are
/// centimetres off (the lens is really in the frames).
#[test]
fn poses_through_a_lens_and_perspective_are_accurate_when_the_lens_is_undone() {
    let cam = FloorCamera::paper_lab(2e-2)
        .with_lens(Lens::typical_webcam())
        .unwrap();
    let det = Detector::new("DICT_4X4_50").unwrap();
    let map = cam.floor_map();
    let naive = FloorMap {
        lens: None,
        ..map.clone()
    };
    let poses = [
        (0.0, 0.0, 0.0),
        (1.85, 0.95, 0.7),
        (-1.85, -0.95, -2.2),
        (1.9, -0.9, std::f64::consts::PI - 1e-3),
        (-1.0, 0.9, -std::f64::consts::FRAC_PI_2),
        (-1.9, 0.2, 1.5),
        (0.9, -0.4, 3.0),
        (0.3, 0.5, -0.02),
    ];
    let (mut worst, mut worst_naive, mut worst_heading) = (0.0f64, 0.0f64, 0.0f64);
    for (seed, chunk) in poses.chunks(4).enumerate() {
        let robots: Vec<(Pose, MarkerMount)> = chunk
            .iter()
            .enumerate()
            .map(|(k, &(x, y, theta))| {
                (
                    Pose { x, y, theta },
                    MarkerMount {
                        id: k as i32 + 1,
                        side_m: 0.10,
                        offset: (0.02, 0.0),
                    },
                )
            })
            .collect();
        let imp = Imperfections {
            blur_sigma_px: 0.8,
            noise_sigma: 3.0,
        };
        let img = render(&cam, det.dictionary(), &robots, &imp, seed as i32).unwrap();
        let dets = det.detect(&img).unwrap();
        assert_eq!(dets.len(), 4, "every marker found");
        for (truth, m) in &robots {
            let d = dets.iter().find(|d| d.id == m.id).unwrap();
            let p = map.pose(&d.corners, m).unwrap();
            worst = worst.max((p.x - truth.x).hypot(p.y - truth.y));
            worst_heading = worst_heading.max(wrap(p.theta - truth.theta).abs().to_degrees());
            let q = naive.pose(&d.corners, m).unwrap();
            worst_naive = worst_naive.max((q.x - truth.x).hypot(q.y - truth.y));
        }
    }
    assert!(worst < 1.5e-3, "worst position error {:.3} mm", worst * 1e3);
    assert!(
        worst_heading < 1.0,
        "worst heading error {worst_heading:.3} deg"
    );
    assert!(
        worst_naive > 2e-2,
        "ignoring the lens only costs {:.1} mm?",
        worst_naive * 1e3
    );
}

/// A calibration file with a lens that cannot be one is refused, naming the key.
#[test]
fn a_bad_lens_in_the_calibration_is_an_error_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cal.toml");
    let cal = calib::Calibration {
        width: 1280,
        height: 720,
        dictionary: "DICT_4X4_50".into(),
        image_to_floor: FloorCamera::paper_lab(0.0).floor_map().image_to_floor,
        reprojection_error_m: 0.0,
        robot: vec![],
        lens: Some(Lens::typical_webcam()),
    };
    cal.save(&p).unwrap();
    assert_eq!(calib::Calibration::load(&p).unwrap(), cal, "round trip");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replace("-0.12, 0.05, 0.0, 0.0, 0.0", "-0.12, 0.05"),
    )
    .unwrap();
    let e = calib::Calibration::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("cal.toml") && e.contains("`lens`") && e.contains("4 or 5"),
        "{e}"
    );
}
