//! `agent`: one robot's controller, as its own process.
//!
//! Waits for the plan, then per frame of its robot: computes its errors (eq. 5, 6) and its
//! current neighbours' from their measurements in the camera's scene, takes each neighbour's
//! acceleration from the state it sent after its last command (normally in already; waited
//! for until a deadline: a silent neighbour is a missing link for that sample, a_ij = 0),
//! applies the control law and the dynamic extension, publishes its wheel command, and then
//! its own state for the next sample. It subscribes to its current neighbours only and moves
//! its subscriptions when the topology switches. All the mathematics is `formation::sim`'s.

mod connect;
mod neighbours;
mod ports;
mod profile;
mod scene;
mod topologies;

use clap::Parser;
use formation::experiment::Experiment;
use formation::sim::{
    agent_command, agent_errors, control_law, AgentErrors, Command, LaneGains, NeighbourState, Plan,
};
use neighbours::{Checks, Neighbours};
use ports::Ports;
use profile::Cpu;
use scene::Scene;
use std::time::{Duration, Instant};
use topologies::{Pair, Topologies};
use wire::{
    alive_nodes, claim, command_kind, gate, now_ns, phase, role, run_member, status_kind,
    termination_requested, wait_for_plan, zero_command, zero_state, zero_status, Claim, CommandV3,
    Control, ControlReader, Domain, Error, MemberArgs, OrWire, PlanWire, PoseV1, Refused,
    ScenePose, Services, StateV1, StatusV3, Vec4, Who,
};

#[derive(Parser)]
#[command(
    name = "agent",
    about = "One robot's formation controller (eq. 2-4, 34, 35) over iceoryx2"
)]
struct Args {
    /// Robot number, from 1
    #[arg(long)]
    id: usize,
    #[command(flatten)]
    member: MemberArgs,
    /// Join from another machine: start this host's gateway (unless one runs), connected to
    /// the gateway of the supervisor's host at tcp/ADDR:PORT
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    connect: Option<String>,
    /// Run on one processor only: the (id - 1)th of those this process may use, modulo
    /// their number (`supervisor run --pin-agents`)
    #[arg(long)]
    pin: bool,
    #[command(flatten)]
    log: wire::LogArgs,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    args.log.init();
    if args.id == 0 {
        eprintln!("agent: --id 0: robots are numbered from 1");
        return std::process::ExitCode::from(2);
    }
    run_member("agent", Some(args.id), &args.member, |domain| {
        if let Some(Err(e)) = args.connect.as_deref().map(wire::check_endpoint) {
            return Err(Refused(format!("--connect {e}")).into());
        }
        let gateway = match args.connect.as_deref() {
            Some(ep) => connect::join(domain, ep)?,
            None => None,
        };
        let claimed = take_robot(domain, args.id)?;
        tracing::info!(robot = args.id, pid = std::process::id(), domain = %domain.0, "agent started");
        let result = run(&args, domain);
        // (a gateway this agent started ends by itself once no agent is left on this host)
        drop(gateway);
        drop(claimed);
        result
    })
}

/// One robot, one controller: two agents would both command its wheels. The claim is atomic
/// (of two agents started at once for one robot, one gets it) and held for life (across
/// hosts, a node of that name the gateway knows on another host also counts).
fn take_robot(domain: &Domain, id: usize) -> Result<Claim, Refused> {
    let mine = role::agent(id);
    let claimed = claim(domain, &mine);
    let holder = || {
        alive_nodes(domain)
            .into_iter()
            .find(|(name, _)| *name == mine)
    };
    let mut held = holder();
    // Holding the claim, a node of that name still listed alive is one that is dying (a
    // killed agent's node outlives it a moment): wait for it, refuse only if it stays.
    let t0 = std::time::Instant::now();
    while claimed.is_ok() && held.is_some() && t0.elapsed() < std::time::Duration::from_secs(2) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        held = holder();
    }
    match (claimed, held) {
        (Ok(c), None) => Ok(c),
        (_, held) => {
            let pid = held.map_or("unknown".into(), |(_, pid)| pid.to_string());
            Err(Refused(format!(
                "robot {id} already has an agent in domain {} (pid {pid})",
                domain.0
            )))
        }
    }
}

