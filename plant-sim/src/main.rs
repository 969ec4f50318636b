//! `plant-sim`: the simulated robots and their camera, as a process.
//!
//! Waits for the plan, then per sample k: publishes every robot's frame (pose with noise,
//! dropped or late as the sensing model says), waits for the live agents' commands (lockstep:
//! until all answered or a deadline; real time: the same within one 30 Hz period), applies
//! them, publishes the ground-truth record, and moves the robots. A robot whose agent is
//! silent for more than 200 ms of sample time is stopped (wheels at zero) until it speaks.
//! All the physics is `formation::sim`'s. With a live camera (see `bridge`), it simulates
//! nothing and is the robots' side of the wire.

mod bridge;
mod side;

use clap::Parser;
use formation::experiment::PlantKind;
use formation::sim::{
    measure, plant_advance, record_sample, sample_time, Command, Plan, PlantRobot,
};
use iceoryx2::port::update_connections::UpdateConnections;
use std::time::Duration;
use wire::*;

#[derive(Parser)]
#[command(
    name = "plant-sim",
    about = "Simulated differential-drive robots and overhead camera, publishing poses"
)]
struct Args {
    /// iceoryx2 domain (isolates independent systems on one machine)
    #[arg(long, default_value = "main")]
    domain: String,
    /// Exit when the parent process dies (set by `supervisor run` in lockstep mode)
    #[arg(long)]
    die_with_parent: bool,
    /// How long to wait for the plan, seconds
    #[arg(long, default_value_t = 30.0)]
    plan_timeout: f64,
}

