//! `agent`: one robot's controller, as its own process.
//!
//! Waits for the plan, then per frame of its robot: computes its errors (eq. 5, 6), publishes
//! them for its neighbours, collects its current neighbours' errors for the same sample until
//! they are all in or a deadline passes (a silent neighbour is a missing link for that sample,
//! a_ij = 0), applies the control law and the dynamic extension, and publishes its wheel
//! command. It subscribes to its current neighbours only and moves its subscriptions when the
//! topology switches. All the mathematics is `formation::sim`'s.

use clap::Parser;
use formation::experiment::Experiment;
use formation::reference::MAX_DIMS;
use formation::sim::{
    agent_command, agent_errors, control_law, Command, LaneGains, Measurement, NeighbourState, Plan,
};
use formation::topology::Topology;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use wire::*;

#[derive(Parser)]
#[command(
    name = "agent",
    about = "One robot's formation controller (eq. 2-4, 34, 35) over iceoryx2"
)]
struct Args {
    /// Robot number, from 1
    #[arg(long)]
    id: usize,
    /// iceoryx2 domain (isolates independent systems on one machine)
    #[arg(long, default_value = "main")]
    domain: String,
    /// Exit when the parent process dies (set by `supervisor run` in lockstep mode)
    #[arg(long)]
    die_with_parent: bool,
    /// How long to wait for the plan, seconds
    #[arg(long, default_value_t = 60.0)]
    plan_timeout: f64,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    if args.id == 0 {
        eprintln!("agent: --id 0: robots are numbered from 1");
        return std::process::ExitCode::from(2);
    }
    if args.die_with_parent {
        die_with_parent();
    }
    let domain = match Domain::parse(&args.domain) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("agent {}: --domain: {e}", args.id);
            return std::process::ExitCode::from(2);
        }
    };
    // One robot, one controller: two agents would both command its wheels. The claim is
    // atomic (of two agents started at once for one robot, one gets it) and held for life.
    let mine = role::agent(args.id);
    let claimed = claim(&domain, &mine);
    let holder = alive_nodes(&domain)
        .into_iter()
        .find(|(name, _)| *name == mine);
    if let (Err(_), _) | (_, Some(_)) = (&claimed, &holder) {
        let pid = holder.map_or("unknown".into(), |(_, pid)| pid.to_string());
        eprintln!(
            "agent {}: robot {} already has an agent in domain {} (pid {pid})",
            args.id, args.id, domain.0
        );
        return std::process::ExitCode::from(2);
    }
    let result = run(&args, &domain);
    drop(claimed);
    // The last process of a domain to leave removes its files from /dev/shm.
    remove_domain_leftovers(&domain);
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("agent {}: {e}", args.id);
            // A robot number the plan does not have is the user's mistake; the rest is not.
            std::process::ExitCode::from(if e.to_string().starts_with("--id") {
                2
            } else {
                1
            })
        }
    }
}

/// The most topology switches one run takes (a `ctl` switch is a person's command; the plan
/// carries fewer).
const MAX_SWITCHES: usize = 4096;

/// Robot i's in-neighbours (j, a_ij), ascending, and the robots that listen to it.
type Links = (Vec<(usize, f64)>, Vec<usize>);

/// The topology in force at a sample: the plan's schedule, then the switches the pose source
/// assigned (each replaces the schedule from its sample on).
struct Topologies<'a> {
    exp: &'a Experiment,
    /// (from_seq, topology), in order of from_seq
    switches: Vec<(u64, Topology)>,
    cache: BTreeMap<(usize, usize), Links>,
}

impl<'a> Topologies<'a> {
    /// Takes a switch in force from sample `from` on (from a control message or the plan; the
    /// same switch may come by both): kept in order of `from`, once.
    /// Returns false for a switch no real system sends: past the plan's end, or one too many.
    fn learn(&mut self, from: u64, t: Topology) -> bool {
        if from >= self.exp.samples as u64 || self.switches.len() >= MAX_SWITCHES {
            return false;
        }
        if self.switches.iter().any(|(s, _)| *s == from) {
            return true;
        }
        self.switches.push((from, t));
        self.switches.sort_by_key(|s| s.0);
        self.cache.clear();
        true
    }

