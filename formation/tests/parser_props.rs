//! Property tests of the experiment parser and validation: arbitrary text never panics, and
//! anything accepted lies within the documented bounds (`formation::limits`).

use formation::experiment::{parse, preset};
use formation::limits;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Truth: parsing is total (an error, never a panic), for any bytes.
    #[test]
    fn arbitrary_text_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(f) = parse(&text) {
            let _ = f.validate();
        }
    }

    /// Truth: a preset with any one number replaced by an arbitrary f64 either validates to
    /// an experiment whose every number lies inside its bound, or is refused with that key.
    #[test]
    fn accepted_values_are_within_their_bounds(
        which in 0usize..12,
        x in prop_oneof![any::<f64>(), -1e6..1e6f64, Just(1e-320), Just(1e308)],
    ) {
        let mut f = preset("set1").unwrap();
        let (key, bound) = match which {
            0 => { f.trajectory.radius = x; ("trajectory.radius", limits::RADIUS) }
            1 => { f.trajectory.theta_rate = x; ("trajectory.theta_rate", limits::THETA_RATE) }
            2 => { f.trajectory.centre_rate = Some(x); ("trajectory.centre_rate", limits::CENTRE_RATE) }
            3 => { f.trajectory.centre_radius = Some(x); ("trajectory.centre_radius", limits::CENTRE_RADIUS) }
            4 => { f.robot.wheel_radius = x; ("robot.wheel_radius", limits::WHEEL_RADIUS) }
            5 => { f.robot.axle_length = x; ("robot.axle_length", limits::AXLE_LENGTH) }
            6 => { f.robot.max_wheel_speed = x; ("robot.max_wheel_speed", limits::MAX_WHEEL_SPEED) }
            7 => { f.gains.alpha = x; ("gains.alpha", limits::ALPHA) }
            8 => { f.gains.delta = x; ("gains.delta", limits::DELTA) }
            9 => { f.noise.position_sigma_m = x; ("noise.position_sigma_m", limits::POSITION_SIGMA) }
            10 => { f.rate_hz = x; ("rate_hz", limits::RATE_HZ) }
            _ => { f.trajectory.radius_amplitude = x; ("trajectory.radius_amplitude", limits::RADIUS_AMPLITUDE) }
        };
        match f.validate() {
            Ok(e) => {
                prop_assert!(x.is_finite() && x >= bound.lo && x <= bound.hi, "{key} = {x} accepted");
                prop_assert!(e.samples >= 1);
            }
            Err(err) => {
                let inside = x.is_finite() && x >= bound.lo && x <= bound.hi;
                // inside the bound, a value can still be refused by another rule (too many
                // samples at that rate); outside, only by its own key
                prop_assert!(inside || err.key == key, "{key} = {x}: {err}");
            }
        }
    }
}