fn run(args: &Args, domain: &Domain) -> Result<(), Error> {
    let me = args.id;
    if args.pin {
        let cpu = wire::pin_to_one_cpu(me.saturating_sub(1)).map_err(|e| format!("--pin: {e}"))?;
        tracing::info!(robot = me, cpu, "pinned");
    }
    let node = domain.node(&format!("agent-{me}"))?;
    let Some(pw) = wait_for_plan(&node, args.member.plan_timeout(60.0)?)? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let exp = pw.experiment()?;
    let (n, run) = (exp.n, pw.run);
    if me < 1 || me > n {
        return Err(Refused(format!("--id {me}: this system has robots 1..={n}")).into());
    }
    tracing::info!(robot = me, run = %format!("{run:x}"), n, experiment = %exp.name, "plan received");
    let svc = Services::new(&node, n);
    let plan = Plan::new(&exp);
    let mut a = Agent {
        i: me - 1,
        checks: (run, n, exp.samples as u64),
        plan: &plan,
        gains: LaneGains::of(&exp.gains),
        // Half the plant's deadline: an agent that waited for a silent neighbour still
        // answers the plant in time.
        deadline: Duration::from_micros(pw.deadline_us / 2),
        ports: Ports::open(&svc, domain, me, run)?,
        svc: &svc,
        neighbours: Neighbours::default(),
        topo: Topologies::new(&exp),
        subscribed: None,
        stats: zero_status(),
        cpu: Cpu::for_robot(me - 1),
        prev: None,
        scene: Scene::open(&svc, n, plan.safety.is_some())?,
        buffers: Default::default(),
    };
    a.stats.kind = status_kind::AGENT;
    a.stats.robot = me as u32;
    a.stats.run = run;
    a.stats.agents = n as u32;
    // The switches made before I started (a restarted agent must not use the schedule's
    // topology where `ctl` replaced it); a later plan brings any I missed on control (one
    // made while I was subscribing).
    a.stats.malformed += a.topo.learn_plan(&pw);
    // Ready for sample 0: subscribed to its neighbours; then hello.
    a.subscribe_for(0)?;
    a.stats.neighbours = a.topo.at(0, a.i).0.len() as u32;
    a.ports.send_status(&mut a.stats, None, false, true);
    a.serve(&pw, &exp, domain)?;
    a.ports.send_status(&mut a.stats, a.cpu.start, true, true);
    Ok(())
}

/// The rhythm of an agent's loop: which frames it takes, when it last had one, when it warms
/// up, and which samples are its turn for its status and for a look at the plan.
struct Pace {
    period: Duration,
    gate: gate::FrameGate,
    last_frame_at: Option<Instant>,
    plant_missing_since: Option<Instant>,
    last_status: Instant,
    /// real time: wake this long before the next frame is due (a period after this one came)
    /// and touch the ports the frame will need, so that it finds them warm
    warm_up: Option<Duration>,
    warm_at: Option<Instant>,
    /// status once a second at the plan's rate, the agents in turn (not all in one sample)
    status_every: u64,
    /// the plan, for a switch missed on control: looked at twice in each period of its
    /// republishing, not at every sample (an empty look is a walk over its connections), the
    /// agents in turn
    plan_every: u64,
    /// my robot's number, from 1: my turn
    me: u64,
}

