//! The closed loop, sample by sample: camera -> error -> control law -> plant command ->
//! plant. One kernel, generic over [`Lane`]: `simulate` runs it with `f64`, the gain sweep
//! with [`crate::lane::Lanes`] (one gain combination per lane), so both compute one model.
//!
//! One sample k (t_k = k / rate):
//! 1. the camera captures every robot's true pose (kept `latency` frames in a ring);
//! 2. each robot seen in the frame captured at k - latency measures its pose (plus noise),
//!    its errors e_i, de_i against the reference at that frame's time (eq. 5, 6);
//! 3. each seen robot applies its control law with the errors of its current neighbours that
//!    were seen too (a neighbour not seen is a missing link, a_ij = 0, for that sample);
//! 4. DDR: the map (34) gives (a, omega), the agent integrates a into its speed command, the
//!    wheels (35) are limited; a robot not seen keeps its previous command;
//! 5. the plant moves over [t_k, t_k+1) under the held command; a perturbed robot (42) is
//!    held still.
//!
//! Metrics use the true pose against the reference at t_k.

// Loops index robots are indexed across several parallel arrays (state, scratch, plan tables).
#![allow(clippy::needless_range_loop)]
use crate::experiment::{ControllerKind, Experiment, Initial, PlantKind, RenParams};
use crate::lane::Lane;
use crate::plant::{
    body_speeds, double_integrator_exact, dynamic_extension, limit_wheels, unicycle_exact,
    wheel_speeds, RobotParams,
};
use crate::reference::{Desired, Vector, MAX_DIMS};
use crate::sensing::{realise, FrameNoise};
use crate::stability::Gains;

/// Everything every lane of a run shares, computed once.
#[derive(Clone, Debug)]
pub struct Plan {
    pub n: usize,
    pub dims: usize,
    pub samples: usize,
    pub rate_hz: f64,
    pub dt: f64,
    pub plant: PlantKind,
    pub controller: ControllerKind,
    pub robot: RobotParams,
    pub ren: RenParams,
    /// reference of robot i at t_k: `desired[k * n + i]`
    pub desired: Vec<Desired>,
    /// centre velocity and acceleration at t_k (Ren's reference v_r, a_r)
    pub centre_motion: Vec<(Vector, Vector)>,
    /// the camera's error on the frame captured at k: `noise[k * n + i]`
    pub noise: Vec<FrameNoise>,
    pub latency: usize,
    /// robot i held still over [t_k, t_k+1): `held[k * n + i]`
    pub held: Vec<bool>,
    pub segment_of_sample: Vec<u32>,
    /// per topology segment, per robot: in-neighbours (j, a_ij) in ascending j
    pub neighbours: Vec<Vec<Vec<(usize, f64)>>>,
    pub initial: Vec<Initial>,
    /// |omega dt / 2| <= pi/4 is guaranteed by the wheel limit (see `unicycle_exact`)
    pub small_turns: bool,
}

impl Plan {
    pub fn new(exp: &Experiment) -> Plan {
        let (n, k_max) = (exp.n, exp.samples);
        let dt = 1.0 / exp.rate_hz;
        let mut desired = vec![Desired::default(); n * k_max];
        let mut centre_motion = Vec::with_capacity(k_max);
        let mut held = vec![false; n * k_max];
        let mut segment_of_sample = Vec::with_capacity(k_max);
        for k in 0..k_max {
            let t = sample_time(k, exp.rate_hz);
            exp.reference
                .desired_all(t, &mut desired[k * n..(k + 1) * n]);
            let (_, dc, ddc) = exp.reference.centre(t);
            centre_motion.push((dc, ddc));
            for p in &exp.perturbations {
                if p.start_s < t && t < p.end_s {
                    held[k * n + p.robot] = true;
                }
            }
            segment_of_sample.push(exp.schedule.segment_at_sample(k, exp.rate_hz) as u32);
        }
        let r = &exp.robot;
        // Clamped wheels bound |omega| by 2 R w_max / L.
        let max_half_turn = r.wheel_radius * r.max_wheel_speed / r.axle_length * dt;
        Plan {
            n,
            dims: exp.dims,
            samples: k_max,
            rate_hz: exp.rate_hz,
            dt,
            plant: exp.plant,
            controller: exp.controller,
            robot: exp.robot,
            ren: exp.ren,
            desired,
            centre_motion,
            noise: realise(&exp.noise, exp.seed, n, k_max),
            latency: exp.noise.latency_frames,
            held,
            segment_of_sample,
            neighbours: exp
                .schedule
                .segments
                .iter()
                .map(|s| s.topology.neighbours(n))
                .collect(),
            initial: exp.initial.clone(),
            small_turns: max_half_turn <= std::f64::consts::FRAC_PI_4,
        }
    }

