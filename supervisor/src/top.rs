//! `supervisor top`: a terminal monitor of a running system, refreshed four times a second:
//! per agent its liveness, pid, last sample, error norm, neighbours, samples with a missing
//! neighbour, CPU per sample; the loop latency p50/p99 over the last 3 s; the topology in
//! force; the last events. It only listens (statuses, records, control); `q` quits.
//! `--plain` prints the same frame as text instead of drawing it (logs, scripts, tests).

use std::collections::VecDeque;
use std::time::{Duration, Instant};
use wire::{status_kind, Control, ControlReader, OrWire, Services, StatusV3};

use crate::Error;

/// What an agent last said.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentRow {
    pub pid: u32,
    pub sample: u64,
    pub error_norm_mm: f64,
    pub neighbours: u32,
    pub missing: u64,
    /// CPU per sample between its last two statuses, us (None: one status so far)
    pub cpu_us: Option<f64>,
    /// said within the last 1.5 s and not exiting
    pub live: bool,
}

/// Everything one frame shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopState {
    pub domain: String,
    pub experiment: String,
    pub sample: u64,
    pub rate_hz: f64,
    pub topology: String,
    pub agents: Vec<Option<AgentRow>>,
    /// loop latency over the last 3 s of records, us
    pub loop_p50_us: Option<f64>,
    pub loop_p99_us: Option<f64>,
    /// newest last
    pub events: Vec<String>,
}

/// The frame as text lines (what the terminal shows).
pub fn lines(s: &TopState) -> Vec<String> {
    let t = s.sample as f64 / s.rate_hz.max(1e-9);
    let lat = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.0} us"));
    let mut out = vec![
        format!(
            "formation top: domain {}, {} (q quits)",
            s.domain, s.experiment
        ),
        format!(
            "sample {} (t = {t:.2} s), topology {}, loop p50 {} p99 {} (last 3 s)",
            s.sample,
            s.topology,
            lat(s.loop_p50_us),
            lat(s.loop_p99_us)
        ),
        String::new(),
        "robot  state   pid      sample   |e| mm    nbrs  missing  cpu us/sample".into(),
    ];
    for (i, a) in s.agents.iter().enumerate() {
        out.push(match a {
            None => format!("{:<6} unseen", i + 1),
            Some(a) => format!(
                "{:<6} {:<7} {:<8} {:<8} {:<9.3} {:<5} {:<8} {}",
                i + 1,
                if a.live { "live" } else { "silent" },
                a.pid,
                a.sample,
                a.error_norm_mm,
                a.neighbours,
                a.missing,
                a.cpu_us.map_or("-".into(), |c| format!("{c:.1}"))
            ),
        });
    }
    out.push(String::new());
    out.push("events:".into());
    out.extend(s.events.iter().rev().take(6).map(|e| format!("  {e}")));
    out
}

/// The p-th quantile of `xs` (nearest rank).
fn quantile(xs: &[u64], p: f64) -> Option<f64> {
    let mut v = xs.to_vec();
    v.sort_unstable();
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v.get(i).map(|&ns| ns as f64 / 1e3)
}

/// The system as `top` hears it.
struct Listener {
    state: TopState,
    last: Vec<Option<(StatusV3, Instant)>>,
    loops: VecDeque<(Instant, u64)>,
}

impl Listener {
    fn status(&mut self, st: &StatusV3, now: Instant) {
        if st.kind != status_kind::AGENT || st.robot == 0 || st.robot as usize > self.last.len() {
            return;
        }
        let i = st.robot as usize - 1;
        let prev = self.last[i].take();
        if prev.is_some_and(|(p, _)| p.pid != st.pid) {
            self.event(format!("robot {}: a new agent (pid {})", i + 1, st.pid));
        }
        let cpu_us = prev
            .filter(|(p, _)| p.pid == st.pid && st.seq > p.seq)
            .map(|(p, _)| (st.cpu_ns - p.cpu_ns) as f64 / (st.seq - p.seq) as f64 / 1e3);
        let row = AgentRow {
            pid: st.pid,
            sample: st.seq,
            error_norm_mm: st.error_norm * 1e3,
            neighbours: st.neighbours,
            missing: st.samples_missing_neighbours,
            cpu_us: cpu_us.or(self.state.agents[i].as_ref().and_then(|a| a.cpu_us)),
            live: st.exiting == 0,
        };
        if st.exiting == 1 {
            self.event(format!("robot {}: its agent exited", i + 1));
        }
        self.state.agents[i] = Some(row);
        self.last[i] = Some((*st, now));
    }

    fn event(&mut self, e: String) {
        let t = self.state.sample as f64 / self.state.rate_hz.max(1e-9);
        self.state.events.push(format!("t = {t:.2} s: {e}"));
        if self.state.events.len() > 50 {
            self.state.events.remove(0);
        }
    }

