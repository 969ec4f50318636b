//! # formation
//!
//! Time-varying formation tracking for second-order multi-agent systems (Gonzalez-Yances,
//! Morales-Diaz, Becerra, 2023), as pure functions and plain data: no I/O, no clocks, no
//! threads. Every process and the in-process simulator call it.
//!
//! | module | what it holds | paper |
//! |---|---|---|
//! | [`reference`] | formation reference and its derivatives, waypoint splines | eq. 36-38, 40, 41 |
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
