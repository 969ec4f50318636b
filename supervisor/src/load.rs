//! From command-line arguments to a validated experiment, with errors that name the file,
//! the key and the reason.

use clap::{Args, ValueEnum};
use formation::experiment::{self, ControllerKind, Experiment, ExperimentFile, PRESETS};
use formation::sensing::NoiseParams;
use formation::topology::Topology;
use std::fmt;
use std::path::{Path, PathBuf};

/// A user's mistake: exit code 2, nothing written.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// The longest experiment file read, bytes (a preset is about 2 kB).
pub const MAX_EXPERIMENT_BYTES: u64 = 1 << 20;

/// The named topology kinds, as a command-line value.
pub fn topology_kinds() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(Topology::NAMED.map(|t| t.name()))
}

/// A user's string as an error message shows it: at most 120 characters.
pub fn shown(s: &str) -> String {
    const MAX: usize = 120;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let head: String = s.chars().take(MAX).collect();
        format!("{head}... ({} bytes)", s.len())
    }
}

/// The text of an experiment file: a regular file of at most [`MAX_EXPERIMENT_BYTES`].
fn read_experiment_file(path: &std::path::Path) -> Result<String, InputError> {
    wire::read_config_file(path, MAX_EXPERIMENT_BYTES, "an experiment file")
        .map_err(|why| InputError(format!("{}: {why}", shown(&path.display().to_string()))))
}

/// Memory this machine has for a run, bytes (`MemAvailable`), if it says.
fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// Refuses an experiment whose tables would not fit in memory, before anything starts:
/// `plans` processes each hold the plan, one the figures' traces and (`recorded`) the
/// whole recording.
pub fn check_memory(
    source: &str,
    exp: &Experiment,
    plans: u64,
    recorded: bool,
) -> Result<(), InputError> {
    use formation::sim::{Plan, Record};
    let record = if recorded { Record::bytes_for(exp) } else { 0 };
    let need = Plan::bytes_for(exp)
        .saturating_mul(plans)
        .saturating_add(crate::traces::Traces::bytes_for(exp))
        .saturating_add(record);
    // Half of what is free: the rest is the machine's (and the plots', the CSV's buffers).
    let have = available_memory().unwrap_or(u64::MAX) / 2;
    if need > have {
        return Err(InputError(format!(
            "{source}: {} robots x {} samples need about {:.1} GB of memory; this machine has \
             {:.1} GB to spare (half of what is available): use fewer robots, a shorter \
             duration_s or a lower rate_hz",
            exp.n,
            exp.samples,
            need as f64 / 1e9,
            have as f64 / 1e9
        )));
    }
    Ok(())
}

/// The bytes a robot and sample take in samples.csv and in run.mcap (its chunks
/// zstd-compressed), rounded up with a margin from what runs write (samples.csv: set2 366,
/// 1,000 robots in a ring 329; run.mcap: set1 205, set2 209, 1,000 in a ring 214, 64 in a
/// full graph 227).
pub const CSV_BYTES_PER_ROW: u64 = 400;
pub const MCAP_BYTES_PER_ROW: u64 = 350;

/// Refuses a run whose outputs would not fit on the output folder's filesystem, before
/// anything starts (a run that fills the disk fails hours in, and takes the machine's other
/// writers with it).
pub fn check_disk(dir: &Path, exp: &Experiment, mcap: bool) -> Result<(), InputError> {
    let Some(free) = crate::files::free_bytes(dir) else {
        return Ok(());
    };
    disk_verdict(exp, mcap, free)
        .map_err(|why| InputError(format!("--out {}: {why}", dir.display())))
}

