//! `robot-link bench`: the link's own cost on a pseudo-terminal, per protocol: from the
//! command held to its frame written on the port, and to the robot's echo read back
//! (p50/p99 over N frames), bytes per frame, CPU of the link's thread per frame (the far
//! end runs on a thread of its own). The peer: the same
//! bytes echoed back unchanged by the far end (the line's floor: two pty hops, no protocol),
//! in the same run.

use robot_link::config::{ProtocolKind, RobotPort};
use robot_link::emulator::{answer, Emulated};
use robot_link::port::{open_port, Link};
use robot_link::pty::Pty;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use wire::thread_cpu_ns as cpu_ns;

/// What one protocol measured.
pub struct Figures {
    pub name: &'static str,
    pub written_us: Vec<f64>,
    pub echo_us: Vec<f64>,
    pub bytes_out: f64,
    pub bytes_in: f64,
    pub cpu_us: f64,
}

fn robot(kind: ProtocolKind, port: &Path) -> RobotPort {
    let epuck = kind == ProtocolKind::Epuck2;
    RobotPort {
        number: 1,
        port: port.to_string_lossy().into_owned(),
        baud: 115_200,
        protocol: kind,
        wheel_radius: if epuck { 0.0205 } else { 0.05 },
        axle_length: if epuck { 0.053 } else { 0.2 },
        max_wheel_speed: if epuck { std::f64::consts::TAU } else { 6.9 },
        left_sign: 1,
        right_sign: 1,
        pulses_per_rev: if epuck { 1000 } else { 937 },
    }
}

/// The far end on its own thread until `stop`: an emulated robot, or (None) an echo.
fn far_end(mut pty: Pty, mut emu: Option<Emulated>, stop: Arc<AtomicBool>) {
    let start = Instant::now();
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        if !Pty::ready(&[&pty], 5)[0] {
            continue;
        }
        match emu.as_mut() {
            Some(e) => {
                let _ = answer(&mut pty, e, start.elapsed().as_millis() as u32, |b| b);
            }
            None => {
                if let Ok(n) = pty.master.read(&mut buf) {
                    let _ = pty.master.write_all(&buf[..n]);
                }
            }
        }
    }
}

fn with_far_end<T>(
    path: &Path,
    emu: Option<Emulated>,
    f: impl FnOnce() -> Result<T, String>,
) -> Result<T, String> {
    let pty = Pty::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let t = std::thread::spawn(move || far_end(pty, emu, s));
    let r = f();
    stop.store(true, Ordering::Relaxed);
    let _ = t.join();
    r
}

/// One protocol through `Link`, as `robot-link run` drives it.
fn protocol(kind: ProtocolKind, dir: &Path, frames: usize) -> Result<Figures, String> {
    let path = dir.join(kind.name());
    let cfg = robot(kind, &path);
    with_far_end(&path, Some(Emulated::new(&cfg, 0.02)), || {
        let mut link = Link::new(&cfg);
        let params = Default::default();
        link.tend(&params, Instant::now());
        let (mut written, mut echo) = (Vec::new(), Vec::new());
        let warm = 50;
        let mut cpu = 0;
        for seq in 0..(frames + warm) as u32 {
            let (t0, c0) = (Instant::now(), cpu_ns());
            let w = link
                .send(seq, [1.0, 2.0], 150)
                .ok_or("the frame was not written")?;
            while link.echo.is_none_or(|(s, _)| s != seq) {
                if !link.wait_readable(1000) {
                    return Err(format!("no echo of frame {seq}"));
                }
                link.tend(&params, Instant::now());
            }
            let t2 = Instant::now();
            if seq as usize >= warm {
                cpu += cpu_ns() - c0;
                written.push(w.duration_since(t0).as_secs_f64() * 1e6);
                echo.push(t2.duration_since(t0).as_secs_f64() * 1e6);
            }
        }
        let total = (frames + warm) as f64;
        Ok(Figures {
            name: kind.name(),
            written_us: written,
            echo_us: echo,
            bytes_out: link.bytes_out as f64 / total,
            bytes_in: link.bytes_in as f64 / total,
            cpu_us: cpu as f64 / frames as f64 / 1e3,
        })
    })
}

/// The peer: a project frame's worth of bytes echoed unchanged, no protocol either side.
fn raw_echo(dir: &Path, frames: usize, len: usize) -> Result<Figures, String> {
    let path = dir.join("echo");
    with_far_end(&path, None, || {
        let mut port = open_port(&path.to_string_lossy(), 115_200)?;
        let frame = vec![0x55u8; len];
        let (mut written, mut echo) = (Vec::new(), Vec::new());
        let mut buf = [0u8; 64];
        let mut cpu = 0;
        for k in 0..frames + 50 {
            let (t0, c0) = (Instant::now(), cpu_ns());
            port.write_all(&frame).map_err(|e| e.to_string())?;
            let t1 = Instant::now();
            let mut got = 0;
            let deadline = t0 + Duration::from_secs(1);
            while got < len {
                match port.read(&mut buf) {
                    Ok(n) => got += n,
                    Err(_) if Instant::now() < deadline => std::thread::yield_now(),
                    Err(e) => return Err(format!("no echo: {e}")),
                }
            }
            if k >= 50 {
                cpu += cpu_ns() - c0;
                written.push(t1.duration_since(t0).as_secs_f64() * 1e6);
                echo.push(t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        Ok(Figures {
            name: "echo (peer)",
            written_us: written,
            echo_us: echo,
            bytes_out: len as f64,
            bytes_in: len as f64,
            cpu_us: cpu as f64 / frames as f64 / 1e3,
        })
    })
}

pub fn percentile(xs: &[f64], p: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

pub fn run(frames: usize) -> Result<Vec<Figures>, String> {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("robot-link-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let r = (|| {
        let fm = protocol(ProtocolKind::Fm, &dir, frames)?;
        let epuck = protocol(ProtocolKind::Epuck2, &dir, frames)?;
        let echo = raw_echo(&dir, frames, fm.bytes_out.round() as usize)?;
        Ok(vec![fm, epuck, echo])
    })();
    let _ = std::fs::remove_dir_all(&dir);
    r
}
