//! A run for Foxglove: recorded as an MCAP file (`run.mcap`) and, with `supervisor run
//! --live`, served over the Foxglove WebSocket protocol while it goes on, in Foxglove's
//! well-known schemas, so that Foxglove or Lichtblick shows it without configuration.
//! Channels:
//!
//! - `/robot<i>/pose`, `/robot<i>/desired`: `foxglove.PoseInFrame` in frame `floor` (the
//!   robot's pose as recorded, its slot of the formation with the reference's heading);
//! - `/scene`: `foxglove.SceneUpdate`: robots as arrows, slots as spheres, the formation's
//!   centre, the links of the graph in force as lines (grey while both ends are live and
//!   seen, red while one end is not: a missing link);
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
use formation::sim::{sample_time, RobotSample};
use formation::topology::Topology;
use foxglove::bytes::BufMut;
use foxglove::messages::{
    ArrowPrimitive, Color, LinePrimitive, Log, Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, Encode, McapAttachment, Schema};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::Arc;

type Error = Box<dyn std::error::Error>;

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
        buf.put_slice(&serde_json::to_vec(self)?);
        Ok(())
    }
}

struct Channels {
    pose: Vec<Channel<PoseInFrame>>,
    desired: Vec<Channel<PoseInFrame>>,
    state: Vec<Channel<RobotState>>,
    scene: Channel<SceneUpdate>,
    events: Channel<Log>,
}

impl Channels {
    fn open(ctx: &Arc<Context>, n: usize) -> Channels {
        let per =
            |what: &str| -> Vec<String> { (1..=n).map(|i| format!("/robot{i}/{what}")).collect() };
        Channels {
            pose: per("pose")
                .into_iter()
                .map(|t| ctx.channel_builder(t).build())
                .collect(),
            desired: per("desired")
                .into_iter()
                .map(|t| ctx.channel_builder(t).build())
                .collect(),
            state: per("state")
                .into_iter()
                .map(|t| ctx.channel_builder(t).build())
                .collect(),
            scene: ctx.channel_builder("/scene").build(),
            events: ctx.channel_builder("/events").build(),
        }
    }
}

type Mcap = foxglove::McapWriterHandle<std::io::BufWriter<std::fs::File>>;

/// Where a run is shown: its MCAP file (written under a temporary name, renamed when
/// closed), and the live view's server.
pub struct View {
    ch: Channels,
    mcap: Option<(Mcap, PathBuf, PathBuf)>,
    server: Option<foxglove::WebSocketServerHandle>,
    epoch: u64,
    /// `ctl` switches so far (from sample, topology): they replace the schedule
    switches: Vec<(u64, Topology)>,
    /// the links drawn for the graph in force, computed when it changes
    links: Option<(Topology, Vec<(usize, usize)>)>,
    _ctx: Arc<Context>,
}

/// The MCAP file's chunk (uncompressed bytes): the writer keeps, until the file is closed,
/// an index entry per chunk with an offset for every channel in it, so with 3n + 2 channels
/// its memory grows as (file size / chunk) x n; 16 MiB instead of the crate's 1 MiB keeps
/// that to a few MiB for 1,000 robots (a 1.7 GB file) and costs a viewer nothing (it reads a
/// chunk at a time).
const MCAP_CHUNK_BYTES: u64 = 16 << 20;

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
        let ctx = Context::new();
        let mcap = match mcap {
            Some(path) => Some(open_mcap(&ctx, path, exp, toml, epoch)?),
            None => None,
        };
        let server = match live {
            Some(addr) => Some(serve(&ctx, addr)?),
            None => None,
        };
        Ok(View {
            ch: Channels::open(&ctx, exp.n),
            mcap,
            server,
            epoch,
            switches: vec![],
            links: None,
            _ctx: ctx,
        })
    }

    /// The live view's port (None without one).
    pub fn port(&self) -> Option<u16> {
        self.server.as_ref().map(|s| s.port())
    }

    /// A `ctl` switch to `topology` from sample `from` on.
    pub fn switch(&mut self, from: u64, topology: Topology) {
        self.switches.push((from, topology));
    }

    /// Sample k: robot i's record `rs[i]`, `live(i)`: its agent answered.
    pub fn sample(
        &mut self,
        exp: &Experiment,
        k: usize,
        rs: &[RobotSample<f64>],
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
        sample(&self.ch, exp, k, rs, live, links, self.epoch);
    }

    /// The run's events (summary.json's; none for `simulate`) and the experiment's own.
    pub fn events(&self, exp: &Experiment, run: &[Value]) {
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
            self.ch
                .events
                .log_with_time(&log, self.epoch + (t * 1e9).round() as u64);
        }
    }

    /// Closes the file (renamed to its name) and stops the live view.
    pub fn close(self) -> Result<(), Error> {
        if let Some(s) = self.server {
            s.stop().wait_blocking();
        }
        if let Some((mcap, tmp, path)) = self.mcap {
            mcap.close()?;
            std::fs::File::open(&tmp)?.sync_all()?;
            std::fs::rename(&tmp, &path)?;
        }
        Ok(())
    }
}

