//! `supervisor bench`: the figures of the `formation` issue, printed, with the numpy peer run
//! in the same process run for the ratio. Medians throughout (the machine is shared).

mod child;
mod lockstep;

use crate::sweep::{self as driver, SweepConfig};
use bench_kit::flops;
use clap::Args;
use formation::experiment::preset;
use formation::isa::Isa;
use formation::metrics::Tally;
use formation::reference::Desired;
use formation::sensing::NoiseParams;
use formation::sim::{simulate, simulate_each, Batch, LaneGains, Plan, RobotSample};
use formation::stability::Gains;
use formation::sweep::{evaluate_on, grid_values, LANES};
use serde_json::json;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct BenchSimArgs {
    /// Values per gain of the reduced grid run by both us and the peer (taken from the
    /// paper's 30-value grid, as the peer does)
    #[arg(long, default_value_t = 8)]
    pub values: usize,
    /// Also run the full 30^4 = 810,000-combination grid
    #[arg(long)]
    pub full: bool,
    /// Repetitions for medians
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// The peer script (the repository's numpy gain search)
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../bench/peers/sweep_numpy.py"))]
    pub peer: PathBuf,
    /// Python with numpy for the peer (`apt-get install python3-numpy`; skipped with a note
    /// when it cannot run) [default: the first of python3 on the PATH and /usr/bin/python3
    /// that imports numpy]
    #[arg(long)]
    pub python: Option<String>,
    /// Print JSON
    #[arg(long)]
    pub json: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// The peer's reduced grid: np.linspace(0, 1, 32)[1:-1][::max(1, 30 // per)][:per].
fn peer_grid(per: usize) -> Vec<f64> {
    let all = grid_values(30, 0.0, 1.0);
    all.iter()
        .step_by((30 / per).max(1))
        .take(per)
        .copied()
        .collect()
}

/// Runs the peer once with `python`; returns (simulations/s, its stdout line).
fn run_peer(args: &BenchSimArgs, python: &str) -> Result<(f64, String), String> {
    let out = Command::new(python)
        .arg(&args.peer)
        .arg(args.values.to_string())
        .output()
        .map_err(|e| format!("cannot start {python}: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if !out.status.success() {
        return Err(format!(
            "peer failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    // "... in X s = Y simulations/s ..."
    let rate = text
        .split(" = ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse::<f64>().ok())
        .ok_or_else(|| format!("cannot read the peer's output: {text}"))?;
    Ok((rate, text))
}

use crate::Error;
type Report = serde_json::Map<String, serde_json::Value>;

pub fn run(args: &BenchSimArgs) -> Result<(), Error> {
    let mut report = Report::new();
    gain_search(args, &mut report)?;
    kernel_vs_peak(args, &mut report)?;
    if args.full {
        full_grid(args, &mut report)?;
    }
    one_set2_run(args, &mut report)?;
    ring_of_50(args, &mut report)?;
    command_vs_kernel(args, &mut report)?;
    lockstep::lockstep_vs_simulate(args.json, args.repeats, &mut report)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::Value::Object(report))?
        );
    }
    Ok(())
}

/// The experiment of the gain search: set1, ring, perfect camera, ideal robots, the start
/// offsets, as the peer's.
fn search_experiment() -> Result<formation::experiment::Experiment, Error> {
    let mut f = preset("set1").expect("preset");
    f.set_topology("ring");
    f.noise = NoiseParams::OFF;
    f.robot = formation::plant::RobotParams::default();
    f.start_at_slots(true)?;
    Ok(f.validate()?)
}

/// The gain search, ours and the peer's rate.
fn gain_search(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    let never = AtomicBool::new(false);
    let exp = search_experiment()?;
    let cfg = SweepConfig {
        values: peer_grid(args.values),
        top: 10,
        saturation_limit_s: 0.5,
        progress: false,
    };
    let mut rates = Vec::new();
    let mut last = None;
    for _ in 0..args.repeats {
        let r = driver::run(&exp, &cfg, &never);
        rates.push(r.evaluated as f64 / r.seconds);
        last = Some(r);
    }
    let ours = median(rates);
    let last = last.expect("at least one repeat");
    say!(
        args.json,
        "gain search, set1 ring, {}^4 = {} combinations:",
        args.values,
        last.combinations
    );
    say!(
        args.json,
        "  ours: {ours:.0} simulations/s (median of {})",
        args.repeats
    );
    for l in driver::lines(&last) {
        say!(args.json, "{l}");
    }
    report.insert("sweep_reduced_sims_per_s".into(), json!(ours));
    if let Some(b) = last.best.first() {
        report.insert(
            "sweep_best".into(),
            json!({"gains": b.gains, "summed_error_norm": b.summed_error_norm}),
        );
    }
    report.insert(
        "sweep_reduced_combinations".into(),
        json!(last.combinations),
    );
    let mut peer_rates = Vec::new();
    let mut peer_line = String::new();
    let python = (args.python.as_deref())
        .or_else(|| wire::python_with("numpy"))
        .unwrap_or(wire::PYTHONS[0]);
    for _ in 0..args.repeats.clamp(1, 3) {
        match run_peer(args, python) {
            Ok((r, line)) => {
                peer_rates.push(r);
                peer_line = line;
            }
            Err(e) => {
                say!(args.json, "  peer: not run ({e})");
                break;
            }
        }
    }
    if !peer_rates.is_empty() {
        let p = median(peer_rates);
        say!(
            args.json,
            "  peer (numpy): {p:.0} simulations/s -- {peer_line}"
        );
        say!(args.json, "  ratio ours/peer: {:.1}x", ours / p);
        report.insert("peer_sims_per_s".into(), json!(p));
        report.insert("peer_line".into(), json!(peer_line));
        report.insert("ratio".into(), json!(ours / p));
    }
    Ok(())
}

/// The sweep's kernel (`LANES` combinations through `formation::sweep::evaluate_on`, one
/// thread, no pruning) against one core's vector peak, on each instruction set this CPU has
/// (the sweep runs the widest): its operations per step counted on a [`flops::Counted`]
/// lane, its steps timed (over windows of [`KERNEL_WINDOW`]). The peak: two floating-point
/// vector instructions per cycle (two FP ports; the kernel's code has no fused multiply-add,
/// Rust does not contract a * b + c) x the f64 lanes of the instruction set x the clock
/// measured (the nominal one where it cannot be).
fn kernel_vs_peak(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    let exp = search_experiment()?;
    let plan = Plan::new(&exp);
    let mut b: Batch<flops::Counted> = Batch::new(&plan, LaneGains::of(&exp.gains));
    let before = flops::counted();
    for _ in 0..plan.samples {
        b.step::<false>(&plan, &mut []);
    }
    let after = flops::counted();
    let per_step = |x: u64, y: u64| (x - y) as f64 / plan.samples as f64;
    let (arith, other) = (per_step(after.0, before.0), per_step(after.1, before.1));
    let nominal = flops::clock_ghz();
    let clock = flops::measured_clock_ghz().or(nominal);
    let combos: Vec<(usize, Gains)> = (0..LANES).map(|l| (l, exp.gains)).collect();
    let mut per_isa = Vec::new();
    for isa in Isa::ALL.into_iter().filter(|i| i.available()) {
        let run = || std::hint::black_box(evaluate_on(isa, &plan, &combos, 1e9, &|| f64::INFINITY));
        let steps =
            median(rates_over(args.repeats, KERNEL_WINDOW, run)) * (plan.samples * LANES) as f64;
        let (lanes, name) = flops::isa_lanes(isa);
        let peak = clock.map(|ghz| 2.0 * lanes as f64 * ghz);
        let (gf, gops) = (arith * steps / 1e9, (arith + other) * steps / 1e9);
        let share = |x: f64| peak.map_or(f64::NAN, |p| 100.0 * x / p);
        say!(
            args.json,
            "sweep kernel on {name}{}, one core: {arith:.0} arithmetic + {other:.0} other FP operations per step of one simulation ({} robots); {steps:.0} steps/s: {gf:.2} GFLOP/s ({:.1} % of the peak), {gops:.2} G FP operations/s ({:.1} %); peak {} GFLOP/s = 2 FP ports x {lanes} lanes x {} GHz measured (nominal {} GHz)",
            if isa == Isa::best() { " (the sweep's)" } else { "" },
            plan.n,
            share(gf),
            share(gops),
            peak.map_or("unknown".into(), |p| format!("{p:.1}")),
            clock.map_or("unknown".into(), |f| format!("{f:.2}")),
            nominal.map_or("unknown".into(), |f| format!("{f:.2}")),
        );
        per_isa.push(json!({"arith_per_step": arith, "other_per_step": other,
            "steps_per_s": steps, "gflops": gf, "g_fp_ops": gops, "peak_gflops": peak,
            "lanes": lanes, "isa": name, "clock_ghz": clock, "nominal_clock_ghz": nominal,
            "percent_of_peak_arith": share(gf), "percent_of_peak_all": share(gops)}));
    }
    // the sweep's own (the widest) first-level, every one under `per_isa`
    let mut best = per_isa
        .last()
        .cloned()
        .expect("the build's own always runs");
    best["per_isa"] = json!(per_isa);
    report.insert("kernel_vs_peak".into(), best);
    Ok(())
}

/// How long one timed repetition of the kernel runs: a bundle's run is a few milliseconds,
/// too short to time alone on a shared host (a clock step-up, a preemption).
const KERNEL_WINDOW: Duration = Duration::from_millis(250);

/// `f`'s rate, calls per second, over `repeats` windows of at least `window` each (the number
/// of calls a window makes set by a first, untimed call).
fn rates_over<T>(repeats: usize, window: Duration, f: impl Fn() -> T) -> Vec<f64> {
    let t = Instant::now();
    f();
    let calls = (window.as_secs_f64() / t.elapsed().as_secs_f64())
        .ceil()
        .max(1.0) as usize;
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                f();
            }
            calls as f64 / t.elapsed().as_secs_f64()
        })
        .collect()
}

