//! One robot's serial link as the host holds it: the port (opened exclusively, never
//! blocking), the protocol, whether the robot answers, and the reconnection of a port that
//! went away.

use crate::config::{LinkParams, RobotPort};
use crate::protocol::{self, Protocol, Reply};
use serialport::{SerialPort, TTYPort};
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

/// What became of a link in one look at it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    None,
    /// it stopped answering (or its port went away)
    Lost,
    /// it answers again
    Back,
}

pub struct Link {
    pub cfg: RobotPort,
    proto: Box<dyn Protocol>,
    port: Option<TTYPort>,
    /// answered within the link's timeout
    pub up: bool,
    /// since when we wait for an answer (the last reply, or the first command written after
    /// the port opened)
    heard: Instant,
    /// whether a command was written since the port opened: until then the robot has been
    /// asked nothing, and its silence (a slow start-up before sample 0) does not lose it
    asked: bool,
    next_try: Instant,
    /// the frames written lately: (sequence, when)
    sent: Vec<(u32, Instant)>,
    pub last: Option<Reply>,
    pub echo: Option<(u32, Duration)>,
    pub bad_frames: u32,
    /// why the port is closed (for the log), once per loss
    pub why: Option<String>,
    /// bytes written and read so far
    pub bytes_out: u64,
    pub bytes_in: u64,
    out: Vec<u8>,
}

/// Opens a serial device for the link: raw 8N1 at `baud`, non-blocking reads, and an
/// exclusive advisory lock, so that a second link on the same robot is refused (TIOCEXCL,
/// which serialport also sets, does not stop root).
pub fn open_port(path: &str, baud: u32) -> Result<TTYPort, String> {
    let port = serialport::new(path, baud)
        .timeout(Duration::ZERO)
        .open_native()
        .map_err(|e| format!("{path}: {e}"))?;
    // SAFETY: flock(2) on a descriptor the port owns.
    if unsafe { libc::flock(port.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(format!("{path}: in use by another robot-link"));
    }
    Ok(port)
}

impl Link {
    pub fn new(cfg: &RobotPort) -> Link {
        let now = Instant::now();
        Link {
            cfg: cfg.clone(),
            proto: protocol::for_kind(cfg.protocol),
            port: None,
            up: false,
            heard: now,
            asked: false,
            next_try: now,
            sent: Vec::new(),
            last: None,
            echo: None,
            bad_frames: 0,
            why: None,
            bytes_out: 0,
            bytes_in: 0,
            out: Vec::new(),
        }
    }

    /// Opens the port if it is closed and its retry is due.
    fn connect(&mut self, params: &LinkParams, now: Instant) {
        if self.port.is_some() || now < self.next_try {
            return;
        }
        self.next_try = now + Duration::from_millis(params.reconnect_ms as u64);
        match open_port(&self.cfg.port, self.cfg.baud) {
            Ok(p) => {
                self.port = Some(p);
                self.proto = protocol::for_kind(self.cfg.protocol);
                self.heard = now;
                self.asked = false;
                self.why = None;
            }
            Err(e) => self.why = Some(e),
        }
    }

    fn close(&mut self, why: String) {
        self.port = None;
        self.why = Some(why);
    }

    /// Writes the command of sample `seq`: at most one frame is ever queued (one already
    /// waiting is discarded: the newest command wins). Returns when it was written.
    pub fn send(&mut self, seq: u32, wheels: [f64; 2], ttl_ms: u16) -> Option<Instant> {
        let port = self.port.as_mut()?;
        if port.bytes_to_write().unwrap_or(0) > 0 {
            let _ = port.clear(serialport::ClearBuffer::Output);
        }
        self.out.clear();
        self.proto.request(seq, wheels, ttl_ms, &mut self.out);
        match port.write(&self.out) {
            Ok(n) if n == self.out.len() => {
                self.bytes_out += n as u64;
                let now = Instant::now();
                if !self.asked {
                    (self.asked, self.heard) = (true, now);
                }
                self.sent.retain(|(s, _)| seq.wrapping_sub(*s) < 16);
                self.sent.push((seq, now));
                Some(now)
            }
            Ok(_) => None, // a partial frame: the decoder drops it at the next delimiter
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => None,
            Err(e) => {
                self.close(format!("{}: write: {e}", self.cfg.port));
                None
            }
        }
    }

    /// Reads what the robot sent, judges whether it is up, opens a closed port when due.
    pub fn tend(&mut self, params: &LinkParams, now: Instant) -> Change {
        self.connect(params, now);
        self.read(now);
        let was = self.up;
        let timeout = Duration::from_millis(params.lost_after_ms as u64);
        self.up = self.port.is_some() && (!self.asked || now.duration_since(self.heard) < timeout);
        match (was, self.up) {
            (true, false) => Change::Lost,
            (false, true) => Change::Back,
            _ => Change::None,
        }
    }

    fn read(&mut self, now: Instant) {
        let Some(port) = self.port.as_mut() else {
            return;
        };
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        let closed = loop {
            match port.read(&mut buf) {
                Ok(0) => break Some("hung up".to_string()),
                Ok(n) => got.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {
                    break None
                }
                Err(e) => break Some(format!("read: {e}")),
            }
        };
        self.bytes_in += got.len() as u64;
        for b in got {
            match self.proto.feed(b) {
                Some(Ok(r)) => self.answered(r, now),
                Some(Err(())) => self.bad_frames = self.bad_frames.saturating_add(1),
                None => {}
            }
        }
        if let Some(why) = closed {
            self.close(format!("{}: {why}", self.cfg.port));
        }
    }

    fn answered(&mut self, r: Reply, now: Instant) {
        if let Some(&(s, at)) = self.sent.iter().find(|(s, _)| *s == r.seq) {
            self.echo = Some((s, now.duration_since(at)));
            self.heard = now;
            self.last = Some(r);
        } else {
            // an answer to nothing we sent lately: noise, or a forgery
            self.bad_frames = self.bad_frames.saturating_add(1);
        }
    }

    /// Tells the robot to stop now (time-to-live 0), as a last word.
    pub fn stop(&mut self, seq: u32) {
        self.send(seq, [0.0; 2], 0);
        if let Some(p) = self.port.as_mut() {
            let _ = p.flush();
        }
    }

    pub fn connected(&self) -> bool {
        self.port.is_some()
    }

    /// Waits up to `timeout_ms` for bytes from the robot; false on timeout or no port.
    pub fn wait_readable(&self, timeout_ms: i32) -> bool {
        let Some(p) = self.port.as_ref() else {
            return false;
        };
        let mut fd = libc::pollfd {
            fd: p.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut fd, 1, timeout_ms) > 0 }
    }
}
