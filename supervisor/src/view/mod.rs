//! A run for Foxglove: recorded as an MCAP file (`run.mcap`) and, with `supervisor run
//! --live`, served over the Foxglove WebSocket protocol while it goes on, in Foxglove's
//! well-known schemas, so that Foxglove or Lichtblick shows it without configuration.
//! Channels:
//!
//! - `/robot<i>/pose`, `/robot<i>/desired`: `foxglove.PoseInFrame` in frame `floor` (the
//!   robot's pose as recorded, its slot of the formation with the reference's heading);
//! - `/scene`: `foxglove.SceneUpdate`: robots as arrows, slots as spheres, the formation's
//!   centre, the links of the graph in force as two line lists (grey: both ends live and
//!   seen; red: one end is not, a missing link);
//! - `/robot<i>/state`: JSON (`fm.RobotState`): error norm, wheel commands, saturation,
//!   whether its agent answered, whether the camera saw it: the plot channels;
//! - `/events`: `foxglove.Log`: every event of summary.json, topology switches and
//!   perturbations;
//! - the experiment file as an attachment (`experiment.toml`) and metadata.
//!
//! Every message is stamped with its sample time t_k counted from the recording's epoch
//! (the wall clock when the run started), so no time stamp is zero and a viewer shows the
//! date of the run; the sample time itself is in each message (`t`, the Log's name).

use formation::experiment::{Experiment, PlantKind};
use formation::reference::Desired;
use formation::sim::{sample_time, RobotSample};
use formation::topology::Topology;
use foxglove::bytes::BufMut;
use foxglove::messages::{
    ArrowPrimitive, Color, LinePrimitive, Log, Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Context, Encode, Schema};
use out::{Out, Topic};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

mod out;

use crate::Error;

/// Robot i's plot channel.
#[derive(serde::Serialize)]
struct RobotState {
    t: f64,
    error_norm: f64,
    wl: f64,
    wr: f64,
    saturated: bool,
    /// the safety filter on the command in force: "pass", "active" or "stopped"
    safety: &'static str,
    live: bool,
    seen: bool,
}

/// The live view's word for a safety filter's outcome.
fn safety_word(code: f64) -> &'static str {
    use formation::safety::Outcome;
    match Outcome::of_code(code as u32) {
        Outcome::Pass => "pass",
        Outcome::Active => "active",
        Outcome::Infeasible => "stopped",
    }
}

const ROBOT_STATE_SCHEMA: &str = r#"{"type":"object","title":"fm.RobotState","properties":{
"t":{"type":"number","description":"sample time, s"},
"error_norm":{"type":"number","description":"|e_i|, m (true position against the reference)"},
"wl":{"type":"number","description":"left wheel command in force, rad/s"},
"wr":{"type":"number","description":"right wheel command in force, rad/s"},
"saturated":{"type":"boolean","description":"a wheel command at its limit"},
"safety":{"type":"string","enum":["pass","active","stopped"],"description":"the safety filter on the command in force: passed, changed, or wheels stopped (no safe command)"},
"live":{"type":"boolean","description":"its agent answered this sample"},
"seen":{"type":"boolean","description":"the camera saw it this sample"}}}"#;

impl Encode for RobotState {
    type Error = serde_json::Error;
    fn get_schema() -> Option<Schema> {
        Some(Schema::new(
            "fm.RobotState",
            "jsonschema",
            ROBOT_STATE_SCHEMA.as_bytes(),
        ))
    }
    fn get_message_encoding() -> String {
        "json".into()
    }
    fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
        serde_json::to_writer(buf.writer(), self)
    }
}

/// The view's topics.
struct Channels {
    pose: Vec<Topic>,
    desired: Vec<Topic>,
    state: Vec<Topic>,
    scene: Topic,
    events: Topic,
}

