//! # vision
//!
//! The paper's measurement: one camera looking down on the floor (1280x720 at 30 fps over
//! 4.13 m x 2.32 m), an ArUco marker on each robot, OpenCV's detector. This crate holds the
//! pieces: the floor <-> image map (a homography, from calibration), a synthetic overhead
//! camera that renders what the camera would see of robots at known poses (for tests, demos
//! and benchmarks without hardware), detection, and marker corners -> robot pose.

pub mod calib;
pub mod capture;
pub mod lens;
pub mod live;

pub use lens::Lens;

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

/// The synthetic camera: image size, the map from floor metres to ideal (pinhole) pixels, and
/// optionally a lens that distorts them (with the maps that render through it).
#[derive(Clone)]
pub struct FloorCamera {
    pub width: i32,
    pub height: i32,
    /// floor (x right, y up, metres) -> ideal image (u right, v down, pixels)
    pub floor_to_image: H3,
    lens: Option<(Lens, Mat, Mat)>,
}

/// How far outside the frame the ideal image is rendered before a barrel lens pulls it in.
const LENS_MARGIN: i32 = 160;

impl FloorCamera {
    /// The paper's lab: 1280x720 over 4.13 m x 2.32 m (310 px/m), floor origin at the image
    /// centre, camera straight above. `tilt` (1/m) adds perspective: the scale changes by
    /// `tilt` per metre along x (0 = none; 2e-2 is a camera a degree or so off vertical).
    pub fn paper_lab(tilt: f64) -> FloorCamera {
        let s = 310.0;
        FloorCamera {
            width: 1280,
            height: 720,
            floor_to_image: [[s, 0.0, 640.0], [0.0, -s, 360.0], [tilt, 0.0, 1.0]],
            lens: None,
        }
    }

    /// The same camera seen through `lens` (builds the render maps once: ~0.1 s at 720p).
    pub fn with_lens(mut self, lens: Lens) -> Result<FloorCamera> {
        lens.check()?;
        let (mx, my) = lens.render_maps(self.width, self.height, LENS_MARGIN as f64)?;
        self.lens = Some((lens, mx, my));
        Ok(self)
    }

    pub fn lens(&self) -> Option<&Lens> {
        self.lens.as_ref().map(|l| &l.0)
    }

