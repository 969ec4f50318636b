//! Sampled-data stability: the closed loop as the lab runs it (a sample every dt, the
//! camera's frames `latency` samples old, the velocity from the camera's filter or the
//! encoders, commands acting `command latency` samples after they were computed, wheels that
//! lag their command), linearised, one Laplacian mode at a time.
//!
//! The continuous-time check (eq. 11, `stability.rs`) says nothing of the sampling or of the
//! delays. Here the error of each mode of L obeys a linear recurrence x_{k+1} = A(mu) x_k, and
//! the loop is stable iff every A(mu) has spectral radius below 1 (mu over the eigenvalues
//! of L; mu = 0 is the tracking part).
//!
//! The linearisation, per axis (the choice the paper leaves open, written down):
//! - double integrator: exactly the kernel's plant (acceleration held over the sample);
//! - DDR: the motion along the heading, which the kernel follows exactly when the formation
//!   moves straight and the errors lie along the motion (omega = 0): the agent integrates
//!   its acceleration into a speed command (v_cmd += a dt, acting over the sample it was
//!   computed in), each wheel follows its command with the first-order lag (the sample's
//!   mean speed moves the robot), the encoders report that mean. Across the heading the map
//!   (34) turns the velocity instead; that direction is not modelled here.
//!
//! The recurrence's matrix is built by applying one sample of the loop ([`step`]) to each
//! unit state vector, so the matrix and the loop cannot disagree.

use crate::experiment::PlantKind;
use crate::sensing::VelocitySource;
use crate::stability::{eigenvalues, Gains};
use nalgebra::{Complex, DMatrix};

/// The sampled loop's settings: what the experiment says of sampling, sensing and robots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledLoop {
    /// the robots' model: DDR or double integrator
    pub plant: PlantKind,
    /// the sample period, s
    pub dt: f64,
    /// camera: frames between capture and use
    pub latency: usize,
    /// where the controller's velocity comes from: the encoders or the camera
    pub velocity: VelocitySource,
    /// camera velocity: the time constant of its low-pass filter, s (0: none)
    pub velocity_filter_s: f64,
    /// radio: samples between a command and its robot acting on it
    pub command_latency: usize,
    /// DDR: the wheels' first-order time constant, s
    pub wheel_lag_s: f64,
}

impl SampledLoop {
    /// The loop of experiment `exp`: its sample rate, its `[noise]` and its `[robot]`.
    pub fn of(exp: &crate::experiment::Experiment) -> SampledLoop {
        SampledLoop {
            plant: exp.plant,
            dt: 1.0 / exp.rate_hz,
            latency: exp.noise.latency_frames,
            velocity: exp.noise.velocity,
            velocity_filter_s: exp.noise.velocity_filter_s,
            command_latency: exp.robot.command_latency_frames,
            wheel_lag_s: exp.robot.wheel_lag_s,
        }
    }

