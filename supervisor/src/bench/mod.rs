//! `supervisor bench`: latency of the control loop of the process runtime, in real time, and
//! of the same tick pattern over UDP on 127.0.0.1 in the same run.
//!
//! One sample's loop: the plant publishes every robot's pose; each agent computes its errors,
//! sends them to its neighbours, waits for theirs, computes its command and sends it; the
//! loop ends when the plant holds every robot's command. Measured by the plant's clock.

pub use bench_kit::floor::waiter_process;
use bench_kit::{floor, udp, wake};

use crate::load::{ExperimentArgs, InputError, ModelArgs};
use crate::run::{self, RestartPolicy, RunArgs, RunReport};
use clap::Args;
use hdrhistogram::Histogram;
use serde_json::{json, Value};
use std::time::Duration;
use wire::phase;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Number of robots (agent processes)
    #[arg(long, default_value_t = 4)]
    pub agents: usize,
    /// Topology
    #[arg(long, default_value = "ring", value_parser = crate::load::topology_kinds())]
    pub topology: String,
    /// Samples to measure
    #[arg(long, default_value_t = 900)]
    pub samples: usize,
    /// Sample rate, Hz
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Agents' warm-up before each frame, microseconds (default: as `run`'s)
    #[arg(long)]
    pub warm_up_us: Option<u64>,
    /// Pin each agent to one processor, as `run --pin-agents`, and each UDP thread the same
    #[arg(long)]
    pub pin_agents: bool,
    /// Also run it again with `supervisor top` attached, and compare
    #[arg(long)]
    pub monitor: bool,
    /// iceoryx2 domain (default bench-<pid>); with --hosts, the other hosts' agents join it
    #[arg(long)]
    pub domain: Option<String>,
    /// A system across hosts, as `run --hosts` (the other hosts' agents are started there,
    /// with the command lines printed)
    #[arg(long)]
    pub hosts: Option<std::path::PathBuf>,
    /// Print JSON
    #[arg(long)]
    pub json: bool,
}

struct Figures {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
}

fn figures(ns: &[u64]) -> Figures {
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("histogram bounds");
    for &x in ns {
        let _ = h.record(x.max(1));
    }
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
    Figures {
        p50: us(0.5),
        p99: us(0.99),
        p999: us(0.999),
        max: h.max() as f64 / 1e3,
    }
}

use crate::Error;

pub fn run(args: &BenchArgs) -> Result<(), Error> {
    check(args)?;
    let (exp, rep) = run_system(args, false)?;
    let monitored = match args.monitor {
        true => Some(run_system(args, true)?.1),
        false => None,
    };
    // The first samples include the processes' first touches of their pages: drop 1 s.
    let warm = (args.rate as usize).min(rep.loop_ns.len() / 4);
    // The peer as it runs best here (unpinned), and pinned as the agents are when they are.
    let udp = udp::pattern(&exp, args.samples, args.rate, false)?;
    let udp_pinned = match args.pin_agents {
        true => Some(udp::pattern(&exp, args.samples, args.rate, true)?),
        false => None,
    };
    let tail = |ns: &[u64]| figures(&ns[warm.min(ns.len() / 4)..]);
    let m = Measured {
        ours: figures(&rep.loop_ns[warm..]),
        udp: tail(&udp.loop_ns),
        udp_cpu_us: udp.cpu_ns_per_sample.iter().map(|c| c / 1e3).collect(),
        udp_pinned: udp_pinned.as_ref().map(|p| tail(&p.loop_ns)),
        udp_pinned_cpus: udp_pinned.map(|p| p.cpus),
        hop: udp::wake_hop_us(Duration::from_micros(200), 2000)?,
        // A thread asleep for a whole period, as an agent is between samples.
        cold: udp::wake_hop_us(Duration::from_secs_f64(1.0 / args.rate), 60)?,
        timeline: (0..4)
            .map(|j| {
                let v: Vec<u64> = rep.hops_ns[warm.min(rep.hops_ns.len())..]
                    .iter()
                    .flatten()
                    .map(|h| h[j])
                    .collect();
                figures(&v)
            })
            .collect(),
        wakes: wake::compare()?,
        floor: floor::measure(args.agents)?,
        monitored: monitored.map(|r| figures(&r.loop_ns[warm.min(r.loop_ns.len() / 4)..])),
        rep,
    };
    print_text(args, &m);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&m.json(args))?);
    }
    Ok(())
}