impl Pace {
    fn new(pw: &PlanWire, exp: &Experiment, i: usize) -> Pace {
        let period = Duration::from_secs_f64(1.0 / exp.rate_hz);
        // a live agent is served at most one sample per period (real time) or per deadline
        // (lockstep: the plant waits that long for it)
        let step = match pw.lockstep {
            true => Duration::from_micros(pw.deadline_us).min(period),
            false => period,
        };
        Pace {
            period,
            gate: gate::FrameGate::new(step),
            last_frame_at: None,
            plant_missing_since: None,
            last_status: Instant::now(),
            warm_up: (!pw.lockstep && pw.warm_up_us > 0)
                .then(|| Duration::from_micros(pw.warm_up_us)),
            warm_at: None,
            status_every: exp.rate_hz.round().max(1.0) as u64,
            plan_every: (exp.rate_hz * wire::PLAN_REPUBLISH.as_secs_f64() / 2.0).max(1.0) as u64,
            me: i as u64 + 1,
        }
    }

    /// Frame `seq` taken at `at`.
    fn took(&mut self, seq: u64, at: Instant) {
        self.last_frame_at = Some(at);
        self.warm_at = self.warm_up.map(|w| at + self.period.saturating_sub(w));
        self.gate.took(seq, at);
    }
}

/// The longest an agent goes without sending its status.
const STATUS_AT_LEAST: Duration = Duration::from_millis(500);

/// How often an agent says hello again until its first frame comes.
const HELLO_REPEAT: Duration = Duration::from_millis(10);

/// One robot's controller at work.
struct Agent<'a> {
    i: usize,
    checks: Checks,
    plan: &'a Plan,
    gains: LaneGains<f64>,
    deadline: Duration,
    ports: Ports,
    svc: &'a Services<'a>,
    neighbours: Neighbours,
    topo: Topologies<'a>,
    /// the topologies the subscriptions are for: they change only when the topology does
    subscribed: Option<Pair>,
    stats: StatusV3,
    cpu: Cpu,
    /// the command in force (None: none yet, the robot's or the plan's is taken)
    prev: Option<Command<f64>>,
    /// every robot's measurement of the frame, and the plan's safety filter
    scene: Scene,
    /// a sample's in-neighbours and their terms, kept from one sample to the next
    buffers: (Vec<(usize, f64)>, Vec<Heard>),
}

/// A neighbour's terms for my control law: its weight, its errors, its acceleration.
type Heard = (f64, AgentErrors<f64>, Vec4);