    /// Where each part of the state sits in the state vector.
    fn layout(&self) -> Layout {
        let (l, d) = (self.latency, self.command_latency);
        // p, v (DI velocity / DDR wheel speed at the sample's end), vlast (DDR encoder), vf
        // (camera filter), vc (DDR speed command), then the histories
        Layout {
            hist: 5,
            enc: 5 + l + 1,
            pipe: 5 + 2 * l + 1,
            len: 5 + 2 * l + 1 + d,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Layout {
    /// positions of the last l + 1 samples: hist + j holds p_{k-1-j}
    hist: usize,
    /// encoder velocities of the last l samples: enc + j holds venc_{k-1-j}
    enc: usize,
    /// commands sent at the last d samples: pipe + j holds the one of k-1-j
    pipe: usize,
    len: usize,
}

const P: usize = 0;
const V: usize = 1;
const VLAST: usize = 2;
const VF: usize = 3;
const VC: usize = 4;

type C = Complex<f64>;

/// One sample of the linearised loop for the Laplacian eigenvalue `mu`: the state at k to
/// the state at k + 1 (errors against the reference; its feedforward cancels).
pub fn step(s: &SampledLoop, g: &Gains, mu: C, x: &[C]) -> Vec<C> {
    let lay = s.layout();
    let (l, d, dt) = (s.latency, s.command_latency, s.dt);
    // 1, 2. capture now; the frame captured at k - l, as the agent measures it
    let venc_now = match s.plant {
        PlantKind::Ddr => x[VLAST],
        PlantKind::DoubleIntegrator => x[V],
    };
    let (pm, vm, vf) = measure(s, &lay, x, venc_now);
    // 3. the law of mode mu (eq. 2-4 with L replaced by mu)
    let u = -(pm * (g.alpha + g.gamma * mu)) - vm * (g.beta + g.delta * mu);
    // 4. the agent's command, and the one the radio delivers now
    let mut vc = x[VC];
    let sent = match s.plant {
        PlantKind::Ddr => {
            vc += u * dt;
            vc
        }
        PlantKind::DoubleIntegrator => u,
    };
    let acting = if d == 0 { sent } else { x[lay.pipe + d - 1] };
    // 5. the plant
    let mut y = vec![C::new(0.0, 0.0); lay.len];
    plant(s, x, acting, &mut y);
    // (a state the loop does not use goes to 0, so that it adds no eigenvalue of modulus 1)
    if s.velocity == VelocitySource::Camera {
        y[VF] = vf;
    }
    if s.plant == PlantKind::Ddr {
        y[VC] = vc;
    }
    // 6. the histories move on by one sample
    y[lay.hist] = x[P];
    for j in 1..=l {
        y[lay.hist + j] = x[lay.hist + j - 1];
    }
    if l > 0 {
        y[lay.enc] = venc_now;
        for j in 1..l {
            y[lay.enc + j] = x[lay.enc + j - 1];
        }
    }
    if d > 0 {
        y[lay.pipe] = sent;
        for j in 1..d {
            y[lay.pipe + j] = x[lay.pipe + j - 1];
        }
    }
    y
}

/// What the agent measures at sample k: the position of the frame captured at k - l, its
/// velocity (the camera's filter updated with that frame, or the encoders' reading of then),
/// and the filter's new state.
fn measure(s: &SampledLoop, lay: &Layout, x: &[C], venc_now: C) -> (C, C, C) {
    let l = s.latency;
    let pm = if l == 0 { x[P] } else { x[lay.hist + l - 1] };
    let before = x[lay.hist + l];
    match s.velocity {
        VelocitySource::Camera => {
            let a = if s.velocity_filter_s > 0.0 {
                1.0 - (-s.dt / s.velocity_filter_s).exp()
            } else {
                1.0
            };
            let vf = x[VF] + (((pm - before) / s.dt) - x[VF]) * a;
            (pm, vf, vf)
        }
        VelocitySource::Encoder => {
            let vm = if l == 0 { venc_now } else { x[lay.enc + l - 1] };
            (pm, vm, x[VF])
        }
    }
}

/// The plant over one sample under the command `acting`: position, velocity (DDR: the
/// wheels' lagged speed, whose mean over the sample moves the robot and is what the encoders
/// report).
fn plant(s: &SampledLoop, x: &[C], acting: C, y: &mut [C]) {
    let dt = s.dt;
    match s.plant {
        PlantKind::Ddr => {
            let (end, mean) = match s.wheel_lag_s > 0.0 {
                true => {
                    let e = (-dt / s.wheel_lag_s).exp();
                    (e, s.wheel_lag_s / dt * (1.0 - e))
                }
                false => (0.0, 0.0),
            };
            let vmean = acting + (x[V] - acting) * mean;
            y[V] = acting + (x[V] - acting) * end;
            y[P] = x[P] + vmean * dt;
            y[VLAST] = vmean;
        }
        PlantKind::DoubleIntegrator => {
            y[P] = x[P] + x[V] * dt + acting * (0.5 * dt * dt);
            y[V] = x[V] + acting * dt;
        }
    }
}

/// The recurrence's matrix A(mu), column j = `step` of the unit vector j.
pub fn recurrence(s: &SampledLoop, g: &Gains, mu: C) -> DMatrix<C> {
    let n = s.layout().len;
    let mut a = DMatrix::from_element(n, n, C::new(0.0, 0.0));
    let mut unit = vec![C::new(0.0, 0.0); n];
    for j in 0..n {
        unit[j] = C::new(1.0, 0.0);
        let col = step(s, g, mu, &unit);
        unit[j] = C::new(0.0, 0.0);
        for (i, v) in col.into_iter().enumerate() {
            a[(i, j)] = v;
        }
    }
    a
}

/// The spectral radius of A(mu): the error of that mode shrinks (or grows) by about this
/// factor per sample. A complex matrix is embedded as the real [[Re, -Im], [Im, Re]], whose
/// eigenvalues are those of A and of its conjugate (the same moduli).
pub fn spectral_radius(s: &SampledLoop, g: &Gains, mu: C) -> f64 {
    let a = recurrence(s, g, mu);
    let n = a.nrows();
    let real = if a.iter().all(|z| z.im == 0.0) {
        a.map(|z| z.re)
    } else {
        DMatrix::from_fn(2 * n, 2 * n, |i, j| {
            let z = a[(i % n, j % n)];
            match (i < n, j < n) {
                (true, true) | (false, false) => z.re,
                (true, false) => -z.im,
                (false, true) => z.im,
            }
        })
    };
    eigenvalues(&real)
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The distinct eigenvalues mu of a Laplacian, the modes of the loop: a symmetric L (an
/// undirected graph) by the symmetric eigensolver (real, exact multiplicities), any other by
/// the real Schur form. Imaginary parts below 1e-12 of the scale are rounding and dropped, as
/// are a symmetric L's eigenvalues that close to 0 (its consensus-free mode is 0 exactly);
/// eigenvalues within 1e-9 of each other are one mode.
pub fn laplacian_modes(l: &DMatrix<f64>) -> Vec<C> {
    let scale = l.amax().max(1.0);
    let mut mus: Vec<C> = if l == &l.transpose() {
        l.clone()
            .symmetric_eigenvalues()
            .iter()
            .map(|&x| C::new(if x.abs() < 1e-12 * scale { 0.0 } else { x }, 0.0))
            .collect()
    } else {
        eigenvalues(l)
            .into_iter()
            .map(|z| match z.im.abs() < 1e-12 * scale {
                true => C::new(z.re, 0.0),
                false => z,
            })
            .collect()
    };
    let mut distinct: Vec<C> = Vec::new();
    mus.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    for mu in mus {
        if distinct
            .last()
            .is_none_or(|d| (d - mu).norm() > 1e-9 * scale)
        {
            distinct.push(mu);
        }
    }
    distinct
}

/// The largest spectral radius over the Laplacian's eigenvalues (the loop's).
pub fn loop_radius(s: &SampledLoop, g: &Gains, laplacian_eigs: &[C]) -> f64 {
    laplacian_eigs
        .iter()
        .map(|&mu| spectral_radius(s, g, mu))
        .fold(0.0, f64::max)
}

/// The delay margin in frames: the largest camera latency L such that the loop is stable for
/// every latency 0..=L (the other settings as given); None when even L = 0 is unstable,
/// `Err(max)` when it is still stable at `max`.
pub fn delay_margin(
    s: &SampledLoop,
    g: &Gains,
    laplacian_eigs: &[C],
    max: usize,
) -> Result<Option<usize>, usize> {
    let mut last = None;
    for l in 0..=max {
        let at = SampledLoop { latency: l, ..*s };
        if loop_radius(&at, g, laplacian_eigs) >= 1.0 {
            return Ok(last);
        }
        last = Some(l);
    }
    Err(max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: a velocity filter of 0 s is no filter, also written -0 (which the experiment
    /// file's bound, 0 to 10 s inclusive, takes): the recurrence is the unfiltered one, bit
    /// for bit, and finite.
    #[test]
    fn a_filter_of_minus_zero_seconds_is_no_filter() {
        let at = |tau: f64| {
            let s = SampledLoop {
                plant: PlantKind::Ddr,
                dt: 1.0 / 30.0,
                latency: 1,
                velocity: VelocitySource::Camera,
                velocity_filter_s: tau,
                command_latency: 1,
                wheel_lag_s: 0.0,
            };
            recurrence(&s, &Gains::PAPER, C::new(2.0, 0.0))
        };
        let (zero, minus) = (at(0.0), at(-0.0));
        assert!(zero.iter().all(|z| z.re.is_finite() && z.im.is_finite()));
        assert!(zero
            .iter()
            .zip(minus.iter())
            .all(|(a, b)| a.re.to_bits() == b.re.to_bits() && a.im.to_bits() == b.im.to_bits()));
    }

    /// A DDR loop whose real Schur form keeps a 2x2 block with real roots (full graph,
    /// 4 frames of camera latency): nalgebra's reading of it gave NaN, which
    /// `stability::eigenvalues` sorted into a panic. Truth: every eigenvalue is finite and
    /// A's characteristic polynomial vanishes there (det(A - z I) ~ 0 relative to the
    /// product of the matrix's scale).
    #[test]
    fn every_eigenvalue_of_a_recurrence_is_finite_and_a_root() {
        let s = SampledLoop {
            plant: PlantKind::Ddr,
            dt: 1.0 / 30.0,
            latency: 4,
            velocity: VelocitySource::Camera,
            velocity_filter_s: 0.05,
            command_latency: 1,
            wheel_lag_s: 0.1,
        };
        let g = Gains {
            delta: 2.0,
            ..Gains::PAPER
        };
        for mu in [0.0, 4.0] {
            let a = recurrence(&s, &g, C::new(mu, 0.0)).map(|z| z.re);
            let ev = eigenvalues(&a);
            assert!(
                ev.iter().all(|z| z.re.is_finite() && z.im.is_finite()),
                "{ev:?}"
            );
            let n = a.nrows();
            for z in &ev {
                let m = a.map(|x| C::new(x, 0.0)) - DMatrix::<C>::identity(n, n) * *z;
                let det = m.determinant().norm();
                assert!(det < 1e-6, "mu {mu}: det(A - {z} I) = {det}");
            }
        }
        assert!(spectral_radius(&s, &g, C::new(4.0, 0.0)) > 1.0);
    }

    /// Truth: Gelfand's formula, rho(A) = lim ||A^k||^(1/k), by repeated squaring of the
    /// complex matrix itself (k = 2^14), against the real embedding `spectral_radius` uses
    /// for a complex mu (a directed graph's: the 3-cycle's 1.5 + 0.866i), stable and not.
    #[test]
    fn the_spectral_radius_of_a_complex_mode_is_gelfands() {
        let gelfand = |a: &DMatrix<C>| {
            let (mut m, mut log) = (a.clone(), 0.0f64);
            for _ in 0..14 {
                m = &m * &m;
                let r = m.norm();
                m /= C::new(r, 0.0);
                log = 2.0 * log + r.ln();
            }
            // after s squarings m = A^(2^s) / ||A^(2^s)|| and log = ln ||A^(2^s)||
            (log / (1u64 << 14) as f64).exp()
        };
        let g = Gains {
            delta: 2.0,
            ..Gains::PAPER
        };
        let mu = C::new(1.5, 0.75f64.sqrt());
        for plant in [PlantKind::DoubleIntegrator, PlantKind::Ddr] {
            for latency in [1, 5] {
                let s = SampledLoop {
                    plant,
                    dt: 1.0 / 30.0,
                    latency,
                    velocity: VelocitySource::Camera,
                    velocity_filter_s: 0.05,
                    command_latency: 1,
                    wheel_lag_s: 0.1,
                };
                let want = gelfand(&recurrence(&s, &g, mu));
                let got = spectral_radius(&s, &g, mu);
                assert!(
                    (got - want).abs() < 2e-3,
                    "{plant:?} {latency}: {got} vs {want}"
                );
            }
        }
    }
}