/// The options, checked here: the bench writes its experiment to a temporary file, and an
/// error must name the option, not that file.
fn check(args: &BenchArgs) -> Result<(), InputError> {
    if args.agents == 0 || args.agents > wire::MAX_AGENTS {
        return Err(InputError(format!(
            "--agents {}: must be 1 to {}",
            args.agents,
            wire::MAX_AGENTS
        )));
    }
    if args.samples == 0 {
        return Err(InputError("--samples 0: must be at least 1".into()));
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        let e = format!("--rate {}: must be a finite number > 0 Hz", args.rate);
        return Err(InputError(e));
    }
    Ok(())
}

/// Runs the system of `args` (set1 with its agents, topology and rate) in real time, in a
/// domain and folder of its own, removed afterwards; returns the experiment and the run's
/// figures. `monitor`: with `supervisor top --plain` attached for the whole run.
fn run_system(
    args: &BenchArgs,
    monitor: bool,
) -> Result<(formation::experiment::Experiment, RunReport), Error> {
    let duration = args.samples as f64 / args.rate;
    let out = std::env::temp_dir().join(format!("fm-bench-{}", std::process::id()));
    let exp_args = ExperimentArgs {
        model: ModelArgs {
            experiment: "set1".into(),
            topology: Some(args.topology.clone()),
            controller: None,
            agents: Some(args.agents),
            start: None,
            safety: None,
        },
        duration: Some(duration),
        seed: None,
        noise: None,
    };
    let mut file = exp_args.file()?;
    file.rate_hz = args.rate;
    let toml_path = out.with_extension("toml");
    std::fs::create_dir_all(&out)?;
    std::fs::write(&toml_path, formation::experiment::to_toml(&file))?;
    let ra = RunArgs {
        exp: ExperimentArgs {
            model: ModelArgs {
                experiment: toml_path.to_string_lossy().into_owned(),
                ..exp_args.model.clone()
            },
            ..exp_args.clone()
        },
        out: Some(out.clone()),
        realtime: true,
        domain: args
            .domain
            .clone()
            .unwrap_or_else(|| format!("bench-{}", std::process::id())),
        kill: vec![],
        restart: vec![],
        restart_policy: RestartPolicy::Never,
        deadline_ms: None,
        warm_up_us: args.warm_up_us,
        pin_agents: args.pin_agents,
        poses: run::Poses::Plant,
        robots: None,
        hosts: args.hosts.clone(),
        mcap: None,
        live: None,
        camera_lens: false,
        record_frames: None,
        replay: None,
        camera: None,
        video: None,
        input: None,
        calibration: None,
        quiet: true,
        json: false,
    };
    let top = monitor.then(|| attach_top(&ra.domain, duration));
    let rep = run::run(&ra);
    if let Some(t) = top {
        let _ = t.join();
    }
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&toml_path);
    Ok((file.validate()?, rep?))
}

/// `supervisor top --plain` attached to `domain` (once its plan is out) for the run's
/// `duration`, its frames thrown away.
fn attach_top(domain: &str, duration: f64) -> std::thread::JoinHandle<()> {
    let (domain, me) = (domain.to_string(), std::env::current_exe());
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(500));
        let Ok(me) = me else { return };
        let secs = format!("{}", duration + 1.0);
        let _ = std::process::Command::new(me)
            .args(["top", "--domain", &domain, "--plain", "--for", &secs])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status();
    })
}

/// What the bench measured.
struct Measured {
    rep: RunReport,
    /// the same run with `top` attached (`--monitor`)
    monitored: Option<Figures>,
    ours: Figures,
    udp: Figures,
    /// the peer with each thread pinned as the agents are (`--pin-agents`)
    udp_pinned: Option<Figures>,
    /// the processors each of its threads was allowed (the kernel's account, at its end)
    udp_pinned_cpus: Option<Vec<Vec<usize>>>,
    /// the timeline of a sample (wall time after the poses are out), over the measured ones
    timeline: Vec<Figures>,
    /// a wake-up after 200 us asleep, after a whole period asleep: (p50, p99) us
    hop: (f64, f64),
    cold: (f64, f64),
    /// the doorbells against iceoryx2's events
    wakes: Vec<wake::WakeFigures>,
    /// each UDP peer thread's CPU time per sample, us
    udp_cpu_us: Vec<f64>,
    /// n wake-ups per round as threads and as processes
    floor: Vec<floor::Floor>,
}

impl Measured {
    /// Each agent's CPU time per sample, us.
    fn cpu(&self) -> Vec<f64> {
        self.rep
            .agent_cpu_ns_per_sample
            .iter()
            .map(|c| c / 1e3)
            .collect()
    }

