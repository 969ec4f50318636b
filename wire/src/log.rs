//! Logging, the same in every process: `tracing` to stderr (which `supervisor run` sends to
//! `<out>/logs/<process>.log`), one line per event with its level, the process and the
//! time since it started. The level: `RUST_LOG` if set (`RUST_LOG=debug`,
//! `RUST_LOG=agent=trace`; the children of a run inherit it), else info (the supervisor's
//! own console: warnings), one step up per `-v`, one down per `-q`.

use clap::Args;
use tracing_subscriber::EnvFilter;

/// Every binary's `-v`/`-q` flags: its log level, one step up or down per flag.
#[derive(Args, Clone, Copy, Debug, Default)]
pub struct LogArgs {
    /// More log lines (-v debug, -vv trace); RUST_LOG overrides
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Fewer log lines (-q warnings, -qq errors only)
    #[arg(short, long, action = clap::ArgAction::Count, global = true, conflicts_with = "verbose")]
    pub quiet: u8,
}

impl LogArgs {
    /// The level these flags ask for, from `default` (the levels: error, warn, info, debug,
    /// trace).
    pub fn level(&self, default: &str) -> &'static str {
        const LEVELS: [&str; 5] = ["error", "warn", "info", "debug", "trace"];
        let at = LEVELS.iter().position(|l| *l == default).unwrap_or(2) as i32;
        let i = (at + self.verbose as i32 - self.quiet as i32).clamp(0, 4);
        LEVELS[i as usize]
    }

    /// Starts a process's logging at info (a child of a run: its log is a file).
    pub fn init(&self) {
        self.init_at("info");
    }

    /// Starts the logging at `default` unless the flags or RUST_LOG say otherwise (once; a
    /// second call does nothing).
    pub fn init_at(&self, default: &str) {
        let filter = EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| EnvFilter::new(self.level(default)));
        // SAFETY: isatty(3) on the stderr descriptor.
        let ansi = unsafe { libc::isatty(2) } == 1;
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(ansi)
            .with_timer(tracing_subscriber::fmt::time::uptime())
            .try_init();
    }
}

/// A line of a command's text report: on stdout, or on stderr with `--json` (whose stdout is
/// one JSON document and nothing else). `say!(json, "format", args...)`.
#[macro_export]
macro_rules! say {
    ($json:expr, $($t:tt)*) => {
        if $json {
            eprintln!($($t)*)
        } else {
            println!($($t)*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::LogArgs;

    /// Truth: the rule as the module states it.
    #[test]
    fn each_flag_moves_the_level_one_step() {
        let l = |verbose, quiet| LogArgs { verbose, quiet };
        assert_eq!(l(0, 0).level("info"), "info");
        assert_eq!(l(1, 0).level("info"), "debug");
        assert_eq!(l(5, 0).level("info"), "trace");
        assert_eq!(l(0, 1).level("info"), "warn");
        assert_eq!(l(0, 9).level("info"), "error");
        assert_eq!(l(0, 0).level("warn"), "warn");
        assert_eq!(l(1, 0).level("warn"), "info");
    }
}