impl Agent<'_> {
    /// Subscribes to the in-neighbours of samples k and k + 1, if they changed.
    fn subscribe_for(&mut self, k: u64) -> Result<(), Error> {
        let pair = self.topo.pair(k);
        if self.subscribed != Some(pair) {
            let want = self.topo.upcoming(k, self.i);
            self.neighbours.subscribe(self.svc, &want)?;
            self.subscribed = Some(pair);
        }
        Ok(())
    }

    /// The control loop: a sample per frame until a stop, the end of the node, or the end of
    /// the plant.
    fn serve(&mut self, pw: &PlanWire, exp: &Experiment, domain: &Domain) -> Result<(), Error> {
        let mut pace = Pace::new(pw, exp, self.i);
        // Whether to look for a frame and control before waiting. Not right after a sample:
        // the agents' bell counts every ring since its last wait returned, and each frame
        // and control message is rung after it is out, so one published since ends the
        // next wait at once, and the look after that wait takes it.
        let mut look = true;
        loop {
            // (right after a sample, straight to the wait: a signal ends it, and the look
            // after it asks)
            if look && termination_requested() {
                return Ok(());
            }
            let frame = match look {
                true => (self.ports).newest_frame(&pace.gate, self.checks, &mut self.stats)?,
                false => None,
            };
            // Control after the frame: the pose source publishes a topology switch before
            // the frame it applies to, so none slips past the frame read here.
            if look
                && self.ports.control_news()
                && drain_control(&self.ports.control, &mut self.topo, &mut self.stats)?
            {
                return Ok(());
            }
            look = true;
            let Some(pose) = frame else {
                match self.between_samples(&mut pace, domain)? {
                    true => continue,
                    false => return Ok(()), // the plan is done (or its plant died)
                }
            };
            let (t_frame, frame_at) = (now_ns(), Instant::now());
            pace.took(pose.seq, frame_at);
            self.sample(&pose, (t_frame, frame_at))?;
            self.after_sample(&mut pace, pose.seq)?;
            look = false;
        }
    }

    /// Between samples: blocks until the frames are out (or it is time to warm up). Before
    /// the first frame the hello is repeated until the samples start: one sent before the
    /// plant subscribed is lost, and the plant waits for it. False once the plant is gone
    /// and nobody stopped me.
    fn between_samples(&mut self, pace: &mut Pace, domain: &Domain) -> Result<bool, Error> {
        let mut limit = match pace.last_frame_at {
            None => HELLO_REPEAT,
            Some(_) => Duration::from_millis(50),
        };
        if let Some(at) = pace.warm_at {
            let now = Instant::now();
            if at <= now {
                pace.warm_at = None;
                self.warm_up()?;
                return Ok(true); // and the frame and control, at the top
            }
            limit = limit.min(at - now);
        }
        self.ports.frames.wait(limit);
        self.stats.wakes += 1;
        let now = Instant::now();
        if plant_gone(
            domain,
            now,
            &mut pace.last_frame_at,
            &mut pace.plant_missing_since,
        ) {
            return Ok(false);
        }
        let quiet = now.saturating_duration_since(pace.last_status);
        if pace.last_frame_at.is_none() && quiet >= HELLO_REPEAT {
            self.ports.send_status(&mut self.stats, None, false, true);
            pace.last_status = now;
        } else if quiet > STATUS_AT_LEAST {
            self.status();
            pace.last_status = now;
        }
        Ok(true)
    }

    /// After sample k: the plan (in my turn), the neighbours of the next samples, my status
    /// (in my turn, or when half a second passed without one).
    fn after_sample(&mut self, pace: &mut Pace, k: u64) -> Result<(), Error> {
        if (k + pace.me).is_multiple_of(pace.plan_every) {
            self.ports.drain_plan(&mut self.topo, &mut self.stats)?;
            self.ports.look_at_control_anyway();
        }
        // A switch the plan brought: subscribe now to the neighbours of the next samples.
        self.subscribe_for(k + 1)?;
        self.stats.neighbours = self.topo.at(k + 1, self.i).0.len() as u32;
        let every = pace.status_every;
        // (the time of my frame stands for now: a sample is short)
        let at = pace.last_frame_at.unwrap_or_else(Instant::now);
        if k % every == pace.me % every
            || at.saturating_duration_since(pace.last_status) > STATUS_AT_LEAST
        {
            self.status();
            pace.last_status = at;
        }
        // (the next sample's first phase, if it is profiled: see `profile.rs`)
        self.cpu.mark(&mut self.stats, k + 1, phase::TO_WAIT);
        Ok(())
    }

    /// Before a frame: takes what came for it (the neighbours' states, a scene) and touches
    /// the publishers, so that the frame finds them in the caches.
    fn warm_up(&mut self) -> Result<(), Error> {
        self.neighbours.take(None, self.checks, &mut self.stats);
        self.scene.take(None, self.checks, &mut self.stats)?;
        self.ports.warm_up();
        Ok(())
    }

    fn status(&mut self) {
        self.ports
            .send_status(&mut self.stats, self.cpu.start, false, false);
    }

    /// One sample: my errors, my neighbours' from the scene with their accelerations from
    /// their states (within the deadline), the control law and the dynamic extension, my
    /// state for the next sample out to my listeners, my command out to the plant.
    fn sample(&mut self, pose: &PoseV1, (t_frame, frame_at): (u64, Instant)) -> Result<(), Error> {
        let (i, k, plan) = (self.i, pose.seq, self.plan);
        self.cpu.mark(&mut self.stats, k, phase::POSE);
        self.stats.poses += 1;
        self.stats.seq = k;
        // (the buffers of every sample, lent out for this one)
        let (mut in_nb, mut heard) = std::mem::take(&mut self.buffers);
        in_nb.clone_from(&self.topo.at(k, i).0);
        self.subscribe_for(k)?;
        // (Re)start: continue from the command the robot executes, if the source knows it.
        let mut prev_cmd = self.prev.unwrap_or_else(|| start_command(plan, i, pose));
        let kc = pose.capture_seq as usize;
        let own =
            (pose.seen == 1).then(|| agent_errors(plan, kc, i, &ScenePose::of(pose).measurement()));
        let mut cmd = zero_command();
        cmd.robot = self.stats.robot;
        cmd.run = self.stats.run;
        cmd.seq = k;
        cmd.pid = self.stats.pid; // this process's, read once (getpid is a system call)
        cmd.kind = command_kind::HOLD;
        cmd.t_ns = [t_frame, t_frame, 0]; // a hold has no neighbours' terms
        if let Some(own) = &own {
            let missing = self.hear(pose, (&in_nb, frame_at), &mut heard)?;
            cmd.t_ns[1] = now_ns();
            let nstates = heard.iter().map(|(w, e, u)| {
                let s = NeighbourState {
                    e: &e.e,
                    de: &e.de,
                    vm: &e.vm,
                    u_prev: u,
                };
                (*w, s)
            });
            let u = control_law(plan, &self.gains, kc, i, own, nstates);
            prev_cmd = agent_command(plan, &prev_cmd, own, u);
            if let Some(s) = &plan.safety {
                self.scene.filter(plan, s, (pose, i), &mut prev_cmd);
            }
            fill_command(&mut cmd, &prev_cmd, missing);
            self.stats.samples_missing_neighbours += (missing > 0) as u64;
            self.stats.error_norm = own.e[..plan.dims].iter().map(|x| x * x).sum::<f64>().sqrt();
        }
        self.prev = Some(prev_cmd);
        self.buffers = (in_nb, heard);
        // Subscribed to the next samples' neighbours before my command lets the plant on to
        // the next frame (lockstep): none of their states for it is sent before I listen.
        self.subscribe_for(k + 1)?;
        // My state for the next sample before my command: in lockstep the plant sends the
        // next frame once it has every command, and every state for it is in by then.
        if k + 1 < self.checks.2 {
            let state = state_message(&self.stats, own.as_ref(), &prev_cmd);
            self.ports.state.send_copy(state).or_wire("state send")?;
            // Wake the agents that read it, should one be waiting for it: a ring at a
            // process that is not waiting is one atomic add (the doorbell).
            for j in &self.topo.at(k + 1, i).1 {
                self.ports.bells.ring(Who::Agent(j + 1));
            }
        }
        cmd.t_ns[2] = now_ns();
        self.ports.command.send_copy(cmd).or_wire("command send")?;
        self.stats.commands += 1;
        self.ports.bells.ring(Who::Plant);
        self.cpu.mark(&mut self.stats, k, phase::COMMAND);
        Ok(())
    }

    /// My in-neighbours' terms for sample k into `heard`: each one's errors (from its entry
    /// of the scene) and acceleration (from its state for sample k; at sample 0, its initial
    /// command's, which the plan gives), with its weight; returns how many are missing links
    /// (no state within the deadline from my frame, taken at `frame_at`, or no scene). A
    /// neighbour the camera does not see is left out and is not missing (as in
    /// `formation::sim`).
    fn hear(
        &mut self,
        pose: &PoseV1,
        (in_nb, frame_at): (&[(usize, f64)], Instant),
        heard: &mut Vec<Heard>,
    ) -> Result<u32, Error> {
        let (k, plan, checks) = (pose.seq, self.plan, self.checks);
        let until = frame_at + self.deadline;
        let frames = &mut self.ports.frames;
        let scene = (self.scene).find(
            (pose, self.i, in_nb),
            until,
            frames,
            checks,
            &mut self.stats,
        )?;
        self.cpu.mark(&mut self.stats, k, phase::SCENE);
        if k > 0 {
            let wake = &mut self.ports.wake;
            (self.neighbours).collect(k, in_nb, until, wake, checks, &mut self.stats);
        }
        heard.clear();
        let mut missing = 0;
        for &(j, w) in in_nb {
            let u = match k {
                0 => Some(formation::sim::PlantRobot::<f64>::initial(plan, j).cmd.u),
                _ => self.neighbours.state(j, k).map(|s| s.u_prev),
            };
            match (scene, u) {
                (true, Some(u)) => heard.extend(self.scene.errors_of(plan, j).map(|e| (w, e, u))),
                _ => missing += 1,
            }
        }
        self.cpu.mark(&mut self.stats, k, phase::NEIGHBOURS);
        Ok(missing)
    }
}

