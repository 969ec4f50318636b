//! The floor and the image: homographies, the measurement map (lens undone, then the
//! homography), markers on robots, and a marker's corners -> the robot's pose.

use crate::error::Result;
use crate::lens::Lens;
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

/// A 3x3 homography, row-major, mapping homogeneous points.
pub type H3 = [[f64; 3]; 3];

pub fn apply(h: &H3, p: (f64, f64)) -> (f64, f64) {
    let w = h[2][0] * p.0 + h[2][1] * p.1 + h[2][2];
    (
        (h[0][0] * p.0 + h[0][1] * p.1 + h[0][2]) / w,
        (h[1][0] * p.0 + h[1][1] * p.1 + h[1][2]) / w,
    )
}

pub fn invert(h: &H3) -> H3 {
    let [[a, b, c], [d, e, f], [g, k, l]] = *h;
    let det = a * (e * l - f * k) - b * (d * l - f * g) + c * (d * k - e * g);
    let m = [
        [e * l - f * k, c * k - b * l, b * f - c * e],
        [f * g - d * l, a * l - c * g, c * d - a * f],
        [d * k - e * g, b * g - a * k, a * e - b * d],
    ];
    m.map(|r| r.map(|x| x / det))
}

/// The measurement's map from image pixels to the floor: undo the lens (if any), then the
/// homography from ideal pixels to floor metres.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorMap {
    pub lens: Option<Lens>,
    pub image_to_floor: H3,
}

impl FloorMap {
    /// The robot's pose from its marker's detected corners (see [`pose_from_corners`]).
    pub fn pose(&self, corners: &[(f64, f64); 4], mount: &MarkerMount) -> Result<Pose> {
        let ideal = match &self.lens {
            None => *corners,
            Some(l) => {
                let u = l.undistort(corners)?;
                [u[0], u[1], u[2], u[3]]
            }
        };
        Ok(pose_from_corners(&self.image_to_floor, &ideal, mount))
    }
}

/// A marker on a robot: its ArUco id, its printed side (black square) in metres, and where its
/// centre is in the robot's frame (x forward, y left) relative to the wheel-axis centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerMount {
    pub id: i32,
    pub side_m: f64,
    pub offset: (f64, f64),
}

/// A robot's pose on the floor: wheel-axis centre and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// The marker's four corners on the floor in ArUco's order (top-left, top-right,
/// bottom-right, bottom-left of the marker image), the marker image's x axis along the
/// robot's heading. `scale` 1 gives the black square; more includes the white quiet zone.
pub fn marker_floor_corners(pose: &Pose, m: &MarkerMount, scale: f64) -> [(f64, f64); 4] {
    let (s, c) = pose.theta.sin_cos();
    let cx = pose.x + c * m.offset.0 - s * m.offset.1;
    let cy = pose.y + s * m.offset.0 + c * m.offset.1;
    let h = 0.5 * m.side_m * scale;
    [(-h, h), (h, h), (h, -h), (-h, -h)].map(|(a, b)| (cx + c * a - s * b, cy + s * a + c * b))
}

/// The robot's pose from its marker's detected corners: corners to the floor through the
/// inverse of the camera map, centre the mean of the four, heading the mean direction of the
/// marker's x axis (left edge -> right edge) and of its y axis turned by -90 degrees, then the
/// mount offset removed to get the wheel-axis centre.
pub fn pose_from_corners(
    image_to_floor: &H3,
    corners: &[(f64, f64); 4],
    mount: &MarkerMount,
) -> Pose {
    let f = corners.map(|p| apply(image_to_floor, p));
    let cx = f.iter().map(|p| p.0).sum::<f64>() / 4.0;
    let cy = f.iter().map(|p| p.1).sum::<f64>() / 4.0;
    // x axis: (c1 + c2) - (c0 + c3); y axis: (c0 + c1) - (c3 + c2), turned to x by (y, -x).
    let ax = (
        f[1].0 + f[2].0 - f[0].0 - f[3].0,
        f[1].1 + f[2].1 - f[0].1 - f[3].1,
    );
    let ay = (
        f[0].0 + f[1].0 - f[3].0 - f[2].0,
        f[0].1 + f[1].1 - f[3].1 - f[2].1,
    );
    let sx = ax.0 + ay.1;
    let sy = ax.1 - ay.0;
    let theta = sy.atan2(sx);
    let (s, c) = theta.sin_cos();
    Pose {
        x: cx - (c * mount.offset.0 - s * mount.offset.1),
        y: cy - (s * mount.offset.0 + c * mount.offset.1),
        theta,
    }
}

/// The image of a marker's centre: where its diagonals cross (exact under any homography,
/// unlike the mean of the corners).
pub fn marker_centre(c: &[(f64, f64); 4]) -> (f64, f64) {
    // c0 + s (c2 - c0) = c1 + t (c3 - c1)
    let (d1, d2) = (
        (c[2].0 - c[0].0, c[2].1 - c[0].1),
        (c[3].0 - c[1].0, c[3].1 - c[1].1),
    );
    let den = d1.0 * d2.1 - d1.1 * d2.0;
    if den.abs() < 1e-12 {
        return ((c[0].0 + c[2].0) / 2.0, (c[0].1 + c[2].1) / 2.0);
    }
    let (bx, by) = (c[1].0 - c[0].0, c[1].1 - c[0].1);
    let s = (bx * d2.1 - by * d2.0) / den;
    (c[0].0 + s * d1.0, c[0].1 + s * d1.1)
}

/// A homography from point pairs (least squares over all of them, at least four), and the
/// RMS reprojection error in the target plane's units.
pub fn fit_homography(from: &[(f64, f64)], to: &[(f64, f64)]) -> Result<(H3, f64)> {
    if from.len() < 4 || from.len() != to.len() {
        return Err(format!(
            "a homography needs at least 4 point pairs, got {} and {}",
            from.len(),
            to.len()
        )
        .into());
    }
    let a: Vector<Point2f> = from
        .iter()
        .map(|p| Point2f::new(p.0 as f32, p.1 as f32))
        .collect();
    let b: Vector<Point2f> = to
        .iter()
        .map(|p| Point2f::new(p.0 as f32, p.1 as f32))
        .collect();
    let mut mask = Mat::default();
    let m = calib3d::find_homography(&a, &b, &mut mask, 0, 3.0)?;
    if m.rows() != 3 || m.cols() != 3 {
        return Err("the points do not determine a homography (collinear?)".into());
    }
    let mut h = [[0.0; 3]; 3];
    for (r, row) in h.iter_mut().enumerate() {
        for (c, x) in row.iter_mut().enumerate() {
            *x = *m.at_2d::<f64>(r as i32, c as i32)?;
        }
    }
    let err = (from
        .iter()
        .zip(to)
        .map(|(p, q)| {
            let r = apply(&h, *p);
            (r.0 - q.0).powi(2) + (r.1 - q.1).powi(2)
        })
        .sum::<f64>()
        / from.len() as f64)
        .sqrt();
    Ok((h, err))
}

/// Wraps an angle to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let t =
        (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    if t <= -std::f64::consts::PI {
        t + 2.0 * std::f64::consts::PI
    } else {
        t
    }
}
