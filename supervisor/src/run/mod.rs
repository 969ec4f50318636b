//! `supervisor run`: the system of the design card, one process per robot.
//!
//! Publishes the plan, spawns `plant-sim` and the n agents, watches them, records every
//! sample the plant reports (streamed into samples.csv as it arrives, so a crash loses
//! nothing recorded), applies scripted faults, and writes the outputs `simulate` writes plus
//! the run's events and message counts.
//!
//! The steps, one room each: `args` (the options and their checks), `plan` (everything
//! decided before anything starts), `children` (the processes), `recorder` (the recording,
//! the events, the counts), `summary` (the outputs).

mod args;
mod children;
mod link_log;
mod plan;
mod recorder;
mod remote;
mod summary;

pub use args::{Poses, RestartPolicy, RunArgs};
pub use recorder::robot_sample;

use crate::load::InputError;
use children::{Children, Ended};
use formation::sim::sample_time;
use formation::topology::Topology;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections as _;
use plan::Prepared;
use recorder::Recorder;
use std::time::{Duration, Instant};
use wire::{
    alive_nodes, claim, control_op, remove_domain_leftovers, role, termination_requested,
    topology_control, zero_control, Bell, Claim, Control, ControlReader, ControlV1, Domain,
    Doorbells, Ipc, LinkV1, OrWire, PlanV1, RecordV2, Services, StatusV3, Who,
};

use crate::Error;

/// What a run measured of itself, for `bench`.
pub struct RunReport {
    /// per sample: wall time from publishing the poses to holding every live agent's command
    pub loop_ns: Vec<u64>,
    /// samples in which a live agent missed the plant's deadline
    pub late_samples: u64,
    /// samples in which an agent missed a neighbour's state
    pub missing_neighbour_samples: u64,
    /// per agent: CPU time of its control loop per sample, ns
    pub agent_cpu_ns_per_sample: Vec<f64>,
    /// per agent: that CPU time per phase of the sample (`wire::phase`), ns
    pub agent_phase_ns_per_sample: Vec<[f64; wire::phase::COUNT]>,
    /// per agent: blocking waits that returned, per sample
    pub agent_wakes_per_sample: Vec<f64>,
    /// per sample, over the agents that answered it: wall time from publishing the poses to
    /// the first agent having its frame, the last having its frame, the last having sent its
    /// state, the last having sent its command, ns (`None`: nobody answered)
    pub hops_ns: Vec<Option<[u64; 4]>>,
    /// the agents' warm-up before each frame the run used (`PlanWire::warm_up_us`), us
    pub warm_up_us: u64,
    pub samples: usize,
}

