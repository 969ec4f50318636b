//! `simulate --seeds K`: the same experiment under K seeds of the camera's noise (the seed
//! given, then the next ones), each metric's mean and sample standard deviation over them, so
//! that a claim such as "full > ring" comes with its spread. The seed draws only the camera
//! model (noise, drops): with `--noise off` every seed gives the same numbers.

use formation::experiment::Experiment;
use formation::metrics::{self, Metrics};
use rayon::prelude::*;
use serde_json::{json, Value};

/// The metrics of seeds `exp.seed + 1 ..` up to K in all, beside `first` (the run of
/// `exp.seed` itself, already made), in seed order.
pub fn over_seeds(exp: &Experiment, k: usize, first: Metrics) -> Vec<Metrics> {
    let rest: Vec<Metrics> = (1..k as u64)
        .into_par_iter()
        .map(|j| {
            let mut e = exp.clone();
            e.seed = exp.seed.wrapping_add(j);
            metrics::of_run(&e)
        })
        .collect();
    std::iter::once(first).chain(rest).collect()
}

/// Mean and sample standard deviation (K - 1 in the divisor; 0 for one value).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn spread(xs: &[f64]) -> Value {
    let (mean, std) = mean_std(xs);
    json!({"mean": mean, "std": std, "values": xs})
}

/// summary.json's `seeds`: each metric over the seeds (per topology segment too).
pub fn summary(exp: &Experiment, ms: &[Metrics]) -> Value {
    let of = |f: &dyn Fn(&Metrics) -> f64| spread(&ms.iter().map(f).collect::<Vec<_>>());
    let times = |f: &dyn Fn(&Metrics) -> Option<f64>| {
        let xs: Vec<f64> = ms.iter().filter_map(f).collect();
        if xs.is_empty() {
            Value::Null
        } else {
            spread(&xs)
        }
    };
    let segments: Vec<Value> = (0..ms[0].segments.len())
        .map(|s| {
            json!({
                "topology": ms[0].segments[s].topology,
                "start_s": ms[0].segments[s].start_s,
                "mean_error_norm_m": of(&|m| m.segments[s].mean_error_norm_m),
                "last10s_mean_error_norm_m": of(&|m| m.segments[s].last10s_mean_error_norm_m),
            })
        })
        .collect();
    json!({
        "count": ms.len(),
        "first_seed": exp.seed,
        "mean_error_norm_m": of(&|m| m.mean_error_norm_m),
        "formation_error_m": of(&|m| m.formation_error_m),
        "final_error_norm_m": of(&|m| m.final_error_norm_m),
        "recovery_time_s": times(&|m| m.recovery_time_s),
        "robot_recovery_time_s": times(&|m| m.robot_recovery_time_s),
        "segments": segments,
    })
}

/// The table: each metric as mean +- std over the seeds, mm.
pub fn print(v: &Value) {
    let mm = |m: &Value| {
        format!(
            "{:.3} +- {:.3} mm",
            m["mean"].as_f64().unwrap_or(0.0) * 1e3,
            m["std"].as_f64().unwrap_or(0.0) * 1e3
        )
    };
    println!("  over {} seeds (from {}):", v["count"], v["first_seed"]);
    for key in [
        "mean_error_norm_m",
        "formation_error_m",
        "final_error_norm_m",
    ] {
        println!("    {:<22} {}", key.trim_end_matches("_m"), mm(&v[key]));
    }
    for key in ["recovery_time_s", "robot_recovery_time_s"] {
        let r = &v[key];
        if !r.is_null() {
            println!(
                "    {:<22} {:.2} +- {:.2} s ({} of the seeds recover)",
                key.trim_end_matches("_s"),
                r["mean"].as_f64().unwrap_or(0.0),
                r["std"].as_f64().unwrap_or(0.0),
                r["values"].as_array().map_or(0, |a| a.len())
            );
        }
    }
    for s in v["segments"].as_array().into_iter().flatten() {
        println!(
            "    segment {} from {} s: {} (last 10 s {})",
            s["topology"].as_str().unwrap_or("?"),
            s["start_s"],
            mm(&s["mean_error_norm_m"]),
            mm(&s["last10s_mean_error_norm_m"])
        );
    }
}

#[cfg(test)]
mod tests {
    use super::mean_std;

    /// Truth: worked by hand: mean 5, squared deviations 9+1+1+9 = 20, 20/3, sqrt.
    #[test]
    fn sample_standard_deviation() {
        let (m, s) = mean_std(&[2.0, 4.0, 6.0, 8.0]);
        assert_eq!(m, 5.0);
        assert!((s - (20.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
    }
}
