//! The sensing model: what an overhead camera tells each robot's controller.
//!
//! The paper blames its errors on camera noise, above all heading noise that enters omega
//! through the division by v in (34). The model: Gaussian noise on the measured position
//! (each axis) and heading, frames dropped at random (a robot not seen in a frame gets no new
//! command and its neighbours treat its link as missing for that sample), and a latency of a
//! whole number of frames. All draws come from one ChaCha8 stream seeded by the experiment's
//! seed, drawn in a fixed order that does not depend on the state, so a run is reproducible to
//! the bit and every gain combination of a sweep sees the same camera.
//!
//! The velocity a controller uses comes either from the robot's wheel encoders (its true
//! speed over the last interval along the measured heading) or, as in the paper's lab, from
//! the camera: the difference of two measured positions over the frames between them,
//! smoothed by a first-order low-pass filter ([`CameraVelocity`]). Differencing turns the
//! position noise sigma_p into a velocity noise of sqrt(2) sigma_p / dt (42 mm/s for 1 mm at
//! 30 Hz), which the law (2)-(4) passes on through beta and, once per neighbour, delta.

use crate::lane::Lane;
use crate::reference::MAX_DIMS;
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Sensing parameters of an experiment (`[noise]` in the file).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseParams {
    /// standard deviation of the measured position, per axis, metres
    #[serde(default)]
    pub position_sigma_m: f64,
    /// standard deviation of the measured heading, degrees
    #[serde(default)]
    pub heading_sigma_deg: f64,
    /// probability that a robot is missing from a frame
    #[serde(default)]
    pub drop_probability: f64,
    /// whole frames between capture and the command that uses it
    #[serde(default)]
    pub latency_frames: usize,
    /// where the controller's velocity comes from: "encoder" or "camera"
    #[serde(default)]
    pub velocity: VelocitySource,
    /// camera velocity: the time constant of its first-order low-pass filter, seconds (0: the
    /// raw difference of the last two measured positions)
    #[serde(default)]
    pub velocity_filter_s: f64,
}

/// Where a controller's velocity measurement comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VelocitySource {
    /// the wheel encoders: the true speed over the last interval, along the measured heading
    /// (a double integrator: its true velocity)
    #[default]
    Encoder,
    /// the camera: measured positions differenced over the frames between them, filtered
    Camera,
}

impl NoiseParams {
    /// No noise (the default): every frame exact, none dropped, no latency, the velocity from
    /// the encoders.
    pub const OFF: NoiseParams = NoiseParams {
        position_sigma_m: 0.0,
        heading_sigma_deg: 0.0,
        drop_probability: 0.0,
        latency_frames: 0,
        velocity: VelocitySource::Encoder,
        velocity_filter_s: 0.0,
    };
    /// `--noise paper`: our model of the paper's camera (1280x720 over 4.13 m, so 3.2 mm per
    /// pixel). ArUco centres are good to a few tenths of a pixel on a lab's camera with motion
    /// blur: 1 mm; heading 0.5 degree; 1 frame in 100 lost; one frame of latency (33 ms at
    /// 30 Hz: USB capture plus detection). These are our choices, not the paper's figures.
    pub const PAPER: NoiseParams = NoiseParams {
        position_sigma_m: 1.0e-3,
        heading_sigma_deg: 0.5,
        drop_probability: 0.01,
        latency_frames: 1,
        velocity: VelocitySource::Encoder,
        velocity_filter_s: 0.0,
    };
    /// `--noise lab` (the presets' default): the paper's lab as its section 5 describes it.
    /// - position 1.25 mm per axis: the camera resolves 3.2 mm per pixel (1280 px over
    ///   4.13 m); an ArUco centre, the mean of four sub-pixel corners of a marker moving
    ///   2-3 mm per frame (motion blur), is good to about 0.4 pixel;
    /// - heading 1 degree: the corners of a marker about 20 px wide, each good to ~0.25 px,
    ///   give its direction to atan(0.35 / 20), about 1 degree;
    /// - 1 frame in 100 lost, one frame (33 ms) from capture to the controller (USB capture
    ///   and detection, as `paper`);
    /// - velocity from the camera (the paper's abstract: "the position and velocity of the
    ///   neighbouring robots are obtained from a computer vision system"), through a
    ///   first-order filter of 0.04 s (1.2 frames). With a = 1 - exp(-dt / tau) the filtered
    ///   difference of white position noise has the standard deviation
    ///   (a / dt) sigma_p sqrt(2 / (2 - a)): 25 mm/s here, against 53 mm/s unfiltered. A
    ///   longer filter lags the formation's own motion by tau times its acceleration (up to
    ///   0.05 m/s^2 on set2's path), which the law turns into a position error of about
    ///   beta / alpha = 4.5 s times that velocity error: 0.1 s puts set2 at 11 mm for every
    ///   topology, above the paper's 6-10 mm. The filter and the position noise are the
    ///   values of the model chosen against the paper's figures (docs/experiments.md says how); the
    ///   others follow from its setup.
    pub const LAB: NoiseParams = NoiseParams {
        position_sigma_m: 1.25e-3,
        heading_sigma_deg: 1.0,
        drop_probability: 0.01,
        latency_frames: 1,
        velocity: VelocitySource::Camera,
        velocity_filter_s: 0.04,
    };
}