    /// Identifies the topology in force at sample k: (schedule segment, number of switches).
    fn key(&self, k: u64) -> (usize, usize) {
        let sw = self.switches.iter().filter(|(s, _)| *s <= k).count();
        let seg = if sw > 0 {
            usize::MAX
        } else {
            self.exp
                .schedule
                .segment_at_sample(k as usize, self.exp.rate_hz)
        };
        (seg, sw)
    }

    /// Identifies the topologies of samples k and k + 1 (and the switches known so far).
    fn pair(&self, k: u64) -> (usize, (usize, usize), (usize, usize)) {
        (self.switches.len(), self.key(k), self.key(k + 1))
    }

    /// In-neighbours (j, a_ij) of robot i, ascending, and the robots that listen to i.
    fn at(&mut self, k: u64, i: usize) -> &Links {
        let key = self.key(k);
        let n = self.exp.n;
        let (exp, switches) = (self.exp, &self.switches);
        self.cache.entry(key).or_insert_with(|| {
            let topo = if key.1 > 0 {
                &switches[key.1 - 1].1
            } else {
                &exp.schedule.segments[key.0].topology
            };
            let nb = topo.neighbours(n);
            let listeners = (0..n)
                .filter(|&j| nb[j].iter().any(|&(src, _)| src == i))
                .collect();
            (nb[i].clone(), listeners)
        })
    }
}

struct Neighbour {
    sub: Subscriber<Ipc, StateV1, ()>,
    /// the latest valid message, by sequence number
    latest: Option<StateV1>,
    /// false after it missed a deadline: not waited for until it speaks again
    live: bool,
}

impl Neighbour {
    /// Whether its state of sample k (or a later one) is in.
    fn has(&self, k: u64) -> bool {
        self.latest.is_some_and(|l| l.seq >= k)
    }
}

