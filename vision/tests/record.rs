//! The recording thread: every frame handed to it is written, in order, also when the camera
//! hands them faster than they are written (then it waits, and says how often).

use opencv::core::{Mat, Scalar, CV_8UC1};
use opencv::prelude::*;
use vision::capture::{BackgroundRecorder, Recorder, RECORD_QUEUE};

/// Truth: frame k is a flat image of grey level k, so each file says which frame it holds.
#[test]
fn every_frame_is_written_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let pattern = format!("{}/%05d.png", dir.path().display());
    let frames = RECORD_QUEUE + 60; // more than the queue holds: the camera must wait
    let mut rec = BackgroundRecorder::start(Recorder::create(&pattern, 64, 48, 30.0).unwrap());
    for k in 0..frames {
        let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC1, Scalar::all(k as f64)).unwrap();
        rec.write(&img).unwrap();
    }
    rec.finish().unwrap();
    for k in 0..frames {
        let p = dir.path().join(format!("{k:05}.png"));
        let img =
            opencv::imgcodecs::imread(p.to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE)
                .unwrap();
        assert_eq!(*img.at_2d::<u8>(10, 10).unwrap(), k as u8, "frame {k}");
    }
    assert!(!dir.path().join(format!("{frames:05}.png")).exists());
}