    fn tick(&mut self, now: Instant) {
        for (a, l) in self.state.agents.iter_mut().zip(&self.last) {
            if let (Some(a), Some((_, at))) = (a.as_mut(), l) {
                a.live &= now.duration_since(*at) < Duration::from_millis(1500);
            }
        }
        while self
            .loops
            .front()
            .is_some_and(|(t, _)| now.duration_since(*t) > Duration::from_secs(3))
        {
            self.loops.pop_front();
        }
        let ns: Vec<u64> = self.loops.iter().map(|(_, l)| *l).collect();
        self.state.loop_p50_us = quantile(&ns, 0.5);
        self.state.loop_p99_us = quantile(&ns, 0.99);
    }
}

pub fn top(domain: &str, plain: bool, for_s: Option<f64>) -> Result<(), Error> {
    let (node, plan, exp) = crate::watch::attach(domain, "top")?;
    let svc = Services::new(&node, exp.n);
    let status = svc
        .status()?
        .subscriber_builder()
        .create()
        .or_wire("status")?;
    let records = svc
        .record()?
        .subscriber_builder()
        .create()
        .or_wire("record")?;
    let control = ControlReader::open(&svc, plan.run)?;
    let mut l = Listener {
        state: TopState {
            domain: domain.into(),
            experiment: exp.name.clone(),
            rate_hz: exp.rate_hz,
            topology: exp.schedule.segments[0].topology.name().into(),
            agents: vec![None; exp.n],
            ..TopState::default()
        },
        last: vec![None; exp.n],
        loops: VecDeque::new(),
    };
    let mut screen = if plain { None } else { Some(ratatui::init()) };
    let t0 = Instant::now();
    let result = (|| -> Result<(), Error> {
        while !wire::termination_requested() && for_s.is_none_or(|s| t0.elapsed().as_secs_f64() < s)
        {
            let now = Instant::now();
            while let Some(s) = status.receive().or_wire("status")? {
                if s.validate(plan.run).is_ok() {
                    l.status(&s, now);
                }
            }
            while let Some(r) = records.receive().or_wire("record")? {
                if r.robot == 1 && r.run == plan.run {
                    l.state.sample = l.state.sample.max(r.seq);
                    l.loops.push_back((now, r.loop_ns));
                }
            }
            while let Some(c) = control.next()? {
                if let Ok(Control::Topology { from_seq, topology }) = c {
                    l.state.topology = topology.name().into();
                    l.event(format!(
                        "topology {} from sample {from_seq}",
                        topology.name()
                    ));
                }
            }
            let k = l.state.sample as usize;
            if !l.state.events.iter().any(|e| e.contains("topology ")) {
                let seg = exp.schedule.segment_at_sample(k, exp.rate_hz);
                l.state.topology = exp.schedule.segments[seg].topology.name().into();
            }
            l.tick(now);
            if show(&mut screen, &l.state)? {
                break;
            }
        }
        Ok(())
    })();
    if screen.is_some() {
        ratatui::restore();
    }
    result
}

/// Draws a frame (or prints it, plain) and waits a quarter second for a key; true: quit.
fn show(screen: &mut Option<ratatui::DefaultTerminal>, s: &TopState) -> Result<bool, Error> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    let text = lines(s).join("\n");
    let Some(term) = screen.as_mut() else {
        println!("{text}\n");
        std::thread::sleep(Duration::from_millis(250));
        return Ok(false);
    };
    term.draw(|f| f.render_widget(ratatui::widgets::Paragraph::new(text.as_str()), f.area()))?;
    if event::poll(Duration::from_millis(250))? {
        if let Event::Key(k) = event::read()? {
            let ctrl_c =
                k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
            return Ok(matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c);
        }
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the frame as it should read, written out by hand for a fixed state.
    #[test]
    fn a_frame_reads_as_written() {
        let row = |pid, live| AgentRow {
            pid,
            sample: 630,
            error_norm_mm: 3.25,
            neighbours: 2,
            missing: 1,
            cpu_us: Some(41.5),
            live,
        };
        let s = TopState {
            domain: "lab".into(),
            experiment: "set1".into(),
            sample: 630,
            rate_hz: 30.0,
            topology: "ring".into(),
            agents: vec![Some(row(101, true)), Some(row(102, false)), None],
            loop_p50_us: Some(214.0),
            loop_p99_us: Some(546.4),
            events: vec!["t = 20.00 s: robot 2: its agent exited".into()],
        };
        let want = "\
formation top: domain lab, set1 (q quits)
sample 630 (t = 21.00 s), topology ring, loop p50 214 us p99 546 us (last 3 s)

robot  state   pid      sample   |e| mm    nbrs  missing  cpu us/sample
1      live    101      630      3.250     2     1        41.5
2      silent  102      630      3.250     2     1        41.5
3      unseen

events:
  t = 20.00 s: robot 2: its agent exited";
        assert_eq!(lines(&s).join("\n"), want);
    }
}
