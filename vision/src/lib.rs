//! # vision
//!
//! The paper's measurement: one camera looking down on the floor (1280x720 at 30 fps over
//! 4.13 m x 2.32 m), an ArUco marker on each robot, OpenCV's detector. This crate holds the
//! pieces: the floor <-> image map (a homography, from calibration), a synthetic overhead
//! camera that renders what the camera would see of robots at known poses (for tests, demos
//! and benchmarks without hardware), detection, and marker corners -> robot pose.

pub mod calib;
pub mod capture;
mod detect;
mod error;
mod geometry;
pub mod lens;
pub mod live;
mod sequence;
mod synthetic;

pub use capture::frame_path;
pub use detect::{dictionary, Detection, Detector};
pub use error::Result;
pub use geometry::{
    apply, fit_homography, invert, marker_centre, marker_floor_corners, pose_from_corners, wrap,
    FloorMap, MarkerMount, Pose, H3,
};
pub use lens::Lens;
pub use sequence::measure_sequence;
pub use synthetic::{lab_camera, render, FloorCamera, Imperfections};