    /// Whether robot i's controller gets a frame at sample k.
    #[inline(always)]
    pub fn seen(&self, k: usize, i: usize) -> bool {
        k >= self.latency && !self.noise[(k - self.latency) * self.n + i].dropped
    }
}

/// t_k = k / rate: computed from the index, never accumulated.
pub fn sample_time(k: usize, rate_hz: f64) -> f64 {
    k as f64 / rate_hz
}

/// The gains, one value per lane.
#[derive(Clone, Copy, Debug)]
pub struct LaneGains<R> {
    pub alpha: R,
    pub beta: R,
    pub gamma: R,
    pub delta: R,
}

impl LaneGains<f64> {
    pub fn of(g: &Gains) -> Self {
        LaneGains {
            alpha: g.alpha,
            beta: g.beta,
            gamma: g.gamma,
            delta: g.delta,
        }
    }
}

/// What the camera sees of one robot (true state).
#[derive(Clone, Copy, Debug)]
struct Snapshot<R> {
    pos: [R; MAX_DIMS],
    vel: [R; MAX_DIMS],
    th: R,
    v: R,
}

/// One robot: its true state (plant) and its controller's state (agent).
#[derive(Clone, Copy, Debug)]
struct Robot<R: Lane> {
    pos: [R; MAX_DIMS],
    /// true velocity (double integrator)
    vel: [R; MAX_DIMS],
    /// DDR true heading and speed over the last interval (what the wheel encoders report)
    th: R,
    v: R,
    /// agent: the integrated speed command and the last turn rate
    v_cmd: R,
    omega: R,
    /// wheel command held until the next one
    wl: R,
    wr: R,
    saturated: R::Mask,
    /// last commanded planar acceleration (held by a double integrator; Ren's a_j)
    u: [R; MAX_DIMS],
}

/// One robot at one sample, as recorded.
#[derive(Clone, Copy, Debug)]
pub struct RobotSample<R> {
    pub pos: [R; MAX_DIMS],
    pub vel: [R; MAX_DIMS],
    pub th: R,
    pub v: R,
    /// true position error against the reference at t_k (metrics)
    pub err: [R; MAX_DIMS],
    /// true velocity error
    pub derr: [R; MAX_DIMS],
    pub err_norm: R,
    /// commanded acceleration in force (new if `seen`, else held)
    pub u: [R; MAX_DIMS],
    pub omega: R,
    pub wl: R,
    pub wr: R,
    /// 1.0 where the wheel command in force hit the limit
    pub saturated: R,
    pub seen: bool,
}

/// Per-lane outcome of one sample.
#[derive(Clone, Copy, Debug)]
pub struct StepOut<R> {
    /// (1/n) sum_i ||e_i||: the summand of eq. 39
    pub mean_err: R,
    /// 1.0 where some robot's wheels are at the limit
    pub any_saturated: R,
}