/// An agent silent for longer than this (sample time) gets its robot stopped.
const SILENCE_S: f64 = 0.2;
/// How long to wait at start for every agent's hello, and for a restarting agent.
const STARTUP: Duration = Duration::from_secs(20);

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    if args.die_with_parent {
        die_with_parent();
    }
    // One plant per domain: a second would publish frames to the same agents and take
    // their commands (the claim is atomic and held for the process's life).
    let claimed = match Domain::parse(&args.domain).map(|d| claim(&d, role::PLANT)) {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => {
            eprintln!("plant-sim: {e}: one plant per domain");
            return std::process::ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("plant-sim: --domain: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let result = run(&args);
    drop(claimed);
    // The last process of a domain to leave removes its files from /dev/shm.
    if let Ok(d) = Domain::parse(&args.domain) {
        remove_domain_leftovers(&d);
    }
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plant-sim: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

/// The plant's view of one robot: its state and what it knows of its agent.
struct Robot {
    state: PlantRobot<f64>,
    /// sample of the last message (command or hold) from its agent
    last_heard: Option<usize>,
    /// waited for in this sample (lockstep barrier)
    live: bool,
    stopped: bool,
    rejoined: bool,
    hello: bool,
    /// the pid of its agent's last hello
    agent_pid: Option<u32>,
    /// a new agent said hello since the robot was last answered: its first answer is a rejoin
    reincarnated: bool,
    /// being (re)started: waited for with the start-up patience
    expecting: bool,
}

/// What an agent did in a sample.
struct Answer {
    answered: bool,
    new_command: bool,
    missing_neighbours: u32,
    hop_ns: [u64; 3],
}

/// What the plant measured of a sample, for the records.
struct Loop {
    run: u64,
    loop_ns: u64,
    late: u32,
    malformed: u64,
}

impl Robot {
    fn new(plan: &Plan, i: usize) -> Robot {
        Robot {
            state: PlantRobot::initial(plan, i),
            last_heard: None,
            live: true,
            stopped: false,
            rejoined: false,
            hello: false,
            agent_pid: None,
            reincarnated: false,
            expecting: false,
        }
    }

    /// The answers of sample k: a robot that answered is heard (and rejoins if it was
    /// stopped); a live one that did not is not waited for again until it speaks (returns
    /// true: late); a new command is held; a robot silent for more than `silence` samples is
    /// stopped, wheels at zero, never left driving.
    /// Its agent is being (re)started: wait for it, with the start-up patience.
    fn expect(&mut self) {
        self.live = true;
        self.expecting = true;
        self.hello = true;
    }

    fn settle(
        &mut self,
        plan: &Plan,
        k: usize,
        answered: bool,
        new_cmd: Option<CommandV2>,
        silence: usize,
    ) -> bool {
        let mut late = false;
        if answered {
            self.expecting = false;
            // back after a stop, or a new agent (one that came back before its robot was
            // stopped is a rejoin too)
            if self.stopped || self.reincarnated {
                self.stopped = false;
                self.reincarnated = false;
                self.rejoined = true;
            }
            self.last_heard = Some(k);
        } else if self.live {
            late = true;
            self.live = false; // not waited for again until it speaks
        }
        if let Some(c) = new_cmd {
            self.state.cmd = Command {
                u: c.u,
                v_cmd: c.v_cmd,
                omega: c.omega,
                wl: c.wl,
                wr: c.wr,
                saturated: c.saturated != 0,
            };
        }
        let silent = match self.last_heard {
            Some(h) => k - h > silence,
            None => k > silence,
        };
        if silent {
            self.stopped = true;
        }
        if self.stopped {
            self.state.cmd.wl = 0.0;
            self.state.cmd.wr = 0.0;
            self.state.cmd.v_cmd = 0.0;
            self.state.cmd.u = [0.0; formation::reference::MAX_DIMS];
            self.state.cmd.saturated = false;
            if plan.plant == PlantKind::DoubleIntegrator {
                self.state.vel = [0.0; formation::reference::MAX_DIMS];
            }
        }
        late
    }

    /// The record of robot i at sample k (what `samples.csv` holds); clears `rejoined`.
    fn record(
        &mut self,
        plan: &Plan,
        k: usize,
        i: usize,
        seen: bool,
        a: Answer,
        l: Loop,
    ) -> RecordV2 {
        let s = record_sample(plan, k, i, &self.state, seen);
        let mut flags = 0;
        for (on, f) in [
            (s.seen, record_flag::SEEN),
            (a.new_command, record_flag::NEW_COMMAND),
            (a.answered, record_flag::ANSWERED),
            (self.stopped, record_flag::STOPPED),
            (self.rejoined, record_flag::REJOINED),
        ] {
            if on {
                flags |= f;
            }
        }
        self.rejoined = false;
        RecordV2 {
            version: WIRE_VERSION,
            robot: (i + 1) as u32,
            run: l.run,
            seq: k as u64,
            flags,
            saturated: (s.saturated != 0.0) as u32,
            pos: s.pos,
            vel: s.vel,
            theta: s.th,
            v: s.v,
            err: s.err,
            derr: s.derr,
            err_norm: s.err_norm,
            u: s.u,
            omega: s.omega,
            wl: s.wl,
            wr: s.wr,
            loop_ns: l.loop_ns,
            late_agents: l.late,
            malformed: l.malformed as u32,
            missing_neighbours: a.missing_neighbours,
            _pad: 0,
            hop_ns: a.hop_ns,
        }
    }
}

fn run(args: &Args) -> Result<(), Err> {
    let domain = Domain::parse(&args.domain)?;
    let node = domain.node("plant-sim")?;
    let Some(pw) = wait_for_plan(&node, Duration::from_secs_f64(args.plan_timeout))? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let plan = Plan::new(&exp);
    let (n, run) = (plan.n, pw.run);
    let svc = Services::new(&node, n);
    if pw.camera_poses {
        // Real robots under a live camera: nothing to simulate.
        return bridge::run(&node, &domain, &pw, &plan, &svc);
    }

    let pose_pubs = svc.pose_publishers()?;
    let (bells, _) = Doorbells::open(&domain)?;
    let mut side = side::Side::open(&svc, &bells, &pw, n)?;
    let truth_pub = match pw.vision_poses {
        true => Some(svc.truth()?.publisher_builder().create().or_wire("truth")?),
        false => None,
    };

    let mut robots: Vec<Robot> = (0..n).map(|i| Robot::new(&plan, i)).collect();
    let ring = plan.latency + 1;
    let mut history: Vec<PlantRobot<f64>> = robots
        .iter()
        .map(|r| r.state)
        .cycle()
        .take(n * ring)
        .collect();
    let silence_samples = (SILENCE_S * plan.rate_hz).floor() as usize;
    let period = Duration::from_secs_f64(plan.dt);
    // Start-up: every agent (and the synthetic camera) says hello; until then no frame.
    if !side.startup(&node, &mut robots) {
        return Ok(());
    }

    let clock0 = std::time::Instant::now();
    for k in 0..plan.samples {
        if termination_requested() || side.stop {
            break;
        }
        for &(robot, _) in pw.expect.iter().filter(|e| e.1 == k as u64) {
            if let Some(r) = (robot as usize)
                .checked_sub(1)
                .and_then(|i| robots.get_mut(i))
            {
                r.expect();
            }
        }
        // Control (and, in real time, the wait until sample k is due: clock0 + k * period).
        let due = period * k as u32;
        loop {
            if side.drain(&mut robots, Some(k)) {
                break;
            }
            let left = due.saturating_sub(clock0.elapsed());
            if pw.lockstep || left.is_zero() {
                break;
            }
            side.wake.wait(left.min(Duration::from_millis(5)));
        }
        if side.stop {
            break;
        }

        // 1. the camera: capture, then every robot's frame for this sample
        history[(k % ring) * n..(k % ring + 1) * n]
            .iter_mut()
            .zip(&robots)
            .for_each(|(h, r)| *h = r.state);
        let kc = k.wrapping_sub(plan.latency);
        let t_pub = now_ns();
        if let Some(tp) = &truth_pub {
            // The camera is `vision --synthetic`: it gets the truth and publishes the poses.
            for (i, r) in robots.iter().enumerate() {
                let t = TruthV1 {
                    version: WIRE_VERSION,
                    robot: (i + 1) as u32,
                    run,
                    seq: k as u64,
                    x: r.state.pos[0],
                    y: r.state.pos[1],
                    theta: r.state.th,
                };
                tp.send_copy(t).or_wire("truth send")?;
            }
            bells.ring(Who::Vision);
        }
        for i in 0..n {
            if truth_pub.is_some() {
                break;
            }
            let mut p = zero_pose();
            p.robot = (i + 1) as u32;
            p.run = run;
            p.seq = k as u64;
            let c = &robots[i].state.cmd;
            p.hint_v_cmd = c.v_cmd;
            p.hint_u = c.u;
            if plan.seen(k, i) {
                let m = measure(&plan, kc, i, &history[(kc % ring) * n + i]);
                p.seen = 1;
                p.capture_seq = kc as u64;
                p.t = sample_time(kc, plan.rate_hz);
                p.pos = m.pos;
                p.theta = m.th;
                p.speed = m.v;
                p.vel = m.vel;
            } else {
                p.capture_seq = k.saturating_sub(plan.latency) as u64;
                p.t = sample_time(p.capture_seq as usize, plan.rate_hz);
            }
            pose_pubs[i].send_copy(p).or_wire("pose send")?;
        }
        if truth_pub.is_none() {
            // One ring for every agent, after the last frame: one wake-up syscall.
            bells.ring(Who::Agents);
        }

        // 2. the live agents' commands for this sample
        let lockstep = pw.lockstep;
        let next_due = period * (k as u32 + 1);
        let camera_in_the_loop = truth_pub.is_some();
        let a = side.collect(
            &plan,
            k,
            &mut robots,
            t_pub,
            || !lockstep && clock0.elapsed() >= next_due, // real time: the next frame is due
            |i| {
                // A new subscriber gets the last frame from the publisher's history when the
                // publisher looks at its connections (`vision` does the same for its own).
                if !camera_in_the_loop {
                    let _ = pose_pubs[i].update_connections();
                    bells.ring(Who::Agents);
                }
            },
        )?;
        let mut late = 0u32;
        for (i, r) in robots.iter_mut().enumerate() {
            late += r.settle(&plan, k, a.answered[i], a.new_cmd[i], silence_samples) as u32;
        }

        // 3. the ground truth of this sample, for the recording
        for (i, r) in robots.iter_mut().enumerate() {
            side.record(&plan, k, i, r, plan.seen(k, i), &a, late)?;
        }
        bells.ring(Who::Supervisor);

        // 4. the robots move under the commands in force
        for (i, r) in robots.iter_mut().enumerate() {
            let held = plan.held[k * n + i] || r.stopped;
            plant_advance(&plan, &mut r.state, held);
        }
        if k % 30 == 29 {
            side.status(k as u64, false);
            if robots.iter().any(|r| !r.live) {
                for p in &pose_pubs {
                    let _ = p.update_connections();
                }
            }
        }
    }
    side.status(plan.samples as u64, true);
    Ok(())
}

fn drain_status(
    sub: &Subscriber,
    run: u64,
    n: usize,
    robots: &mut [Robot],
    malformed: &mut u64,
    vision: &mut bool,
) {
    while let Ok(Some(s)) = sub.receive() {
        let st = *s;
        if st.version != WIRE_VERSION || st.run != run {
            *malformed += 1;
            continue;
        }
        if st.kind == status_kind::VISION {
            *vision = true;
        }
        if st.kind == status_kind::AGENT && st.robot >= 1 && st.robot as usize <= n {
            let r = &mut robots[st.robot as usize - 1];
            r.hello = true;
            if r.agent_pid.is_some_and(|p| p != st.pid) {
                r.reincarnated = true;
            }
            r.agent_pid = Some(st.pid);
            if st.exiting == 0 && !r.live && r.last_heard.is_some() {
                r.live = true;
            }
        }
    }
}

type Subscriber = iceoryx2::port::subscriber::Subscriber<Ipc, StatusV2, ()>;
type ControlSub = iceoryx2::port::subscriber::Subscriber<Ipc, ControlV1, ()>;
type ControlPub = iceoryx2::port::publisher::Publisher<Ipc, ControlV1, ()>;

/// Handles control messages; returns true when asked to stop. As the pose source, the plant
/// sequences topology requests: it assigns them a sample and republishes them.
#[allow(clippy::too_many_arguments)]
fn drain_control(
    sub: &ControlSub,
    run: u64,
    n: usize,
    robots: &mut [Robot],
    stop: &mut bool,
    k: Option<usize>,
    publ: &ControlPub,
    bells: &Doorbells,
) -> bool {
    while let Ok(Some(s)) = sub.receive() {
        let c = *s;
        if c.version != WIRE_VERSION || (c.run != run && c.run != 0) {
            continue;
        }
        match c.op {
            control_op::STOP => *stop = true,
            control_op::EXPECT if c.robot >= 1 && c.robot as usize <= n => {
                let r = &mut robots[c.robot as usize - 1];
                r.expect();
            }
            control_op::TOPOLOGY_REQUEST if control_topology(&c).is_ok() && c.n as usize == n => {
                let mut a = c;
                a.op = control_op::TOPOLOGY;
                a.run = run;
                // Two samples ahead: every agent learns of it with this sample's frame and
                // subscribes to its new neighbours a sample before it needs them.
                a.from_seq = k.map_or(0, |k| k as u64 + 2);
                let _ = publ.send_copy(a);
                bells.ring_all_agents(n);
            }
            _ => {}
        }
    }
    *stop
}
