//! A run streamed through a window of its plan (`simulate_each`, `simulate`'s outputs)
//! against the same run on the whole plan (`simulate`): the truth is the whole plan, the
//! records must be the same bit for bit.

use formation::experiment::{preset, Experiment};
use formation::sim::{
    sample_time, simulate, simulate_each, Batch, LaneGains, PlanWindow, RobotSample,
};

/// Every number of a record, as bits.
fn bits(r: &RobotSample<f64>) -> Vec<u64> {
    let mut v: Vec<u64> = [r.pos, r.vel, r.err, r.derr, r.u]
        .iter()
        .flatten()
        .map(|x| x.to_bits())
        .collect();
    for x in [
        r.th,
        r.v,
        r.err_norm,
        r.omega,
        r.wl,
        r.wr,
        r.saturated,
        r.safety,
    ] {
        v.push(x.to_bits());
    }
    v.push(r.seen as u64);
    v
}

/// The presets that exercise every row of the plan: the camera's noise, drops and latency
/// (the lab model), a perturbation (holds), the safety filter (the frame's poses), and a
/// camera three frames late with the radio two (the rows kept across a window's edge).
fn experiments() -> Vec<Experiment> {
    let mut v: Vec<Experiment> = ["set1", "set2", "set5-perturbation", "swap", "contract"]
        .iter()
        .map(|p| preset(p).unwrap().validate().unwrap())
        .collect();
    let mut f = preset("set2").unwrap();
    f.noise.latency_frames = 3;
    f.robot.command_latency_frames = 2;
    f.duration_s = 10.0;
    v.push(f.validate().unwrap());
    v
}

#[test]
fn a_streamed_run_is_the_whole_plans_bit_for_bit() {
    for exp in experiments() {
        let whole = simulate(&exp);
        let mut k_seen = 0;
        let mut slots = vec![Default::default(); exp.n];
        let same: Result<(), String> =
            simulate_each(&exp, &LaneGains::of(&exp.gains), |k, rs, des| {
                k_seen += 1;
                for (i, r) in rs.iter().enumerate() {
                    if bits(r) != bits(&whole.at(k)[i]) {
                        return Err(format!("{}: sample {k} robot {i}", exp.name));
                    }
                }
                // the references handed along are every slot at t_k, as the reference makes them
                exp.reference
                    .desired_all(sample_time(k, exp.rate_hz), &mut slots);
                if des != &slots[..] {
                    return Err(format!("{}: sample {k}'s references", exp.name));
                }
                Ok(())
            });
        same.unwrap();
        assert_eq!(k_seen, exp.samples, "{}", exp.name);
    }
}

/// Truth as above, with windows of 1, 2 and 7 samples: a refill at almost every step, and
/// windows narrower than the camera's latency.
#[test]
fn any_window_width_gives_the_same_run() {
    for exp in experiments() {
        let whole = simulate(&exp);
        for width in [1, 2, 7] {
            let mut w = PlanWindow::new(&exp, width);
            let mut batch = Batch::new(&w.plan, LaneGains::of(&exp.gains));
            let mut out = vec![RobotSample::zero(); exp.n];
            for k in 0..exp.samples {
                w.reach(&exp, k);
                batch.step::<true>(&w.plan, &mut out);
                for (i, r) in out.iter().enumerate() {
                    assert!(
                        bits(r) == bits(&whole.at(k)[i]),
                        "{} width {width}: sample {k} robot {i}",
                        exp.name
                    );
                }
                assert!(w.plan.desired.len() <= exp.n * (width + exp.noise.latency_frames));
            }
        }
    }
}

/// Truth: the plan's row count, n rows a sample. A whole plan is the largest allocation of
/// a run held in memory, so its rows are reserved exactly (no doubling's slack of up to 2x).
#[test]
fn a_whole_plan_holds_no_more_rows_than_it_has() {
    use formation::sim::Plan;
    for exp in experiments() {
        let plan = Plan::new(&exp);
        let rows = exp.n * exp.samples;
        assert_eq!(plan.desired.len(), rows, "{}", exp.name);
        assert_eq!(plan.held.len(), rows, "{}", exp.name);
        assert_eq!(plan.desired.capacity(), rows, "{}", exp.name);
        assert_eq!(plan.held.capacity(), rows, "{}", exp.name);
        assert_eq!(plan.noise.len(), rows, "{}", exp.name);
        assert_eq!(plan.noise.capacity(), rows, "{}", exp.name);
    }
}