impl Default for NoiseParams {
    fn default() -> Self {
        NoiseParams::OFF
    }
}

/// One robot's camera reading errors for one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameNoise {
    /// error on the measured x, m
    pub dx: f64,
    /// error on the measured y, m
    pub dy: f64,
    /// error on the measured heading, rad
    pub dtheta: f64,
    /// the robot is missing from this frame
    pub dropped: bool,
}

/// The noise of every frame for every robot: `table[k * n + i]`.
pub fn realise(params: &NoiseParams, seed: u64, n: usize, samples: usize) -> Vec<FrameNoise> {
    let mut out = Vec::new();
    NoiseStream::new(params, seed, n).push(&mut out, samples);
    out
}

/// The camera's noise drawn frame by frame in [`realise`]'s order: a run streamed in
/// windows draws the same numbers as the whole table.
#[derive(Clone, Debug)]
pub struct NoiseStream {
    /// None: no noise (every frame perfect, none dropped)
    rng: Option<ChaCha8Rng>,
    normals: Normals,
    params: NoiseParams,
    n: usize,
}

impl NoiseStream {
    /// The stream of the experiment's `seed` for `n` robots, from its first frame. With no
    /// noise in `params` it draws nothing.
    pub fn new(params: &NoiseParams, seed: u64, n: usize) -> NoiseStream {
        // (`OFF` among them; the latency and the velocity source draw nothing)
        let silent = params.position_sigma_m == 0.0
            && params.heading_sigma_deg == 0.0
            && params.drop_probability == 0.0;
        NoiseStream {
            rng: (!silent).then(|| ChaCha8Rng::seed_from_u64(seed)),
            normals: Normals::default(),
            params: *params,
            n,
        }
    }

    /// Appends the noise of the next `samples` frames of every robot to `out`.
    pub fn push(&mut self, out: &mut Vec<FrameNoise>, samples: usize) {
        out.reserve_exact(samples * self.n);
        let Some(rng) = &mut self.rng else {
            out.resize(out.len() + samples * self.n, FrameNoise::default());
            return;
        };
        let sig_p = self.params.position_sigma_m;
        let sig_h = self.params.heading_sigma_deg.to_radians();
        for _ in 0..samples * self.n {
            // Always three normals and one uniform per frame, whatever the parameters, so that
            // changing one sigma leaves the other draws as they were.
            let g1 = self.normals.next(rng);
            let g2 = self.normals.next(rng);
            let g3 = self.normals.next(rng);
            let u = unit(rng);
            out.push(FrameNoise {
                dx: sig_p * g1,
                dy: sig_p * g2,
                dtheta: sig_h * g3,
                dropped: u < self.params.drop_probability,
            });
        }
    }
}

