//! `plant-sim`: the simulated robots and their camera, as a process.
//!
//! Waits for the plan, then per sample k: publishes every robot's frame (pose with noise,
//! dropped or late as the sensing model says), waits for the live agents' commands (lockstep:
//! until all answered or a deadline; real time: the same within one 30 Hz period), applies
//! them, publishes the ground-truth record, and moves the robots. A robot whose agent is
//! silent for more than 200 ms of sample time is stopped (wheels at zero) until it speaks.
//! All the physics is `formation::sim`'s. With `--robots` (the plan's robots.toml) the
//! wheels are not the agents' commands but what emulated robots at the far end of each
//! serial line do with the frames `robot-link` sends them (`hosted.rs`). With a live
//! camera there is nothing to simulate: `robot-link` is then the robots' side.

mod camera;
mod hosted;
mod kills;

use camera::Camera;
use clap::Parser;
use formation::sim::{plant_advance, CommandPipe, Plan};
use hosted::Hosted;
use kills::KillHolds;
use robot_side::robot::{Robot, SILENCE_S};
use robot_side::side;
use std::time::{Duration, Instant};
use wire::{
    claim, now_ns, role, run_member, termination_requested, wait_for_plan, CommandV3, Domain,
    Doorbells, Error, MemberArgs, Refused, Services, Who,
};

#[derive(Parser)]
#[command(
    name = "plant-sim",
    about = "Simulated differential-drive robots and overhead camera, publishing poses"
)]
struct Args {
    #[command(flatten)]
    member: MemberArgs,
    #[command(flatten)]
    log: wire::LogArgs,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    args.log.init();
    run_member("plant-sim", None, &args.member, |domain| {
        // One plant per domain: a second would publish frames to the same agents and take
        // their commands (the claim is atomic and held for the process's life).
        let _claimed = claim(domain, role::PLANT)
            .map_err(|e| Refused(format!("{e}: one plant per domain")))?;
        tracing::info!(pid = std::process::id(), domain = %domain.0, "plant-sim started");
        run(&args, domain)
    })
}

fn run(args: &Args, domain: &Domain) -> Result<(), Error> {
    let node = domain.node("plant-sim")?;
    let Some(pw) = wait_for_plan(&node, args.member.plan_timeout(30.0)?)? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let plan = Plan::new(&exp);
    tracing::info!(run = %format!("{:x}", pw.run), n = plan.n, experiment = %exp.name, robots = pw.robots.is_some(), "plan received");
    let svc = Services::new(&node, plan.n);
    if pw.poses.live_camera() {
        return Err("with a live camera the robots are real: robot-link is their side".into());
    }
    let mut hosted = Hosted::open(pw.robots.as_deref(), &plan)?;
    let (bells, _) = Doorbells::open(domain)?;
    let mut side = side::Side::open(&svc, &bells, &pw, plan.n)?;
    let robots: Vec<Robot> = (0..plan.n).map(|i| Robot::new(&plan, i)).collect();
    let mut world = World {
        camera: Camera::open(&svc, &pw, &plan, &robots, &bells)?,
        robots,
        radio: CommandPipe::new(plan.n, plan.command_latency),
        sent: vec![None; plan.n],
    };
    let robots = &mut world.robots;
    // Start-up: every agent (and the synthetic camera) says hello; until then no frame.
    if !side.startup(&node, robots) {
        return Ok(());
    }
    let waited: Vec<usize> = (1..=plan.n).filter(|&i| !robots[i - 1].live).collect();
    tracing::info!(silent = ?waited, "every agent said hello (or was given up on): samples start");
    let clock = Clock {
        start: Instant::now(),
        period: Duration::from_secs_f64(plan.dt),
        lockstep: pw.lockstep,
    };
    let mut kills = KillHolds::new(plan.n);
    for k in 0..plan.samples {
        if termination_requested() || side.stop {
            break;
        }
        for &(robot, _) in pw.expect.iter().filter(|e| e.1 == k as u64) {
            if let Some(r) = (robot as usize)
                .checked_sub(1)
                .and_then(|i| world.robots.get_mut(i))
            {
                r.expect();
            }
        }
        kills.hold(&pw, k, &world.robots);
        wait_until_due(&mut side, &mut world.robots, &clock, k);
        if side.stop {
            break;
        }
        sample(&plan, k, &mut side, &mut world, &clock, hosted.as_mut())?;
        if k % 30 == 29 {
            side.status(k as u64, false);
            if world.robots.iter().any(|r| !r.live) {
                world.camera.refresh();
            }
        }
    }
    side.status(plan.samples as u64, true);
    Ok(())
}

/// The simulated robots, their camera, and the radio link between the agents and the robots
/// (the plan's command latency).
struct World {
    camera: Camera,
    robots: Vec<Robot>,
    radio: CommandPipe<CommandV3>,
    /// each robot's newest command, on its way or in force (what a restarted agent goes on
    /// from); None after a stop
    sent: Vec<Option<CommandV3>>,
}

/// The plan's clock: in real time sample k is due at `start + k * period`.
struct Clock {
    start: Instant,
    period: Duration,
    lockstep: bool,
}

/// Control, and in real time the wait until sample k is due.
fn wait_until_due(side: &mut side::Side, robots: &mut [Robot], clock: &Clock, k: usize) {
    let due = clock.period * k as u32;
    loop {
        if side.drain(robots, Some(k)) {
            break;
        }
        let left = due.saturating_sub(clock.start.elapsed());
        if clock.lockstep || left.is_zero() {
            break;
        }
        side.wake.wait(left.min(Duration::from_millis(5)));
    }
}

/// One sample: the frames, the live agents' commands, the records, the robots' motion.
fn sample(
    plan: &Plan,
    k: usize,
    side: &mut side::Side,
    world: &mut World,
    clock: &Clock,
    hosted: Option<&mut Hosted>,
) -> Result<(), Error> {
    let World {
        camera,
        robots,
        radio,
        sent,
    } = world;
    // 1. the camera: capture, then every robot's frame for this sample
    let t_pub = now_ns();
    camera.publish(plan, k, robots, sent)?;

    // 2. the live agents' commands for this sample
    let next_due = clock.period * (k as u32 + 1);
    let give_up = || !clock.lockstep && clock.start.elapsed() >= next_due;
    let a = side.collect(plan, k, robots, t_pub, give_up, |i| camera.offer_again(i))?;
    let silence = (SILENCE_S * plan.rate_hz).floor() as usize;
    let mut late = 0u32;
    for (i, r) in robots.iter_mut().enumerate() {
        let arriving = radio.pass(k, i, a.new_cmd[i]);
        late += r.settle(plan, k, a.answered_by[i], arriving, silence) as u32;
        sent[i] = a.new_cmd[i].or(sent[i]);
        if r.stopped {
            radio.clear(i); // a stopped robot drives on nothing that was on its way
            sent[i] = None;
        }
    }

    // 3. with emulated robots, their wheels are what they do with the link's frames
    let hosted_wheels = hosted.is_some();
    if let Some(h) = hosted {
        h.drive(plan, robots, &give_up);
    }

    // 4. the ground truth of this sample, for the recording
    for (i, r) in robots.iter_mut().enumerate() {
        side.record(plan, k, i, r, plan.seen(k, i), &a, late)?;
    }
    side.bells.ring(Who::Supervisor);

    // 5. the robots move under the commands in force (emulated robots: their own wheels)
    for (i, r) in robots.iter_mut().enumerate() {
        let held = !hosted_wheels && (plan.held(k, i) || r.stopped);
        plant_advance(plan, &mut r.state, held);
    }
    Ok(())
}