/// The state of one run, or of one bundle of runs that differ only in their gains.
pub struct Batch<'p, R: Lane> {
    plan: &'p Plan,
    gains: LaneGains<R>,
    robots: Vec<Robot<R>>,
    /// ring of the last `latency + 1` captures: `history[slot * n + i]`
    history: Vec<Snapshot<R>>,
    scratch_e: Vec<[R; MAX_DIMS]>,
    scratch_de: Vec<[R; MAX_DIMS]>,
    scratch_vm: Vec<[R; MAX_DIMS]>,
    scratch_cs: Vec<(R, R)>,
    scratch_u: Vec<[R; MAX_DIMS]>,
    /// samples each robot spent with its wheels at the limit
    pub saturated_samples: Vec<R>,
    pub k: usize,
}

impl<'p, R: Lane> Batch<'p, R> {
    pub fn new(plan: &'p Plan, gains: LaneGains<R>) -> Self {
        let z = R::splat(0.0);
        let zero = [z; MAX_DIMS];
        let robots = plan
            .initial
            .iter()
            .map(|ini| {
                let mut pos = zero;
                let mut vel = zero;
                for d in 0..plan.dims {
                    pos[d] = R::splat(ini.position[d]);
                    vel[d] = R::splat(ini.velocity[d]);
                }
                let (wl, wr) = wheel_speeds(ini.speed, 0.0, &plan.robot);
                Robot {
                    pos,
                    vel,
                    th: R::splat(ini.heading),
                    v: R::splat(ini.speed),
                    v_cmd: R::splat(ini.speed),
                    omega: z,
                    wl: R::splat(wl),
                    wr: R::splat(wr),
                    saturated: z.lt(z),
                    u: zero,
                }
            })
            .collect();
        let n = plan.n;
        let snap = Snapshot {
            pos: zero,
            vel: zero,
            th: z,
            v: z,
        };
        Batch {
            plan,
            gains,
            robots,
            history: vec![snap; n * (plan.latency + 1)],
            scratch_e: vec![zero; n],
            scratch_de: vec![zero; n],
            scratch_vm: vec![zero; n],
            scratch_cs: vec![(z, z); n],
            scratch_u: vec![zero; n],
            saturated_samples: vec![z; n],
            k: 0,
        }
    }

