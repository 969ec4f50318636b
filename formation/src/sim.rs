//! The closed loop, sample by sample: camera -> error -> control law -> plant command ->
//! plant. One kernel, generic over [`Lane`]: `simulate` runs it with `f64`, the gain sweep
//! with [`crate::lane::Lanes`] (one gain combination per lane), so both compute one model.
//!
//! One sample k (t_k = k / rate):
//! 1. the camera captures every robot's true pose (kept `latency` frames in a ring);
//! 2. each robot seen in the frame captured at k - latency measures its pose (plus noise)
//!    and velocity (its encoders', or the camera's filtered difference of positions), its
//!    errors e_i, de_i against the reference at that frame's time (eq. 5, 6);
//! 3. each seen robot applies its control law with the errors of its current neighbours that
//!    were seen too (a neighbour not seen is a missing link, a_ij = 0, for that sample);
//! 4. DDR: the map (34) gives (a, omega), the agent integrates a into its speed command, the
//!    wheels (35) are limited; with `[safety]`, the safety filter (`crate::safety`) against
//!    every robot seen in the frame; a robot not seen keeps its previous command; a command reaches
//!    its robot `command_latency_frames` samples after it was computed;
//! 5. the plant moves over [t_k, t_k+1) under the held command, each wheel following its
//!    command with the first-order lag `wheel_lag_s`; a perturbed robot (42) is held still.
//!
//! Metrics use the true pose against the reference at t_k.

// Loops index robots are indexed across several parallel arrays (state, scratch, plan tables).
#![allow(clippy::needless_range_loop)]
use crate::experiment::{ControllerKind, Experiment, Initial, PlantKind, RenParams};
use crate::lane::Lane;
use crate::plant::{
    body_speeds, double_integrator_exact, dynamic_extension, limit_wheels, unicycle_exact,
    wheel_speeds, LagFactors, RobotParams,
};
use crate::reference::{Desired, Vector, MAX_DIMS};
use crate::safety::{Outcome, Pose, SafetyFilter, SafetyParams};
use crate::sensing::{realise, CameraVelocity, FrameNoise, NoiseStream, VelocitySource};
use crate::stability::Gains;

/// Everything every lane of a run shares, computed once.
#[derive(Clone, Debug)]
pub struct Plan {
    /// number of robots
    pub n: usize,
    /// m: coordinates per robot (2 for a DDR)
    pub dims: usize,
    /// samples in the run
    pub samples: usize,
    /// the sample rate (the camera's frame rate), Hz
    pub rate_hz: f64,
    /// the sample period 1 / rate_hz, s
    pub dt: f64,
    /// the robots' model: DDR or double integrator
    pub plant: PlantKind,
    /// the control law: proposed (eq. 2-4), tracking only, or Ren's (eq. 43)
    pub controller: ControllerKind,
    /// the DDR's physical parameters (`[robot]`)
    pub robot: RobotParams,
    /// Ren's controller's parameters (eq. 43)
    pub ren: RenParams,
    /// the first sample whose rows `desired`, `noise` and `held` hold (0 for a whole run's
    /// plan; a window of a streamed run holds the rows from `base` on, see [`PlanWindow`])
    pub base: usize,
    /// reference of robot i at t_k: `desired[(k - base) * n + i]` ([`Plan::desired`])
    pub desired: Vec<Desired>,
    /// centre velocity and acceleration at t_k (Ren's reference v_r, a_r)
    pub centre_motion: Vec<(Vector, Vector)>,
    /// the camera's error on the frame captured at k: `noise[(k - base) * n + i]`
    pub noise: Vec<FrameNoise>,
    /// the camera's latency, frames: at sample k the controllers use the frame captured at
    /// k - latency
    pub latency: usize,
    /// where the controllers' velocity comes from: the encoders or the camera
    pub velocity: VelocitySource,
    /// the camera velocity's filter time constant, s
    pub velocity_filter_s: f64,
    /// the wheels' first-order lag over one sample (None: no lag)
    pub wheel_lag: Option<LagFactors>,
    /// samples between a command and its robot acting on it
    pub command_latency: usize,
    /// the safety filter (None: off)
    pub safety: Option<SafetyParams>,
    /// robot i held still over [t_k, t_k+1): `held[(k - base) * n + i]`
    pub held: Vec<bool>,
    /// the topology segment in force at sample k (an index into `neighbours`)
    pub segment_of_sample: Vec<u32>,
    /// per topology segment, per robot: in-neighbours (j, a_ij) in ascending j
    pub neighbours: Vec<Vec<Vec<(usize, f64)>>>,
    /// each robot's state at t = 0 (`[[initial]]`)
    pub initial: Vec<Initial>,
    /// |omega dt / 2| <= pi/4 is guaranteed by the wheel limit (see `unicycle_exact`)
    pub small_turns: bool,
}

impl Plan {
    /// The bytes a `Plan` of `exp` holds (its per-sample tables), for refusing an
    /// experiment that cannot fit before anything starts.
    pub fn bytes_for(exp: &Experiment) -> u64 {
        let pairs = exp.n as u64 * exp.samples as u64;
        let per_pair = std::mem::size_of::<Desired>()
            + std::mem::size_of::<FrameNoise>()
            + std::mem::size_of::<bool>();
        let per_sample = std::mem::size_of::<(Vector, Vector)>() + std::mem::size_of::<u32>();
        pairs * per_pair as u64 + exp.samples as u64 * per_sample as u64
    }

