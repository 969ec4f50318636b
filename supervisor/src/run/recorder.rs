//! The recording of a run: every record the plant sends, assembled into complete samples and
//! streamed into samples.csv as they complete (a crash loses nothing recorded); the run's
//! events; the message counts per robot; the statuses of every agent incarnation; how far a
//! real-time run fell behind its clock.

use crate::output;
use formation::experiment::Experiment;
use formation::sim::{sample_time, RobotSample};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};
use wire::{record_flag, status_kind, LinkV1, RecordV2, StatusV3};

use crate::Error;

/// Per-robot message counts, from the plant's records (so a crash of an agent loses none).
#[derive(Default, Clone, Copy)]
pub struct Counts {
    pub poses: u64,
    pub commands: u64,
    pub missing: u64,
}

/// The run's events (agent lost, robot stopped, agent rejoined, topology switch), each at
/// the sample time it happened.
pub struct Events {
    pub list: Vec<Value>,
    /// an agent-lost event waiting for its time: the first sample its robot's record shows
    /// unanswered (the supervisor sees the exit by its recording, which may lag the plant)
    lost_pending: Vec<Option<usize>>,
    stopped: Vec<bool>,
    awaiting_rejoin: Vec<bool>,
    /// the sample time since which robot i's records show it unanswered (None: it answered
    /// last)
    unanswered_since: Vec<Option<f64>>,
    /// an agent on another host unheard of (its host's gateway lost it) that has not yet
    /// missed a sample: lost at its first unanswered one, forgotten if it answers first
    unreachable: Vec<Option<String>>,
}

impl Events {
    fn new(n: usize) -> Events {
        Events {
            list: Vec::new(),
            lost_pending: vec![None; n],
            stopped: vec![false; n],
            awaiting_rejoin: vec![false; n],
            unanswered_since: vec![None; n],
            unreachable: vec![None; n],
        }
    }

    /// Agent i, on host `host`, is no longer among the domain's live nodes: lost, at the
    /// first sample its robot's record shows unanswered (one already, or the next), unless
    /// it answers before it misses one.
    pub fn agent_unreachable(&mut self, i: usize, host: &str) {
        match self.unanswered_since[i] {
            Some(t) => self.push_unreachable(i, t, host),
            None => self.unreachable[i] = Some(host.to_string()),
        }
    }

    fn push_unreachable(&mut self, i: usize, t: f64, host: &str) {
        self.awaiting_rejoin[i] = true;
        self.list
            .push(json!({"t": t, "kind": "agent-lost", "robot": i + 1,
            "exit": format!("unreachable on host {host}")}));
    }

    /// Whether agent i was lost and has not rejoined since.
    pub fn awaiting_rejoin(&self, i: usize) -> bool {
        self.awaiting_rejoin[i]
    }

    /// Agent i exited (status `st`) when the recording was at sample time t: lost at the
    /// first sample of the unanswered run its robot's records end with. Records of samples
    /// the recording has not completed may come in before or after the exit is seen, some
    /// answered (sent before it died), some not (late under load, then dead), so the time is
    /// settled as they come, until it rejoins. (An agent lost again before it rejoined starts
    /// a new run: its robot's records have been unanswered since the earlier loss.)
    pub fn agent_lost(&mut self, i: usize, t: f64, st: &ExitStatus) {
        if self.awaiting_rejoin[i] {
            self.unanswered_since[i] = None;
        }
        self.lost_pending[i] = Some(self.list.len());
        self.awaiting_rejoin[i] = true;
        let t = self.unanswered_since[i].unwrap_or(t);
        self.list
            .push(json!({"t": t, "kind": "agent-lost", "robot": i + 1, "exit": format!("{st}")}));
    }

