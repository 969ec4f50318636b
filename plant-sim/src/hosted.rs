//! Emulated robots hosted by the plant (`--poses plant --robots robots.toml`): each robot's
//! serial line is a pseudo-terminal at its port's path, with `robot_link::emulator`'s
//! firmware at the plant's end. The simulated robot moves with that firmware's wheels
//! (motor lag included), so the agents' commands reach it only through `robot-link`, the
//! protocol and the line.

use formation::experiment::PlantKind;
use formation::sim::Plan;
use robot_link::config::RobotsFile;
use robot_link::emulator::{answer, Emulated};
use robot_link::pty::Pty;
use robot_side::robot::Robot;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use wire::Error;

/// The motors' time constant of the hosted robots, s (a small robot's wheel under its PID).
const MOTOR_TAU_S: f64 = 0.02;
/// How long a sample waits for the link's frame of that sample before the robots move on
/// what they hold.
const FRAME_WAIT: Duration = Duration::from_millis(12);

/// The emulated robots, and a signal rung when their lines brought bytes.
type Lines = (Mutex<Vec<Emulated>>, Condvar);

pub struct Hosted {
    /// robot i's emulation (robots.toml covers 1..=n), and the lines' thread's signal that
    /// a frame was taken
    robots: Arc<Lines>,
    /// what each had accepted when the last sample moved it
    seen: Vec<Option<u32>>,
    start: Instant,
    stop: Arc<AtomicBool>,
}

impl Hosted {
    /// None without robots.toml; the robots' lines opened otherwise.
    pub fn open(text: Option<&str>, plan: &Plan) -> Result<Option<Hosted>, Error> {
        let Some(text) = text else { return Ok(None) };
        if plan.plant != PlantKind::Ddr {
            return Err("--robots drives differential-drive robots (plant = \"ddr\")".into());
        }
        let file =
            RobotsFile::parse(text, Some(plan.n)).map_err(|e| format!("robots.toml: {e}"))?;
        let mut ptys = Vec::new();
        let mut robots = Vec::new();
        for i in 1..=plan.n {
            let cfg = file.robot(i).expect("robots.toml covers every robot");
            ptys.push(Pty::open(Path::new(&cfg.port)).map_err(|e| format!("{}: {e}", cfg.port))?);
            robots.push(Emulated::new(cfg, MOTOR_TAU_S));
        }
        let h = Hosted {
            robots: Arc::new((Mutex::new(robots), Condvar::new())),
            seen: vec![None; plan.n],
            start: Instant::now(),
            stop: Arc::new(AtomicBool::new(false)),
        };
        let (robots, stop, start) = (h.robots.clone(), h.stop.clone(), h.start);
        std::thread::spawn(move || serve_lines(ptys, &robots, &stop, start));
        Ok(Some(h))
    }

    /// Sample k: waits (briefly) for the link's frame of this sample at every robot, then
    /// sets each robot's wheels to the mean of what its motors do over the sample, as the
    /// model robot's wheel speeds.
    pub fn drive(&mut self, plan: &Plan, robots: &mut [Robot], give_up: &impl Fn() -> bool) {
        let until = Instant::now() + FRAME_WAIT;
        let (lock, taken) = &*self.robots;
        let mut emus = lock.lock().expect("emulator lock");
        loop {
            let fresh = emus
                .iter()
                .zip(&self.seen)
                .all(|(e, s)| e.end.accepted() != *s);
            let now = Instant::now();
            if fresh || now >= until || give_up() {
                break;
            }
            // woken by the lines' thread (a frame taken), or every 2 ms to ask give_up again
            let wait = (until - now).min(Duration::from_millis(2));
            emus = taken.wait_timeout(emus, wait).expect("emulator lock").0;
        }
        let now_ms = self.start.elapsed().as_millis() as u32;
        for (i, (e, r)) in emus.iter_mut().zip(robots.iter_mut()).enumerate() {
            self.seen[i] = e.end.accepted();
            let forward = e.advance(plan.dt, now_ms);
            let w = e
                .port
                .model_wheels(forward, plan.robot.wheel_radius, plan.robot.axle_length);
            r.state.cmd.wl = w[0];
            r.state.cmd.wr = w[1];
        }
    }
}

impl Drop for Hosted {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The lines' thread: every byte from a link fed to its robot's firmware at once (the
/// firmware's clock is the plant's), the answers written back.
fn serve_lines(mut ptys: Vec<Pty>, robots: &Lines, stop: &AtomicBool, start: Instant) {
    let (lock, taken) = robots;
    while !stop.load(Ordering::Relaxed) {
        let ready = Pty::ready(&ptys.iter().collect::<Vec<_>>(), 2);
        for (i, pty) in ptys.iter_mut().enumerate() {
            if ready[i] {
                let now_ms = start.elapsed().as_millis() as u32;
                let mut emus = lock.lock().expect("emulator lock");
                let _ = answer(pty, &mut emus[i], now_ms, |b| b);
                taken.notify_all();
            }
        }
    }
}