    /// An agent's CPU time per sample in each phase, us, averaged over the agents.
    fn phases(&self) -> [f64; phase::COUNT] {
        let k = self.rep.agent_phase_ns_per_sample.len().max(1) as f64;
        let mut m = [0.0; phase::COUNT];
        for ph in &self.rep.agent_phase_ns_per_sample {
            for (a, b) in m.iter_mut().zip(ph) {
                *a += b / 1e3 / k;
            }
        }
        m
    }

    fn wakes(&self) -> f64 {
        self.rep.agent_wakes_per_sample.iter().sum()
    }

    fn json(&self, args: &BenchArgs) -> Value {
        let (ours, udp, tl, phases) = (&self.ours, &self.udp, &self.timeline, self.phases());
        let q = |f: &Figures| json!({"p50": f.p50, "p99": f.p99});
        json!({
            "with_top_attached_us": self.monitored.as_ref().map(q),
            "agent_phase_cpu_us": phase::NAMES.iter().zip(phases).map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "agent_wakes_per_sample": self.wakes(),
            "wake_hop_us": self.hop.0,
            "wake_hop_after_period_us": {"p50": self.cold.0, "p99": self.cold.1},
            "timeline_us": {
                "first_frame_in": q(&tl[0]),
                "last_frame_in": q(&tl[1]),
                "last_neighbours_heard": q(&tl[2]),
                "last_command_out": q(&tl[3]),
            },
            "warm_up_us": self.rep.warm_up_us,
            "agents": args.agents, "topology": args.topology, "samples": self.rep.samples, "rate_hz": args.rate,
            "iceoryx2_us": {"p50": ours.p50, "p99": ours.p99, "p999": ours.p999, "max": ours.max},
            "udp_us": {"p50": udp.p50, "p99": udp.p99, "p999": udp.p999, "max": udp.max},
            "pin_agents": args.pin_agents,
            "udp_pinned_us": self.udp_pinned.as_ref().map(|u| json!({"p50": u.p50, "p99": u.p99, "p999": u.p999, "max": u.max})),
            "udp_pinned_cpus": self.udp_pinned_cpus,
            "ratio_udp_over_iceoryx2_p50": udp.p50 / ours.p50,
            "late_samples": self.rep.late_samples,
            "missing_neighbour_samples": self.rep.missing_neighbour_samples,
            "agent_cpu_us_per_sample": self.cpu(),
            "wake_us": self.wakes.iter().map(|w| json!({
                "kind": w.name, "p50": w.hop_us.0, "p99": w.hop_us.1, "idle_ring_ns": w.idle_ring_ns,
            })).collect::<Vec<_>>(),
            "udp_cpu_us_per_sample": self.udp_cpu_us,
            "floor_round_us": self.floor.iter().map(|f| {
                let r = figures(&f.round_ns);
                json!({"shape": f.shape, "p50": r.p50, "p99": r.p99, "waits_per_round": f.waits_per_round, "pids": f.pids})
            }).collect::<Vec<_>>(),
        })
    }
}

/// The latency table: ours, the UDP peer (and pinned, with `--pin-agents`), and each peer's
/// ratio to ours.
fn print_latencies(json: bool, m: &Measured) {
    let ours = &m.ours;
    say!(
        json,
        "  iceoryx2  {:>9.1}  {:>9.1}  {:>9.1}  {:>9.1}",
        ours.p50,
        ours.p99,
        ours.p999,
        ours.max
    );
    let peers = [
        (
            "UDP       ",
            "UDP",
            Some(&m.udp),
            "127.0.0.1, blocking sockets, one thread per agent",
        ),
        (
            "UDP pinned",
            "UDP pinned",
            m.udp_pinned.as_ref(),
            "each thread on one processor, as the agents are",
        ),
    ];
    for (label, _, f, what) in &peers {
        if let Some(u) = f {
            say!(
                json,
                "  {label}{:>9.1}  {:>9.1}  {:>9.1}  {:>9.1}   ({what})",
                u.p50,
                u.p99,
                u.p999,
                u.max
            );
        }
    }
    for (_, name, f, _) in &peers {
        if let Some(u) = f {
            say!(
                json,
                "  ratio {name}/iceoryx2: p50 {:.2}x, p99 {:.2}x",
                u.p50 / ours.p50,
                u.p99 / ours.p99
            );
        }
    }
}

