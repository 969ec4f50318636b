//! The peer `bench` compares the runtime with, in the same run: the same tick pattern over
//! UDP on 127.0.0.1, one thread per agent with blocking sockets, the same `formation`
//! computations as the agents; and the cost of one wake-up of a thread here.

use formation::experiment::Experiment;
use formation::sim::{
    agent_command, agent_errors, control_law, LaneGains, Measurement, NeighbourState, Plan,
    PlantRobot,
};
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use crate::Error;

/// What one wake-up costs here: two threads bounce a byte over UDP on 127.0.0.1, each
/// blocked in `recv` until the other sends, after `pause` asleep; the median and the 99th
/// percentile of half a round trip, us.
pub fn wake_hop_us(pause: Duration, n: usize) -> Result<(f64, f64), Error> {
    let (a, b) = (
        UdpSocket::bind("127.0.0.1:0")?,
        UdpSocket::bind("127.0.0.1:0")?,
    );
    a.connect(b.local_addr()?)?;
    b.connect(a.local_addr()?)?;
    a.set_read_timeout(Some(Duration::from_secs(2)))?;
    b.set_read_timeout(Some(Duration::from_secs(2)))?;
    let echo = std::thread::spawn(move || -> std::io::Result<()> {
        let mut buf = [0u8; 1];
        for _ in 0..n {
            b.recv(&mut buf)?;
            b.send(&buf)?;
        }
        Ok(())
    });
    let mut rt = Vec::with_capacity(n);
    let mut buf = [0u8; 1];
    for _ in 0..n {
        // A pause, so that the echo thread is asleep when the byte comes (as agents are).
        std::thread::sleep(pause);
        let t = Instant::now();
        a.send(&buf)?;
        a.recv(&mut buf)?;
        rt.push(t.elapsed().as_nanos() as u64);
    }
    echo.join().map_err(|_| "ping-pong thread panicked")??;
    rt.sort_unstable();
    Ok((rt[n / 2] as f64 / 2e3, rt[n * 99 / 100] as f64 / 2e3))
}

/// The word at `at` of a datagram, little-endian.
fn word(buf: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(buf[at..at + 8].try_into().expect("8 bytes"))
}

/// An agent's state of sample k: `S`, k, robot, e and de (4 doubles each).
fn state_message(k: u64, i: usize, e: &[f64; 4], de: &[f64; 4]) -> [u8; 81] {
    let mut msg = [0u8; 81];
    msg[0] = b'S';
    msg[1..9].copy_from_slice(&k.to_le_bytes());
    msg[9..17].copy_from_slice(&(i as u64).to_le_bytes());
    for (d, x) in e.iter().chain(de.iter()).enumerate() {
        msg[17 + 8 * d..25 + 8 * d].copy_from_slice(&x.to_le_bytes());
    }
    msg
}

/// An agent's command of sample k: `C`, k, robot, the wheel speeds.
fn command_message(k: u64, i: usize, wl: f64, wr: f64) -> [u8; 33] {
    let mut c = [0u8; 33];
    c[0] = b'C';
    c[1..9].copy_from_slice(&k.to_le_bytes());
    c[9..17].copy_from_slice(&(i as u64).to_le_bytes());
    c[17..25].copy_from_slice(&wl.to_le_bytes());
    c[25..33].copy_from_slice(&wr.to_le_bytes());
    c
}

/// The neighbours' latest states: (sample, e and de), by robot.
type States = Vec<Option<(u64, [f64; 8])>>;

/// Keeps a neighbour's state message.
fn store(buf: &[u8], len: usize, states: &mut States) {
    if len >= 81 && buf[0] == b'S' {
        let (k, j) = (word(buf, 1), word(buf, 9) as usize);
        let mut v = [0.0; 8];
        for (d, x) in v.iter_mut().enumerate() {
            *x = f64::from_bits(word(buf, 17 + 8 * d));
        }
        states[j] = Some((k, v));
    }
}

/// One agent of the pattern: robot i, listening to `inn`, heard by `out`.
struct UdpAgent {
    i: usize,
    plan: Arc<Plan>,
    inn: Vec<(usize, f64)>,
    out: Vec<usize>,
    addrs: Vec<SocketAddr>,
    plant: SocketAddr,
    gains: LaneGains<f64>,
    /// pinned to a processor as agent i's process is (`--pin-agents`)
    pin: bool,
}

/// What one agent thread of the pattern reports at its end.
struct Served {
    /// the processors it was allowed (the kernel's account: one, when pinned)
    cpus: Vec<usize>,
    /// its CPU time per sample, ns (the thread's clock, from the first pose on)
    cpu_ns_per_sample: f64,
}