fn run(args: &Args, domain: &Domain) -> Result<(), Err> {
    let me = args.id;
    let node = domain.node(&format!("agent-{me}"))?;
    let Some(pw) = wait_for_plan(&node, Duration::from_secs_f64(args.plan_timeout))? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let (n, run) = (exp.n, pw.run);
    if me < 1 || me > n {
        return Err(format!("--id {me}: this system has robots 1..={n}").into());
    }
    let i = me - 1;
    let plan = Plan::new(&exp);
    let gains = LaneGains::of(&exp.gains);
    let svc = Services::new(&node, n);
    // Half the plant's deadline: an agent that waited for a silent neighbour still answers
    // the plant in time.
    let deadline = Duration::from_micros(pw.deadline_us / 2);

    let pose_sub = svc
        .pose(me)?
        .subscriber_builder()
        .create()
        .or_wire("pose")?;
    let state_pub = svc
        .state(me)?
        .publisher_builder()
        .create()
        .or_wire("state")?;
    let cmd_pub = svc
        .commands()?
        .publisher_builder()
        .create()
        .or_wire("commands")?;
    let status_pub = svc
        .status()?
        .publisher_builder()
        .create()
        .or_wire("status")?;
    let control_sub = svc
        .control()?
        .subscriber_builder()
        .create()
        .or_wire("control")?;
    let plan_sub = Services::plan(&node)?
        .subscriber_builder()
        .create()
        .or_wire("plan")?;
    // Wake-ups: the agents' bell (a sample's frames are out; control), my own (my
    // neighbours' states; control), and everyone else's.
    let (bells, _) = Doorbells::open(domain)?;
    let mut frames = bells.bell(Who::Agents);
    let mut wake = bells.bell(Who::Agent(me));
    let mut neighbours: BTreeMap<usize, Neighbour> = BTreeMap::new();
    let mut topo = Topologies {
        exp: &exp,
        switches: Vec::new(),
        cache: BTreeMap::new(),
    };

    // Subscribes to exactly the in-neighbours of sample k (before anyone publishes for k).
    let subscribe =
        |neighbours: &mut BTreeMap<usize, Neighbour>, want: &[(usize, f64)]| -> Result<(), Err> {
            neighbours.retain(|j, _| want.iter().any(|&(w, _)| w == *j));
            for &(j, _) in want {
                if let std::collections::btree_map::Entry::Vacant(v) = neighbours.entry(j) {
                    let sub = svc
                        .state(j + 1)?
                        .subscriber_builder()
                        .create()
                        .map_err(|e| format!("state {}: {e:?}", j + 1))?;
                    v.insert(Neighbour {
                        sub,
                        latest: None,
                        live: true,
                    });
                }
            }
            Ok(())
        };

    let mut stats = zero_status();
    stats.kind = status_kind::AGENT;
    stats.robot = me as u32;
    stats.run = run;
    stats.agents = n as u32;
    // The switches made before I started (a restarted agent must not use the schedule's
    // topology where `ctl` replaced it); a later plan brings any I missed on control (one
    // made while I was subscribing).
    learn_switches(&pw, n, &mut topo, &mut stats);
    // CPU time is counted from the first frame on: the control loop's cost, not start-up's.
    let cpu0 = std::cell::Cell::new(None::<u64>);
    // The hello and the goodbye wake the plant and the supervisor (the plant waits for the
    // one and stops waiting for this agent at the other); the periodic ones are read when
    // they next look, so that they never wake a process in the middle of a sample.
    let send_status = |stats: &mut StatusV2, exiting: bool, ring: bool| {
        stats.exiting = exiting as u32;
        stats.cpu_ns = cpu0.get().map_or(0, |c| cpu_ns() - c);
        let _ = status_pub.send_copy(*stats);
        if ring {
            bells.ring(Who::Supervisor);
            bells.ring(Who::Plant);
        }
    };

    // Ready for sample 0: subscribed to its neighbours; then hello.
    let first = topo.at(0, i).0.clone();
    let upcoming = |topo: &mut Topologies<'_>, k: u64| -> Vec<(usize, f64)> {
        let mut v = topo.at(k, i).0.clone();
        v.extend(topo.at(k + 1, i).0.iter().copied());
        v
    };
    subscribe(&mut neighbours, &upcoming(&mut topo, 0))?;
    // The topologies (of a sample and the next) the subscriptions are for: they change only
    // when the topology does.
    let mut subscribed = topo.pair(0);
    stats.neighbours = first.len() as u32;
    send_status(&mut stats, false, true);

    let mut prev: Option<Command<f64>> = None;
    // a live agent is served at most one sample per period (real time) or per deadline
    // (lockstep: the plant waits that long for it)
    let step = if pw.lockstep {
        Duration::from_micros(pw.deadline_us).min(Duration::from_secs_f64(1.0 / exp.rate_hz))
    } else {
        Duration::from_secs_f64(1.0 / exp.rate_hz)
    };
    let mut gate = gate::FrameGate::new(step);
    let mut last_frame_at: Option<Instant> = None;
    let samples = exp.samples as u64;
    let mut last_status = Instant::now();
    // Where the CPU time goes, per phase (wire::phase); counted from the first frame on.
    let mut c_last = 0u64;
    // Real time: wake once `warm_up` before the next frame is due (a period after this one
    // came) and touch the ports the frame will need, so that it finds them in the caches.
    let warm_up = (!pw.lockstep && pw.warm_up_us > 0).then(|| Duration::from_micros(pw.warm_up_us));
    let period = Duration::from_secs_f64(1.0 / exp.rate_hz);
    let mut warm_at: Option<Instant> = None;
    // Status once a second at the plan's rate, the agents in turn (not all in one sample).
    let every = exp.rate_hz.round().max(1.0) as u64;
    loop {
        if termination_requested() {
            break;
        }
        // The newest valid frame of my robot within reach of the last (`wire::gate`).
        let mut frame: Option<PoseV1> = None;
        while let Some(s) = pose_sub.receive().or_wire("pose")? {
            let p = *s;
            if p.validate(run, n, samples).is_err() || p.robot as usize != me {
                stats.malformed += 1;
                continue;
            }
            match gate.judge(p.seq, Instant::now()) {
                gate::Verdict::Take if frame.is_none_or(|f| p.seq > f.seq) => frame = Some(p),
                gate::Verdict::Refused => stats.malformed += 1,
                _ => {}
            }
        }
        // Control after the frame: the pose source publishes a topology switch before the
        // frame it applies to, so none slips past the frame read here.
        if drain_control(&control_sub, run, n, &mut topo, &mut stats)? {
            break;
        }
        let Some(pose) = frame else {
            // Between samples: block until the frames are out (or it is time to warm up).
            let mut limit = Duration::from_millis(50);
            if let Some(at) = warm_at {
                let now = Instant::now();
                if at <= now {
                    warm_at = None;
                    take_states(&mut neighbours, None, (run, n, samples), &mut stats);
                    let _ = state_pub.update_connections();
                    let _ = cmd_pub.update_connections();
                    continue; // and the frame and control, at the top
                }
                limit = limit.min(at - now);
            }
            frames.wait(limit);
            stats.wakes += 1;
            if plant_gone(domain, &mut last_frame_at) {
                break; // the plan is done (or its plant died) and nobody stopped me
            }
            if last_status.elapsed() > Duration::from_millis(500) {
                send_status(&mut stats, false, false);
                last_status = Instant::now();
            }
            continue;
        };
        let (t_frame, frame_at) = (now_ns(), Instant::now());
        last_frame_at = Some(frame_at);
        warm_at = warm_up.map(|w| frame_at + period.saturating_sub(w));
        let k = pose.seq;
        let c_pose = cpu_ns();
        if cpu0.get().is_none() {
            cpu0.set(Some(c_pose));
        } else {
            stats.phase_cpu_ns[phase::POSE] += c_pose - c_last;
        }
        gate.took(k, frame_at);
        stats.poses += 1;
        stats.seq = k;
        let (in_nb, listeners) = topo.at(k, i).clone();
        let pair = topo.pair(k);
        if subscribed != pair {
            subscribe(&mut neighbours, &upcoming(&mut topo, k))?;
            subscribed = pair;
        }
        // (Re)start: continue from the command the robot executes, if the source knows it.
        let mut prev_cmd = prev.unwrap_or_else(|| start_command(&plan, i, &pose));

        let mut state = zero_state();
        state.robot = me as u32;
        state.run = run;
        state.seq = k;
        let kc = pose.capture_seq as usize;
        let own = (pose.seen == 1).then(|| {
            let m = Measurement {
                pos: pose.pos,
                th: pose.theta,
                v: pose.speed,
                vel: pose.vel,
            };
            agent_errors(&plan, kc, i, &m)
        });
        if let Some(o) = &own {
            state.valid = 1;
            state.e = o.e;
            state.de = o.de;
            state.vm = o.vm;
            state.u_prev = prev_cmd.u;
        }
        state_pub.send_copy(state).or_wire("state send")?;
        // Wake the agents that read my state: a ring at a process that is not waiting is one
        // atomic add (the doorbell), so there is nothing to gain by guessing who waits.
        for j in &listeners {
            bells.ring(Who::Agent(j + 1));
        }

        let c_state = cpu_ns();
        stats.phase_cpu_ns[phase::STATE] += c_state - c_pose;
        let mut c_heard = c_state;
        let mut cmd = zero_command();
        cmd.robot = me as u32;
        cmd.run = run;
        cmd.seq = k;
        cmd.t_ns = [t_frame, now_ns(), 0];
        if let Some(own) = own {
            // Collect the neighbours' states of sample k.
            let until = Instant::now() + deadline;
            loop {
                take_states(&mut neighbours, Some(k), (run, n, samples), &mut stats);
                let waiting = in_nb
                    .iter()
                    .filter(|(j, _)| neighbours.get(j).is_some_and(|nb| nb.live && !nb.has(k)))
                    .count();
                if waiting == 0 {
                    break;
                }
                let now = Instant::now();
                if now >= until {
                    for (j, _) in &in_nb {
                        if let Some(nb) = neighbours.get_mut(j) {
                            if !nb.has(k) {
                                nb.live = false;
                            }
                        }
                    }
                    break;
                }
                // Woken once, by the last of them to ring (or by anything else that rings).
                wake.wait_for(waiting as u32, (until - now).min(Duration::from_millis(5)));
                stats.wakes += 1;
            }
            c_heard = cpu_ns();
            stats.phase_cpu_ns[phase::NEIGHBOURS] += c_heard - c_state;
            let mut missing = 0u32;
            let mut heard: Vec<(f64, &StateV1)> = Vec::with_capacity(in_nb.len());
            for &(j, w) in &in_nb {
                match neighbours.get(&j).and_then(|nb| nb.latest.as_ref()) {
                    Some(st) if st.seq == k && st.valid == 1 => heard.push((w, st)),
                    Some(st) if st.seq == k => {} // not in its frame: a missing link, not a fault
                    _ => missing += 1,
                }
            }
            let nstates = heard.iter().map(|(w, st)| {
                (
                    *w,
                    NeighbourState {
                        e: &st.e,
                        de: &st.de,
                        vm: &st.vm,
                        u_prev: &st.u_prev,
                    },
                )
            });
            let u = control_law(&plan, &gains, kc, i, &own, nstates);
            let c = agent_command(&plan, &prev_cmd, &own, u);
            prev_cmd = c;
            cmd.kind = command_kind::NEW;
            cmd.u = c.u;
            cmd.v_cmd = c.v_cmd;
            cmd.omega = c.omega;
            cmd.wl = c.wl;
            cmd.wr = c.wr;
            cmd.saturated = c.saturated as u32;
            cmd.missing_neighbours = missing;
            if missing > 0 {
                stats.samples_missing_neighbours += 1;
            }
            stats.error_norm = own.e[..plan.dims].iter().map(|x| x * x).sum::<f64>().sqrt();
        } else {
            cmd.kind = command_kind::HOLD;
        }
        prev = Some(prev_cmd);
        cmd.t_ns[2] = now_ns();
        cmd_pub.send_copy(cmd).or_wire("command send")?;
        stats.commands += 1;
        bells.ring(Who::Plant);
        c_last = cpu_ns();
        stats.phase_cpu_ns[phase::COMMAND] += c_last - c_heard;

        // The plan (republished every 200 ms), off the sample's path: it brings a switch I
        // missed on control, which happens only to an agent subscribing during a switch.
        while let Some(m) = plan_sub.receive().or_wire("plan")? {
            match PlanWire::decode(&m) {
                Ok(p) if p.run == run => learn_switches(&p, n, &mut topo, &mut stats),
                Ok(_) => {} // another run's plan: not for me
                Err(_) => stats.malformed += 1,
            }
        }
        // Subscribe now to the neighbours of the next two samples.
        let pair = topo.pair(k + 1);
        if subscribed != pair {
            subscribe(&mut neighbours, &upcoming(&mut topo, k + 1))?;
            subscribed = pair;
        }
        stats.neighbours = topo.at(k + 1, i).0.len() as u32;
        if k % every == me as u64 % every || last_status.elapsed() > Duration::from_millis(500) {
            send_status(&mut stats, false, false);
            last_status = Instant::now();
        }
    }
    send_status(&mut stats, true, true);
    Ok(())
}