/// A camera's velocity estimate of one robot: the difference of its measured positions
/// between the last two frames it was seen in, over the time between them, through a
/// first-order low-pass filter of time constant tau, discretised exactly for a held input:
/// v <- v + (1 - exp(-gap dt / tau)) (raw - v). Until the robot's second frame it reports the
/// velocity it started with (the plan's, which a camera also starts from).
#[derive(Clone, Copy, Debug)]
pub struct CameraVelocity<R> {
    /// the last frame the robot was seen in, and its measured position
    last: Option<(usize, [R; MAX_DIMS])>,
    vel: [R; MAX_DIMS],
    /// the last gap's (frames, 1 / span, filter gain): nearly every frame has the gap of the
    /// one before, so the `exp` is computed once per change of gap, not once per frame
    step: (usize, f64, f64),
}

impl<R: Lane> CameraVelocity<R> {
    /// An estimate that reports `initial_velocity`, m/s, until the robot's second frame.
    pub fn new(initial_velocity: [R; MAX_DIMS]) -> Self {
        CameraVelocity {
            last: None,
            vel: initial_velocity,
            step: (usize::MAX, 0.0, 0.0),
        }
    }

    /// 1 / span and the filter's gain over a gap of `gap` frames.
    #[inline(always)]
    fn step(&mut self, gap: usize, dt: f64, tau: f64) -> (f64, f64) {
        if self.step.0 != gap {
            let span = gap as f64 * dt;
            let gain = if tau > 0.0 {
                1.0 - (-span / tau).exp()
            } else {
                1.0
            };
            self.step = (gap, 1.0 / span, gain);
        }
        (self.step.1, self.step.2)
    }

    /// Takes the robot's measured position in frame `kc` (frames come in order) and returns
    /// the filtered velocity. `dt` and `tau` are the plan's: the same at every call.
    #[inline(always)]
    pub fn update(
        &mut self,
        kc: usize,
        pos: &[R; MAX_DIMS],
        dims: usize,
        dt: f64,
        tau: f64,
    ) -> [R; MAX_DIMS] {
        if let Some((k0, p0)) = self.last {
            let (inv, gain) = self.step(kc - k0, dt, tau);
            let (inv, a) = (R::splat(inv), R::splat(gain));
            for d in 0..dims {
                let raw = (pos[d] - p0[d]) * inv;
                self.vel[d] = self.vel[d] + a * (raw - self.vel[d]);
            }
        }
        self.last = Some((kc, *pos));
        self.vel
    }
}

/// Uniform in [0, 1) with 53 random bits.
fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normals by Marsaglia's polar method (no trigonometry), two per accepted draw.
#[derive(Clone, Debug, Default)]
struct Normals {
    spare: Option<f64>,
}

