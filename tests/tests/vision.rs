//! The closed loop through real detection: `supervisor run --poses vision-synthetic` renders
//! the plant's ground truth as the overhead camera would see it, detects the ArUco markers
//! with OpenCV and feeds the agents what it measured.

use system_tests::*;

/// The figure: set1 with poses from the synthetic camera keeps the mean error norm
/// within 2 mm of the same run fed by the plant's noise-free poses.
#[test]
fn set1_through_the_synthetic_camera_stays_within_2_mm() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("vision");
    let o = supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--noise",
            "off",
            "--poses",
            "vision-synthetic",
            "--domain",
            &d,
            "--out",
            "v",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = supervisor(
        &["simulate", "-e", "set1", "--noise", "off", "--out", "s"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let (v, s) = (
        summary(&dir.path().join("v")),
        summary(&dir.path().join("s")),
    );
    let (ev, es) = (
        v["mean_error_norm_m"].as_f64().unwrap(),
        s["mean_error_norm_m"].as_f64().unwrap(),
    );
    assert!(
        (ev - es).abs() < 2e-3,
        "through the camera {ev} m vs plant poses {es} m"
    );
    assert_eq!(v["samples_recorded"], 1885);
    for m in v["messages"].as_array().unwrap() {
        assert_eq!(m["commands"], 1885, "every frame answered: {m}");
    }
    // Every marker was found in every frame: no sample was held for lack of a pose.
    let csv = std::fs::read_to_string(dir.path().join("v/samples.csv")).unwrap();
    let unseen = csv.lines().skip(1).filter(|l| l.ends_with(",0")).count();
    assert_eq!(unseen, 0, "{unseen} robot-samples without a detection");
    // The recording has the camera's pose error against the ground truth it rendered.
    let cam = &v["vision"];
    assert!(cam["position_rms_m"].as_f64().unwrap() < 1.5e-3, "{cam}");
    assert!(cam["heading_rms_deg"].as_f64().unwrap() < 0.5, "{cam}");
    assert_eq!(cam["missed"], 0);
    assert_eq!(cam["found"], 4 * 1885);
    assert!(shm_files(&d).is_empty());
}