/// The outputs' size against `free` bytes.
fn disk_verdict(exp: &Experiment, mcap: bool, free: u64) -> Result<(), String> {
    let per = CSV_BYTES_PER_ROW + if mcap { MCAP_BYTES_PER_ROW } else { 0 };
    let need = (exp.n as u64)
        .saturating_mul(exp.samples as u64)
        .saturating_mul(per);
    if need <= free {
        return Ok(());
    }
    Err(format!(
        "{} robots x {} samples write about {:.1} GB (samples.csv{}); the disk has {:.1} GB free: \
         use fewer robots, a shorter duration_s or a lower rate_hz{}",
        exp.n,
        exp.samples,
        need as f64 / 1e9,
        if mcap { ", run.mcap" } else { "" },
        free as f64 / 1e9,
        if mcap { ", or --no-mcap" } else { "" }
    ))
}

#[cfg(test)]
mod disk_tests {
    use super::*;

    /// Truth: 4 robots x 1885 samples x (400 + 350) bytes = 5.655 MB: refused with 5 MB
    /// free, taken with 6; without the recording 3.016 MB.
    #[test]
    fn the_outputs_must_fit_on_the_disk() {
        let exp = formation::experiment::preset("set1")
            .unwrap()
            .validate()
            .unwrap();
        assert_eq!(exp.n * exp.samples, 4 * 1885);
        let why = disk_verdict(&exp, true, 5_000_000).unwrap_err();
        assert!(
            why.contains("0.0 GB free") && why.contains("--no-mcap"),
            "{why}"
        );
        assert!(disk_verdict(&exp, true, 5_655_000).is_ok());
        assert!(disk_verdict(&exp, true, 5_654_999).is_err());
        assert!(disk_verdict(&exp, false, 3_016_000).is_ok());
        assert!(disk_verdict(&exp, false, 3_015_999).is_err());
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum NoiseArg {
    /// perfect camera: no noise, no drops, no latency
    Off,
    /// the paper's camera as first modelled: 1 mm position and 0.5 deg heading noise
    /// (standard deviations), 1% of robots missing from a frame, one frame of latency,
    /// velocity from the wheel encoders
    Paper,
    /// the lab model (the presets' default): 1.25 mm and 1 deg noise, 1% drops, one frame of
    /// latency, velocity from the camera (positions differenced, 0.04 s low-pass)
    Lab,
}

impl NoiseArg {
    pub fn params(self) -> NoiseParams {
        match self {
            NoiseArg::Off => NoiseParams::OFF,
            NoiseArg::Paper => NoiseParams::PAPER,
            NoiseArg::Lab => NoiseParams::LAB,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            NoiseArg::Off => "off",
            NoiseArg::Paper => "paper",
            NoiseArg::Lab => "lab",
        }
    }
}

/// Where the robots start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum StartArg {
    /// on their slots (the presets' default)
    Slots,
    /// a few centimetres off them (the offsets the numpy peer of the gain search uses)
    Offsets,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    Proposed,
    Tracking,
    Ren,
}

/// The experiment and the overrides of its model.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// A preset (set1, set2, set3, set3-full-ring, ..., set4, set4-scaling, set5,
    /// set5-perturbation, swap, contract; see `supervisor presets`) or a TOML experiment file
    #[arg(long, short = 'e')]
    pub experiment: String,
    /// One topology for the whole run (tree: the path 1-2-..-n; star: robot 1 at the hub)
    #[arg(long, value_parser = topology_kinds())]
    pub topology: Option<String>,
    /// Control law: proposed (eq. 2-4), tracking (eq. 3 only), ren (eq. 43)
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Number of robots (slots respaced evenly; a preset's robots start on them, a file's
    /// extra robots 4 cm off theirs)
    #[arg(long)]
    pub agents: Option<usize>,
    /// Where the robots start: on their slots, or offsets (3-6 cm off them); the experiment's
    /// own initial states without it
    #[arg(long, value_enum)]
    pub start: Option<StartArg>,
    /// The safety filter: on (the experiment's `[safety]`, or its defaults when it has
    /// none) or off; the experiment's own choice without it
    #[arg(long, value_enum)]
    pub safety: Option<SafetyArg>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SafetyArg {
    On,
    Off,
}

impl SafetyArg {
    pub fn name(self) -> &'static str {
        match self {
            SafetyArg::On => "on",
            SafetyArg::Off => "off",
        }
    }
}

/// The experiment and the overrides every experiment-running command takes.
#[derive(Args, Debug, Clone)]
pub struct ExperimentArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Length of the run in seconds (one revolution of the paper's centre: 62.83)
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of the camera noise
    #[arg(long)]
    pub seed: Option<u64>,
    /// Camera model: lab (the presets'), paper, or off (perfect); see `[noise]` in docs/file-formats.md
    #[arg(long, value_enum)]
    pub noise: Option<NoiseArg>,
}

impl ModelArgs {
    /// Where the experiment comes from, for error messages.
    pub fn source(&self) -> String {
        if experiment::preset(&self.experiment).is_some() {
            format!("preset {}", self.experiment)
        } else {
            shown(&self.experiment)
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
                        shown(&self.experiment),
                        names.join(", ")
                    )));
                }
                let text = read_experiment_file(&path)?;
                let mut f = experiment::parse(&text)
                    .map_err(|e| InputError(format!("{}: {e}", shown(&self.experiment))))?;
                if f.name.is_none() {
                    f.name = path
                        .file_stem()
                        .map(|s| formation::limits::name_from_stem(&s.to_string_lossy()));
                }
                f
            }
        };
        if let Some(t) = &self.topology {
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
        match self.safety {
            Some(SafetyArg::On) => {
                f.safety.get_or_insert(formation::safety::SafetyParams::LAB);
            }
            Some(SafetyArg::Off) => f.safety = None,
            None => {}
        }
        // A preset's robots start on their slots, also when --agents respaced them.
        let preset_respaced =
            self.agents.is_some() && experiment::preset(&self.experiment).is_some();
        let start = self.start.or(preset_respaced.then_some(StartArg::Slots));
        if let Some(st) = start {
            f.start_at_slots(st == StartArg::Offsets)
                .map_err(|e| InputError(format!("{} with --start: {e}", self.source())))?;
        }
        Ok(f)
    }
}

