//! The lens: pinhole intrinsics and OpenCV's distortion model (Brown-Conrady: k1, k2, p1, p2
//! [, k3]). Distortion moves an ideal pinhole pixel to where the real lens puts it; the
//! measurement undoes it on the detected corners before the image -> floor homography, which
//! is therefore a map from *ideal* (undistorted) pixels to the floor.

use crate::error::Result;
use opencv::core::{self, Mat, Point2f, TermCriteria, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

/// Intrinsics and distortion, as OpenCV's `calibrateCamera` reports them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lens {
    /// [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels
    pub camera_matrix: [[f64; 3]; 3],
    /// k1, k2, p1, p2 and optionally k3 (OpenCV's order)
    pub distortion: Vec<f64>,
}

impl Lens {
    /// A typical 720p USB webcam over the paper's floor: 70 degree horizontal field of view
    /// (fx = fy = 914 px, so 310 px/m puts the camera 2.95 m above the floor), moderate
    /// barrel distortion (k1 = -0.12, k2 = 0.05: 56 px at the image corners).
    pub fn typical_webcam() -> Lens {
        Lens {
            camera_matrix: [[914.0, 0.0, 640.0], [0.0, 914.0, 360.0], [0.0, 0.0, 1.0]],
            distortion: vec![-0.12, 0.05, 0.0, 0.0, 0.0],
        }
    }

    /// The reason this lens is unusable, if it is (for the calibration file's errors).
    pub fn check(&self) -> std::result::Result<(), String> {
        let k = &self.camera_matrix;
        if !k
            .iter()
            .flatten()
            .chain(&self.distortion)
            .all(|x| x.is_finite())
        {
            return Err("must be finite numbers".into());
        }
        if k[0][0] <= 0.0 || k[1][1] <= 0.0 || k[2] != [0.0, 0.0, 1.0] || k[1][0] != 0.0 {
            return Err(
                "camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
                    .into(),
            );
        }
        if !matches!(self.distortion.len(), 4 | 5) {
            return Err(format!(
                "distortion needs 4 or 5 coefficients (k1, k2, p1, p2[, k3]), got {}",
                self.distortion.len()
            ));
        }
        Ok(())
    }

    fn coeff(&self, i: usize) -> f64 {
        self.distortion.get(i).copied().unwrap_or(0.0)
    }

    /// Where the lens puts the ideal pixel `p` (the closed-form forward model).
    pub fn distort(&self, p: (f64, f64)) -> (f64, f64) {
        let k = &self.camera_matrix;
        let (fx, s, cx, fy, cy) = (k[0][0], k[0][1], k[0][2], k[1][1], k[1][2]);
        let y = (p.1 - cy) / fy;
        let x = (p.0 - cx - s * y) / fx;
        let (k1, k2, p1, p2, k3) = (
            self.coeff(0),
            self.coeff(1),
            self.coeff(2),
            self.coeff(3),
            self.coeff(4),
        );
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (fx * xd + s * yd + cx, fy * yd + cy)
    }

    fn mats(&self) -> Result<(Mat, Mat)> {
        let k = Mat::from_slice_2d(&self.camera_matrix)?;
        let d = Mat::from_slice(&self.distortion)?.try_clone()?;
        Ok((k, d))
    }

    /// The ideal pixels of distorted ones (OpenCV's iterative inverse, run to convergence:
    /// its default five iterations leave tenths of a pixel at the corners of a webcam).
    pub fn undistort(&self, pts: &[(f64, f64)]) -> Result<Vec<(f64, f64)>> {
        if pts.is_empty() {
            return Ok(Vec::new());
        }
        let (k, d) = self.mats()?;
        let src: Vector<Point2f> = pts
            .iter()
            .map(|p| Point2f::new(p.0 as f32, p.1 as f32))
            .collect();
        let mut dst: Vector<Point2f> = Vector::new();
        let crit = TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 50, 1e-10)?;
        opencv::calib3d::undistort_points_iter(
            &src,
            &mut dst,
            &k,
            &d,
            &core::no_array(),
            &k,
            crit,
        )?;
        Ok(dst.iter().map(|p| (p.x as f64, p.y as f64)).collect())
    }

    /// The maps `remap` needs to render through this lens: for each pixel of the distorted
    /// `width` x `height` image, where it is in an ideal image offset by `margin` pixels.
    pub fn render_maps(&self, width: i32, height: i32, margin: f64) -> Result<(Mat, Mat)> {
        let mut all = Vec::with_capacity((width * height) as usize);
        for v in 0..height {
            for u in 0..width {
                all.push((u as f64, v as f64));
            }
        }
        let ideal = self.undistort(&all)?;
        let mut mx =
            Mat::new_rows_cols_with_default(height, width, core::CV_32FC1, core::Scalar::all(0.0))?;
        let mut my = mx.try_clone()?;
        {
            let (sx, sy) = (mx.data_typed_mut::<f32>()?, my.data_typed_mut::<f32>()?);
            for (i, p) in ideal.iter().enumerate() {
                sx[i] = (p.0 + margin) as f32;
                sy[i] = (p.1 + margin) as f32;
            }
        }
        Ok((mx, my))
    }
}
