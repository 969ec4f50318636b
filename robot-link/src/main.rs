//! `robot-link`: the robots' side of the wire when the robots are real (or emulated).
//!
//! `robot-link run` waits for the plan, takes the robots from its robots.toml, and per
//! frame sends each robot the command in force over its serial link (`run.rs`, `links.rs`).
//! `robot-link emulate --robots robots.toml` emulates those robots on pseudo-terminals at
//! their ports' paths, for trying a setup before the robots arrive.

mod bench;
mod emulate;
mod links;
mod run;

use clap::{Parser, Subcommand};
use formation::sim::Plan;
use robot_link::config::RobotsFile;
use std::process::ExitCode;
use std::time::Duration;
use wire::{claim, role, run_member, wait_for_plan, Domain, Error, MemberArgs, Refused, Services};

#[derive(Parser)]
#[command(
    name = "robot-link",
    about = "Serial links to the robots: commands out, encoders back"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    #[command(flatten)]
    log: wire::LogArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Join a run: send each robot its command in force, record what was sent
    Run {
        #[command(flatten)]
        member: MemberArgs,
    },
    /// Time the link on a pseudo-terminal: command held -> frame written -> echo read, per
    /// protocol, against a plain echo of the same bytes
    Bench {
        #[arg(long, default_value_t = 1000)]
        frames: usize,
        /// stdout is one JSON document
        #[arg(long)]
        json: bool,
    },
    /// Emulate the robots of a robots.toml on pseudo-terminals at their ports' paths
    Emulate {
        #[arg(long)]
        robots: String,
        /// emulate only this robot of the file (one process per robot: unplug one alone)
        #[arg(long)]
        only: Option<usize>,
        /// the motors' first-order time constant, ms
        #[arg(long, default_value_t = 20.0)]
        motor_tau_ms: f64,
        /// flip one bit in this share of the bytes, both ways (a noisy line)
        #[arg(long, default_value_t = 0.0)]
        corrupt: f64,
        /// read the line only every this many ms (a slow robot)
        #[arg(long, default_value_t = 0)]
        slow_ms: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// print the wheels every this many ms
        #[arg(long, default_value_t = 100)]
        report_ms: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    cli.log.init();
    match cli.cmd {
        Cmd::Run { member } => run_member("robot-link", None, &member, |domain| {
            serve(domain, member.plan_timeout(30.0)?)
        }),
        Cmd::Bench { frames, json } => bench_cmd(frames.max(10), json),
        Cmd::Emulate {
            robots,
            only,
            motor_tau_ms,
            corrupt,
            slow_ms,
            seed,
            report_ms,
        } => {
            let mut file = match load(&robots) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("robot-link: {e}");
                    return ExitCode::from(2);
                }
            };
            if let Some(k) = only {
                file.robot.retain(|r| r.number == k);
                if file.robot.is_empty() {
                    eprintln!("robot-link: --only {k}: {robots} has no robot {k}");
                    return ExitCode::from(2);
                }
            }
            if !(0.0..=1.0).contains(&corrupt) || !(0.0..=10_000.0).contains(&motor_tau_ms) {
                eprintln!("robot-link: --corrupt is a share (0 to 1), --motor-tau-ms 0 to 10000");
                return ExitCode::from(2);
            }
            wire::termination_requested(); // installs the handlers
            let faults = emulate::Faults {
                corrupt,
                slow_ms,
                seed,
            };
            match emulate::emulate(&file, motor_tau_ms / 1000.0, &faults, report_ms.max(1)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("robot-link emulate: {e}");
                    ExitCode::from(1)
                }
            }
        }
    }
}

fn bench_cmd(frames: usize, json: bool) -> ExitCode {
    let figures = match bench::run(frames) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("robot-link bench: {e}");
            return ExitCode::from(1);
        }
    };
    let floor = bench::percentile(&figures[2].echo_us, 0.5);
    let rows: Vec<serde_json::Value> = figures
        .iter()
        .map(|f| {
            serde_json::json!({
                "protocol": f.name,
                "frames": f.echo_us.len(),
                "written_us": {"p50": bench::percentile(&f.written_us, 0.5), "p99": bench::percentile(&f.written_us, 0.99)},
                "echo_us": {"p50": bench::percentile(&f.echo_us, 0.5), "p99": bench::percentile(&f.echo_us, 0.99)},
                "echo_p50_vs_peer": bench::percentile(&f.echo_us, 0.5) / floor,
                "bytes_per_frame": {"out": f.bytes_out, "in": f.bytes_in},
                "link_cpu_us_per_frame": f.cpu_us,
            })
        })
        .collect();
    if json {
        println!("{}", serde_json::json!({ "robot_link_bench": rows }));
        return ExitCode::SUCCESS;
    }
    println!("robot-link bench: {frames} frames per protocol on a pseudo-terminal (medians, p99)");
    println!(
        "{:<12} {:>14} {:>14} {:>9} {:>10} {:>12}",
        "protocol", "written us", "echo us", "vs peer", "bytes o/i", "cpu us/frame"
    );
    for (f, r) in figures.iter().zip(&rows) {
        println!(
            "{:<12} {:>6.1} / {:>5.1} {:>6.1} / {:>5.1} {:>8.2}x {:>4.0} / {:<4.0} {:>10.1}",
            f.name,
            r["written_us"]["p50"].as_f64().unwrap(),
            r["written_us"]["p99"].as_f64().unwrap(),
            r["echo_us"]["p50"].as_f64().unwrap(),
            r["echo_us"]["p99"].as_f64().unwrap(),
            r["echo_p50_vs_peer"].as_f64().unwrap(),
            f.bytes_out,
            f.bytes_in,
            f.cpu_us
        );
    }
    ExitCode::SUCCESS
}

fn load(path: &str) -> Result<RobotsFile, String> {
    RobotsFile::load(std::path::Path::new(path), None).map(|(f, _)| f)
}

/// `run`: the claim (the plant's role with a live camera, the link's beside a simulated
/// plant; a role held by another is [`Refused`], the agent's rule), the plan, the loop.
fn serve(domain: &Domain, plan_timeout: Duration) -> Result<(), Error> {
    let node = domain.node("robot-link")?;
    let Some(pw) = wait_for_plan(&node, plan_timeout)? else {
        return Err("no plan arrived (is the supervisor running in this domain?)".into());
    };
    let camera = pw.poses.live_camera();
    let _claim = claim(domain, if camera { role::PLANT } else { role::LINK })
        .map_err(|e| Refused(format!("{e}: one robots' side per domain")))?;
    let exp = pw.experiment()?;
    let plan = Plan::new(&exp);
    tracing::info!(run = %format!("{:x}", pw.run), n = plan.n, camera, "robot-link: plan received");
    let file = match &pw.robots {
        Some(text) => Some(
            RobotsFile::parse(text, Some(plan.n))
                .map_err(|e| format!("the plan's robots.toml: {e}"))?,
        ),
        None if camera => None,
        None => return Err("the plan names no robots (supervisor run --robots)".into()),
    };
    let svc = Services::new(&node, plan.n);
    run::run(&node, domain, &pw, &plan, &svc, file.as_ref())
}
