//! The lab model (the presets' defaults: `NoiseParams::LAB`, `RobotParams::LAB`, robots
//! starting on their slots) against the paper's measurements on real robots. The truth here
//! is the paper's own tables: what must hold is their orderings and ratios, over several
//! seeds of the camera, and magnitudes within a factor of 2; not its exact values.

use formation::experiment::{preset, ControllerKind, ExperimentFile};
use formation::metrics::{self, Metrics};
use formation::sim::simulate;

/// The metrics of `seeds` runs of a preset (seeds 1, 2, ...), after `change`.
fn runs(name: &str, seeds: u64, change: impl Fn(&mut ExperimentFile)) -> Vec<Metrics> {
    (1..=seeds)
        .map(|seed| {
            let mut f = preset(name).unwrap();
            change(&mut f);
            f.seed = seed;
            let exp = f.validate().unwrap();
            metrics::compute(&exp, &simulate(&exp))
        })
        .collect()
}

/// Mean and sample standard deviation.
fn spread(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

fn mean_errors(name: &str, topology: &str) -> Vec<f64> {
    runs(name, 5, |f| f.set_topology(topology))
        .iter()
        .map(|m| m.mean_error_norm_m)
        .collect()
}

/// Table 1 (mean error norm over the whole run, mm): set1 full 3.24, ring 1.71, tree 1.57;
/// set2 full 10.09, ring 6.74, tree 6.34.
/// - full > ring > tree on both sets, each gap larger than either topology's standard
///   deviation over 5 seeds (on set2 full > ring only just: docs/experiments.md says so), and full > ring
///   seed by seed;
/// - every set2 figure at least twice its set1 figure;
/// - every figure within a factor of 2 of the paper's.
#[test]
fn table_1_orderings_ratios_and_magnitudes() {
    let paper = [("set1", [3.24, 1.71, 1.57]), ("set2", [10.09, 6.74, 6.34])];
    let mut means = Vec::new();
    for (name, want) in paper {
        let e: Vec<Vec<f64>> = ["full", "ring", "tree"]
            .iter()
            .map(|t| mean_errors(name, t))
            .collect();
        let s: Vec<(f64, f64)> = e.iter().map(|x| spread(x)).collect();
        for k in 0..3 {
            let ratio = s[k].0 * 1e3 / want[k];
            assert!(
                (0.5..2.0).contains(&ratio),
                "{name} {k}: {:?} vs {}",
                s[k],
                want[k]
            );
        }
        assert!(
            s[0].0 - s[1].0 > s[0].1.max(s[1].1),
            "{name} full > ring: {s:?}"
        );
        assert!(
            s[1].0 - s[2].0 > s[1].1.max(s[2].1),
            "{name} ring > tree: {s:?}"
        );
        for seed in 0..5 {
            // and seed by seed (the same camera noise for every topology)
            assert!(e[0][seed] > e[1][seed], "{name} seed {}: {e:?}", seed + 1);
        }
        means.push(s);
    }
    for k in 0..3 {
        assert!(
            means[1][k].0 >= 2.0 * means[0][k].0,
            "set2 vs set1: {means:?}"
        );
    }
}

/// Table 2 (set3: tree, then ring from 20.94 s, then full from 41.88 s; the last 10 s of each
/// segment, as the paper measured it): the error rises tree -> ring -> full, here on the
/// mean over 5 seeds.
#[test]
fn table_2_errors_rise_with_the_connectivity() {
    let ms = runs("set3", 5, |_| {});
    let seg = |s: usize| {
        spread(
            &ms.iter()
                .map(|m| m.segments[s].last10s_mean_error_norm_m)
                .collect::<Vec<_>>(),
        )
    };
    let (tree, ring, full) = (seg(0), seg(1), seg(2));
    assert!(
        tree.0 < ring.0 && ring.0 < full.0,
        "{tree:?} {ring:?} {full:?}"
    );
    assert!(full.0 - ring.0 > full.1.max(ring.1), "{ring:?} {full:?}");
}

/// Table 3 (a switch at 30 s and the perturbation (42) of robot 1 over 29.5-30.5 s, every
/// ordered pair): the second segment's steady state (its last 10 s) follows Table 1's
/// order of its new topology, whatever the first was.
#[test]
fn table_3_second_segments_follow_their_new_topology() {
    let mut after = std::collections::BTreeMap::<&str, Vec<f64>>::new();
    for (a, b) in [
        ("full", "ring"),
        ("full", "tree"),
        ("ring", "full"),
        ("ring", "tree"),
        ("tree", "full"),
        ("tree", "ring"),
    ] {
        let ms = runs(&format!("set3-{a}-{b}"), 5, |_| {});
        let (m, _) = spread(
            &ms.iter()
                .map(|m| m.segments[1].last10s_mean_error_norm_m)
                .collect::<Vec<_>>(),
        );
        after.entry(b).or_default().push(m);
    }
    let (full, ring, tree) = (&after["full"], &after["ring"], &after["tree"]);
    for f in full {
        for r in ring {
            assert!(f > r, "full {full:?} ring {ring:?}");
        }
    }
    for r in ring {
        for t in tree {
            assert!(r > t, "ring {ring:?} tree {tree:?}");
        }
    }
}

/// Section 5.1.5: after the perturbation (42) the perturbed robot's own error recovers in
/// the order full < ring < tree < tracking only (more neighbours pull it back harder: the
/// consensus adds gamma times its degree to its restoring gain). Mean recovery time over 20
/// seeds (the calm rule on a noisy error is noisy, 2 s per seed). The mean error norm over
/// all robots does not keep that order (the consensus moves the neighbours toward the held
/// robot, so the mean hides it): docs/experiments.md says so.
#[test]
fn the_perturbed_robot_recovers_faster_with_more_neighbours() {
    let recovery = |controller: ControllerKind, topology: &str| {
        let ms = runs("set5-perturbation", 20, |f| {
            f.controller = controller;
            f.set_topology(topology);
        });
        let times: Vec<f64> = ms
            .iter()
            .map(|m| m.robot_recovery_time_s.unwrap())
            .collect();
        spread(&times).0
    };
    let full = recovery(ControllerKind::Proposed, "full");
    let ring = recovery(ControllerKind::Proposed, "ring");
    let tree = recovery(ControllerKind::Proposed, "tree");
    let alone = recovery(ControllerKind::Tracking, "none");
    assert!(
        full < ring && ring < tree && tree < alone,
        "{full} {ring} {tree} {alone}"
    );
}

/// Ren's controller (43), with its gains taken from ours (gamma0 = alpha, gamma1 = beta),
/// lags a rotating formation by about (gamma1 / gamma0) r theta_dot: it is more than ten
/// times worse than the proposed controller on both paths, and worse on the scaling path
/// (whose formation moves faster about its centre) than on the circle: the opposite of the
/// paper's two figures (48.35 mm on the circle, 22.57 mm on the scaling path).
#[test]
fn ren_is_much_worse_on_both_paths_and_worst_on_the_faster_one() {
    let circle = runs("set4", 2, |_| {});
    let scaling = runs("set4-scaling", 2, |_| {});
    let proposed_circle = runs("set4", 2, |f| f.controller = ControllerKind::Proposed);
    let proposed_scaling = runs("set4-scaling", 2, |f| {
        f.controller = ControllerKind::Proposed
    });
    for s in 0..2 {
        let (rc, rs) = (circle[s].mean_error_norm_m, scaling[s].mean_error_norm_m);
        assert!(rc > 10.0 * proposed_circle[s].mean_error_norm_m, "{rc}");
        assert!(rs > 10.0 * proposed_scaling[s].mean_error_norm_m, "{rs}");
        assert!(rs > 2.0 * rc, "{rs} vs {rc}");
    }
}
