//! Detection and pose against ground truth on frames rendered by the synthetic camera, the
//! floor map against a known homography.

use vision::*;

fn mount(id: i32) -> MarkerMount {
    MarkerMount {
        id,
        side_m: 0.10,
        offset: (0.02, 0.01),
    }
}

/// Truth: the poses the frame was rendered from. Headings near 0 and near +-pi (where the
/// angle wraps), markers near the image border, with blur and noise.
#[test]
fn detected_poses_match_the_rendered_ones() {
    let cam = FloorCamera::paper_lab(0.0);
    let det = Detector::new("DICT_4X4_50").unwrap();
    let inv = invert(&cam.floor_to_image);
    let cases = [
        Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        },
        Pose {
            x: 0.5,
            y: 0.3,
            theta: 1e-3,
        },
        Pose {
            x: -0.7,
            y: -0.2,
            theta: std::f64::consts::PI - 1e-3,
        },
        Pose {
            x: 1.0,
            y: -0.6,
            theta: -std::f64::consts::PI + 2e-3,
        },
        Pose {
            x: 1.90,
            y: 0.95,
            theta: 0.7,
        }, // near the top-right corner
        Pose {
            x: -1.90,
            y: -0.95,
            theta: -2.2,
        }, // near the bottom-left corner
        Pose {
            x: 1.92,
            y: 0.0,
            theta: -1.57,
        }, // near the right border
        Pose {
            x: 0.0,
            y: -1.0,
            theta: 2.9,
        }, // near the bottom border
    ];
    for (seed, chunk) in cases.chunks(4).enumerate() {
        let robots: Vec<(Pose, MarkerMount)> = chunk
            .iter()
            .enumerate()
            .map(|(k, p)| (*p, mount(k as i32 + 1)))
            .collect();
        let img = render(
            &cam,
            det.dictionary(),
            &robots,
            &Imperfections {
                blur_sigma_px: 0.8,
                noise_sigma: 3.0,
            },
            seed as i32,
        )
        .unwrap();
        let dets = det.detect(&img).unwrap();
        assert_eq!(
            dets.len(),
            robots.len(),
            "found {:?}",
            dets.iter().map(|d| d.id).collect::<Vec<_>>()
        );
        for (truth, m) in &robots {
            let d = dets
                .iter()
                .find(|d| d.id == m.id)
                .expect("each marker found");
            let p = pose_from_corners(&inv, &d.corners, m);
            let e = (p.x - truth.x).hypot(p.y - truth.y);
            let h = wrap(p.theta - truth.theta).abs().to_degrees();
            assert!(
                e < 1.5e-3,
                "robot {}: position off by {:.3} mm",
                m.id,
                e * 1e3
            );
            assert!(h < 1.0, "robot {}: heading off by {h:.3} deg", m.id);
        }
    }
}

/// An empty floor has no markers: nothing is invented.
#[test]
fn an_empty_floor_gives_no_detection() {
    let cam = FloorCamera::paper_lab(0.0);
    let det = Detector::new("DICT_4X4_50").unwrap();
    let img = render(
        &cam,
        det.dictionary(),
        &[],
        &Imperfections {
            blur_sigma_px: 1.0,
            noise_sigma: 6.0,
        },
        3,
    )
    .unwrap();
    assert!(det.detect(&img).unwrap().is_empty());
}

/// Truth: corners computed from a pose give back that pose exactly (no image involved).
#[test]
fn pose_from_exact_corners_is_exact() {
    let cam = FloorCamera::paper_lab(2e-2);
    let inv = invert(&cam.floor_to_image);
    for &(x, y, t) in &[(0.3, -0.4, 0.0), (-1.0, 0.5, 3.1), (0.0, 0.0, -2.0)] {
        let pose = Pose { x, y, theta: t };
        let m = mount(1);
        let px = marker_floor_corners(&pose, &m, 1.0).map(|p| apply(&cam.floor_to_image, p));
        let back = pose_from_corners(&inv, &px, &m);
        assert!(
            (back.x - x).abs() < 1e-9
                && (back.y - y).abs() < 1e-9
                && wrap(back.theta - t).abs() < 1e-9,
            "{back:?}"
        );
    }
}

/// Truth: a known homography (with perspective). Points mapped through it and fitted again
/// give it back (up to scale, normalised by h33), with a reprojection error at the level of
/// the single-precision points OpenCV takes.
#[test]
fn calibration_round_trip() {
    let h: H3 = [
        [305.0, 12.0, 640.0],
        [-8.0, -298.0, 362.0],
        [0.012, -0.02, 1.0],
    ];
    let floor: Vec<(f64, f64)> = [
        (-1.9, -1.0),
        (1.9, -1.0),
        (1.9, 1.0),
        (-1.9, 1.0),
        (0.0, 0.0),
        (0.7, -0.3),
        (-1.2, 0.6),
        (1.1, 0.9),
    ]
    .to_vec();
    let img: Vec<(f64, f64)> = floor.iter().map(|&p| apply(&h, p)).collect();
    let (fit, err) = fit_homography(&floor, &img).unwrap();
    assert!(err < 1e-3, "reprojection error {err} px");
    for r in 0..3 {
        for c in 0..3 {
            let (a, b) = (fit[r][c] / fit[2][2], h[r][c] / h[2][2]);
            assert!(
                (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                "h[{r}][{c}]: {a} vs {b}"
            );
        }
    }
    assert!(fit_homography(&floor[..3], &img[..3]).is_err());
}

#[test]
fn unknown_dictionary_is_an_error() {
    let e = Detector::new("DICT_9X9_7").err().expect("an error");
    assert!(e.to_string().contains("DICT_9X9_7"));
}

/// Truth by hand, independent of the corner function `render` uses: with the identity map
/// (pixels are floor metres), a 0.1 m marker mounted 0.02 m ahead of and 0.01 m left of the
/// axle's centre of a robot at (1, 2): its corners, in ArUco's order (the marker's top-left,
/// top-right, bottom-right, bottom-left, its x axis pointing right and y axis up), written
/// out below for heading 0 and heading 90 deg.
#[test]
fn pose_from_hand_written_corners() {
    let id: H3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let m = MarkerMount {
        id: 1,
        side_m: 0.1,
        offset: (0.02, 0.01),
    };
    // heading 0: marker centre (1.02, 2.01)
    let east = [(0.97, 2.06), (1.07, 2.06), (1.07, 1.96), (0.97, 1.96)];
    // heading 90 deg: marker centre (0.99, 2.02), its x axis along +y
    let north = [(0.94, 1.97), (0.94, 2.07), (1.04, 2.07), (1.04, 1.97)];
    for (corners, theta) in [(east, 0.0), (north, std::f64::consts::FRAC_PI_2)] {
        let p = pose_from_corners(&id, &corners, &m);
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12,
            "{p:?}"
        );
        assert!(wrap(p.theta - theta).abs() < 1e-12, "{p:?} vs {theta}");
    }
}