/// My state for the next sample, for my neighbours: the acceleration of my command in force,
/// and my errors of this sample (eq. 5, 6) when my robot was in its frame.
fn state_message(stats: &StatusV3, own: Option<&AgentErrors<f64>>, prev: &Command<f64>) -> StateV1 {
    let mut state = zero_state();
    state.robot = stats.robot;
    state.run = stats.run;
    state.seq = stats.seq + 1;
    state.u_prev = prev.u;
    if let Some(o) = own {
        state.valid = 1;
        state.e = o.e;
        state.de = o.de;
        state.vm = o.vm;
    }
    state
}

/// A new wheel command on the wire.
fn fill_command(cmd: &mut CommandV3, c: &Command<f64>, missing: u32) {
    cmd.kind = command_kind::NEW;
    cmd.u = c.u;
    cmd.v_cmd = c.v_cmd;
    cmd.omega = c.omega;
    cmd.wl = c.wl;
    cmd.wr = c.wr;
    cmd.saturated = c.saturated as u32;
    cmd.safety = c.safety().code();
    cmd.missing_neighbours = missing;
}

/// How long an agent waits without a frame before it looks whether its plant still runs.
const QUIET: Duration = Duration::from_secs(1);

/// On a host with a gateway, how long the plant may be unheard of before the agent takes it
/// for gone: a plant on another host is unheard of while the network between them is cut,
/// and the agent must be there to rejoin when it is back.
const PARTITION_GRACE: Duration = Duration::from_secs(30);