/// The full paper grid (30^4): on the gain search's experiment (noise off, the peer's), and
/// on set1 as `supervisor sweep -e set1` runs it (the preset's lab camera noise and robot).
fn full_grid(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    let cfg = SweepConfig {
        values: grid_values(30, 0.0, 1.0),
        top: 10,
        saturation_limit_s: 0.5,
        progress: false,
    };
    let never = AtomicBool::new(false);
    let runs = [
        ("noise off", "sweep_full_seconds", search_experiment()?),
        (
            "set1 as `supervisor sweep -e set1` runs it: the lab's camera noise",
            "sweep_full_default_seconds",
            preset("set1").expect("preset").validate()?,
        ),
    ];
    for (what, key, exp) in runs {
        let r = driver::run(&exp, &cfg, &never);
        say!(
            args.json,
            "full grid 30^4 = {} ({what}): {:.2} s",
            r.combinations,
            r.seconds
        );
        for l in driver::lines(&r) {
            say!(args.json, "{l}");
        }
        report.insert(key.into(), json!(r.seconds));
    }
    Ok(())
}

/// One set2 run, 4 DDRs, 62.83 s at 30 Hz, recorded (what `simulate` computes).
fn one_set2_run(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    let e2 = preset("set2").expect("preset").validate()?;
    let reps = 51;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        let rec = simulate(&e2);
        std::hint::black_box(&rec);
        times.push(t.elapsed().as_secs_f64());
    }
    let set2_ms = median(times) * 1e3;
    say!(
        args.json,
        "one set2 run (4 DDRs, {} samples, camera noise on): {set2_ms:.3} ms (median of {reps})",
        e2.samples
    );
    report.insert("set2_run_ms".into(), json!(set2_ms));
    Ok(())
}

