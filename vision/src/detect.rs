//! Detection: OpenCV's ArUco detector with the settings chosen here.

use crate::error::Result;
use opencv::aruco;
use opencv::core::{self, Mat, Point2f, Vector};
use opencv::prelude::*;

/// The ArUco dictionary of that name.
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

/// The detector with the settings chosen here: corner refinement CONTOUR, adaptive threshold
/// constant 10 and one 13 px window: faster than OpenCV's defaults and more accurate on the
/// lab's frames, and no marker lost through a webcam lens (the figures: ARCHITECTURE.md's
/// choices, `vision bench --opencv-defaults`).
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