    /// The whole run's plan of `exp`: every sample's reference, camera noise and holds.
    pub fn new(exp: &Experiment) -> Plan {
        let mut plan = Plan::without_rows(exp);
        plan.noise = realise(&exp.noise, exp.seed, exp.n, exp.samples);
        plan.push_rows(exp, 0..exp.samples);
        plan
    }

    /// The plan without its per-robot rows (`desired`, `noise`, `held` empty).
    fn without_rows(exp: &Experiment) -> Plan {
        let (n, k_max) = (exp.n, exp.samples);
        let dt = 1.0 / exp.rate_hz;
        let mut centre_motion = Vec::with_capacity(k_max);
        let mut segment_of_sample = Vec::with_capacity(k_max);
        for k in 0..k_max {
            let t = sample_time(k, exp.rate_hz);
            let (_, dc, ddc) = exp.reference.centre(t);
            centre_motion.push((dc, ddc));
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
            base: 0,
            desired: vec![],
            centre_motion,
            noise: vec![],
            latency: exp.noise.latency_frames,
            velocity: exp.noise.velocity,
            velocity_filter_s: exp.noise.velocity_filter_s,
            wheel_lag: LagFactors::of(exp.robot.wheel_lag_s, dt),
            command_latency: exp.robot.command_latency_frames,
            safety: exp.safety,
            held: vec![],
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

    /// Appends the reference and hold rows of samples `ks` (the noise rows are the
    /// caller's).
    fn push_rows(&mut self, exp: &Experiment, ks: std::ops::Range<usize>) {
        let n = self.n;
        // exactly: a whole plan's rows are its largest allocation
        self.desired.reserve_exact(ks.len() * n);
        self.held.reserve_exact(ks.len() * n);
        for k in ks {
            let t = sample_time(k, exp.rate_hz);
            let at = self.desired.len();
            self.desired.resize(at + n, Desired::default());
            exp.reference.desired_all(t, &mut self.desired[at..at + n]);
            let at = self.held.len();
            self.held.resize(at + n, false);
            for p in &exp.perturbations {
                if p.start_s < t && t < p.end_s {
                    self.held[at + p.robot] = true;
                }
            }
        }
    }

    /// Every robot's reference at t_k (robot i's at `[i]`).
    pub fn desired_row(&self, k: usize) -> &[Desired] {
        let at = (k - self.base) * self.n;
        &self.desired[at..at + self.n]
    }

    /// Robot i's reference at t_k.
    #[inline(always)]
    pub fn desired(&self, k: usize, i: usize) -> &Desired {
        &self.desired[(k - self.base) * self.n + i]
    }

    /// The camera's error on robot i in the frame captured at k.
    #[inline(always)]
    pub fn noise(&self, k: usize, i: usize) -> &FrameNoise {
        &self.noise[(k - self.base) * self.n + i]
    }

    /// Whether robot i is held still over [t_k, t_k+1).
    #[inline(always)]
    pub fn held(&self, k: usize, i: usize) -> bool {
        self.held[(k - self.base) * self.n + i]
    }

    /// Whether robot i's controller gets a frame at sample k.
    #[inline(always)]
    pub fn seen(&self, k: usize, i: usize) -> bool {
        k >= self.latency && !self.noise(k - self.latency, i).dropped
    }
}

/// t_k = k / rate: computed from the index, never accumulated.
pub fn sample_time(k: usize, rate_hz: f64) -> f64 {
    k as f64 / rate_hz
}

/// The first sample whose time is t or later: where a scripted event at time t (`--kill`,
/// `--restart`) lands. A time given as k / rate lands on k (the 1e-9 of a sample forgives
/// its rounding).
pub fn first_sample_at(t: f64, rate_hz: f64) -> u64 {
    (t * rate_hz - 1e-9).ceil().max(0.0) as u64
}

/// The gains, one value per lane.
#[derive(Clone, Copy, Debug)]
pub struct LaneGains<R> {
    /// alpha: the tracking gain on the position error, 1/s^2 (eq. 3)
    pub alpha: R,
    /// beta: the tracking gain on the velocity error, 1/s (eq. 3)
    pub beta: R,
    /// gamma: the consensus gain on the position errors, 1/s^2 (eq. 4)
    pub gamma: R,
    /// delta: the consensus gain on the velocity errors, 1/s (eq. 4)
    pub delta: R,
}

impl<R: Lane> LaneGains<R> {
    /// The gains `g` in every lane.
    pub fn of(g: &Gains) -> Self {
        LaneGains {
            alpha: R::splat(g.alpha),
            beta: R::splat(g.beta),
            gamma: R::splat(g.gamma),
            delta: R::splat(g.delta),
        }
    }
}

/// The true state of one robot (the plant's side), and the command it is executing.
#[derive(Clone, Copy, Debug)]
pub struct PlantRobot<R: Lane> {
    /// true position, m
    pub pos: [R; MAX_DIMS],
    /// true velocity (double integrator)
    pub vel: [R; MAX_DIMS],
    /// DDR true heading, and speed over the last interval (what the wheel encoders report)
    pub th: R,
    /// DDR: true speed over the last interval, m/s
    pub v: R,
    /// DDR: the wheels' true speeds (they follow the command's with the wheel lag)
    pub wl: R,
    /// DDR: the right wheel's true speed, rad/s (the left's is `wl`)
    pub wr: R,
    /// the command in force: held until the next one arrives
    pub cmd: Command<R>,
}

/// One robot's command, as the agent sends it and the plant holds it.
#[derive(Clone, Copy, Debug)]
pub struct Command<R: Lane> {
    /// planar acceleration u_i (the double integrator applies it; Ren's a_j)
    pub u: [R; MAX_DIMS],
    /// DDR: the agent's speed command (integrated a), turn rate, limited wheel speeds
    pub v_cmd: R,
    /// DDR: turn rate, rad/s (eq. 34)
    pub omega: R,
    /// DDR: left wheel speed, rad/s, after the limit (eq. 35)
    pub wl: R,
    /// DDR: right wheel speed, rad/s, after the limit (eq. 35)
    pub wr: R,
    /// where the nominal wheel speeds exceeded the limit
    pub saturated: R::Mask,
    /// where the safety filter changed the command, and where it stopped the wheels
    pub filtered: R::Mask,
    /// where the safety filter found no feasible command and stopped the wheels
    pub stopped: R::Mask,
}

impl Command<f64> {
    /// The safety filter's outcome for this command.
    pub fn safety(&self) -> Outcome {
        match (self.filtered, self.stopped) {
            (_, true) => Outcome::Infeasible,
            (true, false) => Outcome::Active,
            _ => Outcome::Pass,
        }
    }
    /// Records the safety filter's outcome `o` for this command (the inverse of
    /// [`Command::safety`]).
    pub fn set_safety(&mut self, o: Outcome) {
        self.filtered = o == Outcome::Active;
        self.stopped = o == Outcome::Infeasible;
    }
}

/// What the camera reports of one robot for one frame: pose with noise, encoder speed, and
/// (camera velocity) its velocity estimate.
#[derive(Clone, Copy, Debug)]
pub struct Measurement<R> {
    /// measured position (true plus the camera's noise), m
    pub pos: [R; MAX_DIMS],
    /// DDR: measured heading; double integrator: unused
    pub th: R,
    /// DDR: wheel-encoder speed
    pub v: R,
    /// double integrator: velocity; camera velocity: the camera's estimate
    pub vel: [R; MAX_DIMS],
}

/// What agent i computes from its measurement and shares with its neighbours (eq. 5, 6).
#[derive(Clone, Copy, Debug)]
pub struct AgentErrors<R> {
    /// e_i: measured position less the reference's, m (eq. 5)
    pub e: [R; MAX_DIMS],
    /// de_i: measured velocity less the reference's, m/s (eq. 6)
    pub de: [R; MAX_DIMS],
    /// measured velocity (Ren's v_i)
    pub vm: [R; MAX_DIMS],
    /// cos, sin of the measured heading (DDR)
    pub cs: (R, R),
}

impl<R: Lane> AgentErrors<R> {
    /// All zero: a placeholder for errors not computed yet.
    pub fn zero() -> Self {
        let z = [R::splat(0.0); MAX_DIMS];
        AgentErrors {
            e: z,
            de: z,
            vm: z,
            cs: (z[0], z[0]),
        }
    }
}

/// What a neighbour j contributes to agent i's law: its errors and its last acceleration.
#[derive(Clone, Copy, Debug)]
pub struct NeighbourState<'a, R> {
    /// e_j, neighbour j's position error, m (eq. 5)
    pub e: &'a [R; MAX_DIMS],
    /// de_j, its velocity error, m/s (eq. 6)
    pub de: &'a [R; MAX_DIMS],
    /// its measured velocity (Ren's v_j), m/s
    pub vm: &'a [R; MAX_DIMS],
    /// a_j of the previous sample (Ren)
    pub u_prev: &'a [R; MAX_DIMS],
}

impl<R: Lane> PlantRobot<R> {
    /// Robot i at t = 0, executing the initial command (its initial speed, no turn).
    pub fn initial(plan: &Plan, i: usize) -> Self {
        let z = R::splat(0.0);
        let ini = &plan.initial[i];
        let mut pos = [z; MAX_DIMS];
        let mut vel = [z; MAX_DIMS];
        for d in 0..plan.dims {
            pos[d] = R::splat(ini.position[d]);
            vel[d] = R::splat(ini.velocity[d]);
        }
        let (wl, wr) = wheel_speeds(ini.speed, 0.0, &plan.robot);
        PlantRobot {
            pos,
            vel,
            th: R::splat(ini.heading),
            v: R::splat(ini.speed),
            wl: R::splat(wl),
            wr: R::splat(wr),
            cmd: Command {
                u: [z; MAX_DIMS],
                v_cmd: R::splat(ini.speed),
                omega: z,
                wl: R::splat(wl),
                wr: R::splat(wr),
                saturated: z.lt(z),
                filtered: z.lt(z),
                stopped: z.lt(z),
            },
        }
    }
}

/// Robot i's camera velocity estimate at the start of the run: it starts from the robot's
/// initial velocity.
pub fn initial_velocity<R: Lane>(plan: &Plan, i: usize) -> CameraVelocity<R> {
    CameraVelocity::new(start_velocity(&plan.initial[i], plan.plant, plan.dims).map(R::splat))
}

/// A robot's velocity at t = 0: a DDR's initial speed along its heading, a double
/// integrator's initial velocity.
pub fn start_velocity(ini: &Initial, plant: PlantKind, dims: usize) -> [f64; MAX_DIMS] {
    let mut vel = [0.0; MAX_DIMS];
    if plant == PlantKind::Ddr {
        vel[0] = ini.speed * ini.heading.cos();
        vel[1] = ini.speed * ini.heading.sin();
    } else {
        vel[..dims].copy_from_slice(&ini.velocity[..dims]);
    }
    vel
}

/// The camera: robot i's frame captured at sample `kc` from its true state `truth`, with the
/// camera's velocity estimate `est` when the velocity comes from the camera.
#[inline(always)]
pub fn observe<R: Lane>(
    plan: &Plan,
    kc: usize,
    i: usize,
    truth: &PlantRobot<R>,
    est: &mut CameraVelocity<R>,
) -> Measurement<R> {
    let mut m = measure(plan, kc, i, truth);
    if plan.velocity == VelocitySource::Camera {
        m.vel = est.update(kc, &m.pos, plan.dims, plan.dt, plan.velocity_filter_s);
    }
    m
}

/// Robot i's pose and encoder readings in the frame captured at sample `kc`: its true state
/// `truth` with the camera's noise.
#[inline(always)]
pub fn measure<R: Lane>(plan: &Plan, kc: usize, i: usize, truth: &PlantRobot<R>) -> Measurement<R> {
    let noise = *plan.noise(kc, i);
    let mut pos = truth.pos;
    pos[0] = pos[0] + R::splat(noise.dx);
    pos[1] = pos[1] + R::splat(noise.dy);
    Measurement {
        pos,
        th: truth.th + R::splat(noise.dtheta),
        v: truth.v,
        vel: truth.vel,
    }
}

/// Agent i's errors from a frame captured at sample `kc`, against the reference at that
/// frame's time (eq. 5, 6). The velocity is the camera's estimate, or (encoders) a DDR's encoder
/// speed along the measured heading and a double integrator's true velocity.
#[inline(always)]
pub fn agent_errors<R: Lane>(
    plan: &Plan,
    kc: usize,
    i: usize,
    m: &Measurement<R>,
) -> AgentErrors<R> {
    let z = R::splat(0.0);
    let des = plan.desired(kc, i);
    let mut vm = m.vel;
    let mut cs = (z, z);
    if plan.plant == PlantKind::Ddr {
        let (s, c) = m.th.sin_cos();
        cs = (c, s);
        if plan.velocity == VelocitySource::Encoder {
            vm = [z; MAX_DIMS];
            vm[0] = m.v * c;
            vm[1] = m.v * s;
        }
    }
    let mut e = [z; MAX_DIMS];
    let mut de = [z; MAX_DIMS];
    for d in 0..plan.dims {
        e[d] = m.pos[d] - R::splat(des.pos[d]);
        de[d] = vm[d] - R::splat(des.vel[d]);
    }
    AgentErrors { e, de, vm, cs }
}

/// Agent i's acceleration (eq. 2-4, or eq. 43 for Ren) from its own errors and those of the
/// neighbours heard from, given in ascending j with their weights a_ij.
#[inline(always)]
pub fn control_law<'a, R: Lane + 'a, I>(
    plan: &Plan,
    g: &LaneGains<R>,
    kc: usize,
    i: usize,
    own: &AgentErrors<R>,
    neighbours: I,
) -> [R; MAX_DIMS]
where
    I: Iterator<Item = (f64, NeighbourState<'a, R>)> + Clone,
{
    let z = R::splat(0.0);
    let (e, de) = (own.e, own.de);
    let des = plan.desired(kc, i);
    let mut u = [z; MAX_DIMS];
    match plan.controller {
        ControllerKind::Proposed | ControllerKind::Tracking => {
            for d in 0..plan.dims {
                // eq. 4: the consensus term, summed in ascending j
                let mut cons = z;
                for (w, nb) in neighbours.clone() {
                    cons = cons
                        + R::splat(w) * (g.gamma * (e[d] - nb.e[d]) + g.delta * (de[d] - nb.de[d]));
                }
                // eq. 2, 3, 8
                u[d] = R::splat(des.acc[d]) - g.beta * de[d] - g.alpha * e[d] - cons;
            }
        }
        ControllerKind::Ren => {
            // eq. 43 written in the errors: with xi_iD = c + delta_i, (q_i - delta_i) - q_r = e_i and
            // (q_i - delta_i) - (q_j - delta_j) = e_i - e_j. a_j is neighbour j's acceleration
            // of the previous sample (the latest it can have broadcast).
            let ren = plan.ren;
            let (dc, ddc) = plan.centre_motion[kc];
            let vi = own.vm;
            let (g0, g1, gr) = (
                R::splat(ren.gamma0),
                R::splat(ren.gamma1),
                R::splat(ren.reference_gain),
            );
            let mut k_i = ren.reference_gain;
            for (w, _) in neighbours.clone() {
                k_i += w;
            }
            for d in 0..plan.dims {
                let mut sum = z;
                for (w, nb) in neighbours.clone() {
                    let term = nb.u_prev[d] - g0 * (e[d] - nb.e[d]) - g1 * (vi[d] - nb.vm[d]);
                    sum = sum + R::splat(w) * term;
                }
                sum = sum + gr * (R::splat(ddc[d]) - g0 * e[d] - g1 * (vi[d] - R::splat(dc[d])));
                // eq. 43's denominator is 0 with no reference gain and no neighbour heard:
                // nothing to follow, so no acceleration (not 0/0)
                u[d] = if k_i > 0.0 { sum / R::splat(k_i) } else { z };
            }
        }
    }
    u
}

/// Agent i's new command from its acceleration: for a DDR the map (34) with the agent's
/// speed command `prev.v_cmd`, which it integrates, then the wheels (35) and their limit.
#[inline(always)]
pub fn agent_command<R: Lane>(
    plan: &Plan,
    prev: &Command<R>,
    own: &AgentErrors<R>,
    u: [R; MAX_DIMS],
) -> Command<R> {
    let mut c = *prev;
    c.u = u;
    if plan.plant == PlantKind::Ddr {
        let (cos, sin) = own.cs;
        let (a, omega) = dynamic_extension(u[0], u[1], cos, sin, prev.v_cmd, plan.robot.min_speed);
        c.v_cmd = prev.v_cmd + a * R::splat(plan.dt);
        c.omega = omega;
        let (wl, wr) = wheel_speeds(c.v_cmd, omega, &plan.robot);
        let (wl, wr, sat) = limit_wheels(wl, wr, &plan.robot);
        c.wl = wl;
        c.wr = wr;
        c.saturated = sat;
    }
    c
}

/// Robot i's measured pose in the frame and its reference velocity at the frame's time
/// (x, y, heading, vx, vy), as the safety filter reads them.
pub type FramePose<R> = [R; 5];

/// Robot i's entry of the safety filter's view of the frame captured at `kc`.
#[inline(always)]
pub fn frame_pose<R: Lane>(plan: &Plan, kc: usize, i: usize, m: &Measurement<R>) -> FramePose<R> {
    let vel = plan.desired(kc, i).vel;
    [m.pos[0], m.pos[1], m.th, R::splat(vel[0]), R::splat(vel[1])]
}

/// The safety filter on agent i's new command `c`, lane by lane (a lane is one run), against
/// every other robot seen in the frame (`poses`, None where not seen, in ascending j). A
/// command the filter changes gets its speeds and wheels, and the agent integrates on from
/// the filtered speed.
#[inline(always)]
pub fn apply_safety<R: Lane>(
    plan: &Plan,
    s: &SafetyParams,
    filter: &mut SafetyFilter,
    i: usize,
    poses: &[Option<FramePose<R>>],
    c: &mut Command<R>,
) {
    let Some(me) = poses[i] else { return };
    let pose = |p: &FramePose<R>, l: usize| Pose {
        x: p[0].lane(l),
        y: p[1].lane(l),
        theta: p[2].lane(l),
        vx: p[3].lane(l),
        vy: p[4].lane(l),
    };
    for l in 0..R::WIDTH {
        let others = poses
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .filter_map(|(_, p)| p.as_ref().map(|p| pose(p, l)));
        let wheels = (c.wl.lane(l), c.wr.lane(l));
        let f = filter.filter(s, &plan.robot, plan.dt, pose(&me, l), others, wheels);
        R::set_mask_lane(&mut c.filtered, l, f.outcome == Outcome::Active);
        R::set_mask_lane(&mut c.stopped, l, f.outcome == Outcome::Infeasible);
        if f.outcome != Outcome::Pass {
            c.v_cmd.set_lane(l, f.v);
            c.omega.set_lane(l, f.omega);
            c.wl.set_lane(l, f.wl);
            c.wr.set_lane(l, f.wr);
        }
    }
}

/// The plant moves robot `r` over one sample under its command in force; a robot held still
/// (eq. 42) does not move.
#[inline(always)]
pub fn plant_advance<R: Lane>(plan: &Plan, r: &mut PlantRobot<R>, held: bool) {
    let z = R::splat(0.0);
    if plan.plant == PlantKind::Ddr {
        if held {
            r.v = z;
            r.wl = z;
            r.wr = z;
        } else {
            // With a lag, the sample's mean wheel speeds: exact for the distance and the
            // angle turned (both linear in the wheel speeds); only how the turn is spread
            // over the sample is approximated, by the arc of constant curvature.
            let (wl, wr) = match plan.wheel_lag {
                Some(lag) => {
                    let (ml, el) = lag.step(r.wl, r.cmd.wl);
                    let (mr, er) = lag.step(r.wr, r.cmd.wr);
                    (r.wl, r.wr) = (el, er);
                    (ml, mr)
                }
                None => {
                    (r.wl, r.wr) = (r.cmd.wl, r.cmd.wr);
                    (r.wl, r.wr)
                }
            };
            let (v, w) = body_speeds(wl, wr, &plan.robot);
            let (x, y, th) =
                unicycle_exact(r.pos[0], r.pos[1], r.th, v, w, plan.dt, plan.small_turns);
            r.pos[0] = x;
            r.pos[1] = y;
            r.th = th;
            r.v = v;
        }
    } else if held {
        r.vel = [z; MAX_DIMS];
    } else {
        for d in 0..plan.dims {
            let (x, v) = double_integrator_exact(r.pos[d], r.vel[d], r.cmd.u[d], plan.dt);
            r.pos[d] = x;
            r.vel[d] = v;
        }
    }
}

/// The true position error of robot i at sample k and its norm (what the metrics use).
#[inline(always)]
pub fn true_error<R: Lane>(
    plan: &Plan,
    k: usize,
    i: usize,
    r: &PlantRobot<R>,
) -> ([R; MAX_DIMS], R) {
    let z = R::splat(0.0);
    let des = plan.desired(k, i);
    let mut sq = z;
    let mut err = [z; MAX_DIMS];
    for d in 0..plan.dims {
        err[d] = r.pos[d] - R::splat(des.pos[d]);
        sq = sq + err[d] * err[d];
    }
    (err, sq.sqrt())
}

/// The record of robot i at sample k: true state, true errors, the command in force.
pub fn record_sample<R: Lane>(
    plan: &Plan,
    k: usize,
    i: usize,
    r: &PlantRobot<R>,
    seen: bool,
) -> RobotSample<R> {
    let z = R::splat(0.0);
    let ddr = plan.plant == PlantKind::Ddr;
    let des = plan.desired(k, i);
    let (err, norm) = true_error(plan, k, i, r);
    let mut vel = r.vel;
    if ddr {
        let (s, c) = r.th.sin_cos();
        vel[0] = r.v * c;
        vel[1] = r.v * s;
    }
    let mut derr = [z; MAX_DIMS];
    for d in 0..plan.dims {
        derr[d] = vel[d] - R::splat(des.vel[d]);
    }
    RobotSample {
        pos: r.pos,
        vel,
        th: r.th,
        v: r.v,
        err,
        derr,
        err_norm: norm,
        u: r.cmd.u,
        omega: r.cmd.omega,
        wl: r.cmd.wl,
        wr: r.cmd.wr,
        saturated: if ddr {
            R::mask_to_unit(r.cmd.saturated)
        } else {
            z
        },
        safety: R::mask_to_unit(r.cmd.filtered) + R::splat(2.0) * R::mask_to_unit(r.cmd.stopped),
        seen,
    }
}

/// One robot at one sample, as recorded.
#[derive(Clone, Copy, Debug)]
pub struct RobotSample<R> {
    /// true position, m
    pub pos: [R; MAX_DIMS],
    /// true velocity, m/s (a DDR's: its speed along its heading)
    pub vel: [R; MAX_DIMS],
    /// DDR: true heading, rad
    pub th: R,
    /// DDR: speed over the last interval, m/s
    pub v: R,
    /// true position error against the reference at t_k (metrics)
    pub err: [R; MAX_DIMS],
    /// true velocity error
    pub derr: [R; MAX_DIMS],
    /// ||e_i||, the norm of `err`, m (eq. 39's summand)
    pub err_norm: R,
    /// commanded acceleration in force (new if `seen`, else held)
    pub u: [R; MAX_DIMS],
    /// DDR: turn rate command in force, rad/s
    pub omega: R,
    /// DDR: left wheel speed command in force, after the limit, rad/s
    pub wl: R,
    /// DDR: right wheel speed command in force, after the limit, rad/s
    pub wr: R,
    /// 1.0 where the wheel command in force hit the limit
    pub saturated: R,
    /// the safety filter's outcome code for the command in force (`safety::Outcome::code`)
    pub safety: R,
    /// whether the camera saw the robot in this sample's frame (else its command is held)
    pub seen: bool,
}

impl RobotSample<f64> {
    /// A sample with every number zero (a slot to be filled).
    pub fn zero() -> Self {
        RobotSample {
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
            safety: 0.0,
            seen: false,
        }
    }
}

/// Per-lane outcome of one sample.
#[derive(Clone, Copy, Debug)]
pub struct StepOut<R> {
    /// (1/n) sum_i ||e_i||: the summand of eq. 39
    pub mean_err: R,
    /// 1.0 where some robot's wheels are at the limit
    pub any_saturated: R,
}

/// The commands on their way to the robots (the radio link's latency of d samples): what
/// robot i's agent sent at sample k comes out at k + d. One per robot, for the plant's
/// commands off the wire (the kernel's [`SentRing`] keeps the same rule on its own history).
#[derive(Clone, Debug)]
pub struct CommandPipe<T> {
    n: usize,
    d: usize,
    /// `slots[(k % d) * n + i]`: what robot i's agent sent at the last sample k with that slot
    slots: Vec<Option<T>>,
}

impl<T: Copy> CommandPipe<T> {
    /// An empty pipe for `n` robots with a latency of `d` samples (0: a command passes at
    /// once).
    pub fn new(n: usize, d: usize) -> Self {
        CommandPipe {
            n,
            d,
            slots: vec![None; n * d],
        }
    }

    /// Robot i's command sent at sample k (None: none) goes in; out comes the one sent at
    /// k - d (None: none was sent then, the robot keeps the one it has).
    #[inline(always)]
    pub fn pass(&mut self, k: usize, i: usize, sent: Option<T>) -> Option<T> {
        if self.d == 0 {
            return sent;
        }
        std::mem::replace(&mut self.slots[(k % self.d) * self.n + i], sent)
    }

    /// Robot i forgets what was on its way to it (it was stopped).
    pub fn clear(&mut self, i: usize) {
        for slot in self.slots.iter_mut().skip(i).step_by(self.n.max(1)) {
            *slot = None;
        }
    }
}

/// The commands of the kernel's last samples, a row of n per sample in a ring: what each
/// agent sent at sample k (or its last one again, where it sent none), which it integrates
/// from and its neighbours read at k + 1 (Ren's a_j). It is the radio's pipe too: what was
/// sent at k - d arrives at k ([`CommandPipe`]'s rule), so a command is copied once, into
/// the robot, and not through a pipe's slots as well (a bundle's command is a kilobyte).
#[derive(Clone, Debug)]
pub struct SentRing<T> {
    n: usize,
    /// the radio's latency d, in samples
    delay: usize,
    /// rows: d + 1, at least 2 (the last sample's and this one's)
    ring: usize,
    rows: Vec<T>,
    /// whether the agent sent that command (else it is its last one, kept)
    sends: Vec<bool>,
}

impl<T: Copy> SentRing<T> {
    /// Before sample 0 every agent's last command is `first(i)`, and none is on its way.
    pub fn new(n: usize, delay: usize, first: impl Fn(usize) -> T) -> Self {
        let ring = (delay + 1).max(2);
        SentRing {
            n,
            delay,
            ring,
            rows: (0..ring).flat_map(|_| (0..n).map(&first)).collect(),
            sends: vec![false; ring * n],
        }
    }

    /// Sample k's row to fill (commands and whether each was sent) beside the row of the
    /// sample before it, to read.
    #[inline(always)]
    pub fn last_and_this(&mut self, k: usize) -> (&[T], &mut [T], &mut [bool]) {
        let (n, this, last) = (self.n, k % self.ring, (k + self.ring - 1) % self.ring);
        let sends = &mut self.sends[this * n..][..n];
        if last < this {
            let (a, b) = self.rows.split_at_mut(this * n);
            (&a[last * n..][..n], &mut b[..n], sends)
        } else {
            let (a, b) = self.rows.split_at_mut(last * n);
            (&b[..n], &mut a[this * n..][..n], sends)
        }
    }

    /// What arrives at robot i at sample k (once row k is filled): what its agent sent at
    /// k - d, if it sent one.
    #[inline(always)]
    pub fn arrived(&self, k: usize, i: usize) -> Option<&T> {
        let a = (k.checked_sub(self.delay)? % self.ring) * self.n + i;
        self.sends[a].then(|| &self.rows[a])
    }
}

/// The state of one run, or of one bundle of runs that differ only in their gains: the
/// plant's robots, the camera's ring of past frames and velocity estimates, the agents' last
/// commands and those still on their way. (An agent that receives no frame sends nothing.)
pub struct Batch<R: Lane> {
    gains: LaneGains<R>,
    robots: Vec<PlantRobot<R>>,
    /// ring of the last `latency + 1` captures: `history[slot * n + i]`
    history: Vec<PlantRobot<R>>,
    /// the camera's velocity estimate of each robot
    camera_vel: Vec<CameraVelocity<R>>,
    /// the commands the agents sent, and those on their way to the robots
    sent: SentRing<Command<R>>,
    /// each agent's errors of this sample, where the plan has it seen (held in place, not as
    /// `Option`s: a bundle's errors are kilobytes, and an `Option` is built aside and copied in)
    errors: Vec<AgentErrors<R>>,
    /// the measured poses of the frame (the safety filter's view)
    poses: Vec<Option<FramePose<R>>>,
    filter: SafetyFilter,
    /// samples each robot spent with its wheels at the limit
    pub saturated_samples: Vec<R>,
    /// the next sample to step
    pub k: usize,
}

impl<R: Lane> Batch<R> {
    /// The state at sample 0 of `plan` (the plan each step is then given).
    pub fn new(plan: &Plan, gains: LaneGains<R>) -> Self {
        let n = plan.n;
        let robots: Vec<PlantRobot<R>> = (0..n).map(|i| PlantRobot::initial(plan, i)).collect();
        Batch {
            gains,
            history: (0..plan.latency + 1)
                .flat_map(|_| robots.iter().copied())
                .collect(),
            camera_vel: (0..n).map(|i| initial_velocity(plan, i)).collect(),
            sent: SentRing::new(n, plan.robot.command_latency_frames, |i| robots[i].cmd),
            robots,
            errors: vec![AgentErrors::zero(); n],
            poses: vec![None; n],
            filter: SafetyFilter::default(),
            saturated_samples: vec![R::splat(0.0); n],
            k: 0,
        }
    }

    /// Steps 1 and 2: the capture, and each seen agent's measurement and errors.
    #[inline(always)]
    fn capture_and_measure(&mut self, p: &Plan, k: usize) {
        let (n, ring) = (p.n, p.latency + 1);
        // with no latency the camera sees the robots as they are
        if p.latency > 0 {
            self.history[(k % ring) * n..(k % ring + 1) * n].copy_from_slice(&self.robots);
        }
        let kc = k.wrapping_sub(p.latency);
        for i in 0..n {
            if !p.seen(k, i) {
                self.poses[i] = None;
                continue;
            }
            let truth = if p.latency > 0 {
                &self.history[(kc % ring) * n + i]
            } else {
                &self.robots[i]
            };
            let m = observe(p, kc, i, truth, &mut self.camera_vel[i]);
            if p.safety.is_some() {
                self.poses[i] = Some(frame_pose(p, kc, i, &m));
            }
            self.errors[i] = agent_errors(p, kc, i, &m);
        }
    }

    /// Step 3: the control law of each seen agent with the neighbours heard from, its new
    /// command, and (with `[safety]`) the filter.
    #[inline(always)]
    fn control(&mut self, p: &Plan, k: usize) {
        let kc = k.wrapping_sub(p.latency);
        let nbrs = &p.neighbours[p.segment_of_sample[k] as usize];
        let (errors, seen) = (&self.errors, |j| p.seen(k, j));
        let (sent, next, sends) = self.sent.last_and_this(k);
        for i in 0..p.n {
            sends[i] = seen(i);
            if !seen(i) {
                next[i] = sent[i]; // nothing sent: the last one stays the last sent
                continue;
            }
            let heard = nbrs[i].iter().filter(|&&(j, _)| seen(j)).map(|&(j, w)| {
                let ej = &errors[j];
                let (e, de, vm, u_prev) = (&ej.e, &ej.de, &ej.vm, &sent[j].u);
                (w, NeighbourState { e, de, vm, u_prev })
            });
            let own = &errors[i];
            let u = control_law(p, &self.gains, kc, i, own, heard);
            next[i] = agent_command(p, &sent[i], own, u);
            if let Some(s) = &p.safety {
                apply_safety(p, s, &mut self.filter, i, &self.poses, &mut next[i]);
            }
        }
    }

    /// Advances one sample of `p` (the plan it was made for, or a window of it holding
    /// sample k). With `RECORD`, fills `out[i]` for every robot (`out` may be empty
    /// otherwise).
    #[inline(always)]
    pub fn step<const RECORD: bool>(&mut self, p: &Plan, out: &mut [RobotSample<R>]) -> StepOut<R> {
        let (n, k) = (p.n, self.k);
        let z = R::splat(0.0);
        self.capture_and_measure(p, k);
        self.control(p, k);
        // 4. the plant takes the new commands; metrics and record
        let mut sum_norm = z;
        let mut any_sat = z.lt(z);
        let ddr = p.plant == PlantKind::Ddr;
        for i in 0..n {
            // what was sent d samples ago arrives (none: the robot keeps the one it has)
            if let Some(c) = self.sent.arrived(k, i) {
                self.robots[i].cmd = *c;
            }
            let r = &self.robots[i];
            if RECORD {
                out[i] = record_sample(p, k, i, r, p.seen(k, i));
                sum_norm = sum_norm + out[i].err_norm;
            } else {
                sum_norm = sum_norm + true_error(p, k, i, r).1;
            }
            if ddr {
                any_sat = R::mask_or(any_sat, r.cmd.saturated);
                self.saturated_samples[i] =
                    self.saturated_samples[i] + R::mask_to_unit(r.cmd.saturated);
            }
        }
        // 5. the plant moves under the held commands
        for i in 0..n {
            plant_advance(p, &mut self.robots[i], p.held(k, i));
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
    /// number of robots
    pub n: usize,
    /// m: coordinates per robot
    pub dims: usize,
    /// the sample rate, Hz
    pub rate_hz: f64,
    /// robot i's record at sample k: `samples[k * n + i]`
    pub samples: Vec<RobotSample<f64>>,
}

impl Record {
    /// The bytes the recording of `exp` holds (one `RobotSample` per robot and sample).
    pub fn bytes_for(exp: &Experiment) -> u64 {
        exp.n as u64 * exp.samples as u64 * std::mem::size_of::<RobotSample<f64>>() as u64
    }

    /// t_k = k / rate, s: the time of sample k.
    pub fn time(&self, k: usize) -> f64 {
        sample_time(k, self.rate_hz)
    }
    /// The number of samples recorded.
    pub fn len(&self) -> usize {
        self.samples.len() / self.n
    }
    /// Whether no sample was recorded.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
    /// Every robot's record at sample k (robot i's at `[i]`).
    pub fn at(&self, k: usize) -> &[RobotSample<f64>] {
        &self.samples[k * self.n..(k + 1) * self.n]
    }
}

/// Runs an experiment in process.
pub fn simulate(exp: &Experiment) -> Record {
    let plan = Plan::new(exp);
    simulate_plan(&plan, &LaneGains::of(&exp.gains))
}

/// Runs a plan and keeps every sample.
pub fn simulate_plan(plan: &Plan, gains: &LaneGains<f64>) -> Record {
    let mut samples = vec![RobotSample::zero(); plan.n * plan.samples];
    let mut batch = Batch::new(plan, *gains);
    for out in samples.chunks_mut(plan.n) {
        batch.step::<true>(plan, out);
    }
    Record {
        n: plan.n,
        dims: plan.dims,
        rate_hz: plan.rate_hz,
        samples,
    }
}

/// Runs `exp`, handing each sample's records to `each(k, robots, desired)` as it is made
/// (robot i's record at `robots[i]`, its reference at t_k at `desired[i]`, the plan's own row)
/// and keeping none of them: the plan is a [`PlanWindow`], so memory does
/// not grow with the run's length. Stops at the first error `each` returns. The records are
/// `simulate`'s, bit for bit.
pub fn simulate_each<E>(
    exp: &Experiment,
    gains: &LaneGains<f64>,
    mut each: impl FnMut(usize, &[RobotSample<f64>], &[Desired]) -> Result<(), E>,
) -> Result<(), E> {
    let mut window = PlanWindow::new(exp, PlanWindow::WIDTH);
    let mut out = vec![RobotSample::zero(); exp.n];
    let mut batch = Batch::new(&window.plan, *gains);
    for k in 0..exp.samples {
        window.reach(exp, k);
        batch.step::<true>(&window.plan, &mut out);
        each(k, &out, window.plan.desired_row(k))?;
    }
    Ok(())
}

/// A plan whose per-robot rows (reference, noise, holds) are made as a run reaches them,
/// `width` samples at a time, for a run streamed once from start to end: memory O(n x width)
/// where a whole plan is O(n x samples) (129 bytes a robot and sample). Its rows are the
/// whole plan's bit for bit: the same functions, the camera's noise from the same stream in
/// the same order.
pub struct PlanWindow {
    /// the plan, holding the rows of samples from `plan.base` on
    pub plan: Plan,
    noise: NoiseStream,
    width: usize,
}

impl PlanWindow {
    /// Samples made at a time (with 1,000 robots, 8 MB of rows).
    pub const WIDTH: usize = 64;

    /// The window holding samples 0..width.
    pub fn new(exp: &Experiment, width: usize) -> PlanWindow {
        let mut w = PlanWindow {
            plan: Plan::without_rows(exp),
            noise: NoiseStream::new(&exp.noise, exp.seed, exp.n),
            width: width.max(1),
        };
        w.extend(exp, 0);
        w
    }

    /// Makes the rows sample k's step reads present: k's, and the camera's frame
    /// `latency` samples before it. Samples are reached in order.
    pub fn reach(&mut self, exp: &Experiment, k: usize) {
        let p = &self.plan;
        if k < p.base + p.desired.len() / p.n {
            return;
        }
        let keep = k.saturating_sub(p.latency).max(p.base);
        let drop = (keep - p.base) * p.n;
        let p = &mut self.plan;
        p.desired.drain(..drop);
        p.noise.drain(..drop);
        p.held.drain(..drop);
        p.base = keep;
        self.extend(exp, k);
    }

    /// Appends the rows from sample `from` (the next one not made) on, `width` of them.
    fn extend(&mut self, exp: &Experiment, from: usize) {
        let to = (from + self.width).min(exp.samples);
        self.noise.push(&mut self.plan.noise, to - from);
        self.plan.push_rows(exp, from..to);
    }
}