impl Channels {
    fn open(out: &mut Out, n: usize) -> Result<Channels, Error> {
        Ok(Channels {
            pose: per_robot::<PoseInFrame>(out, n, "pose")?,
            desired: per_robot::<PoseInFrame>(out, n, "desired")?,
            state: per_robot::<RobotState>(out, n, "state")?,
            scene: out.topic::<SceneUpdate>("/scene")?,
            events: out.topic::<Log>("/events")?,
        })
    }
}

/// `/robot<i>/<what>` for i = 1..=n.
fn per_robot<T: Encode>(out: &mut Out, n: usize, what: &str) -> Result<Vec<Topic>, Error> {
    (1..=n)
        .map(|i| out.topic::<T>(&format!("/robot{i}/{what}")))
        .collect()
}

/// Where a run is shown: its MCAP file (written under a temporary name, renamed when
/// closed), and the live view's server.
pub struct View {
    ch: Channels,
    out: Out,
    epoch: u64,
    /// `ctl` switches so far (from sample, topology): they replace the schedule
    switches: Vec<(u64, Topology)>,
    /// the links drawn for the graph in force, computed when it changes
    links: Option<(Topology, Vec<(usize, usize)>)>,
}

/// The most links the scene draws: a full graph of 64 robots has 4,032. A denser graph is
/// drawn without its links (a full graph of 1,000 robots would be a million lines in every
/// sample, tens of gigabytes in a run).
pub const MAX_DRAWN_LINKS: usize = 4096;

/// The links j -> i of `topology` over `n` robots, none above [`MAX_DRAWN_LINKS`].
fn drawn_links(topology: &Topology, n: usize) -> Vec<(usize, usize)> {
    let links: Vec<(usize, usize)> = topology
        .neighbours(n)
        .iter()
        .enumerate()
        .flat_map(|(i, nb)| nb.iter().map(move |&(j, _)| (j, i)))
        .collect();
    if links.len() > MAX_DRAWN_LINKS {
        return vec![];
    }
    links
}

impl View {
    /// Opens the MCAP file at `mcap` (if any) and the live view at `live` (if any:
    /// `host:port`); `toml`: the experiment file as run, attached.
    pub fn open(
        exp: &Experiment,
        mcap: Option<&Path>,
        live: Option<&str>,
        toml: &str,
    ) -> Result<View, Error> {
        let epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)?
            .as_nanos() as u64;
        let live = match live {
            Some(addr) => {
                let ctx = Context::new();
                let server = serve(&ctx, addr)?;
                Some((ctx, server))
            }
            None => None,
        };
        let meta = [
            ("experiment", exp.name.clone()),
            ("agents", exp.n.to_string()),
            ("rate_hz", exp.rate_hz.to_string()),
            ("epoch_unix_ns", epoch.to_string()),
        ];
        let meta = meta.map(|(k, v)| (k.to_string(), v)).into();
        let attached = [("experiment.toml", "application/toml", toml.as_bytes())];
        let mut out = Out::open(mcap, ("formation", meta), &attached, epoch, live)?;
        Ok(View {
            ch: Channels::open(&mut out, exp.n)?,
            out,
            epoch,
            switches: vec![],
            links: None,
        })
    }

    /// The live view's port (None without one).
    pub fn port(&self) -> Option<u16> {
        self.out.port()
    }

    /// A `ctl` switch to `topology` from sample `from` on.
    pub fn switch(&mut self, from: u64, topology: Topology) {
        self.switches.push((from, topology));
    }

    /// Sample k: robot i's record `rs[i]`, its reference at t_k `desired[i]`, `live(i)`: its
    /// agent answered.
    pub fn sample(
        &mut self,
        exp: &Experiment,
        k: usize,
        rs: &[RobotSample<f64>],
        desired: &[Desired],
        live: &dyn Fn(usize) -> bool,
    ) {
        let scheduled =
            &exp.schedule.segments[exp.schedule.segment_at_sample(k, exp.rate_hz)].topology;
        let topology = self
            .switches
            .iter()
            .rev()
            .find(|(from, _)| *from as usize <= k)
            .map_or(scheduled, |(_, t)| t);
        if self.links.as_ref().is_none_or(|(t, _)| t != topology) {
            self.links = Some((topology.clone(), drawn_links(topology, exp.n)));
        }
        let links = self.links.as_ref().map_or(&[][..], |(_, l)| &l[..]);
        let mut to = To {
            ch: &mut self.ch,
            out: &mut self.out,
            epoch: self.epoch,
        };
        to.sample(exp, k, rs, desired, live, links);
    }

    /// The run's events (summary.json's; none for `simulate`) and the experiment's own.
    pub fn events(&mut self, exp: &Experiment, run: &[Value]) {
        for e in events(exp, run) {
            let t = e["t"].as_f64().unwrap_or(0.0).max(0.0);
            let robot = e["robot"]
                .as_u64()
                .map_or(String::new(), |r| format!(" robot {r}"));
            let log = Log {
                timestamp: Some(stamp(self.epoch, t)),
                level: 2, // INFO
                message: format!("{}{robot}", e["kind"].as_str().unwrap_or("event")),
                name: format!("t = {t:.3} s"),
                file: String::new(),
                line: 0,
            };
            let at = self.epoch + (t * 1e9).round() as u64;
            self.out.log(&mut self.ch.events, &log, at);
        }
    }

    /// Closes the file (renamed to its name) and stops the live view.
    pub fn close(self) -> Result<(), Error> {
        self.out.close()
    }
}

