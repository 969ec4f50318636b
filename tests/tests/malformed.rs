//! Malformed and wrong-version messages on every service a run reads are dropped and
//! counted, never acted on: a lockstep run under a stream of them still reproduces the
//! in-process simulation to the byte.

use std::time::{Duration, Instant};
use system_tests::*;
use wire::{
    command_kind, control_op, wait_for_plan, zero_command, zero_control, zero_pose, zero_state,
    zero_status, Domain, Doorbells, Services, Who, WIRE_VERSION,
};

#[test]
fn malformed_messages_are_dropped_and_counted() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = domain("malformed");
    let run = spawn_supervisor(
        &[
            "run",
            "-e",
            "set1",
            "--duration",
            "600",
            "--domain",
            &d,
            "--out",
            "m",
        ],
        dir.path(),
    );

    // Joins once the run is up (a run refuses a domain where another process lives).
    assert!(all_up(&d, 4));
    let dom = Domain::parse(&d).unwrap();
    let node = dom.node("injector").unwrap();
    let plan = wait_for_plan(&node, Duration::from_secs(10))
        .unwrap()
        .expect("the run publishes its plan");
    let (n, run_id) = (4, plan.run);
    let svc = Services::new(&node, n);
    let pose = svc.pose(1).unwrap().publisher_builder().create().unwrap();
    let state = svc.state(2).unwrap().publisher_builder().create().unwrap();
    let cmds = svc
        .commands()
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let control = svc.control().unwrap().publisher_builder().create().unwrap();
    let status = svc.status().unwrap().publisher_builder().create().unwrap();
    // The processes' doorbells: every injection wakes them, so they look at it at once.
    let (bells, _) = Doorbells::open(&dom).unwrap();

    // The commands are forged for the sample the plant is collecting now (a command of
    // another sample would be ignored anyway): robot 2's frames say which.
    let now = svc.pose(2).unwrap().subscriber_builder().create().unwrap();
    let mut k_now = 0u64;
    let t0 = Instant::now();
    let mut sent = 0;
    // (until 1.5 s or a quarter of the run's 18,000 samples: the run goes on at its own pace,
    // and each round waits for two more of its samples, so it must not end meanwhile)
    while t0.elapsed() < Duration::from_millis(1500) && k_now < 600 * 30 / 4 {
        while let Some(p) = now.receive().unwrap() {
            k_now = k_now.max(p.seq);
        }
        // pose: wrong version; right run but NaN; robot number of another robot
        let mut p = zero_pose();
        p.robot = 1;
        p.run = run_id;
        p.seq = u64::MAX / 2;
        p.seen = 1;
        p.version = 99;
        pose.send_copy(p).unwrap();
        p.version = WIRE_VERSION;
        p.pos[0] = f64::NAN;
        pose.send_copy(p).unwrap();
        p.pos[0] = 0.0;
        p.robot = 7;
        pose.send_copy(p).unwrap();
        // state of robot 2: NaN errors; another run
        let mut s = zero_state();
        s.robot = 2;
        s.run = run_id;
        s.seq = u64::MAX / 2;
        s.valid = 1;
        s.e[0] = f64::INFINITY;
        state.send_copy(s).unwrap();
        s.e[0] = 0.0;
        s.run = run_id ^ 1;
        state.send_copy(s).unwrap();
        // commands: wheels past the limit; unknown kind; wrong version
        let mut c = zero_command();
        c.robot = 1;
        c.run = run_id;
        c.pid = std::process::id(); // from a sender: each is refused for its own fault
        c.kind = command_kind::NEW;
        c.seq = k_now;
        c.wl = 1e9;
        cmds.send_copy(c).unwrap();
        c.wl = 0.0;
        c.kind = 77;
        cmds.send_copy(c).unwrap();
        c.kind = command_kind::NEW;
        c.version = WIRE_VERSION + 1;
        cmds.send_copy(c).unwrap();
        // control: a stop of another version and of another run must not stop anything
        let mut k = zero_control();
        k.op = control_op::STOP;
        k.version = WIRE_VERSION + 2;
        control.send_copy(k).unwrap();
        k.version = WIRE_VERSION;
        k.run = run_id ^ 2;
        control.send_copy(k).unwrap();
        // status of a wrong version
        let mut st = zero_status();
        st.version = WIRE_VERSION - 1;
        status.send_copy(st).unwrap();
        bells.ring_all_agents(n);
        bells.ring(Who::Plant);
        sent += 1;
        // The next round once robot 2's frames are two samples on: every process has served
        // a sample since, and read this round's messages, so none is lost to a full buffer
        // (the counts below are of what was offered, not of what a busy machine let in).
        let (k, waiting) = (k_now, Instant::now());
        while k_now < k + 2 {
            assert!(
                waiting.elapsed() < Duration::from_secs(30),
                "the run stayed at {k_now}"
            );
            std::thread::sleep(Duration::from_micros(200));
            while let Some(p) = now.receive().unwrap() {
                k_now = k_now.max(p.seq);
            }
        }
    }
    drop((pose, state, cmds, control, status, bells, now));
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(sent > 10, "{sent} rounds");

    let s = summary(&dir.path().join("m"));
    assert!(k_now > 0, "the run was under way during the injection");
    let msgs = s["messages"].as_array().unwrap();
    // Each count is bounded by what was sent a round: every agent 2 bad controls; those
    // that listen to robot 2 (all but itself, full topology) 2 bad states; agent 1 also 3
    // bad poses. The plant: 3 bad commands and a bad status. None is missed: at least one
    // a round each.
    let sent = sent as u64;
    for (m, most) in msgs.iter().zip([7, 2, 4, 4]) {
        let c = m["malformed_dropped"].as_u64().unwrap();
        assert!(c >= sent && c <= most * sent, "{m}: {c} for {sent} rounds");
    }
    let plant = s["plant_malformed_dropped"].as_u64().unwrap();
    assert!(
        plant >= sent && plant <= 4 * sent,
        "plant: {plant} for {sent} rounds"
    );
    assert!(
        msgs[0]["malformed_dropped"].as_u64().unwrap() > 0,
        "agent 1 saw bad poses: {}",
        msgs[0]
    );
    for m in msgs {
        // every agent listens to 2 (full topology) and reads the control service
        assert!(m["malformed_dropped"].as_u64().unwrap() > 0, "{m}");
    }
    assert!(s["plant_malformed_dropped"].as_u64().unwrap() > 0);
    // Never acted on: the recording is the simulation's.
    same_as_simulate(dir.path(), "m", &["--duration", "600"]);
    drop(node);
    assert!(cleanup(&d), "left in /dev/shm: {:?}", shm_files(&d));
}