/// Takes every state the neighbours published (valid ones kept, by sequence number; the rest
/// counted as malformed), or, with `missing_for: Some(k)`, those of the neighbours whose
/// state of sample k is not in yet (the others' queues wait for the next call). A neighbour
/// that speaks is live again.
fn take_states(
    neighbours: &mut BTreeMap<usize, Neighbour>,
    missing_for: Option<u64>,
    (run, n, samples): (u64, usize, u64),
    stats: &mut StatusV2,
) {
    for (j, nb) in neighbours.iter_mut() {
        if missing_for.is_some_and(|k| nb.has(k)) {
            continue;
        }
        while let Ok(Some(s)) = nb.sub.receive() {
            let st = *s;
            if st.validate(run, n, samples).is_err() || st.robot as usize != j + 1 {
                stats.malformed += 1;
                continue;
            }
            nb.live = true;
            if nb.latest.is_none_or(|l| st.seq >= l.seq) {
                nb.latest = Some(st);
            }
        }
    }
}

/// How long an agent waits without a frame before it looks whether its plant still runs.
const QUIET: Duration = Duration::from_secs(1);

/// Whether the plant that served my frames has left the domain (checked once a second of
/// quiet after a frame, since it lists the domain's nodes): when no supervisor is left to
/// stop me, the end of the plan ends me too.
fn plant_gone(domain: &Domain, last_frame_at: &mut Option<Instant>) -> bool {
    let Some(at) = *last_frame_at else {
        return false;
    };
    if at.elapsed() < QUIET {
        return false;
    }
    *last_frame_at = Some(Instant::now()); // look again a second later
    !alive_nodes(domain)
        .iter()
        .any(|(name, _)| name == "plant-sim")
}

