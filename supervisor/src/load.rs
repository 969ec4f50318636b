//! From command-line arguments to a validated experiment, with errors that name the file,
//! the key and the reason.

use clap::{Args, ValueEnum};
use formation::experiment::{self, ControllerKind, Experiment, ExperimentFile, PRESETS};
use formation::sensing::NoiseParams;
use std::fmt;
use std::path::PathBuf;

/// A user's mistake: exit code 2, nothing written.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum NoiseArg {
    /// perfect camera: no noise, no drops, no latency
    Off,
    /// the camera model of `formation::sensing::NoiseParams::PAPER`
    Paper,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    Proposed,
    Tracking,
    Ren,
}

/// The experiment and the overrides every experiment-running command takes.
#[derive(Args, Debug, Clone)]
pub struct ExperimentArgs {
    /// A preset (set1, set2, set3, set3-full-ring, ..., set4, set4-scaling, set5,
    /// set5-perturbation; see `supervisor presets`) or a TOML experiment file
    #[arg(long, short = 'e')]
    pub experiment: String,
    /// One topology for the whole run: full, ring, tree (path 1-2-..-n), star, none
    #[arg(long)]
    pub topology: Option<String>,
    /// Control law: proposed (eq. 2-4), tracking (eq. 3 only), ren (eq. 43)
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Number of robots (slots respaced evenly; extra robots start 4 cm off their slot)
    #[arg(long)]
    pub agents: Option<usize>,
    /// Length of the run in seconds (one revolution of the paper's centre: 62.83)
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of the camera noise
    #[arg(long)]
    pub seed: Option<u64>,
    /// Camera model: off (perfect) or paper (noise, drops, one frame of latency)
    #[arg(long, value_enum)]
    pub noise: Option<NoiseArg>,
}

impl ExperimentArgs {
    /// Where the experiment comes from, for error messages.
    pub fn source(&self) -> String {
        if experiment::preset(&self.experiment).is_some() {
            format!("preset {}", self.experiment)
        } else {
            self.experiment.clone()
        }
    }

    /// The experiment file with the command line's overrides applied (not yet validated).
    pub fn file(&self) -> Result<ExperimentFile, InputError> {
        let mut f = match experiment::preset(&self.experiment) {
            Some(f) => f,
            None => {
                let path = PathBuf::from(&self.experiment);
                if !path.exists() {
                    let names: Vec<&str> = PRESETS.iter().map(|p| p.0).collect();
                    return Err(InputError(format!(
                        "{}: no such preset or file (presets: {})",
                        self.experiment,
                        names.join(", ")
                    )));
                }
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| InputError(format!("{}: cannot read: {e}", path.display())))?;
                let mut f = experiment::parse(&text)
                    .map_err(|e| InputError(format!("{}: {e}", path.display())))?;
                if f.name.is_none() {
                    f.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
                }
                f
            }
        };
        if let Some(t) = &self.topology {
            if formation::topology::Topology::from_kind(t).is_none() {
                return Err(InputError(format!(
                    "--topology: unknown topology `{t}`; expected full, ring, tree, star or none"
                )));
            }
            f.set_topology(t);
        }
        if let Some(c) = self.controller {
            f.controller = match c {
                ControllerArg::Proposed => ControllerKind::Proposed,
                ControllerArg::Tracking => ControllerKind::Tracking,
                ControllerArg::Ren => ControllerKind::Ren,
            };
        }
        if let Some(n) = self.agents {
            f.set_agents(n);
        }
        if let Some(d) = self.duration {
            f.duration_s = d;
            // Segments that would start after the new end are dropped.
            let first = f.topology.first().cloned();
            f.topology.retain(|s| s.start_s < d);
            if f.topology.is_empty() {
                f.topology.extend(first);
            }
        }
        if let Some(s) = self.seed {
            f.seed = s;
        }
        if let Some(nz) = self.noise {
            f.noise = match nz {
                NoiseArg::Off => NoiseParams::OFF,
                NoiseArg::Paper => NoiseParams::PAPER,
            };
        }
        Ok(f)
    }

    pub fn load(&self) -> Result<(ExperimentFile, Experiment), InputError> {
        let f = self.file()?;
        let e = f
            .validate()
            .map_err(|e| InputError(format!("{}: {e}", self.source())))?;
        Ok((f, e))
    }
}
