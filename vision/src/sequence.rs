//! `vision poses`: every frame of a recording measured with a calibration.

use crate::calib;
use crate::capture::{self, frame_path};
use crate::detect::Detector;
use crate::error::Result;
use opencv::core::Mat;
use opencv::prelude::*;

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
