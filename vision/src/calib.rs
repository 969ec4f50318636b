//! The calibration file (TOML): the map from image to floor, the dictionary, and which marker
//! sits where on which robot. `vision calibrate` writes it from a frame of reference markers
//! at known floor positions.

use crate::detect::{dictionary, Detector};
use crate::error::Result;
use crate::geometry::{fit_homography, marker_centre, FloorMap, MarkerMount, H3};
use crate::lens::Lens;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotMarker {
    /// robot number, from 1
    pub robot: usize,
    /// ArUco id on it
    pub marker: i32,
    /// printed black square, metres
    pub side_m: f64,
    /// marker centre from the wheel-axis centre, robot frame (x forward, y left), metres
    pub offset: [f64; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    pub width: i32,
    pub height: i32,
    pub dictionary: String,
    /// floor (metres) = H ideal image (pixels, after the lens is undone), homogeneous,
    /// row-major
    pub image_to_floor: [[f64; 3]; 3],
    /// RMS distance on the floor between the reference points and their fitted images
    pub reprojection_error_m: f64,
    pub robot: Vec<RobotMarker>,
    /// The camera's intrinsics and distortion (from OpenCV's calibrateCamera); none: an ideal
    /// pinhole
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lens: Option<Lens>,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferencePoint {
    pub marker: i32,
    pub floor: [f64; 2],
}

/// A floor point picked in the frame by hand: where it is in the image and on the floor.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickedPoint {
    /// pixels, in the frame as the camera gives it (the lens, if any, is undone)
    pub pixel: [f64; 2],
    /// metres
    pub floor: [f64; 2],
}

/// What `vision calibrate` reads: reference markers at known floor positions and/or floor
/// points picked in the frame (four or more in all), and the robots.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub dictionary: String,
    #[serde(default)]
    pub reference: Vec<ReferencePoint>,
    #[serde(default)]
    pub point: Vec<PickedPoint>,
    pub robot: Vec<RobotMarker>,
    /// Optional intrinsics and distortion: the reference points are undistorted before the fit
    #[serde(default)]
    pub lens: Option<Lens>,
}

fn read_toml<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        let at = e.span().map_or(String::new(), |s| {
            let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
            format!(" (line {line})")
        });
        format!("{}{at}: {}", path.display(), e.message().trim()).into()
    })
}