/// 50 robots in a ring at 30 Hz: closed-loop steps per second.
fn ring_of_50(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    let mut f50 = preset("set1").expect("preset");
    f50.set_agents(50);
    f50.set_topology("ring");
    let e50 = f50.validate()?;
    let plan = Plan::new(&e50);
    let mut rates = Vec::new();
    for _ in 0..args.repeats {
        let mut b: Batch<f64> = Batch::new(&plan, LaneGains::of(&e50.gains));
        let t = Instant::now();
        for _ in 0..plan.samples {
            std::hint::black_box(b.step::<false>(&plan, &mut []));
        }
        rates.push(plan.samples as f64 / t.elapsed().as_secs_f64());
    }
    let steps = median(rates);
    say!(
        args.json,
        "50 robots, ring, 30 Hz: {steps:.0} closed-loop steps/s (Robotarium rps: 333)"
    );
    report.insert("ring50_steps_per_s".into(), json!(steps));
    Ok(())
}

/// The whole `simulate` command (this binary run as a child: start-up, outputs, figures)
/// against its kernel alone (`simulate_each` with nothing done with the samples), set2's
/// 4 robots and 1,000 in a ring for one revolution; with the command's peak memory.
fn command_vs_kernel(args: &BenchSimArgs, report: &mut Report) -> Result<(), Error> {
    for (n, reps) in [(4usize, args.repeats), (1000, args.repeats.clamp(1, 3))] {
        let mut f = preset("set2").expect("preset");
        if n != 4 {
            f.set_agents(n);
            f.set_topology("ring");
        }
        let exp = f.validate()?;
        let (mut kernel, mut whole, mut peak, mut bare) = (vec![], vec![], vec![], vec![]);
        for _ in 0..reps {
            let t = Instant::now();
            let none: Result<(), std::convert::Infallible> =
                simulate_each(&exp, &LaneGains::of(&exp.gains), |_, rs, _| {
                    std::hint::black_box(rs);
                    Ok(())
                });
            let Ok(()) = none;
            kernel.push(t.elapsed().as_secs_f64());
            let (wall, rss) = simulate_child(n, false)?;
            whole.push(wall);
            peak.push(rss);
            bare.push(simulate_child(n, true)?.0);
        }
        let (k, w, m, b) = (median(kernel), median(whole), median(peak), median(bare));
        say!(
            args.json,
            "simulate, {n} robots, {} samples: the command {:.3} s, {:.0} MiB peak; its kernel {:.3} s: {:.1}x; with --no-mcap {:.3} s: {:.1}x (medians of {reps})",
            exp.samples,
            w,
            m / 1048576.0,
            k,
            w / k,
            b,
            b / k
        );
        report.insert(
            format!("simulate_{n}"),
            json!({"command_s": w, "kernel_s": k, "ratio": w / k, "peak_bytes": m, "no_mcap_s": b}),
        );
        let parts = command_parts(&exp)?;
        let shown: Vec<String> = parts.iter().map(|(p, t)| format!("{p} {t:.3} s")).collect();
        say!(
            args.json,
            "  of which (kernel included in each): {}",
            shown.join(", ")
        );
        report.insert(format!("simulate_{n}_parts"), json!(parts));
    }
    Ok(())
}