pub fn run(args: &RunArgs) -> Result<RunReport, Error> {
    let mut p = plan::prepare(args)?;
    let _claim = admit(&p.domain)?;
    let logs = p.dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| InputError(format!("{}: {e}", logs.display())))?;
    fresh_logs(&logs);
    // Before the plan is out: every process that reads the plan finds the doorbells.
    let bells = Doorbells::create(&p.domain, p.n)?;
    // The node's creation removes the resources of dead nodes of this domain.
    let node = p.domain.node("supervisor")?;
    let _ = node.try_cleanup_dead_nodes();
    let mut ports = Ports::open(&node, &p, &bells)?;
    let mut children = Children::start(args, &p, &logs)?;
    if let Some(h) = &p.hosts {
        eprint!("{}", plan::remote_commands(h, &p.domain, args.pin_agents));
    }
    let robots = p.plan.robots.is_some();
    let mut rec = Recorder::create(&p.exp, p.run_id(), p.lockstep, &p.dir, robots)?;
    if p.plan.robots.is_some() {
        let (n, k, hz) = (p.n, p.exp.samples as u64, p.exp.rate_hz);
        ports.link_log = Some(link_log::LinkLog::create(&p.dir, p.run_id(), n, k, hz)?);
    }
    let view = crate::view::View::open(
        &p.exp,
        Some(&p.mcap),
        args.live.as_deref(),
        &p.plan.experiment_toml,
    )
    .map_err(|e| InputError(e.to_string()))?;
    if let Some(port) = view.port() {
        eprintln!(
            "live view: ws://{}:{port} (Foxglove or Lichtblick: Open connection)",
            live_host(args)
        );
    }
    rec.view = Some(view);
    let t_wall = Instant::now();
    let watched = watch(&mut p, &mut ports, &mut children, &mut rec, &bells);
    let wall_s = t_wall.elapsed().as_secs_f64();
    children.say_undone_kills();

    // Stop every process of the run, politely first.
    send_stop(&p, &ports, &bells);
    children.stop(|| while let Ok(Some(_)) = ports.record.receive() {});
    drain_goodbyes(&ports, &mut rec, p.run_id());
    drain_link(&mut ports, &mut rec)?;
    rec.write_complete(true)?;
    if let Some(l) = ports.link_log.as_mut() {
        l.close()?;
    }
    rec.close()?;
    drop((ports, bells));
    drop(node);
    remove_domain_leftovers(&p.domain);
    let w = watched?;
    if rec.done() == 0 {
        return Err(w
            .failed
            .unwrap_or_else(|| format!("no sample was recorded (see {}/)", logs.display()))
            .into());
    }
    let report = summary::write(args, &p, rec, &w.switches, wall_s)?;
    if w.interrupted {
        return Err("interrupted: stopped every process and wrote what was recorded".into());
    }
    match w.failed {
        Some(v) => Err(format!("{v} (wrote what was recorded)").into()),
        None => Ok(report),
    }
}

