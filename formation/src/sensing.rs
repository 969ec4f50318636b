//! The sensing model: what an overhead camera tells each robot's controller.
//!
//! The paper blames its errors on camera noise, above all heading noise that enters omega
//! through the division by v in (34). The model: Gaussian noise on the measured position
//! (each axis) and heading, frames dropped at random (a robot not seen in a frame gets no new
//! command and its neighbours treat its link as missing for that sample), and a latency of a
//! whole number of frames. All draws come from one ChaCha8 stream seeded by the experiment's
//! seed, drawn in a fixed order that does not depend on the state, so a run is reproducible to
//! the bit and every gain combination of a sweep sees the same camera.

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
}

impl NoiseParams {
    pub const OFF: NoiseParams = NoiseParams {
        position_sigma_m: 0.0,
        heading_sigma_deg: 0.0,
        drop_probability: 0.0,
        latency_frames: 0,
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
    };

    pub fn is_off(&self) -> bool {
        *self == NoiseParams::OFF
    }
}

impl Default for NoiseParams {
    fn default() -> Self {
        NoiseParams::OFF
    }
}

/// One robot's camera reading errors for one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameNoise {
    pub dx: f64,
    pub dy: f64,
    pub dtheta: f64,
    pub dropped: bool,
}

/// The noise of every frame for every robot: `table[k * n + i]`.
pub fn realise(params: &NoiseParams, seed: u64, n: usize, samples: usize) -> Vec<FrameNoise> {
    if params.is_off()
        || params.position_sigma_m == 0.0
            && params.heading_sigma_deg == 0.0
            && params.drop_probability == 0.0
    {
        return vec![FrameNoise::default(); n * samples];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normals = Normals::default();
    let sig_p = params.position_sigma_m;
    let sig_h = params.heading_sigma_deg.to_radians();
    let mut out = Vec::with_capacity(n * samples);
    for _ in 0..samples * n {
        // Always three normals and one uniform per frame, whatever the parameters, so that
        // changing one sigma leaves the other draws as they were.
        let g1 = normals.next(&mut rng);
        let g2 = normals.next(&mut rng);
        let g3 = normals.next(&mut rng);
        let u = unit(&mut rng);
        out.push(FrameNoise {
            dx: sig_p * g1,
            dy: sig_p * g2,
            dtheta: sig_h * g3,
            dropped: u < params.drop_probability,
        });
    }
    out
}

/// Uniform in [0, 1) with 53 random bits.
fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normals by Marsaglia's polar method (no trigonometry), two per accepted draw.
#[derive(Default)]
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

    /// Truth: sample moments of 40,000 draws; standard error of sigma is sigma/sqrt(2N) = 0.35%.
    #[test]
    fn noise_has_the_stated_moments_and_is_seeded() {
        let p = NoiseParams {
            position_sigma_m: 0.002,
            heading_sigma_deg: 1.0,
            drop_probability: 0.1,
            latency_frames: 0,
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
}