/// The live view's server on `addr` (`host:port`; port 0: any free one).
pub fn serve(ctx: &Arc<Context>, addr: &str) -> Result<foxglove::WebSocketServerHandle, Error> {
    serve_with(ctx, addr, None)
}

/// [`serve`], telling `listener` what clients do.
pub fn serve_with(
    ctx: &Arc<Context>,
    addr: &str,
    listener: Option<Arc<dyn foxglove::websocket::ServerListener>>,
) -> Result<foxglove::WebSocketServerHandle, Error> {
    let (host, port) = addr
        .rsplit_once(':')
        .and_then(|(h, p)| Some((h.to_string(), p.parse::<u16>().ok()?)))
        .ok_or_else(|| format!("--live {addr}: not host:port"))?;
    let mut server = foxglove::WebSocketServer::new()
        .name("formation")
        .bind(host, port)
        .context(ctx);
    if let Some(l) = listener {
        server = server.listener(l);
    }
    Ok(server
        .start_blocking()
        .map_err(|e| format!("--live {addr}: {e}"))?)
}

/// The run's events, and (for `simulate`, which lists none) the scheduled switches and the
/// perturbations: every event of summary.json, and the experiment's own.
fn events(exp: &Experiment, run: &[Value]) -> Vec<Value> {
    let mut out = run.to_vec();
    if run.is_empty() {
        for s in exp.schedule.segments.iter().skip(1) {
            out.push(serde_json::json!({"t": s.start_s, "kind": "topology-switch", "topology": s.topology.name()}));
        }
    }
    for p in &exp.perturbations {
        out.push(
            serde_json::json!({"t": p.start_s, "kind": "perturbation-start", "robot": p.robot + 1}),
        );
        out.push(
            serde_json::json!({"t": p.end_s, "kind": "perturbation-end", "robot": p.robot + 1}),
        );
    }
    out
}

fn stamp(epoch: u64, t: f64) -> Timestamp {
    let ns = epoch + (t * 1e9).round() as u64;
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn pose(x: f64, y: f64, heading: f64) -> Pose {
    let (s, c) = (heading / 2.0).sin_cos();
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }),
    }
}

fn color(r: f64, g: f64, b: f64) -> Option<Color> {
    Some(Color { r, g, b, a: 1.0 })
}

/// Where one sample goes.
struct To<'a> {
    ch: &'a mut Channels,
    out: &'a mut Out,
    epoch: u64,
}