impl Normals {
    fn next(&mut self, rng: &mut ChaCha8Rng) -> f64 {
        if let Some(x) = self.spare.take() {
            return x;
        }
        loop {
            let u = 2.0 * unit(rng) - 1.0;
            let v = 2.0 * unit(rng) - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = (-2.0 * s.ln() / s).sqrt();
                self.spare = Some(v * f);
                return u * f;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Equivalent mutants (cargo-mutants), which no test can kill: `u < drop_probability` made
    // `<=` in `NoiseStream::push` differs only when the uniform draw equals the probability exactly
    // (for p = 0: a draw of exactly 0, one in 2^53 frames); the polar method's `s < 1.0` made
    // `<=` differs only on a pair on the unit circle to the last bit (about one in 10^16
    // draws), where it returns 0 and its spare 0 instead of drawing again.

    /// Truth: sample moments of 40,000 draws; standard error of sigma is sigma/sqrt(2N) = 0.35%.
    #[test]
    fn noise_has_the_stated_moments_and_is_seeded() {
        let p = NoiseParams {
            position_sigma_m: 0.002,
            heading_sigma_deg: 1.0,
            drop_probability: 0.1,
            latency_frames: 0,
            ..NoiseParams::OFF
        };
        let t = realise(&p, 7, 4, 10_000);
        let n = t.len() as f64;
        let sd = |f: &dyn Fn(&FrameNoise) -> f64| {
            let m = t.iter().map(f).sum::<f64>() / n;
            (t.iter().map(|x| (f(x) - m).powi(2)).sum::<f64>() / n).sqrt()
        };
        assert!((sd(&|x| x.dx) / 0.002 - 1.0).abs() < 0.02);
        assert!((sd(&|x| x.dy) / 0.002 - 1.0).abs() < 0.02);
        assert!((sd(&|x| x.dtheta) / 1f64.to_radians() - 1.0).abs() < 0.02);
        let drops = t.iter().filter(|x| x.dropped).count() as f64 / n;
        assert!((drops - 0.1).abs() < 0.006); // 4 standard errors
        assert_eq!(t, realise(&p, 7, 4, 10_000));
        assert_ne!(t, realise(&p, 8, 4, 10_000));
    }

    /// Truth: the filtered difference of white position noise of standard deviation sigma,
    /// y_k = a sum_j (1 - a)^j (n_{k-j} - n_{k-j-1}) / dt, has the variance
    /// (a / dt)^2 sigma^2 (1 + a / (2 - a)) = (a / dt)^2 sigma^2 2 / (2 - a) (the sum
    /// written out term by term); with no filter (a = 1) that is 2 sigma^2 / dt^2. 40,000
    /// frames: standard error of the standard deviation about 1%.
    #[test]
    fn camera_velocity_noise_has_its_closed_form_spread() {
        let (sigma, dt) = (1.5e-3, 1.0 / 30.0);
        let p = NoiseParams {
            position_sigma_m: sigma,
            ..NoiseParams::OFF
        };
        let noise = realise(&p, 3, 1, 40_000);
        for tau in [0.0f64, 0.05, 0.1] {
            let a: f64 = if tau > 0.0 {
                1.0 - (-dt / tau).exp()
            } else {
                1.0
            };
            let want = a / dt * sigma * (2.0 / (2.0 - a)).sqrt();
            let mut est = CameraVelocity::<f64>::new([0.0; MAX_DIMS]);
            let v: Vec<f64> = noise
                .iter()
                .enumerate()
                .map(|(k, nz)| est.update(k, &[nz.dx, 0.0, 0.0, 0.0], 2, dt, tau)[0])
                .skip(100) // the filter's start
                .collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            assert!((sd / want - 1.0).abs() < 0.04, "tau {tau}: {sd} vs {want}");
        }
    }

    /// Truth: a robot moving at constant velocity c is measured exactly: the difference is c
    /// from the second frame on, a gap of dropped frames included (the difference spans it),
    /// and the filter then moves from the initial velocity v0 toward c by exp(-span / tau)
    /// per frame, the spans adding up: v_k - c = (v0 - c) exp(-k dt / tau) after frame k.
    #[test]
    fn camera_velocity_follows_a_constant_velocity_by_the_filter_law() {
        let (dt, tau, c, v0) = (0.1, 0.3, 0.2, 0.05);
        let mut est = CameraVelocity::<f64>::new([v0, 0.0, 0.0, 0.0]);
        assert_eq!(est.update(0, &[0.0; MAX_DIMS], 2, dt, tau)[0], v0);
        for k in [1usize, 2, 3, 6, 7] {
            // frames 4 and 5 dropped
            let got = est.update(k, &[c * k as f64 * dt, 0.0, 0.0, 0.0], 2, dt, tau)[0];
            let want = c + (v0 - c) * (-(k as f64) * dt / tau).exp();
            assert!((got - want).abs() < 1e-12, "frame {k}: {got} vs {want}");
        }
        let mut raw = CameraVelocity::<f64>::new([v0, 0.0, 0.0, 0.0]);
        raw.update(0, &[0.0; MAX_DIMS], 2, dt, 0.0);
        let got = raw.update(3, &[c * 3.0 * dt, 0.0, 0.0, 0.0], 2, dt, 0.0)[0];
        assert!((got - c).abs() < 1e-12, "no filter: the difference itself");
    }
}