impl ExperimentArgs {
    /// Where the experiment comes from, for error messages.
    pub fn source(&self) -> String {
        self.model.source()
    }

    /// The experiment file with the command line's overrides applied (not yet validated).
    pub fn file(&self) -> Result<ExperimentFile, InputError> {
        let mut f = self.model.file()?;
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
            f.noise = nz.params();
        }
        Ok(f)
    }

    /// The default output folder, `out/<name>` and what the command line changed of the
    /// experiment (topology, controller, noise, agents), so that variants do not overwrite
    /// each other: `simulate -e set1 --topology ring` writes to `out/set1-ring`.
    pub fn default_out(&self, exp: &Experiment, suffix: &str) -> PathBuf {
        let mut name = exp.name.clone();
        if let Some(t) = &self.model.topology {
            name.push_str(&format!("-{t}"));
        }
        if self.model.controller.is_some() {
            name.push_str(&format!("-{}", exp.controller.name()));
        }
        if let Some(nz) = self.noise {
            name.push_str(&format!("-noise-{}", nz.name()));
        }
        if let Some(n) = self.model.agents {
            name.push_str(&format!("-n{n}"));
        }
        if let Some(s) = self.model.safety {
            name.push_str(&format!("-safety-{}", s.name()));
        }
        PathBuf::from("out").join(format!("{name}{suffix}"))
    }

    pub fn load(&self) -> Result<(ExperimentFile, Experiment), InputError> {
        validated(self.source(), self.file()?)
    }
}

/// The file and the experiment it validates to, errors naming where it came from.
fn validated(
    source: String,
    f: ExperimentFile,
) -> Result<(ExperimentFile, Experiment), InputError> {
    let e = f
        .validate()
        .map_err(|e| InputError(format!("{source}: {e}")))?;
    Ok((f, e))
}