    /// Advances one sample. With `RECORD`, fills `out[i]` for every robot (`out` may be empty
    /// otherwise).
    #[inline(always)]
    pub fn step<const RECORD: bool>(&mut self, out: &mut [RobotSample<R>]) -> StepOut<R> {
        let p = self.plan;
        let (n, dims, k, dt) = (p.n, p.dims, self.k, p.dt);
        let ddr = p.plant == PlantKind::Ddr;
        let z = R::splat(0.0);
        let ring = p.latency + 1;

        // 1. capture
        for i in 0..n {
            let r = &self.robots[i];
            self.history[(k % ring) * n + i] = Snapshot {
                pos: r.pos,
                vel: r.vel,
                th: r.th,
                v: r.v,
            };
        }
        // 2. measure and compute errors (eq. 5, 6)
        let kc = k.wrapping_sub(p.latency);
        for i in 0..n {
            if !p.seen(k, i) {
                continue;
            }
            let snap = self.history[(kc % ring) * n + i];
            let noise = p.noise[kc * n + i];
            let des = &p.desired[kc * n + i];
            let mut pm = snap.pos;
            pm[0] = pm[0] + R::splat(noise.dx);
            pm[1] = pm[1] + R::splat(noise.dy);
            let mut vm = snap.vel;
            if ddr {
                let (s, c) = (snap.th + R::splat(noise.dtheta)).sin_cos();
                self.scratch_cs[i] = (c, s);
                vm[0] = snap.v * c;
                vm[1] = snap.v * s;
            }
            for d in 0..dims {
                self.scratch_e[i][d] = pm[d] - R::splat(des.pos[d]);
                self.scratch_de[i][d] = vm[d] - R::splat(des.vel[d]);
            }
            self.scratch_vm[i] = vm;
        }
        // 3. control law
        let nbrs = &p.neighbours[p.segment_of_sample[k] as usize];
        let g = self.gains;
        for i in 0..n {
            if !p.seen(k, i) {
                continue;
            }
            let (e, de) = (self.scratch_e[i], self.scratch_de[i]);
            let des = &p.desired[kc * n + i];
            let mut u = [z; MAX_DIMS];
            match p.controller {
                ControllerKind::Proposed | ControllerKind::Tracking => {
                    for d in 0..dims {
                        // eq. 4: the consensus term, summed in ascending j
                        let mut cons = z;
                        for &(j, w) in &nbrs[i] {
                            if p.seen(k, j) {
                                let ej = self.scratch_e[j][d];
                                let dej = self.scratch_de[j][d];
                                cons = cons
                                    + R::splat(w)
                                        * (g.gamma * (e[d] - ej) + g.delta * (de[d] - dej));
                            }
                        }
                        // eq. 2, 3, 8
                        u[d] = R::splat(des.acc[d]) - g.beta * de[d] - g.alpha * e[d] - cons;
                    }
                }
                ControllerKind::Ren => {
                    // eq. 43 as in SPEC.md: with xi_iD = c + delta_i, (q_i - delta_i) - q_r = e_i
                    // and (q_i - delta_i) - (q_j - delta_j) = e_i - e_j. a_j is neighbour j's
                    // acceleration of the previous sample (the latest it can have broadcast).
                    let ren = p.ren;
                    let (dc, ddc) = p.centre_motion[kc];
                    let vi = self.scratch_vm[i];
                    let (g0, g1, gr) = (
                        R::splat(ren.gamma0),
                        R::splat(ren.gamma1),
                        R::splat(ren.reference_gain),
                    );
                    let mut k_i = ren.reference_gain;
                    for &(j, w) in &nbrs[i] {
                        if p.seen(k, j) {
                            k_i += w;
                        }
                    }
                    for d in 0..dims {
                        let mut sum = z;
                        for &(j, w) in &nbrs[i] {
                            if p.seen(k, j) {
                                let term = self.robots[j].u[d]
                                    - g0 * (e[d] - self.scratch_e[j][d])
                                    - g1 * (vi[d] - self.scratch_vm[j][d]);
                                sum = sum + R::splat(w) * term;
                            }
                        }
                        sum = sum
                            + gr * (R::splat(ddc[d]) - g0 * e[d] - g1 * (vi[d] - R::splat(dc[d])));
                        u[d] = if k_i > 0.0 { sum / R::splat(k_i) } else { z };
                    }
                }
            }
            self.scratch_u[i] = u;
        }
        // 4. plant commands
        for i in 0..n {
            if !p.seen(k, i) {
                continue;
            }
            let u = self.scratch_u[i];
            let r = &mut self.robots[i];
            r.u = u;
            if ddr {
                let (c, s) = self.scratch_cs[i];
                let (a, omega) = dynamic_extension(u[0], u[1], c, s, r.v_cmd, p.robot.min_speed);
                r.v_cmd = r.v_cmd + a * R::splat(dt);
                r.omega = omega;
                let (wl, wr) = wheel_speeds(r.v_cmd, omega, &p.robot);
                let (wl, wr, sat) = limit_wheels(wl, wr, &p.robot);
                r.wl = wl;
                r.wr = wr;
                r.saturated = sat;
            }
        }
        // 5. metrics against the reference at t_k, and the record
        let mut sum_norm = z;
        let mut any_sat = z.lt(z);
        for i in 0..n {
            let r = &self.robots[i];
            let des = &p.desired[k * n + i];
            let mut sq = z;
            let mut err = [z; MAX_DIMS];
            for d in 0..dims {
                err[d] = r.pos[d] - R::splat(des.pos[d]);
                sq = sq + err[d] * err[d];
            }
            let norm = sq.sqrt();
            sum_norm = sum_norm + norm;
            if ddr {
                any_sat = R::mask_or(any_sat, r.saturated);
                self.saturated_samples[i] =
                    self.saturated_samples[i] + R::mask_to_unit(r.saturated);
            }
            if RECORD {
                let mut vel = r.vel;
                if ddr {
                    let (s, c) = r.th.sin_cos();
                    vel[0] = r.v * c;
                    vel[1] = r.v * s;
                }
                let mut derr = [z; MAX_DIMS];
                for d in 0..dims {
                    derr[d] = vel[d] - R::splat(des.vel[d]);
                }
                out[i] = RobotSample {
                    pos: r.pos,
                    vel,
                    th: r.th,
                    v: r.v,
                    err,
                    derr,
                    err_norm: norm,
                    u: r.u,
                    omega: r.omega,
                    wl: r.wl,
                    wr: r.wr,
                    saturated: if ddr { R::mask_to_unit(r.saturated) } else { z },
                    seen: p.seen(k, i),
                };
            }
        }
        // 6. the plant moves under the held command
        for i in 0..n {
            let held = p.held[k * n + i];
            let r = &mut self.robots[i];
            if ddr {
                if held {
                    r.v = z;
                } else {
                    let (v, w) = body_speeds(r.wl, r.wr, &p.robot);
                    let (x, y, th) =
                        unicycle_exact(r.pos[0], r.pos[1], r.th, v, w, dt, p.small_turns);
                    r.pos[0] = x;
                    r.pos[1] = y;
                    r.th = th;
                    r.v = v;
                }
            } else if held {
                r.vel = [z; MAX_DIMS];
            } else {
                for d in 0..dims {
                    let (x, v) = double_integrator_exact(r.pos[d], r.vel[d], r.u[d], dt);
                    r.pos[d] = x;
                    r.vel[d] = v;
                }
            }
        }
        self.k += 1;
        StepOut {
            mean_err: sum_norm / R::splat(n as f64),
            any_saturated: R::mask_to_unit(any_sat),
        }
    }
}

