//! Property tests of every payload's validation: arbitrary well-typed values never panic, and
//! anything accepted is a message a real system could have sent (right version, run, robot,
//! a sample inside the plan, finite numbers, wheels within the limit).

use proptest::prelude::*;
use wire::{
    command_kind, control_op, control_topology, zero_command, zero_control, zero_pose, zero_state,
    PlanWire, MAX_LATENCY_FRAMES, WIRE_VERSION,
};

const RUN: u64 = 77;
const N: usize = 4;
// longer than the most frames between a capture and its use, so that the bound is tried
const SAMPLES: u64 = 3 * MAX_LATENCY_FRAMES;

fn small_or_any() -> impl Strategy<Value = u64> {
    prop_oneof![0..SAMPLES + 10, any::<u64>()]
}

fn num() -> impl Strategy<Value = f64> {
    prop_oneof![any::<f64>(), -10.0..10.0f64]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn poses(version in prop_oneof![3 => Just(WIRE_VERSION), 1 => any::<u32>()],
             run in prop_oneof![3 => Just(RUN), 1 => any::<u64>()],
             robot in prop_oneof![3 => 0u32..6, 1 => any::<u32>()],
             seq in small_or_any(), capture in small_or_any(), seen in 0u32..3,
             x in num(), theta in num(), t in num()) {
        let mut p = zero_pose();
        (p.version, p.run, p.robot, p.seq, p.capture_seq, p.seen) =
            (version, run, robot, seq, capture, seen);
        p.pos[0] = x;
        p.theta = theta;
        p.t = t;
        // Truth: the rule restated, both ways: this version and run, one of robots 1..=N, a
        // sample of the plan captured at most MAX_LATENCY_FRAMES before it, and finite
        // numbers when the robot was seen.
        let measured = x.is_finite() && theta.is_finite() && t.is_finite();
        let sound = version == WIRE_VERSION
            && run == RUN
            && (1..=N as u32).contains(&robot)
            && seq < SAMPLES
            && capture <= seq
            && seq - capture <= MAX_LATENCY_FRAMES
            && seen <= 1
            && (seen == 0 || measured);
        prop_assert_eq!(p.validate(RUN, N, SAMPLES).is_ok(), sound);
    }

    #[test]
    fn states(robot in prop_oneof![0u32..6, any::<u32>()], seq in small_or_any(),
              valid in 0u32..3, e in num()) {
        let mut s = zero_state();
        (s.run, s.robot, s.seq, s.valid) = (RUN, robot, seq, valid);
        s.e[1] = e;
        // Truth: the rule restated, both ways: one of robots 1..=N, a sample of the plan,
        // and finite errors when they are valid.
        let sound = (1..=N as u32).contains(&robot)
            && seq < SAMPLES
            && valid <= 1
            && (valid == 0 || e.is_finite());
        prop_assert_eq!(s.validate(RUN, N, SAMPLES).is_ok(), sound);
    }

    #[test]
    fn commands(robot in prop_oneof![0u32..6, any::<u32>()], kind in 0u32..4,
                pid in prop_oneof![Just(0u32), any::<u32>()],
                wl in num(), wr in num(), v in num()) {
        let mut c = zero_command();
        (c.run, c.robot, c.kind, c.pid) = (RUN, robot, kind, pid);
        (c.wl, c.wr, c.v_cmd) = (wl, wr, v);
        // Truth: the rule restated, both ways (so it cannot hold by nothing being accepted):
        // one of robots 1..=N, a sender, and a hold, or a new command of finite numbers
        // with both wheels within the limit.
        let drivable = v.is_finite() && wl.abs() <= 6.9 && wr.abs() <= 6.9;
        let sound = (1..=N as u32).contains(&robot)
            && pid != 0
            && (kind == command_kind::HOLD || (kind == command_kind::NEW && drivable));
        prop_assert_eq!(c.validate(RUN, N, 6.9).is_ok(), sound);
    }

    /// Truth: a plan of arbitrary bytes and length never decodes to a panic, and a decoded
    /// plan carries the header's run.
    #[test]
    fn plans(len in prop_oneof![0u32..64, any::<u32>()], run in any::<u64>(),
             bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let mut m = PlanWire {
            run,
            experiment_toml: String::new(),
            lockstep: true,
            deadline_us: 1,
            poses: wire::PoseSource::Plant,
            warm_up_us: 0,
            expect: vec![],
            kills: vec![],
            switches: vec![],
            robots: None,
        }
        .encode()
        .unwrap();
        m.len = len;
        m.bytes[..bytes.len()].copy_from_slice(&bytes);
        if let Ok(p) = PlanWire::decode(&m) {
            prop_assert_eq!(p.run, m.run);
        }
    }

    /// Truth: a topology in a control message decodes to a topology of its own n robots,
    /// or is refused, for any bytes.
    #[test]
    fn topologies(kind in any::<u32>(), n in any::<u32>(), w in num()) {
        let mut c = zero_control();
        c.op = control_op::TOPOLOGY;
        c.kind = kind;
        c.n = n;
        c.adjacency[1][0] = w;
        if let Ok(t) = control_topology(&c) {
            let a = t.adjacency(c.n as usize);
            prop_assert!(a.iter().all(|x| x.is_finite() && *x >= 0.0 && *x <= 1e6));
        }
    }
}