impl To<'_> {
    /// Sample k: each robot's poses and state, and the scene.
    fn sample(
        &mut self,
        exp: &Experiment,
        k: usize,
        rs: &[RobotSample<f64>],
        desired: &[Desired],
        live: &dyn Fn(usize) -> bool,
        links: &[(usize, usize)],
    ) {
        let (epoch, t) = (self.epoch, sample_time(k, exp.rate_hz));
        let at = epoch + (t * 1e9).round() as u64;
        let ddr = exp.plant == PlantKind::Ddr;
        let mut slots = Vec::with_capacity(exp.n);
        // one message, its pose replaced for each robot
        let mut msg = PoseInFrame {
            timestamp: Some(stamp(epoch, t)),
            frame_id: "floor".into(),
            pose: None,
        };
        assert_eq!(desired.len(), rs.len(), "a reference per robot");
        for ((i, r), d) in rs.iter().enumerate().zip(desired) {
            let heading = if ddr { r.th } else { r.vel[1].atan2(r.vel[0]) };
            msg.pose = Some(pose(r.pos[0], r.pos[1], heading));
            self.out.log(&mut self.ch.pose[i], &msg, at);
            msg.pose = Some(pose(d.pos[0], d.pos[1], d.vel[1].atan2(d.vel[0])));
            self.out.log(&mut self.ch.desired[i], &msg, at);
            slots.push((d.pos[0], d.pos[1]));
            let state = RobotState {
                t,
                error_norm: r.err_norm,
                wl: r.wl,
                wr: r.wr,
                saturated: r.saturated != 0.0,
                safety: safety_word(r.safety),
                live: live(i),
                seen: r.seen,
            };
            self.out.log(&mut self.ch.state[i], &state, at);
        }
        let scene = scene(exp, t, epoch, rs, &slots, links, live);
        self.out.log(&mut self.ch.scene, &scene, at);
    }
}

/// The scene of one sample: robots, slots, centre, links.
fn scene(
    exp: &Experiment,
    t: f64,
    epoch: u64,
    rs: &[RobotSample<f64>],
    slots: &[(f64, f64)],
    links: &[(usize, usize)],
    live: &dyn Fn(usize) -> bool,
) -> SceneUpdate {
    let ok = |i: usize| live(i) && rs[i].seen;
    let (c, _, _) = exp.reference.centre(t);
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: Some(stamp(epoch, t)),
            frame_id: "floor".into(),
            id: "formation".into(),
            lifetime: None,
            frame_locked: false,
            metadata: vec![],
            arrows: robot_arrows(rs, &ok),
            spheres: dots(slots, (c[0], c[1])),
            lines: lines(links, rs, &ok),
            ..Default::default()
        }],
    }
}

/// Each robot as an arrow along its heading: blue, red while `ok(i)` is false.
fn robot_arrows(rs: &[RobotSample<f64>], ok: &dyn Fn(usize) -> bool) -> Vec<ArrowPrimitive> {
    rs.iter()
        .enumerate()
        .map(|(i, r)| ArrowPrimitive {
            pose: Some(pose(r.pos[0], r.pos[1], r.th)),
            shaft_length: 0.08,
            shaft_diameter: 0.02,
            head_length: 0.04,
            head_diameter: 0.05,
            // blue; amber while the safety filter changes its command; red when its agent is
            // not ok or the filter stopped it
            color: match (ok(i), safety_word(r.safety)) {
                (true, "pass") => color(0.1, 0.4, 0.9),
                (true, "active") => color(0.95, 0.65, 0.0),
                _ => color(0.9, 0.2, 0.1),
            },
        })
        .collect()
}

