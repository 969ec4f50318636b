//! The run's children: finding their binaries, starting `plant-sim`, `vision` and the n
//! agents with their logs, the scripted kills and restarts, the restart policy, watching
//! them exit, and stopping them at the end.

use super::args::{RestartPolicy, RunArgs};
use super::plan::{bin, Prepared};
use super::recorder::Events;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use wire::{control_op, zero_control, ControlV1, Doorbells, Ipc, PoseSource, Who};

use crate::Error;
type ControlPub = iceoryx2::port::publisher::Publisher<Ipc, ControlV1, ()>;

/// The last line a child wrote to its log (its error, when it failed).
pub fn last_line(log: &Path) -> String {
    std::fs::read_to_string(log)
        .ok()
        .and_then(|s| {
            s.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_else(|| format!("see {}", log.display()))
}

/// A path as the children (which run elsewhere) must be given it.
fn absolute(p: &str) -> String {
    match std::path::absolute(p) {
        Ok(a) => a.to_string_lossy().into_owned(),
        Err(_) => p.to_string(),
    }
}

pub struct Proc {
    name: String,
    child: Child,
}

fn spawn(name: &str, args: &[String], logs: &Path) -> Result<Proc, Error> {
    let exe = match name {
        "plant-sim" | "vision" | "robot-link" | "gateway" => bin(name)?,
        _ => bin("agent")?,
    };
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join(format!("{name}.log")))?;
    let child = Command::new(&exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    tracing::info!(child = name, pid = child.id(), "started");
    Ok(Proc {
        name: name.to_string(),
        child,
    })
}

/// `vision`'s arguments for the run's pose source.
fn vision_args(args: &RunArgs, dir: &Path) -> Vec<String> {
    let mut a = vec![
        "run".to_string(),
        "--report".to_string(),
        dir.join("vision.json").to_string_lossy().into_owned(),
    ];
    let live = [
        ("--camera", &args.camera),
        ("--video", &args.video),
        ("--input", &args.input),
    ];
    match (&args.replay, live.iter().find(|(_, v)| v.is_some())) {
        (Some(r), _) => a.extend(["--replay".to_string(), absolute(r)]),
        (None, Some((flag, Some(src)))) => {
            let src = if *flag == "--camera" {
                src.clone()
            } else {
                absolute(src)
            };
            let cal = absolute(args.calibration.as_deref().unwrap_or_default());
            a.extend([flag.to_string(), src, "--calibration".into(), cal]);
        }
        _ => a.push("--synthetic".into()),
    }
    if let Some(r) = &args.record_frames {
        a.extend(["--record".to_string(), absolute(r)]);
    }
    if args.camera_lens {
        a.extend(["--lens", "--tilt", "0.02"].map(String::from));
    }
    a
}

/// The camera or the plant is gone.
pub enum Ended {
    /// the video or image sequence ended (the camera exited cleanly): so does the run
    CameraDone,
    /// the camera failed (what it said): the run cannot go on without its poses
    CameraFailed(String),
    /// the plant failed (what it said)
    PlantFailed(String),
}

pub struct Children {
    /// the robots' side: the plant, or `robot-link` with a live camera
    plant: Option<Proc>,
    /// `robot-link` beside a simulated plant (`--robots` with the plant's poses)
    link: Option<Proc>,
    /// `robot-link run`'s arguments, for a restart
    link_args: Vec<String>,
    vision: Option<Proc>,
    /// this host's gateway to the others (`--hosts`), and its arguments for a restart
    gateway: Option<Proc>,
    gateway_args: Vec<String>,
    /// agent i's process (None: dead, not restarted, or on another host)
    agents: Vec<Option<Proc>>,
    /// (robot, sample, done): the plan's, which the plant holds in lockstep
    kills: Vec<(usize, u64, bool)>,
    /// the agents' processes a scripted kill hit, until they are seen to exit
    killed: Vec<u32>,
    restarts: Vec<(usize, u64, bool)>,
    policy: RestartPolicy,
    /// every child's arguments start with these
    common: Vec<String>,
    /// the agents' own (`--pin`)
    agent_args: Vec<String>,
    logs: PathBuf,
    poses: PoseSource,
    /// the last EXPECT request's number
    request: u64,
    /// when the plant exited
    pub plant_done_at: Option<Instant>,
}

impl Children {
    /// Starts the plant, the camera (if the poses are its) and the n agents.
    pub fn start(args: &RunArgs, p: &Prepared, logs: &Path) -> Result<Children, Error> {
        let mut common = vec!["--domain".to_string(), p.domain.0.clone()];
        if p.lockstep {
            common.push("--die-with-parent".into());
        }
        let side = super::plan::robots_side(p.poses);
        let mut side_args = common.clone();
        if side == "robot-link" {
            side_args.insert(0, "run".into());
        }
        let plant = Some(spawn(side, &side_args, logs)?);
        let mut link_args = common.clone();
        link_args.insert(0, "run".into());
        // (robots with a camera following the plant are refused before anything starts)
        let link = match p.poses.simulated() && p.plan.robots.is_some() {
            true => Some(spawn("robot-link", &link_args, logs)?),
            false => None,
        };
        let vision = match p.poses.from_vision() {
            false => None,
            true => {
                let mut a = vision_args(args, &p.dir);
                a.extend(common.iter().cloned());
                Some(spawn("vision", &a, logs)?)
            }
        };
        let mut gateway_args = common.clone();
        let gateway = match &p.hosts {
            Some(h) => {
                gateway_args.extend(["--host".into(), h.host.clone()]);
                gateway_args.extend(["--listen".into(), h.listen.clone()]);
                Some(spawn("gateway", &gateway_args, logs)?)
            }
            None => None,
        };
        let mut c = Children {
            plant,
            link,
            link_args,
            vision,
            gateway,
            gateway_args,
            agents: Vec::with_capacity(p.n),
            kills: scripted(&p.plan.kills),
            killed: Vec::new(),
            restarts: scripted(&p.plan.expect),
            policy: args.restart_policy,
            common,
            agent_args: match args.pin_agents {
                true => vec!["--pin".into()],
                false => vec![],
            },
            logs: logs.to_path_buf(),
            poses: p.poses,
            request: 0,
            plant_done_at: None,
        };
        for i in 0..p.n {
            let remote = p.hosts.as_ref().and_then(|h| h.remote_host_of(i + 1));
            let a = match remote {
                Some(_) => None,
                None => Some(c.spawn_agent(i)?),
            };
            c.agents.push(a);
        }
        Ok(c)
    }

    fn spawn_agent(&self, i: usize) -> Result<Proc, Error> {
        let mut a = self.common.clone();
        a.extend(self.agent_args.iter().cloned());
        a.extend(["--id".into(), (i + 1).to_string()]);
        spawn(&format!("agent-{}", i + 1), &a, &self.logs)
    }

    /// Starts agent i again; the plant is told to wait for it first (in lockstep the run
    /// would otherwise race ahead).
    fn restart_agent(
        &mut self,
        i: usize,
        control: &ControlPub,
        bells: &Doorbells,
    ) -> Result<(), Error> {
        self.request += 1;
        let mut c = zero_control();
        c.op = control_op::EXPECT;
        c.run = 0;
        c.request = self.request;
        c.robot = (i + 1) as u32;
        let _ = control.send_copy(c);
        bells.ring(Who::Plant);
        self.agents[i] = Some(self.spawn_agent(i)?);
        Ok(())
    }

    /// Says in the log each scripted kill the run ended before: a later kill of one agent
    /// waits for its restarted agent's rejoin, and the run may have no sample left for it.
    pub fn say_undone_kills(&self) {
        for &(robot, sample, done) in &self.kills {
            if !done {
                tracing::warn!(
                    robot,
                    sample,
                    "kill not done: the run ended before its agent rejoined"
                );
            }
        }
    }

    /// Whether an agent this run killed has not yet been seen to exit.
    pub fn kill_unreaped(&self) -> bool {
        !self.killed.is_empty()
    }

    /// With `recorded` samples in the recording (sample time t): the scripted kills and
    /// restarts due by then (the plan's samples), the agents that exited (lost, and restarted
    /// by the policy). `stopping`: a `ctl stop` is under way (an agent that exits cleanly on it
    /// is not lost).
    pub fn tend_agents(
        &mut self,
        (recorded, t): (u64, f64),
        stopping: bool,
        events: &mut Events,
        control: &ControlPub,
        bells: &Doorbells,
    ) -> Result<(), Error> {
        for (k, at, done) in self.kills.iter_mut() {
            if *done || recorded < *at {
                continue;
            }
            let rejoining = events.awaiting_rejoin(*k - 1);
            match self.agents[*k - 1].as_mut() {
                // Already hit by a kill and not yet seen to exit: this kill waits for the
                // restart (two kills due in one look would otherwise hit one process).
                Some(p) if self.killed.contains(&p.child.id()) => continue,
                // Restarted and not yet rejoined: the kill waits for the rejoin, so that every
                // agent-lost has its agent-rejoined (two kills due in one look would otherwise
                // lose the new agent before its first answer).
                Some(_) if rejoining => continue,
                Some(p) => {
                    let _ = p.child.kill();
                    self.killed.push(p.child.id());
                }
                None => {}
            }
            *done = true;
        }
        for i in 0..self.agents.len() {
            let Some(st) = self.agents[i]
                .as_mut()
                .map(|p| p.child.try_wait())
                .transpose()?
            else {
                continue;
            };
            let Some(st) = st else { continue };
            if let Some(p) = self.agents[i].take() {
                self.killed.retain(|&pid| pid != p.child.id());
            }
            if stopping && st.success() {
                continue; // it exited on the stop, as asked
            }
            tracing::warn!(robot = i + 1, status = %st, t, "agent exited");
            events.agent_lost(i, t, &st);
            if self.policy == RestartPolicy::OnFailure && !st.success() {
                self.restart_agent(i, control, bells)?;
            }
        }
        for r in 0..self.restarts.len() {
            let (k, at, done) = self.restarts[r];
            if !done && recorded >= at {
                self.restarts[r].2 = true;
                if self.agents[k - 1].is_none() {
                    self.restart_agent(k - 1, control, bells)?;
                }
            }
        }
        Ok(())
    }

    /// The link beside a simulated plant: one that failed is restarted by the policy (the
    /// emulated robots stop by their watchdog meanwhile). Returns what the log said.
    pub fn tend_link(&mut self, t: f64) -> Result<Option<String>, Error> {
        let Some(l) = self.link.as_mut() else {
            return Ok(None);
        };
        let Some(st) = l.child.try_wait()? else {
            return Ok(None);
        };
        self.link = None;
        if st.success() {
            return Ok(None);
        }
        let why = self.failure("robot-link", st, t);
        if self.policy == RestartPolicy::OnFailure {
            self.link = Some(spawn("robot-link", &self.link_args, &self.logs)?);
        }
        Ok(Some(why))
    }

    /// The gateway to the other hosts: one that exited (whatever its status: it never ends
    /// on its own during a run) is started again at once; the other hosts' robots are stopped
    /// meanwhile by their silence. Returns what its log said.
    pub fn tend_gateway(&mut self, t: f64) -> Result<Option<String>, Error> {
        let Some(g) = self.gateway.as_mut() else {
            return Ok(None);
        };
        let Some(st) = g.child.try_wait()? else {
            return Ok(None);
        };
        let why = self.failure("gateway", st, t);
        self.gateway = Some(spawn("gateway", &self.gateway_args, &self.logs)?);
        Ok(Some(why))
    }

    /// Whether the camera or the plant ended the run at sample time t (the plant's normal
    /// end is seen by `plant_done_at`).
    pub fn ended(&mut self, t: f64) -> Result<Option<Ended>, Error> {
        if let Some(v) = self.vision.as_mut() {
            // The camera is the only pose source: without it the run cannot go on.
            if let Some(st) = v.child.try_wait()? {
                self.vision = None;
                if self.poses.live_camera() && st.success() {
                    return Ok(Some(Ended::CameraDone));
                }
                return Ok(Some(Ended::CameraFailed(self.failure("vision", st, t))));
            }
        }
        if let Some(p) = self.plant.as_mut() {
            if let Some(st) = p.child.try_wait()? {
                let name = std::mem::take(&mut p.name);
                self.plant = None;
                self.plant_done_at = Some(Instant::now());
                // It exits 0 at the end of the run and on a stop; anything else is a failure
                // the user must see (what it sent is still recorded).
                if !st.success() {
                    return Ok(Some(Ended::PlantFailed(self.failure(&name, st, t))));
                }
            }
        }
        Ok(None)
    }

    fn failure(&self, name: &str, st: ExitStatus, t: f64) -> String {
        format!(
            "{name} exited ({st}) at sample time {t:.2} s: {}",
            last_line(&self.logs.join(format!("{name}.log")))
        )
    }

    /// Stops every child still running: they have been sent the domain's stop; each is also
    /// sent SIGTERM (which ends any wait of theirs) and, if still running after its grace,
    /// SIGKILL. `drain` empties the record queue meanwhile (a lockstep plant blocks on a full
    /// one).
    pub fn stop(self, drain: impl Fn()) {
        let mut procs: Vec<Proc> = self
            .agents
            .into_iter()
            .flatten()
            .chain(self.plant)
            .chain(self.link)
            .chain(self.vision)
            .collect();
        for p in procs.iter() {
            // SAFETY: kill(2) on the pid of a child not yet reaped (so not reused).
            unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM) };
        }
        let t_stop = Instant::now();
        let grace = |p: &Proc| match p.name.as_str() {
            "vision" => CAMERA_STOP_GRACE,
            _ => STOP_GRACE,
        };
        while procs.iter().any(|p| t_stop.elapsed() < grace(p)) {
            procs.retain_mut(|p| matches!(p.child.try_wait(), Ok(None)));
            drain();
            std::thread::sleep(Duration::from_millis(5));
        }
        for p in procs.iter_mut() {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
        // the gateway last: the stop has crossed to the other hosts by now
        if let Some(mut g) = self.gateway {
            // SAFETY: kill(2) on the pid of a child not yet reaped (so not reused).
            unsafe { libc::kill(g.child.id() as libc::pid_t, libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < STOP_GRACE && matches!(g.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = g.child.kill();
            let _ = g.child.wait();
        }
    }
}

/// The plan's scripted events (robot, sample) as (robot, sample, done).
fn scripted(events: &[(u32, u64)]) -> Vec<(usize, u64, bool)> {
    events
        .iter()
        .map(|&(k, s)| (k as usize, s, false))
        .collect()
}

/// How long a child has to stop once asked before it is killed (the camera: to close its
/// recording of the frames, which a kill would cut short).
const STOP_GRACE: Duration = Duration::from_millis(500);
const CAMERA_STOP_GRACE: Duration = Duration::from_secs(10);
