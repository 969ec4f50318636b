//! The synthetic overhead camera: what the camera would see of robots at known poses (a grey
//! floor, each robot's marker at its pose, through a lens if any, blur and noise), for tests,
//! demos and benchmarks without hardware.

use crate::error::Result;
use crate::geometry::{apply, invert, marker_floor_corners, FloorMap, MarkerMount, Pose, H3};
use crate::lens::Lens;
use opencv::core::{self, Mat, Point2f, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{aruco, imgproc};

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

/// The paper's lab camera, optionally through a typical webcam lens and tilted (the synthetic
/// camera of `vision run --synthetic` and of `vision bench`).
pub fn lab_camera(lens: bool, tilt: f64) -> Result<FloorCamera> {
    if !tilt.is_finite() || tilt.abs() > 0.2 {
        return Err(format!("--tilt {tilt}: expected a number in [-0.2, 0.2] (1/m)").into());
    }
    let cam = FloorCamera::paper_lab(tilt);
    if lens {
        cam.with_lens(Lens::typical_webcam())
    } else {
        Ok(cam)
    }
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
    for (pose, m) in robots {
        let (tile, scale) = marker_tile(dict, m.id)?;
        let corners = marker_floor_corners(pose, m, scale);
        let dst: Vector<Point2f> = corners
            .iter()
            .map(|&p| {
                let (u, v) = apply(&cam.floor_to_image, p);
                Point2f::new((u + m0 as f64) as f32, (v + m0 as f64) as f32)
            })
            .collect();
        warp_tile(&mut img, &tile, &dst)?;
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
    imperfect(img, cam, imp, seed)
}

/// A marker's image: the black square with its bits, inside a white quiet zone of one cell
/// (4x4 bits + 2 border cells = 6 cells; quiet zone 1 cell each side), inside a ring of
/// floor grey one cell wide, so that the warp interpolates the white/floor edge like every
/// other edge (warping the white edge itself against the untouched frame aliases it into
/// one-pixel steps, which a marker near an axis-aligned heading can lose its quiet zone to).
/// Returns the tile and its side in units of the black square's.
fn marker_tile(dict: &core::Ptr<aruco::Dictionary>, id: i32) -> Result<(Mat, f64)> {
    let cell = 40;
    let bits = dict.marker_size() + 2;
    let mut marker = Mat::default();
    aruco::draw_marker(dict, id, cell * bits, &mut marker, 1)?;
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
    Ok((tile, (bits + 4) as f64 / bits as f64))
}

/// Warps `tile` onto `img` with its corners at `dst` (pixels of `img`), touching only the
/// marker's bounding box.
fn warp_tile(img: &mut Mat, tile: &Mat, dst: &Vector<Point2f>) -> Result<()> {
    let (cw, ch) = (img.cols(), img.rows());
    // Shrink the tile to about its size in the frame first (a box filter: INTER_AREA), so
    // that the warp samples it about one to one; warping the 40 px cells straight down
    // point-samples the edges into one-pixel steps.
    let edge = (0..4)
        .map(|k| {
            let (a, b) = (dst.get(k).unwrap(), dst.get((k + 1) % 4).unwrap());
            (a.x - b.x).hypot(a.y - b.y)
        })
        .fold(0.0f32, f32::max);
    let t = (edge.ceil() as i32 + 1).clamp(8, tile.rows());
    let mut small = Mat::default();
    imgproc::resize(
        tile,
        &mut small,
        Size::new(t, t),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )?;
    // The tile's outer edges (pixel centres at 0..t-1) are at -0.5 and t - 0.5.
    let (lo, hi) = (-0.5f32, t as f32 - 0.5);
    let src: Vector<Point2f> = [(lo, lo), (hi, lo), (hi, hi), (lo, hi)]
        .iter()
        .map(|&(a, b)| Point2f::new(a, b))
        .collect();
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
        return Ok(()); // outside the view
    }
    let local: Vector<Point2f> = dst
        .iter()
        .map(|p| Point2f::new(p.x - bx0 as f32, p.y - by0 as f32))
        .collect();
    let mtx = imgproc::get_perspective_transform(&src, &local, core::DECOMP_LU)?;
    let rect = core::Rect::new(bx0, by0, bx1 - bx0, by1 - by0);
    let mut roi = Mat::roi_mut(img, rect)?;
    let mut patch = roi.try_clone()?;
    imgproc::warp_perspective(
        &small,
        &mut patch,
        &mtx,
        rect.size(),
        imgproc::INTER_LINEAR,
        core::BORDER_TRANSPARENT,
        Scalar::all(0.0),
    )?;
    patch.copy_to(&mut roi)?;
    Ok(())
}

/// Blur and sensor noise (seeded).
fn imperfect(img: Mat, cam: &FloorCamera, imp: &Imperfections, seed: i32) -> Result<Mat> {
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
    if imp.noise_sigma <= 0.0 {
        return Ok(blurred);
    }
    core::set_rng_seed(seed)?;
    let mut noise =
        Mat::new_rows_cols_with_default(cam.height, cam.width, core::CV_16SC1, Scalar::all(0.0))?;
    core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(imp.noise_sigma))?;
    let mut wide = Mat::default();
    blurred.convert_to(&mut wide, core::CV_16SC1, 1.0, 0.0)?;
    let mut sum = Mat::default();
    core::add(&wide, &noise, &mut sum, &core::no_array(), core::CV_16SC1)?;
    let mut out = Mat::default();
    sum.convert_to(&mut out, core::CV_8UC1, 1.0, 0.0)?; // saturating
    Ok(out)
}
