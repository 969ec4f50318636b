//! `supervisor watch`: attaches to a running system (started by anyone) as an observer: it
//! reads the plan and the records the plant publishes (a subscriber beside the run's own
//! supervisor, nothing published) and serves them to the live view and/or writes an MCAP,
//! from the first whole sample it sees until the run ends.

use crate::load::InputError;
use crate::run::robot_sample;
use crate::view::View;
use formation::experiment::Experiment;
use formation::sim::RobotSample;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};
use wire::{record_flag, wait_for_plan, Domain, OrWire, Services};

use crate::Error;

/// How long to wait for a running system's plan.
const PLAN_WAIT: Duration = Duration::from_secs(3);
/// A sample still incomplete when this many later ones have records is skipped.
const SKIP_AFTER: u64 = 3;
/// No record for this long: the run has ended (or stopped), and so does the watch.
const QUIET_END: Duration = Duration::from_secs(5);

/// Joins `domain` as an observer named `name`: its node, the running system's plan and
/// experiment (an input error when no system runs there).
pub fn attach(
    domain: &str,
    name: &str,
) -> Result<(iceoryx2::node::Node<wire::Ipc>, wire::PlanWire, Experiment), Error> {
    let d = Domain::parse(domain).map_err(|e| InputError(format!("--domain: {e}")))?;
    let node = d.node(name)?;
    let Some(plan) = wait_for_plan(&node, PLAN_WAIT)? else {
        return Err(Box::new(InputError(format!(
            "--domain {domain}: no running system (no plan within {PLAN_WAIT:?})"
        ))));
    };
    let exp = plan.experiment()?;
    Ok((node, plan, exp))
}

/// A sample being assembled: each robot's record, with whether its agent answered.
type Slot = Vec<Option<(RobotSample<f64>, bool)>>;

pub fn watch(domain: &str, live: Option<&str>, mcap: Option<&Path>) -> Result<(), Error> {
    crate::files::check_out_file("--mcap", mcap).map_err(InputError)?;
    if live.is_none() && mcap.is_none() {
        return Err(Box::new(InputError(
            "--live or --mcap: nothing to serve or write".into(),
        )));
    }
    let (node, plan, exp) = attach(domain, "watch")?;
    let svc = Services::new(&node, exp.n);
    let records = svc
        .record()?
        .subscriber_builder()
        .create()
        .map_err(|e| format!("another observer is attached (one at a time): {e:?}"))?;
    let mut view = View::open(&exp, mcap, live, &plan.experiment_toml)?;
    if let Some(port) = view.port() {
        let host = live
            .and_then(|a| a.rsplit_once(':'))
            .map_or("127.0.0.1", |(h, _)| h);
        eprintln!("live view: ws://{host}:{port} (watching domain {domain})");
    }
    let (n, run, samples) = (exp.n, plan.run, exp.samples as u64);
    let mut pending: BTreeMap<u64, Slot> = BTreeMap::new();
    let mut next: Option<u64> = None;
    let mut heard = Instant::now();
    while !wire::termination_requested() && heard.elapsed() < QUIET_END {
        while let Some(r) = records.receive().or_wire("record")? {
            if r.validate(run, n, samples).is_err() || next.is_some_and(|k| r.seq < k) {
                continue;
            }
            heard = Instant::now();
            let slot = pending.entry(r.seq).or_insert_with(|| vec![None; n]);
            let answered = r.flags & record_flag::ANSWERED != 0;
            slot[r.robot as usize - 1] = Some((robot_sample(&r), answered));
        }
        // whole samples, in order (from the first whole one seen); one still incomplete
        // when a later one is whole, or three later ones are in, is not coming whole (the
        // observer joined during it, or a record was dropped in real time): skipped
        while let Some((&k, slot)) = pending.iter().next() {
            let whole = slot.iter().all(|s| s.is_some());
            let passed = |by: u64| pending.range(k + by..).next().is_some();
            if !whole && ((next.is_none() && passed(1)) || passed(SKIP_AFTER)) {
                pending.remove(&k);
                next = next.map(|n| n.max(k + 1));
                continue;
            }
            if !whole || next.is_some_and(|n| k != n) {
                break;
            }
            let slot = pending.remove(&k).expect("present");
            let (rs, live): (Vec<_>, Vec<bool>) = slot.into_iter().flatten().unzip();
            let desired = crate::output::desired_at(&exp, k as usize);
            view.sample(&exp, k as usize, &rs, &desired, &|i| live[i]);
            next = Some(k + 1);
        }
        if next == Some(samples) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    view.close()
}
