//! With a live camera (`PlanWire::camera_poses`) there is nothing to simulate: the robots are
//! real and `vision` publishes what the camera measured. `plant-sim` is then the robots' side
//! of the wire: per camera frame it collects the live agents' commands (within the deadline),
//! holds each robot's command in force, stops a robot whose agent has been silent for more
//! than 200 ms of sample time (wheels at zero), and publishes the record of the sample: the
//! measured pose (the only truth there is) with the command. The lab's link to the robots
//! reads the commands from `fm/commands`, or takes this module's place.

use crate::{drain_control, drain_status, Answer, Loop, Robot, SILENCE_S, STARTUP};
use formation::sim::Plan;
use std::time::{Duration, Instant};
use wire::*;

type Node = iceoryx2::node::Node<Ipc>;

pub fn run(node: &Node, pw: &PlanWire, plan: &Plan, svc: &Services<'_>) -> Result<(), Err> {
    let (n, run) = (plan.n, pw.run);
    let poses: Vec<_> = (1..=n)
        .map(|i| svc.pose(i)?.subscriber_builder().create().or_wire("pose"))
        .collect::<Result<_, _>>()?;
    let commands = svc
        .commands()?
        .subscriber_builder()
        .create()
        .or_wire("commands")?;
    let status_svc = svc.status()?;
    let status_pub = status_svc.publisher_builder().create().or_wire("status")?;
    let status_sub = status_svc.subscriber_builder().create().or_wire("status")?;
    let record_pub = svc
        .record()?
        .publisher_builder()
        .create()
        .or_wire("record")?;
    let control = svc.control()?;
    let control_sub = control.subscriber_builder().create().or_wire("control")?;
    let control_pub = control.publisher_builder().create().or_wire("control")?;
    let wake = svc
        .wake_plant()?
        .listener_builder()
        .create()
        .or_wire("wake")?;
    let wake_sup = svc
        .wake_supervisor()?
        .notifier_builder()
        .create()
        .or_wire("wake")?;
    let wake_agents = svc.agent_notifiers()?;

    let mut robots: Vec<Robot> = (0..n).map(|i| Robot::new(plan, i)).collect();
    let (mut malformed, mut stop, mut vision_ready) = (0u64, false, true);
    let silence_samples = (SILENCE_S * plan.rate_hz).floor() as usize;
    let deadline = Duration::from_micros(pw.deadline_us);
    let send_status = |seq: u64, exiting: bool, malformed: u64| {
        let mut s = zero_status();
        s.kind = status_kind::PLANT;
        s.run = run;
        s.agents = n as u32;
        s.seq = seq;
        s.exiting = exiting as u32;
        s.malformed = malformed;
        s.cpu_ns = cpu_ns();
        let _ = status_pub.send_copy(s);
        let _ = wake_sup.notify();
    };
    let t_start = Instant::now();
    while !robots.iter().all(|r| r.hello) && t_start.elapsed() < STARTUP {
        if node.wait(Duration::from_millis(2)).is_err() {
            return Ok(());
        }
        drain_status(
            &status_sub,
            run,
            n,
            &mut robots,
            &mut malformed,
            &mut vision_ready,
        );
        if drain_control(
            &control_sub,
            run,
            n,
            &mut robots,
            &mut stop,
            None,
            &control_pub,
            &wake_agents,
        ) {
            return Ok(());
        }
    }
    for r in robots.iter_mut() {
        r.live = r.hello;
    }
    send_status(0, false, malformed);

    // The frame being assembled: every robot's pose of sample `seq` (the camera publishes
    // them all, seen or not, one frame at a time).
    let mut frame: Vec<Option<PoseV1>> = vec![None; n];
    let mut seq: Option<u64> = None;
    let mut done: u64 = 0;
    let mut last_ready = Instant::now();
    while done < plan.samples as u64 {
        if node.wait(Duration::ZERO).is_err() || stop {
            break;
        }
        drain_status(
            &status_sub,
            run,
            n,
            &mut robots,
            &mut malformed,
            &mut vision_ready,
        );
        if drain_control(
            &control_sub,
            run,
            n,
            &mut robots,
            &mut stop,
            seq.map(|k| k as usize),
            &control_pub,
            &wake_agents,
        ) {
            break;
        }
        for (i, sub) in poses.iter().enumerate() {
            while let Some(s) = sub.receive().or_wire("pose")? {
                let p = *s;
                if p.validate(run, n).is_err() || p.robot as usize != i + 1 {
                    malformed += 1;
                    continue;
                }
                if seq.is_none_or(|k| p.seq > k) {
                    seq = Some(p.seq);
                    frame.iter_mut().for_each(|f| *f = None);
                }
                if seq == Some(p.seq) {
                    frame[i] = Some(p);
                }
            }
        }
        let (Some(k), true) = (seq, frame.iter().all(|f| f.is_some())) else {
            // Between frames; until the first, say that the robots' side is ready (the
            // camera starts a file when it hears it).
            if done == 0 && last_ready.elapsed() > Duration::from_millis(100) {
                send_status(0, false, malformed);
                last_ready = Instant::now();
            }
            let _ = wake.timed_wait(|_| {}, Duration::from_millis(5));
            continue;
        };
        if k >= plan.samples as u64 {
            break;
        }

        // The live agents' commands for this frame.
        let mut answered = vec![false; n];
        let mut missing_nb = vec![0u32; n];
        let mut new_cmd: Vec<Option<CommandV1>> = vec![None; n];
        let patience = if robots.iter().any(|r| r.expecting) {
            STARTUP
        } else {
            deadline
        };
        let until = Instant::now() + patience;
        let t_pub = now_ns();
        loop {
            while let Some(s) = commands.receive().or_wire("commands")? {
                let c = *s;
                if c.validate(run, n, plan.robot.max_wheel_speed).is_err() || c.seq > k {
                    malformed += 1;
                    continue;
                }
                let i = c.robot as usize - 1;
                robots[i].live = true;
                if c.seq == k {
                    answered[i] = true;
                    missing_nb[i] = c.missing_neighbours;
                    if c.kind == command_kind::NEW {
                        new_cmd[i] = Some(c);
                    }
                }
            }
            let now = Instant::now();
            if !(0..n).any(|i| robots[i].live && !answered[i]) || now >= until {
                break;
            }
            let _ = wake.timed_wait(|_| {}, (until - now).min(Duration::from_millis(5)));
        }
        let loop_ns = now_ns().saturating_sub(t_pub);
        let late = (0..n).filter(|&i| robots[i].live && !answered[i]).count() as u32;

        for i in 0..n {
            let r = &mut robots[i];
            r.settle(plan, k as usize, answered[i], new_cmd[i], silence_samples);
            // What the camera measured is the robot's pose; unseen, the last one stands.
            let p = frame[i].expect("complete frame");
            if p.seen == 1 {
                r.state.pos = p.pos;
                r.state.th = p.theta;
                r.state.v = p.speed;
                let (sn, cs) = p.theta.sin_cos();
                r.state.vel = [p.speed * cs, p.speed * sn, 0.0, 0.0];
            }
            let rec = r.record(
                plan,
                k as usize,
                i,
                p.seen == 1,
                Answer {
                    answered: answered[i],
                    new_command: new_cmd[i].is_some(),
                    missing_neighbours: missing_nb[i],
                },
                Loop {
                    run,
                    loop_ns,
                    late,
                    malformed,
                },
            );
            record_pub.send_copy(rec).or_wire("record send")?;
        }
        let _ = wake_sup.notify();
        done = k + 1;
        frame.iter_mut().for_each(|f| *f = None);
        if k % 30 == 29 {
            send_status(k, false, malformed);
        }
    }
    send_status(done, true, malformed);
    Ok(())
}