/// A whole run, recorded: `samples[k * n + i]`.
pub struct Record {
    pub n: usize,
    pub dims: usize,
    pub rate_hz: f64,
    pub samples: Vec<RobotSample<f64>>,
    pub saturated_samples: Vec<f64>,
    pub any_saturated_samples: f64,
}

impl Record {
    pub fn time(&self, k: usize) -> f64 {
        sample_time(k, self.rate_hz)
    }
    pub fn len(&self) -> usize {
        self.samples.len() / self.n
    }
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
    pub fn at(&self, k: usize) -> &[RobotSample<f64>] {
        &self.samples[k * self.n..(k + 1) * self.n]
    }
}

/// Runs an experiment in process.
pub fn simulate(exp: &Experiment) -> Record {
    let plan = Plan::new(exp);
    simulate_plan(&plan, &LaneGains::of(&exp.gains))
}

pub fn simulate_plan(plan: &Plan, gains: &LaneGains<f64>) -> Record {
    let n = plan.n;
    let empty = RobotSample {
        pos: [0.0; MAX_DIMS],
        vel: [0.0; MAX_DIMS],
        th: 0.0,
        v: 0.0,
        err: [0.0; MAX_DIMS],
        derr: [0.0; MAX_DIMS],
        err_norm: 0.0,
        u: [0.0; MAX_DIMS],
        omega: 0.0,
        wl: 0.0,
        wr: 0.0,
        saturated: 0.0,
        seen: false,
    };
    let mut samples = vec![empty; n * plan.samples];
    let mut batch = Batch::new(plan, *gains);
    let mut any = 0.0;
    for k in 0..plan.samples {
        let o = batch.step::<true>(&mut samples[k * n..(k + 1) * n]);
        any += o.any_saturated;
    }
    Record {
        n,
        dims: plan.dims,
        rate_hz: plan.rate_hz,
        samples,
        saturated_samples: batch.saturated_samples.clone(),
        any_saturated_samples: any,
    }
}
