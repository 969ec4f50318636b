//! # vision
//!
//! The paper's measurement: one camera looking down on the floor (1280x720 at 30 fps over
//! 4.13 m x 2.32 m), an ArUco marker on each robot, OpenCV's detector. This crate holds the
//! pieces: the floor <-> image map (a homography, from calibration), a synthetic overhead
//! camera that renders what the camera would see of robots at known poses (for tests, demos
//! and benchmarks without hardware), detection, and marker corners -> robot pose.

pub mod calib;
pub mod live;

use opencv::core::{self, Mat, Point2f, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{aruco, calib3d, imgproc};

pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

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

/// The camera: image size and the map from floor metres to image pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorCamera {
    pub width: i32,
    pub height: i32,
    /// floor (x right, y up, metres) -> image (u right, v down, pixels)
    pub floor_to_image: H3,
}

impl FloorCamera {
    /// The paper's lab: 1280x720 over 4.13 m x 2.32 m (310 px/m), floor origin at the image
    /// centre, camera straight above. `tilt` adds perspective (0 = none; 1e-2 is mild).
    pub fn paper_lab(tilt: f64) -> FloorCamera {
        let s = 310.0;
        FloorCamera {
            width: 1280,
            height: 720,
            floor_to_image: [[s, 0.0, 640.0], [0.0, -s, 360.0], [tilt, 0.0, 1.0]],
        }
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

pub fn dictionary(name: &str) -> Result<core::Ptr<aruco::Dictionary>> {
    let d = match name {
        "DICT_4X4_50" => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_50,
        "DICT_4X4_100" => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_100,
        "DICT_5X5_50" => aruco::PREDEFINED_DICTIONARY_NAME::DICT_5X5_50,
        "DICT_6X6_50" => aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_50,
        other => {
            return Err(format!(
            "dictionary `{other}`: expected DICT_4X4_50, DICT_4X4_100, DICT_5X5_50 or DICT_6X6_50"
        )
            .into())
        }
    };
    Ok(aruco::get_predefined_dictionary(d)?)
}

/// What the synthetic camera adds to a perfect rendering.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Imperfections {
    /// Gaussian blur (motion and focus), pixels
    pub blur_sigma_px: f64,
    /// sensor noise, grey levels (of 255)
    pub noise_sigma: f64,
}

/// Renders what the overhead camera sees: a grey floor and each robot's marker (with its
/// white quiet zone) at its true pose, then blur and noise. 8-bit grey.
pub fn render(
    cam: &FloorCamera,
    dict: &core::Ptr<aruco::Dictionary>,
    robots: &[(Pose, MarkerMount)],
    imp: &Imperfections,
    seed: i32,
) -> Result<Mat> {
    let mut img =
        Mat::new_rows_cols_with_default(cam.height, cam.width, core::CV_8UC1, Scalar::all(110.0))?;
    // Marker image: the black square with its bits, inside a white quiet zone of one cell
    // (4x4 bits + 2 border cells = 6 cells; quiet zone 1 cell each side: 8 cells in all).
    let cell = 40;
    let bits = dict.marker_size() + 2;
    for (pose, m) in robots {
        let mut marker = Mat::default();
        aruco::draw_marker(dict, m.id, cell * bits, &mut marker, 1)?;
        let side = cell * (bits + 2);
        let mut tile =
            Mat::new_rows_cols_with_default(side, side, core::CV_8UC1, Scalar::all(255.0))?;
        let mut roi = Mat::roi_mut(
            &mut tile,
            core::Rect::new(cell, cell, cell * bits, cell * bits),
        )?;
        marker.copy_to(&mut roi)?;
        let scale = (bits + 2) as f64 / bits as f64;
        let corners = marker_floor_corners(pose, m, scale);
        let dst: Vector<Point2f> = corners
            .iter()
            .map(|&p| {
                let (u, v) = apply(&cam.floor_to_image, p);
                Point2f::new(u as f32, v as f32)
            })
            .collect();
        let s = side as f32;
        let src: Vector<Point2f> = [(0.0, 0.0), (s, 0.0), (s, s), (0.0, s)]
            .iter()
            .map(|&(a, b)| Point2f::new(a, b))
            .collect();
        // Warp into the marker's bounding box only (the rest of the frame is untouched).
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in dst.iter() {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let bx0 = (x0.floor() as i32 - 2).clamp(0, cam.width);
        let by0 = (y0.floor() as i32 - 2).clamp(0, cam.height);
        let bx1 = (x1.ceil() as i32 + 2).clamp(0, cam.width);
        let by1 = (y1.ceil() as i32 + 2).clamp(0, cam.height);
        if bx1 <= bx0 || by1 <= by0 {
            continue; // outside the view
        }
        let local: Vector<Point2f> = dst
            .iter()
            .map(|p| Point2f::new(p.x - bx0 as f32, p.y - by0 as f32))
            .collect();
        let mtx = imgproc::get_perspective_transform(&src, &local, core::DECOMP_LU)?;
        let rect = core::Rect::new(bx0, by0, bx1 - bx0, by1 - by0);
        let mut roi = Mat::roi_mut(&mut img, rect)?;
        let mut patch = roi.try_clone()?;
        imgproc::warp_perspective(
            &tile,
            &mut patch,
            &mtx,
            rect.size(),
            imgproc::INTER_AREA,
            core::BORDER_TRANSPARENT,
            Scalar::all(0.0),
        )?;
        patch.copy_to(&mut roi)?;
    }
    let mut blurred = Mat::default();
    if imp.blur_sigma_px > 0.0 {
        imgproc::gaussian_blur(
            &img,
            &mut blurred,
            Size::new(0, 0),
            imp.blur_sigma_px,
            imp.blur_sigma_px,
            core::BORDER_REPLICATE,
        )?;
    } else {
        blurred = img;
    }
    if imp.noise_sigma > 0.0 {
        core::set_rng_seed(seed)?;
        let mut noise = Mat::new_rows_cols_with_default(
            cam.height,
            cam.width,
            core::CV_16SC1,
            Scalar::all(0.0),
        )?;
        core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(imp.noise_sigma))?;
        let mut wide = Mat::default();
        blurred.convert_to(&mut wide, core::CV_16SC1, 1.0, 0.0)?;
        let mut sum = Mat::default();
        core::add(&wide, &noise, &mut sum, &core::no_array(), core::CV_16SC1)?;
        let mut out = Mat::default();
        sum.convert_to(&mut out, core::CV_8UC1, 1.0, 0.0)?; // saturating
        return Ok(out);
    }
    Ok(blurred)
}

/// The detector with the settings chosen here: corner refinement CONTOUR, adaptive threshold
/// constant 15 (OpenCV's defaults take about 28 ms on a noisy 720p frame; these about 4 ms at
/// the same accuracy, see `vision bench`).
pub struct Detector {
    dict: core::Ptr<aruco::Dictionary>,
    params: core::Ptr<aruco::DetectorParameters>,
}

/// One detected marker: id and corners in pixels (ArUco's order).
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub id: i32,
    pub corners: [(f64, f64); 4],
}