/// What the agents said on their way out: the children's goodbyes are in (they have
/// exited); an agent started by hand may still be saying its own, so the drain ends after
/// 10 ms without a status (50 ms at most).
fn drain_goodbyes(ports: &Ports, rec: &mut Recorder, run: u64) {
    let t_drain = Instant::now();
    let mut last = Instant::now();
    while last.elapsed() < Duration::from_millis(10)
        && t_drain.elapsed() < Duration::from_millis(50)
    {
        while let Ok(Some(s)) = ports.status.receive() {
            rec.statuses.note(&s, run);
            last = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The logs of an earlier run in the same folder go: each run's logs are its own (a child
/// restarted within the run appends to its log).
fn fresh_logs(logs: &std::path::Path) {
    for e in std::fs::read_dir(logs).into_iter().flatten().flatten() {
        let name = e.file_name();
        if name.to_string_lossy().ends_with(".log") {
            // (a symlink planted there is removed, never followed)
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The host the live view listens on, as a client would reach it.
fn live_host(args: &RunArgs) -> &str {
    args.live
        .as_deref()
        .and_then(|a| a.rsplit_once(':'))
        .map_or("127.0.0.1", |(h, _)| h)
}

/// One system per domain: a second one would read and drive the first one's robots. The
/// supervisor's claim makes the admission atomic (of two runs started at once, one gets
/// it); the live nodes are those of a system whose supervisor died.
fn admit(domain: &Domain) -> Result<Claim, InputError> {
    let busy = |what: String| {
        InputError(format!(
            "--domain {}: {what}; stop it with `supervisor ctl --domain {} stop` or choose \
             another domain",
            domain.0, domain.0
        ))
    };
    let claimed = claim(domain, role::SUPERVISOR)
        .map_err(|e| busy(format!("{e}: a system is running there")))?;
    let live = alive_nodes(domain);
    if !live.is_empty() {
        let who: Vec<String> = live
            .iter()
            .take(6)
            .map(|(name, pid)| format!("{name} (pid {pid})"))
            .collect();
        let more = if live.len() > 6 { ", ..." } else { "" };
        return Err(busy(format!(
            "a system is running there ({}{more})",
            who.join(", ")
        )));
    }
    Ok(claimed)
}

/// The supervisor's ports: the plan out, records and statuses in, control both ways.
struct Ports {
    plan: Publisher<Ipc, PlanV1, ()>,
    record: Subscriber<Ipc, RecordV2, ()>,
    status: Subscriber<Ipc, StatusV3, ()>,
    control: ControlReader,
    control_pub: Publisher<Ipc, ControlV1, ()>,
    /// the supervisor's bell: records, statuses, control
    wake: Bell,
    /// what `robot-link` sent (with `--robots`), and its log
    link: Subscriber<Ipc, LinkV1, ()>,
    link_log: Option<link_log::LinkLog>,
}

/// The link's records so far into link.csv.
fn drain_link(ports: &mut Ports, rec: &mut Recorder) -> Result<(), Error> {
    while let Some(l) = ports.link.receive().or_wire("link")? {
        if let Some(log) = ports.link_log.as_mut() {
            if log.take(&l, &mut rec.events)? {
                rec.take_link(&l);
            }
        }
    }
    Ok(())
}

impl Ports {
    /// Opens the ports and publishes the plan.
    fn open(
        node: &iceoryx2::node::Node<Ipc>,
        p: &Prepared,
        bells: &Doorbells,
    ) -> Result<Ports, Error> {
        let svc = Services::new(node, p.n);
        let plan = Services::plan(node)?
            .publisher_builder()
            .create()
            .or_wire("plan")?;
        plan.send_copy(p.plan_msg).or_wire("plan send")?;
        let control = svc.control()?;
        Ok(Ports {
            plan,
            record: svc
                .record()?
                .subscriber_builder()
                .create()
                .or_wire("record")?,
            status: svc
                .status()?
                .subscriber_builder()
                .create()
                .or_wire("status")?,
            control: ControlReader {
                sub: control.subscriber_builder().create().or_wire("control")?,
                run: p.run_id(),
                n: p.n,
            },
            control_pub: control.publisher_builder().create().or_wire("control")?,
            wake: bells.bell(Who::Supervisor),
            link: svc.link()?.subscriber_builder().create().or_wire("link")?,
            link_log: None,
        })
    }
}

/// What the watch saw: whether it was interrupted, the failure of a child, and the `ctl`
/// switches (from_seq, topology) in order.
struct Watched {
    interrupted: bool,
    failed: Option<String>,
    switches: Vec<(u64, Topology)>,
}

/// Tells every process of the run to stop (the control service's STOP), and wakes them.
fn send_stop(p: &Prepared, ports: &Ports, bells: &Doorbells) {
    let mut stop = zero_control();
    stop.op = control_op::STOP;
    stop.run = p.run_id();
    let _ = ports.control_pub.send_copy(stop);
    bells.ring_everyone(p.n);
}

/// Watches the run until it ends (every sample recorded, the plant done, the camera gone,
/// or SIGINT/SIGTERM): records, statuses, control, the children.
fn watch(
    p: &mut Prepared,
    ports: &mut Ports,
    children: &mut Children,
    rec: &mut Recorder,
    bells: &Doorbells,
) -> Result<Watched, Error> {
    let mut w = Watched {
        interrupted: false,
        failed: None,
        switches: Vec::new(),
    };
    let mut last_plan = Instant::now();
    let mut stopping = false;
    let mut remote = remote::RemoteAgents::new(p.hosts.as_ref(), p.n);
    loop {
        if termination_requested() {
            w.interrupted = true;
            break;
        }
        ports.wake.wait(Duration::from_millis(20));
        take_messages(p, ports, rec)?;
        tend_link_and_gateway(children, rec)?;
        let asked = take_control(p, ports, rec, &mut w.switches)?;
        if asked && !stopping {
            // `ctl`'s message goes with its publisher when it exits, perhaps before a
            // process busy elsewhere (a lockstep plant waiting out the agents that stopped
            // at once) took it: said again on the run's own publisher, which stays
            send_stop(p, ports, bells);
        }
        stopping |= asked;
        let t = rec.now_t();
        let recorded = (rec.done() as u64, t);
        children.tend_agents(
            recorded,
            stopping,
            &mut rec.events,
            &ports.control_pub,
            bells,
        )?;
        remote.tend(&p.domain, &mut rec.events);
        // A process that subscribed since is handed the plan (the service's history) now,
        // not at the next send: start-up waited up to 200 ms for it.
        let _ = ports.plan.update_connections();
        if last_plan.elapsed() > wire::PLAN_REPUBLISH {
            // Republished so that agents started by hand find it.
            let _ = ports.plan.send_copy(p.plan_msg);
            last_plan = Instant::now();
        }
        // a kill issued is reaped (and recorded lost) before the run ends: a kill that
        // landed with the last samples is not missing from the events
        let recorded_all = rec.done() >= p.exp.samples && !children.kill_unreaped();
        if recorded_all || run_over(children, t, &mut w.failed)? {
            break;
        }
    }
    Ok(w)
}

/// The records (in order; a sample is complete when all n robots are in), the link's, the
/// samples now complete written out, and the statuses (malformed messages each agent
/// incarnation dropped).
fn take_messages(p: &Prepared, ports: &mut Ports, rec: &mut Recorder) -> Result<(), Error> {
    while let Some(s) = ports.record.receive().or_wire("record")? {
        rec.take(&s);
    }
    drain_link(ports, rec)?;
    rec.write_complete(false)?;
    while let Some(s) = ports.status.receive().or_wire("status")? {
        rec.statuses.note(&s, p.run_id());
    }
    Ok(())
}

/// The robot link and the gateway: one that failed is restarted, with its event.
fn tend_link_and_gateway(children: &mut Children, rec: &mut Recorder) -> Result<(), Error> {
    let t = rec.now_t();
    let event = |kind: &str| serde_json::json!({"t": t, "kind": kind, "robot": null});
    if let Some(why) = children.tend_link(t)? {
        eprintln!("warning: {why}");
        rec.events.link(event("robot-link-failed"));
    }
    if let Some(why) = children.tend_gateway(t)? {
        eprintln!("warning: {why}; restarted");
        rec.events.link(event("gateway-restarted"));
    }
    Ok(())
}

/// Whether a child's end ends the run: the camera done or failed, or the plant ended half a
/// second ago (what it sent is in by then); a failure goes to `failed`.
fn run_over(children: &mut Children, t: f64, failed: &mut Option<String>) -> Result<bool, Error> {
    match children.ended(t)? {
        Some(Ended::CameraDone) => return Ok(true),
        Some(Ended::CameraFailed(why)) => {
            *failed = Some(why);
            return Ok(true);
        }
        // what it sent is still recorded: drained before the run ends
        Some(Ended::PlantFailed(why)) => *failed = Some(why),
        None => {}
    }
    let plant_done = children.plant_done_at;
    Ok(plant_done.is_some_and(|at| at.elapsed() > Duration::from_millis(500)))
}

/// Control: a `ctl stop` (returns true: the processes exit as asked, none of them is lost),
/// and the topology switches the pose source assigned, which the plan carries from now on
/// (an agent (re)started later uses them).
fn take_control(
    p: &mut Prepared,
    ports: &Ports,
    rec: &mut Recorder,
    switches: &mut Vec<(u64, Topology)>,
) -> Result<bool, Error> {
    let mut stop = false;
    while let Some(c) = ports.control.next()? {
        match c {
            Ok(Control::Stop) => stop = true,
            Ok(Control::Topology { from_seq, topology }) => {
                let t = sample_time(from_seq as usize, p.exp.rate_hz);
                rec.events.topology_switch(t, topology.name(), None);
                let mut c = topology_control(&topology, p.n);
                c.from_seq = from_seq;
                if let Some(v) = rec.view.as_mut() {
                    v.switch(from_seq, topology.clone());
                }
                switches.push((from_seq, topology));
                match p.plan.with_switch(&c) {
                    Ok(m) => {
                        p.plan_msg = m;
                        let _ = ports.plan.send_copy(p.plan_msg);
                    }
                    Err(e) => eprintln!(
                        "warning: the topology switch at sample {from_seq} does not fit the plan \
                         ({e}); an agent started from now on uses the schedule"
                    ),
                }
            }
            Ok(_) | Err(_) => {}
        }
    }
    Ok(stop)
}