    /// What robot i's record of sample time t says: unanswered (the loss's time), stopped,
    /// rejoined.
    fn record(&mut self, i: usize, t: f64, flags: u32) {
        if flags & record_flag::ANSWERED == 0 {
            let since = *self.unanswered_since[i].get_or_insert(t);
            if let Some(e) = self.lost_pending[i] {
                self.list[e]["t"] = json!(since);
            }
            if let Some(host) = self.unreachable[i].take() {
                self.push_unreachable(i, t, &host);
            }
        } else {
            self.unanswered_since[i] = None;
            self.unreachable[i] = None;
        }
        if flags & record_flag::STOPPED != 0 && !self.stopped[i] {
            self.stopped[i] = true;
            self.list
                .push(json!({"t": t, "kind": "robot-stopped", "robot": i + 1}));
        }
        // (the plant flags a rejoin after a stop and at a new agent's first answer, which
        // may be the same one: one event)
        let rejoined = flags & record_flag::REJOINED != 0;
        // The agent seen to exit answered again after a stall, in a record that came in
        // after its exit was seen: that stop's rejoin, not the loss's, which only a new agent
        // ends.
        let dead_agents_own = self.lost_pending[i].is_some() && flags & record_flag::NEW_AGENT == 0;
        if rejoined && dead_agents_own {
            if std::mem::take(&mut self.stopped[i]) {
                self.rejoined(t, i);
            }
        } else if rejoined && (self.stopped[i] || self.awaiting_rejoin[i]) {
            self.stopped[i] = false;
            self.awaiting_rejoin[i] = false;
            // lost without missing a sample (restarted within the plant's deadline)
            if let Some(e) = self.lost_pending[i].take() {
                let lost_t = self.list[e]["t"].as_f64().unwrap_or(t);
                self.list[e]["t"] = json!(lost_t.min(t));
            }
            self.rejoined(t, i);
        }
    }

    /// Robot i's agent rejoined at sample time t: the event, and the log's line beside the
    /// loss's ("agent exited").
    fn rejoined(&mut self, t: f64, i: usize) {
        tracing::info!(robot = i + 1, t, "agent rejoined");
        self.list
            .push(json!({"t": t, "kind": "agent-rejoined", "robot": i + 1}));
    }

    /// A topology switch in force from sample time t on (`scheduled`: its segment's index).
    pub fn topology_switch(&mut self, t: f64, name: &str, scheduled: Option<usize>) {
        let mut e = json!({"t": t, "kind": "topology-switch", "robot": null, "topology": name});
        if let Some(k) = scheduled {
            e["scheduled"] = json!(k);
        }
        self.list.push(e);
    }

    /// An event of the robots' links (`link_log`).
    pub fn link(&mut self, e: Value) {
        self.list.push(e);
    }