/// Takes the topology switches a plan carries (see [`PlanWire::switches`]).
fn learn_switches(pw: &PlanWire, n: usize, topo: &mut Topologies<'_>, stats: &mut StatusV2) {
    for sw in &pw.switches {
        match sw.topology() {
            Ok(t) if sw.n as usize == n => {
                if !topo.learn(sw.from_seq, t) {
                    stats.malformed += 1;
                }
            }
            _ => stats.malformed += 1,
        }
    }
}

/// Applies control messages: topology switches; returns true on stop.
fn drain_control(
    sub: &Subscriber<Ipc, ControlV1, ()>,
    run: u64,
    n: usize,
    topo: &mut Topologies<'_>,
    stats: &mut StatusV2,
) -> Result<bool, Err> {
    while let Some(s) = sub.receive().or_wire("control")? {
        let c = *s;
        if c.version != WIRE_VERSION || (c.run != run && c.run != 0) {
            stats.malformed += 1;
            continue;
        }
        match c.op {
            control_op::STOP => return Ok(true),
            control_op::TOPOLOGY => match control_topology(&c) {
                Ok(t) if c.n as usize == n => {
                    if !topo.learn(c.from_seq, t) {
                        stats.malformed += 1;
                    }
                }
                _ => stats.malformed += 1,
            },
            _ => {}
        }
    }
    Ok(false)
}

/// The command an agent starts from: the plan's initial one at the start of a run, or the one
/// the robot is executing (when the pose source knows it), or its measured speed.
fn start_command(plan: &Plan, i: usize, pose: &PoseV1) -> Command<f64> {
    let mut c = formation::sim::PlantRobot::<f64>::initial(plan, i).cmd;
    if pose.seq == 0 {
        return c;
    }
    if pose.hint_v_cmd.is_finite() && pose.hint_u.iter().all(|x| x.is_finite()) {
        c.v_cmd = pose.hint_v_cmd;
        c.u = pose.hint_u;
    } else {
        c.v_cmd = pose.speed;
        c.u = [0.0; MAX_DIMS];
    }
    c
}
