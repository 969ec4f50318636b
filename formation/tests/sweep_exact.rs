//! The gain search's pruning is exact: on a small grid, the pruned sweep (8 lanes, the
//! saturation filter and the outranking bound applied as it goes) keeps exactly the top
//! combinations that simulating every combination to the end, one by one, ranks first. The
//! truth is the exhaustive ranking, computed here from `simulate_plan`'s recordings.

use formation::experiment::preset;
use formation::sensing::NoiseParams;
use formation::sim::{simulate_plan, LaneGains, Plan};
use formation::sweep::{combination, evaluate, grid_values, Status, TopK, LANES};

#[test]
fn the_pruned_sweep_equals_the_exhaustive_one() {
    pruned_equals_exhaustive(false);
    pruned_equals_exhaustive(true);
}

fn pruned_equals_exhaustive(noisy: bool) {
    let mut f = preset("set1").unwrap();
    f.set_topology("ring");
    f.start_at_slots(true).unwrap(); // a few cm off: high gains saturate
                                     // the lab model (camera velocity, latencies, wheel lag), with a noiseless camera on the
                                     // first run and the preset's on the second
    f.noise = if noisy {
        f.noise
    } else {
        NoiseParams {
            position_sigma_m: 0.0,
            heading_sigma_deg: 0.0,
            drop_probability: 0.0,
            ..f.noise
        }
    };
    f.duration_s = 6.0 + 7.0 / 30.0; // 187 samples: not a multiple of the check interval
    let exp = f.validate().unwrap();
    let plan = Plan::new(&exp);
    let values = grid_values(3, 0.0, 1.6); // 0.4, 0.8, 1.2: high gains saturate
    let limit_s = 0.2;
    let combos: Vec<_> = (0..values.len().pow(4))
        .map(|c| (c, combination(&values, c)))
        .collect();

    // Exhaustive: every combination to the end.
    let mut truth: Vec<(f64, usize)> = Vec::new();
    let mut saturated = 0;
    for (c, g) in &combos {
        let rec = simulate_plan(&plan, &LaneGains::of(g));
        let summed: f64 = (0..plan.samples)
            .map(|k| rec.at(k).iter().map(|r| r.err_norm).sum::<f64>() / plan.n as f64)
            .sum();
        let any_saturated = (0..plan.samples)
            .filter(|&k| rec.at(k).iter().any(|r| r.saturated != 0.0))
            .count() as f64;
        if any_saturated >= limit_s * plan.rate_hz - 1e-9 {
            saturated += 1;
        } else if summed.is_finite() {
            truth.push((summed, *c));
        }
    }
    truth.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(
        saturated > 0 && !truth.is_empty(),
        "the grid exercises the filter: {saturated}"
    );

    // Pruned: bundles of LANES, the top-10 bound read as it goes.
    let mut top = TopK::new(10);
    for bundle in combos.chunks(LANES) {
        let bound = top.bound();
        for o in evaluate(&plan, bundle, limit_s, || bound) {
            if o.status == Status::Saturated {
                assert!(o.saturation_s >= limit_s - 1e-9, "{o:?}");
            }
            top.offer(o);
        }
    }
    let got: Vec<usize> = top.items().iter().map(|o| o.index).collect();
    let want: Vec<usize> = truth.iter().take(10).map(|t| t.1).collect();
    assert_eq!(got, want, "the same top 10, in the same order");
    for (o, t) in top.items().iter().zip(&truth) {
        let rel = (o.summed_error_norm - t.0).abs() / t.0;
        assert!(
            rel < 1e-12,
            "combination {}: {} vs {}",
            o.index,
            o.summed_error_norm,
            t.0
        );
    }
}