/// Whether the plant that served my frames has left the domain (checked once a second of
/// quiet after a frame, since it lists the domain's nodes): when no supervisor is left to
/// stop me, the end of the plan ends me too. `missing_since`: when it was first found
/// missing, for [`PARTITION_GRACE`].
fn plant_gone(
    domain: &Domain,
    now: Instant,
    last_frame_at: &mut Option<Instant>,
    missing_since: &mut Option<Instant>,
) -> bool {
    let Some(at) = *last_frame_at else {
        return false;
    };
    if now.saturating_duration_since(at) < QUIET {
        return false;
    }
    *last_frame_at = Some(now); // look again a second later
    let here = alive_nodes(domain)
        .iter()
        .any(|(name, _)| name == "plant-sim");
    if here {
        *missing_since = None;
        return false;
    }
    if !wire::gateway_joined(&domain.prefix()) {
        return true;
    }
    missing_since.get_or_insert_with(Instant::now).elapsed() >= PARTITION_GRACE
}

/// Applies control messages: topology switches; returns true on stop.
fn drain_control(
    control: &ControlReader,
    topo: &mut Topologies<'_>,
    stats: &mut StatusV3,
) -> Result<bool, Error> {
    while let Some(c) = control.next()? {
        match c {
            Ok(Control::Stop) => return Ok(true),
            Ok(Control::Topology { from_seq, topology }) => {
                if !topo.learn(from_seq, topology) {
                    stats.malformed += 1;
                }
            }
            Ok(_) => {}
            Err(_) => stats.malformed += 1,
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
        c.u = [0.0; formation::reference::MAX_DIMS];
    }
    c
}