    /// The events in order of time.
    pub fn sorted(mut self) -> Vec<Value> {
        self.list.sort_by(|a, b| {
            a["t"]
                .as_f64()
                .partial_cmp(&b["t"].as_f64())
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        self.list
    }
}

/// The last status of every agent incarnation (pid: malformed messages dropped, CPU time)
/// and the plant's malformed count.
pub struct Statuses {
    pub incarnation: Vec<BTreeMap<u32, StatusV3>>,
    pub malformed: Vec<u64>,
    pub plant_malformed: u64,
}

impl Statuses {
    fn new(n: usize) -> Statuses {
        Statuses {
            incarnation: vec![BTreeMap::new(); n],
            malformed: vec![0; n],
            plant_malformed: 0,
        }
    }

    pub fn note(&mut self, st: &StatusV3, run: u64) {
        let n = self.incarnation.len();
        if st.validate(run).is_err() {
            return;
        }
        if st.kind == status_kind::PLANT {
            self.plant_malformed = self.plant_malformed.max(st.malformed);
        } else if st.kind == status_kind::AGENT && st.robot >= 1 && st.robot as usize <= n {
            let i = st.robot as usize - 1;
            self.incarnation[i].insert(st.pid, *st);
            self.malformed[i] = self.incarnation[i].values().map(|v| v.malformed).sum();
        }
    }
}

/// A sample being assembled: each robot's record once in, with whether its agent answered.
type Slot = Vec<Option<(RobotSample<f64>, bool)>>;

/// (`exp`: the run's experiment, its own copy: the plan changes under the recording)
pub struct Recorder {
    exp: Experiment,
    run: u64,
    lockstep: bool,
    csv: BufWriter<File>,
    last_flush: Instant,
    row: String,
    /// the complete samples, robot-major within a sample
    pub samples: Vec<RobotSample<f64>>,
    /// samples not yet complete (or not yet next), by sample number, with whether each
    /// robot's agent answered
    pending: BTreeMap<u64, Slot>,
    /// the run for Foxglove: run.mcap, the live view (each sample as it is written)
    pub view: Option<crate::view::View>,
    pub events: Events,
    pub counts: Vec<Counts>,
    pub statuses: Statuses,
    /// per sample: the plant's loop time, ns
    pub loop_ns: Vec<u64>,
    pub hops_ns: Vec<Option<[u64; 4]>>,
    pub late_samples: u64,
    pub pace: Pace,
    /// `--robots`: samples written without the link's record of some robot (the link skipped
    /// the frame: it acts on the newest complete one; or its record came too late)
    pub link_unrecorded: u64,
    /// `--robots`: what the link sent each robot, by sample, until the sample is written
    link: Option<BTreeMap<u64, Vec<Option<LinkV1>>>>,
}

/// samples.csv's columns from the link (`--robots`); docs/file-formats.md, "samples.csv".
pub const LINK_COLUMNS: &str = ",link_state,sent_wl,sent_wr,counts_l,counts_r,battery";

/// How many samples the recording waits for the link's record of a sample before it writes
/// the sample without it (the link's columns then empty).
const LINK_PATIENCE: u64 = 3;

impl Recorder {
    /// `robots`: the run drives robots over links (samples.csv gets the link's columns).
    pub fn create(
        exp: &Experiment,
        run: u64,
        lockstep: bool,
        dir: &Path,
        robots: bool,
    ) -> Result<Self, Error> {
        let n = exp.n;
        let mut csv = BufWriter::new(File::create(dir.join("samples.csv"))?);
        let header = output::csv_header(exp);
        match robots {
            true => writeln!(csv, "{}{LINK_COLUMNS}", header.trim_end())?,
            false => csv.write_all(header.as_bytes())?,
        }
        Ok(Recorder {
            exp: exp.clone(),
            run,
            lockstep,
            csv,
            last_flush: Instant::now(),
            row: String::new(),
            samples: Vec::with_capacity(n * exp.samples),
            pending: BTreeMap::new(),
            view: None,
            events: Events::new(n),
            counts: vec![Counts::default(); n],
            statuses: Statuses::new(n),
            loop_ns: Vec::with_capacity(exp.samples),
            hops_ns: vec![None; exp.samples],
            late_samples: 0,
            pace: Pace::default(),
            link_unrecorded: 0,
            link: robots.then(BTreeMap::new),
        })
    }

    /// Takes the link's record of robot i at a sample (already validated by the link log).
    pub fn take_link(&mut self, l: &LinkV1) {
        let (n, done) = (self.exp.n, self.done() as u64);
        if let Some(link) = self.link.as_mut().filter(|_| l.seq >= done) {
            link.entry(l.seq).or_insert_with(|| vec![None; n])[l.robot as usize - 1] = Some(*l);
        }
    }

    /// Whether sample `seq` may be written: with a link, once its record of every robot is
    /// in, or the records of a later sample are (it is not coming), or `force`.
    fn link_ready(&self, seq: u64, force: bool) -> bool {
        let Some(link) = &self.link else { return true };
        force
            || link
                .get(&seq)
                .is_some_and(|v| v.iter().all(|l| l.is_some()))
            || self.pending.range(seq + LINK_PATIENCE..).next().is_some()
    }

    /// Samples complete so far.
    pub fn done(&self) -> usize {
        self.samples.len() / self.exp.n
    }

    /// The sample time the recording has reached.
    pub fn now_t(&self) -> f64 {
        sample_time(self.done(), self.exp.rate_hz)
    }

    /// Takes one record from the plant (one it could not have sent is counted as malformed).
    pub fn take(&mut self, r: &RecordV2) {
        let n = self.exp.n;
        if r.validate(self.run, n, self.exp.samples as u64).is_err() {
            self.statuses.plant_malformed += 1;
            return;
        }
        let i = r.robot as usize - 1;
        let answered = r.flags & record_flag::ANSWERED != 0;
        let slot = self.pending.entry(r.seq).or_insert_with(|| vec![None; n]);
        slot[i] = Some((robot_sample(r), answered));
        let t = sample_time(r.seq as usize, self.exp.rate_hz);
        self.counts[i].poses += 1;
        self.counts[i].commands += answered as u64;
        self.counts[i].missing += (r.missing_neighbours > 0) as u64;
        self.events.record(i, t, r.flags);
        if let Some(h) = self.hops_ns.get_mut(r.seq as usize) {
            let [frame, state, command] = r.hop_ns;
            if answered && frame > 0 {
                let h = h.get_or_insert([u64::MAX, 0, 0, 0]);
                *h = [
                    h[0].min(frame),
                    h[1].max(frame),
                    h[2].max(state),
                    h[3].max(command),
                ];
            }
        }
        if i == 0 {
            self.loop_ns.push(r.loop_ns);
            self.late_samples += (r.late_agents > 0) as u64;
        }
        self.statuses.plant_malformed = self.statuses.plant_malformed.max(r.malformed as u64);
    }

    /// Writes the samples that are complete and next, in order; flushes twice a second.
    /// `force`: the run is over, nothing more is coming from the link.
    pub fn write_complete(&mut self, force: bool) -> Result<(), Error> {
        while let Some((&seq, slot)) = self.pending.iter().next() {
            if seq as usize != self.done()
                || slot.iter().any(|s| s.is_none())
                || !self.link_ready(seq, force)
            {
                break;
            }
            let slot = self.pending.remove(&seq).expect("present");
            let k = seq as usize;
            let (rs, live): (Vec<RobotSample<f64>>, Vec<bool>) = slot.into_iter().flatten().unzip();
            let desired = output::desired_at(&self.exp, k);
            if let Some(v) = &mut self.view {
                v.sample(&self.exp, k, &rs, &desired, &|i| live[i]);
            }
            self.row.clear();
            let link = self
                .link
                .as_mut()
                .map(|l| l.remove(&seq).unwrap_or_else(|| vec![None; rs.len()]));
            if let Some(link) = &link {
                self.link_unrecorded += link.iter().any(|l| l.is_none()) as u64;
            }
            output::csv_rows_with(&mut self.row, &self.exp, k, &rs, &desired, |i, row| {
                if let Some(link) = &link {
                    link_columns(row, link.get(i).copied().flatten());
                }
            });
            self.csv.write_all(self.row.as_bytes())?;
            self.samples.extend(rs);
            if !self.lockstep {
                self.pace.sample(k, self.exp.rate_hz, Instant::now());
            }
        }
        if self.last_flush.elapsed() > Duration::from_millis(500) {
            self.csv.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Flushes samples.csv to the disk; the recording is then closed.
    pub fn close(&mut self) -> Result<(), Error> {
        self.csv.flush()?;
        self.csv.get_ref().sync_all()?;
        Ok(())
    }
}

/// A record as the recording keeps it.
/// Robot i's link columns of a sample (empty when the link did not record it).
fn link_columns(row: &mut String, l: Option<LinkV1>) {
    use std::fmt::Write as _;
    match l {
        Some(l) => {
            let state = ["up", "lost", "stopped"][l.state as usize];
            let _ = write!(
                row,
                ",{state},{},{},{},{},{}",
                l.sent[0], l.sent[1], l.counts[0], l.counts[1], l.battery
            );
        }
        None => row.push_str(",,,,,,"),
    }
}

/// A record as the recording's sample.
pub fn robot_sample(r: &RecordV2) -> RobotSample<f64> {
    RobotSample {
        pos: r.pos,
        vel: r.vel,
        th: r.theta,
        v: r.v,
        err: r.err,
        derr: r.derr,
        err_norm: r.err_norm,
        u: r.u,
        omega: r.omega,
        wl: r.wl,
        wr: r.wr,
        saturated: r.saturated as f64,
        safety: r.safety as f64,
        seen: r.flags & record_flag::SEEN != 0,
    }
}

/// How far behind the plan's clock a real-time run may fall before it is said, s.
pub const LAG_WARNING_S: f64 = 0.5;

/// Whether a real-time run keeps up with its clock: the wall time from the first sample
/// recorded to sample k against k periods.
#[derive(Default)]
pub struct Pace {
    first: Option<(usize, Instant)>,
    last_k: usize,
    /// the largest lag seen, s
    pub lag_s: f64,
    warned: bool,
}

impl Pace {
    /// Sample k was recorded at `now`.
    fn sample(&mut self, k: usize, rate_hz: f64, now: Instant) {
        let (k0, t0) = *self.first.get_or_insert((k, now));
        let lag = (now - t0).as_secs_f64() - (k - k0) as f64 / rate_hz;
        self.lag_s = self.lag_s.max(lag);
        self.last_k = k;
        if self.lag_s > 2.0 * LAG_WARNING_S && !self.warned {
            self.warned = true;
            eprintln!(
                "warning: the run is {:.1} s behind real time at sample {k}: the camera (or \
                 the machine) cannot keep {rate_hz} Hz",
                self.lag_s
            );
        }
    }

    pub fn summary(&self) -> String {
        format!(
            "warning: the run fell behind real time by up to {:.2} s (by sample {}): what was \
             recorded is right, but the robots were driven late",
            self.lag_s, self.last_k
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: samples recorded every 50 ms of a 30 Hz plan fall behind by k (50 - 33.3) ms
    /// at sample k; a run on time has no lag.
    #[test]
    fn the_lag_of_a_slow_run_is_its_wall_time_less_its_sample_time() {
        let t0 = Instant::now();
        let (mut slow, mut on_time) = (Pace::default(), Pace::default());
        for k in 0..=90 {
            slow.sample(k, 30.0, t0 + Duration::from_millis(50 * k as u64));
            on_time.sample(k, 30.0, t0 + Duration::from_secs_f64(k as f64 / 30.0));
        }
        let want = 90.0 * (0.050 - 1.0 / 30.0);
        assert!((slow.lag_s - want).abs() < 1e-9, "{} vs {want}", slow.lag_s);
        assert!(slow.warned, "1 s behind: said during the run");
        assert!(on_time.lag_s.abs() < 1e-9 && !on_time.warned);
        assert!(slow.summary().contains("behind real time by up to 1.50 s"));
    }

    /// The agent-lost time is the first sample of the unanswered run robot 2's records end
    /// with, however the records and the exit interleave: the records of a sample still
    /// incomplete may come in before the exit is seen, and one unanswered (the agent late
    /// under load) may be followed by answers it sent before it died. Truth: the records, by
    /// hand.
    #[test]
    fn an_agent_is_lost_where_its_robots_records_stop_being_answered() {
        use std::os::unix::process::ExitStatusExt;
        let killed = ExitStatus::from_raw(9);
        let (t, answered) = (|k: usize| sample_time(k, 30.0), record_flag::ANSWERED);
        let lost_t = |ev: &Events, e: usize| ev.list[e]["t"].as_f64().unwrap();
        // each case: robot 2's records of samples 10.., `true` answered, and after how many
        // of them the exit is seen; the truth: the sample its final unanswered run starts at
        let cases: [(&[bool], usize, usize); 5] = [
            (&[true, false, false], 1, 11),              // the exit seen first
            (&[true, false, false, false], 3, 11),       // seen two samples late
            (&[true, false, true, false, false], 1, 13), // late once, then answers, then dead
            (&[true, false, true, false, false], 2, 13), // the late record before the exit
            (&[true, false, true, false, false], 4, 13), // the exit seen after all but one
        ];
        for (records, seen_after, truth) in cases {
            let mut ev = Events::new(2);
            for (k, &a) in records.iter().enumerate() {
                if k == seen_after {
                    ev.agent_lost(1, t(10 + k), &killed);
                }
                ev.record(1, t(10 + k), if a { answered } else { 0 });
            }
            assert_eq!(
                lost_t(&ev, 0),
                t(truth),
                "{records:?}, seen after {seen_after}"
            );
        }
        // the dead agent back from a stall before it died, its records in after the exit was
        // seen (stopped at 13, answers at 15-16, dead from 17, stopped again at 19): the stop's
        // rejoin at 15, the loss at 17; a new agent's rejoin (NEW_AGENT) then ends the loss
        let mut ev = Events::new(2);
        ev.agent_lost(1, t(10), &killed);
        for k in 10..22 {
            let f = match k {
                10 | 16 => answered,
                15 => answered | record_flag::REJOINED,
                13 | 14 | 19 | 20 => record_flag::STOPPED,
                21 => answered | record_flag::REJOINED | record_flag::NEW_AGENT,
                _ => 0,
            };
            ev.record(1, t(k), f);
        }
        let got: Vec<(String, f64)> = (ev.sorted().iter())
            .map(|e| {
                (
                    e["kind"].as_str().unwrap().to_string(),
                    e["t"].as_f64().unwrap(),
                )
            })
            .collect();
        let want = [
            ("robot-stopped", 13),
            ("agent-rejoined", 15),
            ("agent-lost", 17),
            ("robot-stopped", 19),
            ("agent-rejoined", 21),
        ]
        .map(|(kind, k)| (kind.to_string(), t(k)));
        assert_eq!(got, want);
        // lost again before it rejoined (a new agent that died before its first answer): from
        // the next unanswered record on, not the earlier loss's time (one event per exit)
        let mut ev = Events::new(2);
        for k in 10..13 {
            ev.record(1, t(k), if k == 10 { answered } else { 0 });
        }
        ev.agent_lost(1, t(12), &killed);
        ev.agent_lost(1, t(14), &killed);
        ev.record(1, t(15), 0);
        assert_eq!(ev.list.len(), 2);
        assert_eq!((lost_t(&ev, 0), lost_t(&ev, 1)), (t(11), t(15)));
    }

    /// A sample the link sent nothing for (it skipped the frame: it acts on the newest
    /// complete one) is written with the link's columns empty and counted. Truth: link
    /// records given for samples 0 and 2 only, so sample 1's four rows have six empty
    /// columns and the count is 1.
    #[test]
    fn a_sample_the_link_skipped_is_written_empty_and_counted() {
        let exp = formation::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        let dir = std::env::temp_dir().join(format!("recorder-link-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut rec = Recorder::create(&exp, 7, true, &dir, true).unwrap();
        for k in 0..3u64 {
            for robot in 1..=4u32 {
                let mut r = wire::zero_record();
                (r.robot, r.run, r.seq) = (robot, 7, k);
                rec.take(&r);
                let mut l = wire::zero_link();
                (l.robot, l.run, l.seq) = (robot, 7, k);
                if k != 1 {
                    rec.take_link(&l);
                }
            }
        }
        rec.write_complete(true).unwrap();
        rec.close().unwrap();
        assert_eq!(rec.link_unrecorded, 1);
        let csv = std::fs::read_to_string(dir.join("samples.csv")).unwrap();
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len(), 12);
        for (j, row) in rows.iter().enumerate() {
            assert_eq!(row.ends_with(",,,,,,"), j / 4 == 1, "row {j}: {row}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