impl Calibration {
    pub fn load(path: &Path) -> Result<Calibration> {
        let c: Calibration = read_toml(path)?;
        let bad = |k: &str, why: &str| -> Result<Calibration> {
            Err(format!("{}: key `{k}`: {why}", path.display()).into())
        };
        if c.width <= 0 || c.height <= 0 {
            return bad("width", "the image size must be positive");
        }
        if !c.image_to_floor.iter().flatten().all(|x| x.is_finite()) {
            return bad("image_to_floor", "must be finite numbers");
        }
        let h = &c.image_to_floor;
        let det = h[0][0] * (h[1][1] * h[2][2] - h[1][2] * h[2][1])
            - h[0][1] * (h[1][0] * h[2][2] - h[1][2] * h[2][0])
            + h[0][2] * (h[1][0] * h[2][1] - h[1][1] * h[2][0]);
        if det.abs() < 1e-300 {
            return bad("image_to_floor", "is singular");
        }
        for (k, r) in c.robot.iter().enumerate() {
            let side_ok = r.side_m.is_finite() && r.side_m > 0.0;
            if r.robot == 0 || !side_ok || !r.offset.iter().all(|x| x.is_finite()) {
                return bad(
                    &format!("robot[{k}]"),
                    "robot >= 1, side_m > 0 and a finite offset are needed",
                );
            }
        }
        dictionary(&c.dictionary)
            .map_err(|e| format!("{}: key `dictionary`: {e}", path.display()))?;
        if let Some(l) = &c.lens {
            l.check()
                .map_err(|e| format!("{}: key `lens`: {e}", path.display()))?;
        }
        Ok(c)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string(self)?;
        let tmp = path.with_extension("toml.tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(())
    }

    pub fn floor_map(&self) -> FloorMap {
        FloorMap {
            lens: self.lens.clone(),
            image_to_floor: self.image_to_floor,
        }
    }

    pub fn mounts(&self) -> Vec<(usize, MarkerMount)> {
        self.robot
            .iter()
            .map(|r| {
                (
                    r.robot,
                    MarkerMount {
                        id: r.marker,
                        side_m: r.side_m,
                        offset: (r.offset[0], r.offset[1]),
                    },
                )
            })
            .collect()
    }
}

/// Fits the image -> floor map from a frame showing the reference markers.
pub fn calibrate(frame: &Path, reference: &Path) -> Result<Calibration> {
    let r: Reference = read_toml(reference)?;
    if r.reference.len() + r.point.len() < 4 {
        return Err(format!(
            "{}: keys `reference` and `point`: needs at least 4 points in all, got {}",
            reference.display(),
            r.reference.len() + r.point.len()
        )
        .into());
    }
    for (k, p) in r.point.iter().enumerate() {
        if !p.pixel.iter().chain(&p.floor).all(|x| x.is_finite()) {
            return Err(format!(
                "{}: key `point[{k}]`: pixel and floor must be finite numbers",
                reference.display()
            )
            .into());
        }
    }
    if let Some(l) = &r.lens {
        l.check()
            .map_err(|e| format!("{}: key `lens`: {e}", reference.display()))?;
    }
    let img = read_frame(frame)?;
    let det = Detector::new(&r.dictionary)
        .map_err(|e| format!("{}: key `dictionary`: {e}", reference.display()))?;
    let found = det.detect(&img)?;
    let mut image_pts = Vec::new();
    let mut floor_pts = Vec::new();
    let mut missing = Vec::new();
    for p in &r.reference {
        match found.iter().find(|d| d.id == p.marker) {
            Some(d) => {
                let ideal = match &r.lens {
                    Some(l) => l.undistort(&d.corners)?,
                    None => d.corners.to_vec(),
                };
                image_pts.push(marker_centre(&[ideal[0], ideal[1], ideal[2], ideal[3]]));
                floor_pts.push((p.floor[0], p.floor[1]));
            }
            None => missing.push(p.marker),
        }
    }
    let picked: Vec<(f64, f64)> = r.point.iter().map(|p| (p.pixel[0], p.pixel[1])).collect();
    let picked = match &r.lens {
        Some(l) => l.undistort(&picked)?,
        None => picked,
    };
    image_pts.extend(picked);
    floor_pts.extend(r.point.iter().map(|p| (p.floor[0], p.floor[1])));
    if image_pts.len() < 4 {
        return Err(format!(
            "{}: reference markers {missing:?} not found; at least 4 points (markers found and points picked) are needed",
            frame.display()
        )
        .into());
    }
    let (h, err): (H3, f64) = fit_homography(&image_pts, &floor_pts)?;
    Ok(Calibration {
        width: img.cols(),
        height: img.rows(),
        dictionary: r.dictionary,
        image_to_floor: h,
        reprojection_error_m: err,
        robot: r.robot,
        lens: r.lens,
    })
}

/// Reads one frame as 8-bit grey; an unreadable or undecodable file is an error naming it.
pub fn read_frame(path: &Path) -> Result<opencv::core::Mat> {
    if !path.exists() {
        return Err(format!("{}: no such frame", path.display()).into());
    }
    let s = path
        .to_str()
        .ok_or_else(|| format!("{}: not a UTF-8 path", path.display()))?;
    let img = opencv::imgcodecs::imread(s, opencv::imgcodecs::IMREAD_GRAYSCALE)?;
    if img.empty() {
        return Err(format!("{}: cannot decode the image", path.display()).into());
    }
    Ok(img)
}