impl Detector {
    pub fn new(dictionary_name: &str) -> Result<Detector> {
        let dict = dictionary(dictionary_name)?;
        let mut params = aruco::DetectorParameters::create()?;
        params.set_corner_refinement_method(aruco::CORNER_REFINE_CONTOUR);
        params.set_adaptive_thresh_constant(15.0);
        // One adaptive-threshold pass with a 13 px window instead of OpenCV's three (3, 13,
        // 23 px): the markers here are 30-45 px across, which the 13 px window segments well.
        params.set_adaptive_thresh_win_size_min(13);
        params.set_adaptive_thresh_win_size_max(13);
        params.set_adaptive_thresh_win_size_step(10);
        Ok(Detector { dict, params })
    }

    /// OpenCV's default detector settings (for comparison in `vision bench`).
    pub fn with_opencv_defaults(dictionary_name: &str) -> Result<Detector> {
        Ok(Detector {
            dict: dictionary(dictionary_name)?,
            params: aruco::DetectorParameters::create()?,
        })
    }

    pub fn dictionary(&self) -> &core::Ptr<aruco::Dictionary> {
        &self.dict
    }

    pub fn detect(&self, img: &Mat) -> Result<Vec<Detection>> {
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(
            img,
            &self.dict,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let mut out = Vec::with_capacity(ids.len());
        for (k, id) in ids.iter().enumerate() {
            let c = corners.get(k)?;
            if c.len() != 4 {
                continue;
            }
            let p = |j: usize| -> Result<(f64, f64)> {
                let q = c.get(j)?;
                Ok((q.x as f64, q.y as f64))
            };
            out.push(Detection {
                id,
                corners: [p(0)?, p(1)?, p(2)?, p(3)?],
            });
        }
        Ok(out)
    }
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

/// The path of frame k of an image sequence named by a printf pattern (`frames/%05d.png`).
pub fn frame_path(pattern: &str, k: usize) -> Result<String> {
    let start = pattern
        .find('%')
        .ok_or_else(|| format!("--input {pattern}: needs a %d or %05d for the frame number"))?;
    let rest = &pattern[start + 1..];
    let end = rest
        .find('d')
        .ok_or_else(|| format!("--input {pattern}: needs a %d or %05d for the frame number"))?;
    let spec = &rest[..end];
    let width: usize = if spec.is_empty() {
        0
    } else {
        spec.trim_start_matches('0')
            .parse()
            .map_err(|_| format!("--input {pattern}: bad width `{spec}`"))?
    };
    Ok(format!(
        "{}{:0width$}{}",
        &pattern[..start],
        k,
        &rest[end + 1..],
        width = width
    ))
}

/// Measures every frame of an image sequence: one row per frame and robot,
/// `frame,robot,seen,x,y,theta` (a robot not found is reported unseen, with empty fields).
pub fn measure_sequence(pattern: &str, cal: &calib::Calibration) -> Result<String> {
    let det = Detector::new(&cal.dictionary)?;
    let mounts = cal.mounts();
    let first = (0..2).find(|&k| {
        frame_path(pattern, k)
            .map(|p| std::path::Path::new(&p).exists())
            .unwrap_or(false)
    });
    let Some(first) = first else {
        return Err(format!("--input {pattern}: no frame 0 or 1 found").into());
    };
    let mut out = String::from("frame,robot,seen,x,y,theta\n");
    let mut k = first;
    loop {
        let path = frame_path(pattern, k)?;
        let p = std::path::Path::new(&path);
        if !p.exists() {
            break;
        }
        let img = calib::read_frame(p)?;
        if img.cols() != cal.width || img.rows() != cal.height {
            return Err(format!(
                "{path}: {}x{} frame, the calibration is for {}x{}",
                img.cols(),
                img.rows(),
                cal.width,
                cal.height
            )
            .into());
        }
        let dets = det.detect(&img)?;
        for (robot, m) in &mounts {
            match dets.iter().find(|d| d.id == m.id) {
                Some(d) => {
                    let pose = pose_from_corners(&cal.image_to_floor, &d.corners, m);
                    out.push_str(&format!(
                        "{k},{robot},1,{},{},{}\n",
                        pose.x, pose.y, pose.theta
                    ));
                }
                None => out.push_str(&format!("{k},{robot},0,,,\n")),
            }
        }
        k += 1;
    }
    Ok(out)
}