fn open_mcap(
    ctx: &Arc<Context>,
    path: &Path,
    exp: &Experiment,
    toml: &str,
    epoch: u64,
) -> Result<(Mcap, PathBuf, PathBuf), Error> {
    let name = path.file_name().ok_or("not a file name")?.to_string_lossy();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let options = foxglove::McapWriteOptions::new().chunk_size(Some(MCAP_CHUNK_BYTES));
    let mcap = foxglove::McapWriter::with_options(options)
        .context(ctx)
        .create_new_buffered_file(&tmp)?;
    let meta = [
        ("experiment", exp.name.clone()),
        ("agents", exp.n.to_string()),
        ("rate_hz", exp.rate_hz.to_string()),
        ("epoch_unix_ns", epoch.to_string()),
    ];
    mcap.write_metadata("formation", meta.map(|(k, v)| (k.to_string(), v)).into())?;
    mcap.attach(&McapAttachment {
        log_time: epoch,
        create_time: epoch,
        name: "experiment.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Owned(toml.as_bytes().to_vec()),
    })?;
    Ok((mcap, tmp, path.to_path_buf()))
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

/// Sample k: each robot's poses and state, and the scene.
fn sample(
    ch: &Channels,
    exp: &Experiment,
    k: usize,
    rs: &[RobotSample<f64>],
    live: &dyn Fn(usize) -> bool,
    links: &[(usize, usize)],
    epoch: u64,
) {
    let t = sample_time(k, exp.rate_hz);
    let at = epoch + (t * 1e9).round() as u64;
    let ddr = exp.plant == PlantKind::Ddr;
    let mut slots = Vec::with_capacity(exp.n);
    for (i, r) in rs.iter().enumerate() {
        let d = exp.reference.desired(i, t);
        let heading = if ddr { r.th } else { r.vel[1].atan2(r.vel[0]) };
        let frame = |p: Pose| PoseInFrame {
            timestamp: Some(stamp(epoch, t)),
            frame_id: "floor".into(),
            pose: Some(p),
        };
        ch.pose[i].log_with_time(&frame(pose(r.pos[0], r.pos[1], heading)), at);
        let slot = pose(d.pos[0], d.pos[1], d.vel[1].atan2(d.vel[0]));
        ch.desired[i].log_with_time(&frame(slot), at);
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
        ch.state[i].log_with_time(&state, at);
    }
    ch.scene
        .log_with_time(&scene(exp, t, epoch, rs, &slots, links, live), at);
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

/// A line per link j -> i: grey, red and thicker while either end is not ok.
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
    links
        .iter()
        .map(|&(j, i)| {
            let up = ok(i) && ok(j);
            LinePrimitive {
                r#type: 2, // LINE_LIST
                pose: Some(pose(0.0, 0.0, 0.0)),
                thickness: if up { 0.01 } else { 0.02 },
                scale_invariant: false,
                points: vec![p(j), p(i)],
                color: if up {
                    color(0.5, 0.5, 0.5)
                } else {
                    color(0.9, 0.1, 0.1)
                },
                colors: vec![],
                indices: vec![],
            }
        })
        .collect()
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
}
