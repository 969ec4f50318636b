//! `robot-link emulate`: the robots of robots.toml, emulated on pseudo-terminals at their
//! ports' paths, until SIGTERM or Ctrl-C. Prints each robot's wheels as JSON lines.

use robot_link::config::RobotsFile;
use robot_link::emulator::{answer, Emulated};
use robot_link::pty::Pty;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use wire::termination_requested;

pub struct Faults {
    /// the share of bytes (both ways) with one bit flipped
    pub corrupt: f64,
    /// read the line only this often (a slow robot), ms; 0: at once
    pub slow_ms: u64,
    pub seed: u64,
}

/// A small xorshift: the corruption's bytes depend only on the seed.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn corrupt(&mut self, share: f64, b: u8) -> u8 {
        if share > 0.0 && (self.next() >> 11) as f64 / (1u64 << 53) as f64 <= share {
            b ^ 1 << (self.next() % 8)
        } else {
            b
        }
    }
}

pub fn emulate(
    file: &RobotsFile,
    tau_s: f64,
    faults: &Faults,
    report_ms: u64,
) -> Result<(), String> {
    let mut robots = Vec::new();
    for r in &file.robot {
        let pty = Pty::open(Path::new(&r.port)).map_err(|e| format!("{}: {e}", r.port))?;
        eprintln!(
            "robot-link emulate: robot {} ({}) at {} -> {}",
            r.number,
            r.protocol.name(),
            r.port,
            pty.name
        );
        robots.push((pty, Emulated::new(r, tau_s)));
    }
    let start = Instant::now();
    let mut last = Instant::now();
    let mut last_read = Instant::now();
    let mut last_report = Instant::now();
    let mut noise = Noise(faults.seed | 1);
    let mut out = std::io::stdout().lock();
    while !termination_requested() {
        let ptys: Vec<&Pty> = robots.iter().map(|(p, _)| p).collect();
        let slow = last_read.elapsed() < Duration::from_millis(faults.slow_ms);
        let ready = if slow {
            std::thread::sleep(Duration::from_millis(1));
            vec![false; ptys.len()]
        } else {
            Pty::ready(&ptys, 1)
        };
        if ready.iter().any(|&r| r) {
            last_read = Instant::now();
        }
        let now_ms = start.elapsed().as_millis() as u32;
        for (k, (pty, emu)) in robots.iter_mut().enumerate() {
            if ready[k] {
                answer(pty, emu, now_ms, |b| noise.corrupt(faults.corrupt, b))
                    .map_err(|e| format!("{}: {e}", pty.link.display()))?;
            }
        }
        let dt = last.elapsed().as_secs_f64();
        last = Instant::now();
        for (_, emu) in robots.iter_mut() {
            emu.advance(dt, now_ms);
        }
        if last_report.elapsed() >= Duration::from_millis(report_ms) {
            last_report = Instant::now();
            for (_, e) in &robots {
                let _ = writeln!(
                    out,
                    "{{\"t\":{:.3},\"robot\":{},\"w\":[{:.4},{:.4}],\"counts\":[{},{}],\"accepted\":{},\"bad_frames\":{}}}",
                    start.elapsed().as_secs_f64(),
                    e.port.number,
                    e.motor.w[0],
                    e.motor.w[1],
                    e.motor.counts(e.port.pulses_per_rev)[0],
                    e.motor.counts(e.port.pulses_per_rev)[1],
                    e.end.accepted().map_or(-1, |a| a as i64),
                    e.end.bad_frames()
                );
            }
            let _ = out.flush();
        }
    }
    Ok(())
}
