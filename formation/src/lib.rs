//! # formation
//!
//! Time-varying formation tracking for second-order multi-agent systems (Gonzalez-Yances,
//! Morales-Diaz, Becerra, 2023), as pure functions and plain data: no I/O, no clocks, no
//! threads. Every process and the in-process simulator call it.
//!
//! | module | what it holds | paper |
//! |---|---|---|
//! | [`reference`](mod@reference) | formation reference and its derivatives, waypoint splines | eq. 36-38, 40, 41 |
//! | [`topology`] | adjacency, Laplacian, topology schedules | section 2, 5.1.3 |
//! | [`stability`] | error matrix E, eigenvalues, eq. 20 closed form, Gershgorin | eq. 10-27 |
//! | [`sampled`] | the sampled loop with its delays and filter, per Laplacian mode: spectral radius, delay margin | |
//! | [`plant`] | DDR dynamic extension, wheels, exact unicycle; double integrator | eq. 1, 28, 34, 35 |
//! | [`sensing`] | camera noise, frame drops, latency, camera velocity | section 5 (data acquisition) |
//! | [`sim`] | the closed-loop kernel (control laws eq. 2-4, 43; perturbation eq. 42) | |
//! | [`metrics`] | mean error norm, formation error, segments, recovery, saturation | eq. 39 |
//! | [`experiment`] | experiment files, validation, the paper's presets | section 5.1 |
//! | [`sweep`] | the gain search's grid and bundled evaluation | section 5.1.2 |
//! | [`fit`] | a run's error statistics, the lab-model parameters a fit varies | |
//! | [`lane`] | scalar/SIMD arithmetic shared by the simulator and the sweep | |
//! | [`isa`] | the vector instructions the sweep's kernel runs on, chosen at run time | |
//!
//! # Examples
//!
//! A paper experiment from its preset, run in process, and its eq. 39 figure. The truth is
//! the experiments' table of the docs: set 1 on a ring with a perfect camera (the robots keep
//! their wheel lag and radio latency) gives a mean error norm of 0.087 mm.
//!
//! ```
//! use formation::{experiment, metrics, sensing::NoiseParams, sim};
//!
//! let mut file = experiment::preset("set1").expect("a built-in preset");
//! file.topology[0].kind = "ring".into();
//! file.noise = NoiseParams::OFF;
//! let exp = file.validate().expect("the preset is valid");
//! let m = metrics::compute(&exp, &sim::simulate(&exp));
//! assert!((m.mean_error_norm_m * 1e3 - 0.087).abs() < 5e-4, "{}", m.mean_error_norm_m);
//! ```
//!
//! An experiment file is checked by key: a mistyped key is named in the error.
//!
//! ```
//! use formation::experiment::{parse, preset, to_toml};
//!
//! let text = to_toml(&preset("set1").unwrap()).replacen("alpha", "alpah", 1);
//! let e = parse(&text).unwrap_err();
//! assert_eq!(e.key, "gains.alpah");
//! ```
//!
//! The error matrix E (eq. 11) of a ring of four, its eigenvalues computed numerically,
//! against their closed form from the Laplacian's (eq. 20): for each eigenvalue mu of -L the
//! two roots of lambda^2 + (beta - delta mu) lambda + (alpha - gamma mu) = 0.
//!
//! ```
//! use formation::stability::{closed_form_eigenvalues, eigenvalues, error_matrix, Gains};
//! use formation::topology::{laplacian, Topology};
//! use nalgebra::Complex;
//!
//! let l = laplacian(&Topology::Ring.adjacency(4));
//! let numeric = eigenvalues(&error_matrix(&Gains::PAPER, &l, 2));
//! // The ring C4's Laplacian has the eigenvalues 0, 2, 2, 4.
//! let mu: Vec<Complex<f64>> = [0.0, 2.0, 2.0, 4.0].map(|x| Complex::new(x, 0.0)).to_vec();
//! let closed = closed_form_eigenvalues(&Gains::PAPER, &mu, 2);
//! assert_eq!(numeric.len(), closed.len());
//! let nearest = |a: &Complex<f64>, set: &[Complex<f64>]| {
//!     set.iter().map(|b| (a - b).norm()).fold(f64::INFINITY, f64::min)
//! };
//! for a in &numeric {
//!     assert!(nearest(a, &closed) < 1e-9, "{a} has no closed-form match");
//! }
//! for b in &closed {
//!     assert!(nearest(b, &numeric) < 1e-9, "{b} was not found numerically");
//! }
//! // Stable: every eigenvalue in the open left half-plane.
//! assert!(formation::stability::max_real_part(&numeric) < 0.0);
//! ```
#![warn(missing_docs)]

pub mod experiment;
pub mod fit;
pub mod isa;
pub mod lane;
pub mod limits;
pub mod metrics;
pub mod plant;
pub mod reference;
pub mod safety;
pub mod sampled;
pub mod sensing;
pub mod sim;
pub mod stability;
pub mod sweep;
pub mod topology;