/// The slots as green dots, the formation's centre as a larger grey one.
fn dots(slots: &[(f64, f64)], centre: (f64, f64)) -> Vec<SpherePrimitive> {
    let dot = |(x, y): (f64, f64), size: f64, c: Option<Color>| SpherePrimitive {
        pose: Some(pose(x, y, 0.0)),
        size: Some(Vector3 {
            x: size,
            y: size,
            z: size,
        }),
        color: c,
    };
    let mut v: Vec<SpherePrimitive> = slots
        .iter()
        .map(|&s| dot(s, 0.04, color(0.2, 0.7, 0.3)))
        .collect();
    v.push(dot(centre, 0.06, color(0.3, 0.3, 0.3)));
    v
}

/// The links j -> i as two line lists (segments j-i), the grey one of links whose ends are
/// both ok and the red, thicker one of the rest (a missing link). Two primitives rather than
/// one a link: a viewer draws a list in one call, and the file holds the points alone.
fn lines(
    links: &[(usize, usize)],
    rs: &[RobotSample<f64>],
    ok: &dyn Fn(usize) -> bool,
) -> Vec<LinePrimitive> {
    let p = |k: usize| Point3 {
        x: rs[k].pos[0],
        y: rs[k].pos[1],
        z: 0.0,
    };
    let (mut up, mut down) = (vec![], vec![]);
    for &(j, i) in links {
        let to = if ok(i) && ok(j) { &mut up } else { &mut down };
        to.extend([p(j), p(i)]);
    }
    let list = |points: Vec<Point3>, thickness: f64, c: Option<Color>| LinePrimitive {
        r#type: 2, // LINE_LIST: each pair of points a segment
        pose: Some(pose(0.0, 0.0, 0.0)),
        thickness,
        scale_invariant: false,
        points,
        color: c,
        colors: vec![],
        indices: vec![],
    };
    vec![
        list(up, 0.01, color(0.5, 0.5, 0.5)),
        list(down, 0.02, color(0.9, 0.1, 0.1)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: a ring of n robots has 2n links (each robot hears both neighbours); a full
    /// graph n (n - 1); the full graph of 64 is drawn, of 65 (4,160 > 4,096) not.
    #[test]
    fn the_links_drawn_are_the_graphs_up_to_the_cap() {
        assert_eq!(drawn_links(&Topology::Ring, 10).len(), 20);
        assert!(drawn_links(&Topology::Ring, 10).contains(&(9, 0)));
        assert_eq!(drawn_links(&Topology::Full, 64).len(), 64 * 63);
        assert!(drawn_links(&Topology::Full, 65).is_empty());
        assert_eq!(drawn_links(&Topology::Ring, 1000).len(), 2000);
    }

    /// Truth: by hand, a ring of 4 (links j -> i for j = i +- 1) with robot 2 (index 1) not
    /// ok: its 4 links (0-1, 2-1 into it, 1-0, 1-2 out) are red, the other 4 grey, each a
    /// segment from robot j's position to robot i's.
    #[test]
    fn the_links_are_two_line_lists_split_by_their_ends() {
        let links = drawn_links(&Topology::Ring, 4);
        let rs: Vec<RobotSample<f64>> = (0..4)
            .map(|i| RobotSample {
                pos: [i as f64, 10.0 * i as f64, 0.0, 0.0],
                ..RobotSample::zero()
            })
            .collect();
        let l = lines(&links, &rs, &|i| i != 1);
        assert_eq!(l.len(), 2);
        let segs = |p: &LinePrimitive| -> Vec<(usize, usize)> {
            p.points
                .chunks(2)
                .map(|s| (s[0].x as usize, s[1].x as usize))
                .collect()
        };
        for p in &l {
            assert!(p.points.iter().all(|q| q.y == 10.0 * q.x && q.z == 0.0));
        }
        let (mut grey, mut red) = (segs(&l[0]), segs(&l[1]));
        grey.sort();
        red.sort();
        assert_eq!(red, [(0, 1), (1, 0), (1, 2), (2, 1)]);
        assert_eq!(grey, [(0, 3), (2, 3), (3, 0), (3, 2)]);
    }
}
