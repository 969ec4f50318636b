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

/// The fields of a segment's figures that name it, the same in every seed.
const SEGMENT_IDENTITY: [&str; 2] = ["topology", "start_s"];

/// One figure over the seeds, `vs[j]` seed j's (as `Metrics` serializes it): numbers (an
/// absent one, such as a recovery time that did not happen, left out) as their spread, or
/// null when no seed has one; a list (per robot, per segment) element by element; an object
/// key by key, its identity (`SEGMENT_IDENTITY`) as it is.
fn over(vs: &[&Value]) -> Value {
    match vs[0] {
        Value::Array(first) => (0..first.len())
            .map(|i| over(&vs.iter().map(|v| &v[i]).collect::<Vec<_>>()))
            .collect(),
        Value::Object(first) => first
            .iter()
            .map(|(k, x)| {
                let v = match SEGMENT_IDENTITY.contains(&k.as_str()) {
                    true => x.clone(),
                    false => over(&vs.iter().map(|v| &v[k]).collect::<Vec<_>>()),
                };
                (k.clone(), v)
            })
            .collect(),
        Value::String(_) => vs[0].clone(),
        _ => {
            let xs: Vec<f64> = vs.iter().filter_map(|v| v.as_f64()).collect();
            match xs.is_empty() {
                true => Value::Null,
                false => spread(&xs),
            }
        }
    }
}

/// summary.json's `seeds`: every figure of the metrics (summary.json's own, as `Metrics`
/// serializes them) over the seeds, per robot and per topology segment too.
pub fn summary(exp: &Experiment, ms: &[Metrics]) -> Value {
    let each: Vec<Value> = ms
        .iter()
        .map(|m| serde_json::to_value(m).expect("metrics serialize as JSON"))
        .collect();
    let mut v = over(&each.iter().collect::<Vec<_>>());
    v["count"] = json!(ms.len());
    v["first_seed"] = json!(exp.seed);
    v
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
    use super::{mean_std, over};
    use serde_json::json;

    /// Truth: worked by hand. Two seeds' figures: a number becomes its spread (mean of 1 and
    /// 3 is 2, the sample standard deviation sqrt(2)); a recovery that happened in one seed
    /// only is the spread of that one; one that never happened is null; per-robot lists go
    /// element by element; a segment keeps its name and start.
    #[test]
    fn every_figure_is_spread_over_the_seeds() {
        let a = json!({"e": 1.0, "r": null, "t": 4.0, "per": [1.0, 10.0],
                       "segments": [{"topology": "ring", "start_s": 0.0, "x": 2.0}]});
        let b = json!({"e": 3.0, "r": null, "t": null, "per": [3.0, 30.0],
                       "segments": [{"topology": "ring", "start_s": 0.0, "x": 4.0}]});
        let v = over(&[&a, &b]);
        let s2 = 2f64.sqrt();
        assert_eq!(
            v["e"],
            json!({"mean": 2.0, "std": s2, "values": [1.0, 3.0]})
        );
        assert_eq!(v["r"], json!(null));
        assert_eq!(v["t"], json!({"mean": 4.0, "std": 0.0, "values": [4.0]}));
        assert_eq!(v["per"][1]["mean"], json!(20.0));
        assert_eq!(v["segments"][0]["topology"], json!("ring"));
        assert_eq!(v["segments"][0]["start_s"], json!(0.0));
        assert_eq!(v["segments"][0]["x"]["mean"], json!(3.0));
    }

    /// Truth: worked by hand: mean 5, squared deviations 9+1+1+9 = 20, 20/3, sqrt.
    #[test]
    fn sample_standard_deviation() {
        let (m, s) = mean_std(&[2.0, 4.0, 6.0, 8.0]);
        assert_eq!(m, 5.0);
        assert!((s - (20.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
    }
}
