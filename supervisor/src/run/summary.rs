//! What a run leaves: the experiment as it was run (the `ctl` switches in its schedule), the
//! metrics, summary.json with the run's events and message counts, the table, and the
//! figures `bench` reads.

use super::args::RunArgs;
use super::plan::Prepared;
use super::recorder::{Recorder, LAG_WARNING_S};
use super::RunReport;
use crate::output;
use crate::traces::Traces;
use formation::experiment::Experiment;
use formation::metrics::Tally;
use formation::sim::Record;
use formation::topology::{Segment, Topology};
use serde_json::{json, Map, Value};

use crate::Error;

/// The experiment as it was run: cut to the samples recorded, and a `ctl` switch replaces
/// the schedule from its sample on (the scheduled segments that start before the first one
/// stay; those that started before the run ended are events).
fn as_run(
    exp: &Experiment,
    done: usize,
    switches: &[(u64, Topology)],
    rec: &mut Recorder,
) -> Experiment {
    let mut out = exp.clone();
    if done < exp.samples {
        out.samples = done;
        out.duration_s = done as f64 / exp.rate_hz;
    }
    let first_ctl = switches.first().map(|(from, _)| *from as f64 / exp.rate_hz);
    let scheduled_kept = |s: &Segment| first_ctl.is_none_or(|f| s.start_s < f);
    out.schedule.segments.retain(scheduled_kept);
    for (from, t) in switches {
        out.schedule.segments.push(Segment {
            start_s: *from as f64 / exp.rate_hz,
            topology: t.clone(),
        });
    }
    for (k, s) in exp.schedule.segments.iter().enumerate().skip(1) {
        if scheduled_kept(s) && s.start_s < out.duration_s {
            rec.events
                .topology_switch(s.start_s, s.topology.name(), Some(k));
        }
    }
    out
}

/// What summary.json holds beyond `simulate`'s: the run's mode, events, message counts.
fn extra(p: &Prepared, rec: Recorder, done: usize, wall_s: f64, quiet: bool) -> Map<String, Value> {
    let n = p.n;
    let mut extra = Map::new();
    let mode = if p.lockstep { "lockstep" } else { "realtime" };
    extra.insert("mode".into(), json!(mode));
    extra.insert("domain".into(), json!(p.domain.0));
    let messages: Vec<Value> = (0..n)
        .map(|i| {
            json!({
                "robot": i + 1,
                "poses": rec.counts[i].poses,
                "commands": rec.counts[i].commands,
                "samples_missing_neighbours": rec.counts[i].missing,
                "malformed_dropped": rec.statuses.malformed[i],
            })
        })
        .collect();
    let plant_malformed = rec.statuses.plant_malformed;
    extra.insert("samples_recorded".into(), json!(done));
    extra.insert("late_agent_samples".into(), json!(rec.late_samples));
    if p.plan.robots.is_some() {
        extra.insert("link_unrecorded_samples".into(), json!(rec.link_unrecorded));
    }
    extra.insert("wall_s".into(), json!(wall_s));
    if !p.lockstep {
        // how far the recording fell behind the plan's clock (0: it kept up)
        extra.insert("realtime_lag_s".into(), json!(rec.pace.lag_s));
        if rec.pace.lag_s > LAG_WARNING_S && !quiet {
            eprintln!("{}", rec.pace.summary());
        }
    }
    extra.insert("events".into(), Value::Array(rec.events.sorted()));
    extra.insert("messages".into(), json!(messages));
    extra.insert("plant_malformed_dropped".into(), json!(plant_malformed));
    if p.poses.from_vision() {
        // The camera's pose error against the ground truth it rendered (null with a live
        // camera: there is none), markers found and missed.
        let v = std::fs::read(p.dir.join("vision.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok());
        extra.insert("vision".into(), v.unwrap_or(Value::Null));
    }
    extra
}

/// The figures `bench` reads, per agent summed over its incarnations.
fn report(p: &Prepared, rec: &Recorder) -> RunReport {
    let k_done = rec.done();
    let per_sample = |x: u64| x as f64 / k_done as f64;
    let inc = &rec.statuses.incarnation;
    let mut hops_ns = rec.hops_ns.clone();
    hops_ns.truncate(k_done);
    RunReport {
        loop_ns: rec.loop_ns.clone(),
        hops_ns,
        warm_up_us: p.plan.warm_up_us,
        late_samples: rec.late_samples,
        missing_neighbour_samples: rec.counts.iter().map(|c| c.missing).sum(),
        agent_cpu_ns_per_sample: inc
            .iter()
            .map(|m| per_sample(m.values().map(|v| v.cpu_ns).sum()))
            .collect(),
        agent_phase_ns_per_sample: inc
            .iter()
            .map(|m| {
                let mut ph = [0.0; wire::phase::COUNT];
                for v in m.values() {
                    for (q, x) in ph.iter_mut().zip(v.phase_cpu_ns) {
                        *q += per_sample(x);
                    }
                }
                ph
            })
            .collect(),
        agent_wakes_per_sample: inc
            .iter()
            .map(|m| per_sample(m.values().map(|v| v.wakes).sum()))
            .collect(),
        samples: k_done,
    }
}

/// Writes the outputs of a run that recorded at least one sample, prints the table (unless
/// quiet or `--json`, which prints summary.json instead) and returns `bench`'s figures.
pub fn write(
    args: &RunArgs,
    p: &Prepared,
    mut rec: Recorder,
    switches: &[(u64, Topology)],
    wall_s: f64,
) -> Result<RunReport, Error> {
    let k_done = rec.done();
    let exp_out = as_run(&p.exp, k_done, switches, &mut rec);
    let report = report(p, &rec);
    let record = Record {
        n: p.n,
        dims: p.exp.dims,
        rate_hz: p.exp.rate_hz,
        samples: std::mem::take(&mut rec.samples),
    };
    let view = rec.view.take();
    let extra = extra(p, rec, k_done, wall_s, args.quiet);
    let tally = Tally::of(&exp_out, &record);
    let m = tally.finish(&exp_out);
    let traces = Traces::of(&record);
    let summary = output::write_run(&p.dir, &exp_out, &traces, tally.series(), &m, Some(extra))
        .map_err(|err| format!("{}: cannot write outputs: {err}", p.dir.display()))?;
    if let Some(mut v) = view {
        let none: &[Value] = &[];
        v.events(
            &exp_out,
            summary["events"].as_array().map_or(none, |e| e.as_slice()),
        );
        v.close()
            .map_err(|e| format!("{}: {e}", p.mcap.display()))?;
    }
    if args.json && !args.quiet {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    if args.quiet || args.json {
        return Ok(report);
    }
    output::print_table(&exp_out, &m);
    let mut sorted = report.loop_ns.clone();
    sorted.sort_unstable();
    if !sorted.is_empty() {
        println!(
            "  {} samples in {:.2} s wall ({}), loop p50 {:.1} us",
            k_done,
            wall_s,
            if p.lockstep { "lockstep" } else { "real time" },
            sorted[sorted.len() / 2] as f64 / 1e3
        );
    }
    println!(
        "  wrote {}/{{summary.json, samples.csv, trajectories.png, error.png, run.mcap, logs/}}",
        p.dir.display()
    );
    Ok(report)
}