/// What takes a run's samples one by one.
type Consumer<'a> = dyn FnMut(usize, &[RobotSample<f64>], &[Desired]) -> std::io::Result<()> + 'a;

/// The kernel with one of the command's consumers at a time: samples.csv's rows, run.mcap,
/// the tally and the traces; then the figures alone. Seconds, once each.
fn command_parts(
    exp: &formation::experiment::Experiment,
) -> Result<Vec<(&'static str, f64)>, Error> {
    use crate::{output, traces::Traces, view::View};
    let dir = tempfile::tempdir()?;
    let gains = LaneGains::of(&exp.gains);
    let timed = |each: &mut Consumer| {
        let t = Instant::now();
        simulate_each(exp, &gains, each).map(|_| t.elapsed().as_secs_f64())
    };
    let mut csv = crate::files::AtomicFile::create(dir.path(), "samples.csv")?;
    let mut row = String::new();
    let csv_s = timed(&mut |k, rs, desired| {
        row.clear();
        output::csv_rows(&mut row, exp, k, rs, desired);
        csv.write_all(row.as_bytes())
    })?;
    csv.finish()?;
    let mut view = View::open(exp, Some(&dir.path().join("run.mcap")), None, "")?;
    let mcap_s = timed(&mut |k, rs, desired| {
        view.sample(exp, k, rs, desired, &|_| true);
        Ok(())
    })?;
    view.close()?;
    let (mut tally, mut traces) = (Tally::new(exp), Traces::new(exp.n, exp.samples));
    let figures_data_s = timed(&mut |_, rs, _| {
        tally.push(rs);
        traces.push(rs);
        Ok(())
    })?;
    let t = Instant::now();
    output::write_run(
        dir.path(),
        exp,
        &traces,
        tally.series(),
        &tally.finish(exp),
        None,
    )?;
    Ok(vec![
        ("samples.csv", csv_s),
        ("run.mcap", mcap_s),
        ("tally and traces", figures_data_s),
        ("figures and summary", t.elapsed().as_secs_f64()),
    ])
}

/// Runs `supervisor simulate -e set2 --agents N --topology ring` (N = 4: set2 itself;
/// `bare`: with `--no-mcap`) into a temporary folder; returns its wall time, s, and its peak
/// resident memory, bytes.
fn simulate_child(n: usize, bare: bool) -> Result<(f64, f64), Error> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().to_str().ok_or("temporary folder not UTF-8")?;
    let n_text = n.to_string();
    let mut args = vec!["simulate", "-e", "set2", "--out", out];
    if n != 4 {
        args.extend(["--agents", n_text.as_str(), "--topology", "ring"]);
    }
    if bare {
        args.push("--no-mcap");
    }
    let u = child::run_self(&args)?;
    Ok((u.wall_s, u.peak_bytes))
}
