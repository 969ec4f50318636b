//! `supervisor bench`: latency of the control loop of the process runtime, in real time, and
//! of the same tick pattern over UDP on 127.0.0.1 in the same run.
//!
//! One sample's loop: the plant publishes every robot's pose; each agent computes its errors,
//! sends them to its neighbours, waits for theirs, computes its command and sends it; the
//! loop ends when the plant holds every robot's command. Measured by the plant's clock.

use crate::load::{ExperimentArgs, InputError, ModelArgs};
use crate::run::{self, RestartPolicy, RunArgs};
use clap::Args;
use formation::sim::{
    agent_command, agent_errors, control_law, LaneGains, Measurement, NeighbourState, Plan,
    PlantRobot,
};
use hdrhistogram::Histogram;
use serde_json::json;
use std::net::UdpSocket;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct RtBenchArgs {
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

/// A line of the text report: on stdout, or on stderr with `--json` (whose stdout is one
/// JSON document and nothing else).
macro_rules! say {
    ($json:expr, $($t:tt)*) => {
        if $json {
            eprintln!($($t)*)
        } else {
            println!($($t)*)
        }
    };
}

pub fn run(args: &RtBenchArgs) -> Result<(), Box<dyn std::error::Error>> {
    // The bench writes its experiment to a temporary file: name the option, not that file.
    if args.agents == 0 || args.agents > wire::MAX_AGENTS {
        let e = format!(
            "--agents {}: must be 1 to {}",
            args.agents,
            wire::MAX_AGENTS
        );
        return Err(InputError(e).into());
    }
    if args.samples == 0 {
        return Err(InputError("--samples 0: must be at least 1".into()).into());
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        let e = format!("--rate {}: must be a finite number > 0 Hz", args.rate);
        return Err(InputError(e).into());
    }
    let duration = args.samples as f64 / args.rate;
    let out = std::env::temp_dir().join(format!("fm-bench-{}", std::process::id()));
    let exp_args = ExperimentArgs {
        model: ModelArgs {
            experiment: "set1".into(),
            topology: Some(args.topology.clone()),
            controller: None,
            agents: Some(args.agents),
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
        domain: format!("bench-{}", std::process::id()),
        kill: vec![],
        restart: vec![],
        restart_policy: RestartPolicy::Never,
        deadline_ms: None,
        warm_up_us: args.warm_up_us,
        poses: run::Poses::Plant,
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
    let rep = run::run(&ra)?;
    // The first samples include the processes' first touches of their pages: drop 1 s.
    let warm = (args.rate as usize).min(rep.loop_ns.len() / 4);
    let ours = figures(&rep.loop_ns[warm..]);
    let cpu: Vec<f64> = rep
        .agent_cpu_ns_per_sample
        .iter()
        .map(|c| c / 1e3)
        .collect();
    let cpu_mean = cpu.iter().sum::<f64>() / cpu.len().max(1) as f64;
    let cpu_max = cpu.iter().cloned().fold(0.0, f64::max);

    let phases: [f64; 4] = {
        let k = rep.agent_phase_ns_per_sample.len().max(1) as f64;
        let mut m = [0.0; 4];
        for ph in &rep.agent_phase_ns_per_sample {
            for (a, b) in m.iter_mut().zip(ph) {
                *a += b / 1e3 / k;
            }
        }
        m
    };
    let wakes: f64 = rep.agent_wakes_per_sample.iter().sum();
    // The timeline of a sample (wall time after the poses are out), over the measured ones.
    let timeline: Vec<Figures> = (0..4)
        .map(|j| {
            let v: Vec<u64> = rep.hops_ns[warm.min(rep.hops_ns.len())..]
                .iter()
                .flatten()
                .map(|h| h[j])
                .collect();
            figures(&v)
        })
        .collect();
    let hop = wake_hop_us(Duration::from_micros(200), 2000)?;
    // A thread asleep for a whole period, as an agent is between samples.
    let cold = wake_hop_us(Duration::from_secs_f64(1.0 / args.rate), 60)?;

    let udp_ns = udp_pattern(&file.validate()?, args.samples, args.rate)?;
    let udp = figures(&udp_ns[warm.min(udp_ns.len() / 4)..]);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&toml_path);

    let period_us = 1e6 / args.rate;
    let warm_up_us = rep.warm_up_us;
    say!(args.json,
        "control loop, {} agents, {} topology, {} samples at {} Hz (real time, separate processes; agents warm up {warm_up_us} us before their frame)",
        args.agents, args.topology, rep.samples, args.rate
    );
    say!(args.json, "                 p50        p99        p99.9      max       (us, pose published -> all commands held)");
    say!(
        args.json,
        "  iceoryx2  {:>9.1}  {:>9.1}  {:>9.1}  {:>9.1}",
        ours.p50,
        ours.p99,
        ours.p999,
        ours.max
    );
    say!(args.json, "  UDP       {:>9.1}  {:>9.1}  {:>9.1}  {:>9.1}   (127.0.0.1, blocking sockets, one thread per agent)", udp.p50, udp.p99, udp.p999, udp.max);
    say!(
        args.json,
        "  ratio UDP/iceoryx2: p50 {:.2}x, p99 {:.2}x",
        udp.p50 / ours.p50,
        udp.p99 / ours.p99
    );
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
        "  where an agent's CPU goes per sample: {:.1} us waking for its pose, {:.1} us errors + state out + listeners notified, {:.1} us waiting for neighbours, {:.1} us law + command out",
        phases[0], phases[1], phases[2], phases[3]
    );
    say!(args.json,
        "  a sample's timeline, p50 / p99 us after the poses are out: first agent has its frame {:.0} / {:.0}, the last {:.0} / {:.0}; last state out {:.0} / {:.0}; last command out {:.0} / {:.0}; the plant holds them all {:.0} / {:.0}",
        timeline[0].p50, timeline[0].p99, timeline[1].p50, timeline[1].p99,
        timeline[2].p50, timeline[2].p99, timeline[3].p50, timeline[3].p99, ours.p50, ours.p99
    );
    say!(args.json,
        "  wake-ups: {wakes:.1} blocking waits returned per sample over all agents (the plant: one, at the last command); one wake-up of a thread costs here {:.1} us after 200 us asleep, {:.1} us (p99 {:.1}) after a whole period asleep (UDP ping-pong, one way)",
        hop.0, cold.0, cold.1
    );
    if args.json {
        let v = json!({
            "agent_phase_cpu_us": {"pose": phases[0], "state": phases[1], "neighbours": phases[2], "command": phases[3]},
            "agent_wakes_per_sample": wakes,
            "wake_hop_us": hop.0,
            "wake_hop_after_period_us": {"p50": cold.0, "p99": cold.1},
            "timeline_us": {
                "first_frame_in": {"p50": timeline[0].p50, "p99": timeline[0].p99},
                "last_frame_in": {"p50": timeline[1].p50, "p99": timeline[1].p99},
                "last_state_out": {"p50": timeline[2].p50, "p99": timeline[2].p99},
                "last_command_out": {"p50": timeline[3].p50, "p99": timeline[3].p99},
            },
            "warm_up_us": warm_up_us,
            "agents": args.agents, "topology": args.topology, "samples": rep.samples, "rate_hz": args.rate,
            "iceoryx2_us": {"p50": ours.p50, "p99": ours.p99, "p999": ours.p999, "max": ours.max},
            "udp_us": {"p50": udp.p50, "p99": udp.p99, "p999": udp.p999, "max": udp.max},
            "ratio_udp_over_iceoryx2_p50": udp.p50 / ours.p50,
            "late_samples": rep.late_samples,
            "missing_neighbour_samples": rep.missing_neighbour_samples,
            "agent_cpu_us_per_sample": cpu,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(())
}

/// What one wake-up costs here: two threads bounce a byte over UDP on 127.0.0.1, each
/// blocked in `recv` until the other sends, after `pause` asleep; the median and the 99th
/// percentile of half a round trip, us.
fn wake_hop_us(pause: Duration, n: usize) -> Result<(f64, f64), Box<dyn std::error::Error>> {
    let (a, b) = (
        UdpSocket::bind("127.0.0.1:0")?,
        UdpSocket::bind("127.0.0.1:0")?,
    );
    a.connect(b.local_addr()?)?;
    b.connect(a.local_addr()?)?;
    a.set_read_timeout(Some(Duration::from_secs(2)))?;
    b.set_read_timeout(Some(Duration::from_secs(2)))?;
    let echo = std::thread::spawn(move || -> std::io::Result<()> {
        let mut buf = [0u8; 1];
        for _ in 0..n {
            b.recv(&mut buf)?;
            b.send(&buf)?;
        }
        Ok(())
    });
    let mut rt = Vec::with_capacity(n);
    let mut buf = [0u8; 1];
    for _ in 0..n {
        // A pause, so that the echo thread is asleep when the byte comes (as agents are).
        std::thread::sleep(pause);
        let t = Instant::now();
        a.send(&buf)?;
        a.recv(&mut buf)?;
        rt.push(t.elapsed().as_nanos() as u64);
    }
    echo.join().map_err(|_| "ping-pong thread panicked")??;
    rt.sort_unstable();
    Ok((rt[n / 2] as f64 / 2e3, rt[n * 99 / 100] as f64 / 2e3))
}

/// The same tick pattern over UDP: a plant thread sends each agent its pose, agents exchange
/// their errors with their neighbours and send their command back, with the same `formation`
/// computations as the agents; returns the plant's loop time per sample.
fn udp_pattern(
    exp: &formation::experiment::Experiment,
    samples: usize,
    rate: f64,
) -> Result<Vec<u64>, Box<dyn std::error::Error>> {
    let n = exp.n;
    let plan = Arc::new(Plan::new(exp));
    let nbrs = exp.schedule.segments[0].topology.neighbours(n);
    let listeners: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| nbrs[j].iter().any(|&(s, _)| s == i))
                .collect()
        })
        .collect();
    let plant_sock = UdpSocket::bind("127.0.0.1:0")?;
    let agent_socks: Vec<UdpSocket> = (0..n)
        .map(|_| UdpSocket::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()?;
    let plant_addr = plant_sock.local_addr()?;
    let addrs: Vec<_> = agent_socks
        .iter()
        .map(|s| s.local_addr())
        .collect::<Result<_, _>>()?;
    let barrier = Arc::new(Barrier::new(n + 1));
    let mut handles = Vec::new();
    for (i, sock) in agent_socks.into_iter().enumerate() {
        let (plan, barrier, addrs) = (plan.clone(), barrier.clone(), addrs.clone());
        let (inn, out) = (nbrs[i].clone(), listeners[i].clone());
        let gains = LaneGains::of(&exp.gains);
        handles.push(std::thread::spawn(move || -> std::io::Result<()> {
            sock.set_read_timeout(Some(Duration::from_secs(2)))?;
            let mut prev = PlantRobot::<f64>::initial(&plan, i).cmd;
            let mut buf = [0u8; 512];
            let mut states: Vec<Option<(u64, [f64; 8])>> = vec![None; plan.n];
            barrier.wait();
            let store = |buf: &[u8], len: usize, states: &mut Vec<Option<(u64, [f64; 8])>>| {
                if len >= 81 && buf[0] == b'S' {
                    let kk = u64::from_le_bytes(buf[1..9].try_into().unwrap());
                    let j = u64::from_le_bytes(buf[9..17].try_into().unwrap()) as usize;
                    let mut v = [0.0; 8];
                    for (d, x) in v.iter_mut().enumerate() {
                        *x = f64::from_le_bytes(buf[17 + 8 * d..25 + 8 * d].try_into().unwrap());
                    }
                    states[j] = Some((kk, v));
                }
            };
            loop {
                let (len, _) = sock.recv_from(&mut buf)?;
                if len < 9 || buf[0] != b'P' {
                    store(&buf, len, &mut states); // a neighbour may be faster than our pose
                    continue;
                }
                let k = u64::from_le_bytes(buf[1..9].try_into().unwrap());
                if k == u64::MAX {
                    return Ok(());
                }
                let st = PlantRobot::<f64>::initial(&plan, i);
                let m = Measurement {
                    pos: st.pos,
                    th: st.th,
                    v: st.v,
                    vel: st.vel,
                };
                let own = agent_errors(&plan, 0, i, &m);
                let mut msg = [0u8; 1 + 8 + 8 + 64];
                msg[0] = b'S';
                msg[1..9].copy_from_slice(&k.to_le_bytes());
                msg[9..17].copy_from_slice(&(i as u64).to_le_bytes());
                for (d, x) in own.e.iter().chain(own.de.iter()).enumerate() {
                    msg[17 + 8 * d..25 + 8 * d].copy_from_slice(&x.to_le_bytes());
                }
                for &j in &out {
                    sock.send_to(&msg, addrs[j])?;
                }
                while inn.iter().any(|&(j, _)| states[j].is_none_or(|s| s.0 < k)) {
                    let (len, _) = sock.recv_from(&mut buf)?;
                    store(&buf, len, &mut states);
                }
                let vals: Vec<([f64; 4], [f64; 4])> = inn
                    .iter()
                    .map(|&(j, _)| {
                        let v = states[j].unwrap().1;
                        ([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
                    })
                    .collect();
                let z = [0.0; 4];
                let heard = inn.iter().zip(&vals).map(|(&(_, w), (e, de))| {
                    (
                        w,
                        NeighbourState {
                            e,
                            de,
                            vm: &z,
                            u_prev: &z,
                        },
                    )
                });
                let u = control_law(&plan, &gains, 0, i, &own, heard);
                prev = agent_command(&plan, &prev, &own, u);
                let mut c = [0u8; 1 + 8 + 8 + 16];
                c[0] = b'C';
                c[1..9].copy_from_slice(&k.to_le_bytes());
                c[9..17].copy_from_slice(&(i as u64).to_le_bytes());
                c[17..25].copy_from_slice(&prev.wl.to_le_bytes());
                c[25..33].copy_from_slice(&prev.wr.to_le_bytes());
                sock.send_to(&c, plant_addr)?;
            }
        }));
    }
    plant_sock.set_read_timeout(Some(Duration::from_secs(2)))?;
    barrier.wait();
    let period = Duration::from_secs_f64(1.0 / rate);
    let t0 = Instant::now();
    let mut out = Vec::with_capacity(samples);
    let mut buf = [0u8; 64];
    for k in 0..samples as u64 {
        let due = period * k as u32;
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
        let start = Instant::now();
        let mut p = [0u8; 9 + 64];
        p[0] = b'P';
        p[1..9].copy_from_slice(&k.to_le_bytes());
        for a in &addrs {
            plant_sock.send_to(&p, a)?;
        }
        let mut got = vec![false; n];
        while got.iter().any(|g| !g) {
            let (len, _) = plant_sock.recv_from(&mut buf)?;
            if len >= 17 && buf[0] == b'C' && u64::from_le_bytes(buf[1..9].try_into().unwrap()) == k
            {
                got[u64::from_le_bytes(buf[9..17].try_into().unwrap()) as usize] = true;
            }
        }
        out.push(start.elapsed().as_nanos() as u64);
    }
    let mut p = [0u8; 9];
    p[0] = b'P';
    p[1..9].copy_from_slice(&u64::MAX.to_le_bytes());
    for a in &addrs {
        plant_sock.send_to(&p, a)?;
    }
    for h in handles {
        let _ = h.join();
    }
    Ok(out)
}
