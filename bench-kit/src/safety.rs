//! `supervisor bench-safety`: the safety filter's cost per agent per sample with 4 and 64
//! robots in range, against the same QP solved by enumerating its KKT points
//! (`formation::safety::solve_by_enumeration`) in the same run. Medians of repeats (the
//! machine is shared).

use crate::Error;
use clap::Args;
use formation::plant::RobotParams;
use formation::safety::{solve_by_enumeration, Pose, SafetyFilter, SafetyParams};
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde_json::json;
use std::hint::black_box;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchSafetyArgs {
    /// Configurations per repeat
    #[arg(long, default_value_t = 2000)]
    pub configs: usize,
    /// Repetitions for medians
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Print JSON
    #[arg(long)]
    pub json: bool,
}

/// One agent's view: itself at the origin, `m` robots within the sensing radius (outside the
/// safety radius), random headings, a random nominal command within the wheel limits.
struct Config {
    me: Pose,
    others: Vec<Pose>,
    wheels: (f64, f64),
}

fn configs(count: usize, m: usize, s: &SafetyParams, r: &RobotParams) -> Vec<Config> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(m as u64);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let tau = std::f64::consts::TAU;
    let mut pose = |lo: f64, hi: f64| {
        let (rho, phi, theta) = (lo + (hi - lo) * unit(), tau * unit(), tau * unit());
        let (vx, vy) = (0.1 * (unit() - 0.5), 0.1 * (unit() - 0.5));
        let w = r.max_wheel_speed * (2.0 * unit() - 1.0);
        (
            Pose {
                x: rho * phi.cos(),
                y: rho * phi.sin(),
                theta,
                vx,
                vy,
            },
            w,
        )
    };
    (0..count)
        .map(|_| {
            let (me, wl) = pose(0.0, 0.0);
            let (_, wr) = pose(0.0, 0.0);
            let others = (0..m)
                .map(|_| pose(s.point_radius(), s.sensing_radius_m).0)
                .collect();
            Config {
                me,
                others,
                wheels: (wl, wr),
            }
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median ns per configuration of the filter and of the peer, and how often the filter acted.
fn measure(cs: &[Config], s: &SafetyParams, r: &RobotParams, repeats: usize) -> (f64, f64, f64) {
    let dt = 1.0 / 30.0;
    let mut f = SafetyFilter::default();
    let qps: Vec<_> = cs
        .iter()
        .map(|c| {
            f.filter(s, r, dt, c.me, c.others.iter().copied(), c.wheels);
            f.last_qp(s, r, c.me.theta, c.wheels)
        })
        .collect();
    let acted = cs
        .iter()
        .filter(|c| {
            let o = f.filter(s, r, dt, c.me, c.others.iter().copied(), c.wheels);
            o.outcome != formation::safety::Outcome::Pass
        })
        .count() as f64
        / cs.len() as f64;
    let (mut ours, mut peer) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        let t = Instant::now();
        for c in cs {
            black_box(f.filter(s, r, dt, c.me, c.others.iter().copied(), c.wheels));
        }
        ours.push(t.elapsed().as_nanos() as f64 / cs.len() as f64);
        let t = Instant::now();
        for (planes, u) in &qps {
            black_box(solve_by_enumeration(planes, *u));
        }
        peer.push(t.elapsed().as_nanos() as f64 / cs.len() as f64);
    }
    (median(ours), median(peer), acted)
}

pub fn run(args: &BenchSafetyArgs) -> Result<(), Error> {
    let (s, r) = (SafetyParams::LAB, RobotParams::LAB);
    let mut rows = Vec::new();
    for m in [4usize, 64] {
        let count = if m == 4 {
            args.configs
        } else {
            (args.configs / 8).max(1)
        };
        let cs = configs(count, m, &s, &r);
        let (ours, peer, acted) = measure(&cs, &s, &r, args.repeats.max(1));
        rows.push(json!({
            "robots_in_range": m, "configs": count, "filter_ns": ours,
            "enumeration_ns": peer, "ratio": peer / ours, "acted_fraction": acted,
        }));
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "safety filter per agent per sample (median of {} repeats)",
        args.repeats
    );
    println!("  robots in range   filter      KKT enumeration   ratio   filter acted");
    for row in &rows {
        println!(
            "  {:>15}   {:>7.2} us   {:>12.2} us   {:>5.1}x   {:>5.1} %",
            row["robots_in_range"].as_u64().unwrap(),
            row["filter_ns"].as_f64().unwrap() / 1e3,
            row["enumeration_ns"].as_f64().unwrap() / 1e3,
            row["ratio"].as_f64().unwrap(),
            100.0 * row["acted_fraction"].as_f64().unwrap()
        );
    }
    Ok(())
}