    /// The exact measurement map of this camera (what a perfect calibration gives).
    pub fn floor_map(&self) -> FloorMap {
        FloorMap {
            lens: self.lens().cloned(),
            image_to_floor: invert(&self.floor_to_image),
        }
    }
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

/// The floor's grey level in rendered frames.
const FLOOR_GREY: f64 = 110.0;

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
    // Through a lens the ideal image is drawn on a canvas `LENS_MARGIN` wider on each side
    // (a barrel lens shows more than the ideal frame), then remapped to the sensor.
    let m0 = if cam.lens.is_some() { LENS_MARGIN } else { 0 };
    let (cw, ch) = (cam.width + 2 * m0, cam.height + 2 * m0);
    let mut img = Mat::new_rows_cols_with_default(ch, cw, core::CV_8UC1, Scalar::all(FLOOR_GREY))?;
    // Marker image: the black square with its bits, inside a white quiet zone of one cell
    // (4x4 bits + 2 border cells = 6 cells; quiet zone 1 cell each side), inside a ring of
    // floor grey one cell wide, so that the warp interpolates the white/floor edge like every
    // other edge (warping the white edge itself against the untouched frame aliases it into
    // one-pixel steps, which a marker near an axis-aligned heading can lose its quiet zone to).
    let cell = 40;
    let bits = dict.marker_size() + 2;
    for (pose, m) in robots {
        let mut marker = Mat::default();
        aruco::draw_marker(dict, m.id, cell * bits, &mut marker, 1)?;
        let side = cell * (bits + 4);
        let mut tile =
            Mat::new_rows_cols_with_default(side, side, core::CV_8UC1, Scalar::all(FLOOR_GREY))?;
        let quiet = cell * (bits + 2);
        let mut white = Mat::roi_mut(&mut tile, core::Rect::new(cell, cell, quiet, quiet))?;
        white.set_to(&Scalar::all(255.0), &core::no_array())?;
        let mut roi = Mat::roi_mut(
            &mut tile,
            core::Rect::new(2 * cell, 2 * cell, cell * bits, cell * bits),
        )?;
        marker.copy_to(&mut roi)?;
        let scale = (bits + 4) as f64 / bits as f64;
        let corners = marker_floor_corners(pose, m, scale);
        let dst: Vector<Point2f> = corners
            .iter()
            .map(|&p| {
                let (u, v) = apply(&cam.floor_to_image, p);
                Point2f::new((u + m0 as f64) as f32, (v + m0 as f64) as f32)
            })
            .collect();
        // Shrink the tile to about its size in the frame first (a box filter: INTER_AREA), so
        // that the warp samples it about one to one; warping the 40 px cells straight down
        // point-samples the edges into one-pixel steps.
        let edge = (0..4)
            .map(|k| {
                let (a, b) = (dst.get(k).unwrap(), dst.get((k + 1) % 4).unwrap());
                (a.x - b.x).hypot(a.y - b.y)
            })
            .fold(0.0f32, f32::max);
        let t = (edge.ceil() as i32 + 1).clamp(8, side);
        let mut small = Mat::default();
        imgproc::resize(
            &tile,
            &mut small,
            Size::new(t, t),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        let tile = small;
        // The tile's outer edges (pixel centres at 0..t-1) are at -0.5 and t - 0.5.
        let (lo, hi) = (-0.5f32, t as f32 - 0.5);
        let src: Vector<Point2f> = [(lo, lo), (hi, lo), (hi, hi), (lo, hi)]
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
        let bx0 = (x0.floor() as i32 - 2).clamp(0, cw);
        let by0 = (y0.floor() as i32 - 2).clamp(0, ch);
        let bx1 = (x1.ceil() as i32 + 2).clamp(0, cw);
        let by1 = (y1.ceil() as i32 + 2).clamp(0, ch);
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
            imgproc::INTER_LINEAR,
            core::BORDER_TRANSPARENT,
            Scalar::all(0.0),
        )?;
        patch.copy_to(&mut roi)?;
    }
    if let Some((_, mx, my)) = &cam.lens {
        let mut sensor = Mat::default();
        imgproc::remap(
            &img,
            &mut sensor,
            mx,
            my,
            imgproc::INTER_CUBIC,
            core::BORDER_CONSTANT,
            Scalar::all(FLOOR_GREY),
        )?;
        img = sensor;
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
/// constant 10 and one 13 px window (OpenCV's defaults take about 12 ms on a noisy 720p frame
/// here; these about 1.6 ms, and are more accurate: see `vision bench --opencv-defaults`).
/// The constant was 15 first; 10 loses no marker in 24,000 through a webcam lens where 15
/// lost one in 4,000 (a marker near an axis-aligned heading).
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
        params.set_adaptive_thresh_constant(10.0);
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

/// Measures every frame of an image sequence (printf pattern) or a video file: one row per
/// frame and robot, `frame,robot,seen,x,y,theta` (a robot not found is reported unseen, with
/// empty fields).
pub fn measure_sequence(pattern: &str, cal: &calib::Calibration) -> Result<String> {
    let det = Detector::new(&cal.dictionary)?;
    let map = cal.floor_map();
    let mounts = cal.mounts();
    let mut out = String::from("frame,robot,seen,x,y,theta\n");
    let mut row = |name: &str, k: usize, img: &Mat| -> Result<()> {
        if img.cols() != cal.width || img.rows() != cal.height {
            return Err(format!(
                "{name}: {}x{} frame, the calibration is for {}x{}",
                img.cols(),
                img.rows(),
                cal.width,
                cal.height
            )
            .into());
        }
        let dets = det.detect(img)?;
        for (robot, m) in &mounts {
            match dets.iter().find(|d| d.id == m.id) {
                Some(d) => {
                    let pose = map.pose(&d.corners, m)?;
                    out.push_str(&format!(
                        "{k},{robot},1,{},{},{}\n",
                        pose.x, pose.y, pose.theta
                    ));
                }
                None => out.push_str(&format!("{k},{robot},0,,,\n")),
            }
        }
        Ok(())
    };
    if !pattern.contains('%') {
        // A video file, through videoio.
        let mut cap = capture::Capture::file(pattern)?;
        while let Some(f) = cap.next_frame()? {
            row(
                &format!("{pattern} frame {}", f.index),
                f.index as usize,
                &f.image,
            )?;
        }
        return Ok(out);
    }
    // An image sequence, file by file, so that a corrupt frame is named.
    let first = (0..2).find(|&k| {
        frame_path(pattern, k)
            .map(|p| std::path::Path::new(&p).exists())
            .unwrap_or(false)
    });
    let Some(first) = first else {
        return Err(format!("--input {pattern}: no frame 0 or 1 found").into());
    };
    let mut k = first;
    loop {
        let path = frame_path(pattern, k)?;
        let p = std::path::Path::new(&path);
        if !p.exists() {
            break;
        }
        let img = calib::read_frame(p)?;
        row(&path, k, &img)?;
        k += 1;
    }
    Ok(out)
}