/// The text report (on stderr with `--json`).
fn print_text(args: &BenchArgs, m: &Measured) {
    let (ours, timeline, rep) = (&m.ours, &m.timeline, &m.rep);
    let cpu = m.cpu();
    let cpu_mean = mean(&cpu);
    let cpu_max = cpu.iter().cloned().fold(0.0, f64::max);
    let phases = m.phases();
    let (hop, cold, wakes) = (m.hop, m.cold, m.wakes());
    let period_us = 1e6 / args.rate;
    let warm_up_us = rep.warm_up_us;
    say!(args.json,
        "control loop, {} agents, {} topology, {} samples at {} Hz (real time, separate processes; agents warm up {warm_up_us} us before their frame{})",
        args.agents, args.topology, rep.samples, args.rate,
        if args.pin_agents { ", each pinned to one processor" } else { "" }
    );
    say!(args.json, "                 p50        p99        p99.9      max       (us, pose published -> all commands held)");
    print_latencies(args.json, m);
    if let Some(t) = &m.monitored {
        say!(args.json, "  with `top` attached (a second run): p50 {:.1} us, p99 {:.1} us ({:.2}x, {:.2}x of the run without)", t.p50, t.p99, t.p50 / ours.p50, t.p99 / ours.p99);
    }
    say!(args.json,
        "  deadline misses: {} samples with a late agent, {} agent-samples with a missing neighbour",
        rep.late_samples, rep.missing_neighbour_samples
    );
    say!(args.json,
        "  agent CPU per sample: mean {cpu_mean:.1} us, max {cpu_max:.1} us ({:.3}% of the {:.0} us period: idle between samples)",
        100.0 * cpu_mean / period_us,
        period_us
    );
    say!(args.json,
        "  where an agent's CPU goes per sample: {:.1} us from its last command to its wait (plan, subscriptions, status), {:.1} us waiting and waking for its pose, {:.1} us own errors + the scene, {:.1} us neighbours' states and errors, {:.1} us law + command out + state for the next sample out",
        phases[phase::TO_WAIT], phases[phase::POSE], phases[phase::SCENE], phases[phase::NEIGHBOURS], phases[phase::COMMAND]
    );
    say!(args.json,
        "  a sample's timeline, p50 / p99 us after the poses are out: first agent has its frame {:.0} / {:.0}, the last {:.0} / {:.0}; the last has its neighbours' terms {:.0} / {:.0}; last command out {:.0} / {:.0}; the plant holds them all {:.0} / {:.0}",
        timeline[0].p50, timeline[0].p99, timeline[1].p50, timeline[1].p99,
        timeline[2].p50, timeline[2].p99, timeline[3].p50, timeline[3].p99, ours.p50, ours.p99
    );
    say!(args.json,
        "  wake-ups: {wakes:.1} blocking waits returned per sample over all agents (the plant: one, at the last command); one wake-up of a thread costs here {:.1} us after 200 us asleep, {:.1} us (p99 {:.1}) after a whole period asleep (UDP ping-pong, one way)",
        hop.0, cold.0, cold.1
    );
    say!(
        args.json,
        "  wake-up of a waiting thread after 200 us asleep, p50 / p99 us, and a ring at one that is not waiting:"
    );
    for w in &m.wakes {
        say!(
            args.json,
            "    {:<27} {:>6.1} / {:>6.1} us, idle ring {:>6.0} ns",
            w.name,
            w.hop_us.0,
            w.hop_us.1,
            w.idle_ring_ns
        );
    }
    print_shape(args, m);
}

/// The cost of the runtime's shape against the peer's: their CPU per agent-sample, and the
/// rounds of bare wake-ups as threads and as processes.
fn print_shape(args: &BenchArgs, m: &Measured) {
    say!(args.json,
        "  CPU per agent-sample: the agents {:.1} us (each process's clock), the UDP peer's threads {:.1} us (each thread's clock)",
        mean(&m.cpu()), mean(&m.udp_cpu_us)
    );
    let f: Vec<Figures> = m.floor.iter().map(|f| figures(&f.round_ns)).collect();
    say!(args.json,
        "  the floor of the shape: one ring wakes {} waiters, each rings back once, nothing else ({} rounds, {} ms apart), p50 / p99 us per round:",
        args.agents, floor::ROUNDS, floor::PAUSE.as_millis()
    );
    for (s, r) in m.floor.iter().zip(&f) {
        say!(
            args.json,
            "    {:<10} {:>7.1} / {:>7.1} us ({:.2} blocking waits per waiter and round)",
            s.shape,
            r.p50,
            r.p99,
            s.waits_per_round
        );
    }
    if let [t, p] = &f[..] {
        say!(args.json,
            "    one process per robot: {:.0} us more per round at p50 than one thread per robot ({:.2}x)",
            p.p50 - t.p50, p.p50 / t.p50
        );
    }
}

/// The mean of `v` (0 when empty).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}
