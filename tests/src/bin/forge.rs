//! `forge`: a hostile host for `tests/hosts.rs`. It joins a domain's Zenoh key space as a
//! plain peer (no gateway, no iceoryx2) and, once it has heard the plan (to learn the run),
//! publishes messages every gateway must refuse, one of each kind every 10 ms: bytes longer
//! than their payload, another run's pose, robot 4's pose on robot 3's service, a state past
//! the plan's samples, a command with a wheel beyond any limit, a message of no service.
//!
//! Usage: `forge DOMAIN ENDPOINT SECONDS` (SECONDS from the first plan it hears); prints how
//! many rounds it sent.

use std::time::{Duration, Instant};
use wire::{command_kind, zero_command, zero_pose, zero_state, CommandV3, PoseV1, StateV1};
use zenoh::Wait;

fn bytes<T>(v: &T) -> Vec<u8> {
    // SAFETY: the wire's payloads are plain data without implicit padding (the gateway's
    // tests check their sizes); reading their bytes is reading initialised integers/floats.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
        .to_vec()
}

/// The forged messages of run `run`: (service, bytes).
fn forgeries(run: u64) -> Vec<(&'static str, Vec<u8>)> {
    let mut other_run = zero_pose();
    (other_run.robot, other_run.run) = (3, run ^ 1);
    let mut wrong_robot = zero_pose();
    (wrong_robot.robot, wrong_robot.run) = (4, run);
    let mut late: StateV1 = zero_state();
    (late.robot, late.run, late.seq) = (3, run, u64::MAX / 2);
    let mut fast: CommandV3 = zero_command();
    (fast.robot, fast.run, fast.kind, fast.wl) = (3, run, command_kind::NEW, 1e9);
    fast.pid = std::process::id(); // from a sender: refused for its wheel alone
    vec![
        ("pose/3", vec![7u8; std::mem::size_of::<PoseV1>() + 1]),
        ("pose/3", bytes(&other_run)),
        ("pose/3", bytes(&wrong_robot)),
        ("state/3", bytes(&late)),
        ("commands", bytes(&fast)),
        ("nothing/here", vec![1, 2, 3]),
    ]
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (domain, endpoint, secs) = (&a[1], &a[2], a[3].parse::<f64>().unwrap());
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    // Retried as the gateways retry (`gateway/src/transport.rs`): host a's gateway listens
    // only once the run starts, after this; with Zenoh's default backoff (1 s, doubling) a
    // lockstep run could be over before the forger's next try.
    c.insert_json5(
        "connect/retry",
        "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}",
    )
    .unwrap();
    let s = zenoh::open(c).wait().expect("zenoh");
    let root = format!("fm/{domain}/msg");
    let plans = s.declare_subscriber(format!("{root}/plan")).wait().unwrap();
    // SECONDS from the first plan heard, not from this start: the run's start-up and
    // Zenoh's reconnection to a gateway not yet listening take what a loaded machine makes
    // them take (up to LEARN_WITHIN)
    const LEARN_WITHIN: Duration = Duration::from_secs(60);
    let t0 = Instant::now();
    let mut learned: Option<Instant> = None;
    let mut run = None;
    let mut rounds = 0;
    loop {
        let done = match learned {
            Some(t) => t.elapsed() >= Duration::from_secs_f64(secs),
            None => t0.elapsed() >= LEARN_WITHIN,
        };
        if done {
            break;
        }
        while let Ok(Some(p)) = plans.try_recv() {
            let b = p.payload().to_bytes();
            run = b
                .get(8..16)
                .map(|r| u64::from_le_bytes(r.try_into().unwrap()));
        }
        if let Some(run) = run {
            learned.get_or_insert_with(Instant::now);
            for (service, b) in forgeries(run) {
                s.put(format!("{root}/{service}"), b).wait().unwrap();
            }
            rounds += 1;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    println!("{rounds}");
}