impl UdpAgent {
    /// Serves until the end.
    fn serve(self, sock: UdpSocket, barrier: &Barrier) -> std::io::Result<Served> {
        let (plan, i) = (&*self.plan, self.i);
        if self.pin {
            wire::pin_to_one_cpu(i)?;
        }
        sock.set_read_timeout(Some(Duration::from_secs(2)))?;
        let gains = &self.gains;
        let mut prev = PlantRobot::<f64>::initial(plan, i).cmd;
        let mut buf = [0u8; 512];
        let mut states: States = vec![None; plan.n];
        barrier.wait();
        let (cpu0, mut samples) = (wire::thread_cpu_ns(), 0u64);
        loop {
            let (len, _) = sock.recv_from(&mut buf)?;
            if len < 9 || buf[0] != b'P' {
                store(&buf, len, &mut states); // a neighbour may be faster than our pose
                continue;
            }
            let k = word(&buf, 1);
            if k == u64::MAX {
                return Ok(Served {
                    cpus: wire::allowed_cpus()?,
                    cpu_ns_per_sample: (wire::thread_cpu_ns() - cpu0) as f64
                        / samples.max(1) as f64,
                });
            }
            samples += 1;
            let st = PlantRobot::<f64>::initial(plan, i);
            let m = Measurement {
                pos: st.pos,
                th: st.th,
                v: st.v,
                vel: st.vel,
            };
            let own = agent_errors(plan, 0, i, &m);
            let msg = state_message(k, i, &own.e, &own.de);
            for &j in &self.out {
                sock.send_to(&msg, self.addrs[j])?;
            }
            while self
                .inn
                .iter()
                .any(|&(j, _)| states[j].is_none_or(|s| s.0 < k))
            {
                let (len, _) = sock.recv_from(&mut buf)?;
                store(&buf, len, &mut states);
            }
            let vals: Vec<([f64; 4], [f64; 4])> = self
                .inn
                .iter()
                .map(|&(j, _)| {
                    let v = states[j].expect("heard").1;
                    ([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
                })
                .collect();
            let z = [0.0; 4];
            let heard = self.inn.iter().zip(&vals).map(|(&(_, w), (e, de))| {
                let s = NeighbourState {
                    e,
                    de,
                    vm: &z,
                    u_prev: &z,
                };
                (w, s)
            });
            let u = control_law(plan, gains, 0, i, &own, heard);
            prev = agent_command(plan, &prev, &own, u);
            sock.send_to(&command_message(k, i, prev.wl, prev.wr), self.plant)?;
        }
    }
}

/// What the tick pattern measured.
pub struct Pattern {
    /// the plant's loop time per sample, ns
    pub loop_ns: Vec<u64>,
    /// the processors each agent's thread was allowed at its end
    pub cpus: Vec<Vec<usize>>,
    /// each agent thread's CPU time per sample, ns (0: a thread that failed)
    pub cpu_ns_per_sample: Vec<f64>,
}

/// The tick pattern over UDP for `samples` samples at `rate` Hz: a plant thread sends each
/// agent its pose, agents exchange their errors with their neighbours and send their
/// command back (with `pin`, agent i's thread on one processor, as `--pin-agents` pins agent
/// i's process).
pub fn pattern(exp: &Experiment, samples: usize, rate: f64, pin: bool) -> Result<Pattern, Error> {
    let n = exp.n;
    let plan = Arc::new(Plan::new(exp));
    let nbrs = exp.schedule.segments[0].topology.neighbours(n);
    let plant_sock = UdpSocket::bind("127.0.0.1:0")?;
    let agent_socks: Vec<UdpSocket> = (0..n)
        .map(|_| UdpSocket::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()?;
    let addrs: Vec<SocketAddr> = agent_socks
        .iter()
        .map(|s| s.local_addr())
        .collect::<Result<_, _>>()?;
    let barrier = Arc::new(Barrier::new(n + 1));
    let mut handles = Vec::new();
    for (i, sock) in agent_socks.into_iter().enumerate() {
        let agent = UdpAgent {
            i,
            plan: plan.clone(),
            inn: nbrs[i].clone(),
            out: (0..n)
                .filter(|&j| nbrs[j].iter().any(|&(s, _)| s == i))
                .collect(),
            addrs: addrs.clone(),
            plant: plant_sock.local_addr()?,
            gains: LaneGains::of(&exp.gains),
            pin,
        };
        let barrier = barrier.clone();
        handles.push(std::thread::spawn(move || agent.serve(sock, &barrier)));
    }
    plant_sock.set_read_timeout(Some(Duration::from_secs(2)))?;
    barrier.wait();
    let out = plant_loop(&plant_sock, &addrs, samples, rate);
    // The end, whatever happened: every agent thread returns.
    let mut p = [0u8; 9];
    p[0] = b'P';
    p[1..9].copy_from_slice(&u64::MAX.to_le_bytes());
    for a in &addrs {
        plant_sock.send_to(&p, a)?;
    }
    // (a thread that failed reports no processor: the plant's loop has its error)
    let served: Vec<Option<Served>> = handles
        .into_iter()
        .map(|h| h.join().ok().and_then(|r| r.ok()))
        .collect();
    Ok(Pattern {
        loop_ns: out?,
        cpu_ns_per_sample: served
            .iter()
            .map(|s| s.as_ref().map_or(0.0, |s| s.cpu_ns_per_sample))
            .collect(),
        cpus: served
            .into_iter()
            .map(|s| s.map(|s| s.cpus).unwrap_or_default())
            .collect(),
    })
}

/// The plant's side: at each tick every pose out, then until every command is in.
fn plant_loop(
    sock: &UdpSocket,
    addrs: &[SocketAddr],
    samples: usize,
    rate: f64,
) -> Result<Vec<u64>, Error> {
    let period = Duration::from_secs_f64(1.0 / rate);
    let t0 = Instant::now();
    let mut out = Vec::with_capacity(samples);
    let mut buf = [0u8; 64];
    for k in 0..samples as u64 {
        let due = period * k as u32;
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
        let start = Instant::now();
        let mut p = [0u8; 9 + 64];
        p[0] = b'P';
        p[1..9].copy_from_slice(&k.to_le_bytes());
        for a in addrs {
            sock.send_to(&p, a)?;
        }
        let mut got = vec![false; addrs.len()];
        while got.iter().any(|g| !g) {
            let (len, _) = sock.recv_from(&mut buf)?;
            if len >= 17 && buf[0] == b'C' && word(&buf, 1) == k {
                got[word(&buf, 9) as usize] = true;
            }
        }
        out.push(start.elapsed().as_nanos() as u64);
    }
    Ok(out)
}
