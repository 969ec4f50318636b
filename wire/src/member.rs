//! The start-up and the end every member process of a domain shares (`agent`, `plant-sim`,
//! `robot-link run`, `vision run`): the options they all take, the domain parsed and the
//! death of the parent armed before anything else, the domain's files removed by the last
//! process to leave, and one rule for the exit status:
//!
//! | status | when |
//! |---|---|
//! | 0 | the run ended in order |
//! | 1 | the process failed while it ran (no plan came, a service broke, a device was lost) |
//! | 2 | it was refused before it took part: a bad argument, or a role another process holds |
//!
//! A refusal is an error of type [`Refused`]; every other error exits 1.

use crate::domain::{remove_domain_leftovers, Domain};
use crate::os::die_with_parent;
use crate::services::Error;
use std::process::ExitCode;
use std::time::Duration;

/// The options every member process of a domain takes.
#[derive(clap::Args, Clone, Debug)]
pub struct MemberArgs {
    /// iceoryx2 domain (isolates independent systems on one machine)
    #[arg(long, default_value = "main")]
    pub domain: String,
    /// Exit when the parent process dies (set by `supervisor run`)
    #[arg(long)]
    pub die_with_parent: bool,
    /// How long to wait for the plan, seconds [default: 30; an agent's: 60]
    #[arg(long, value_name = "S")]
    pub plan_timeout: Option<f64>,
}

impl MemberArgs {
    /// How long to wait for the plan: `--plan-timeout`, else `default_s` seconds. A value
    /// that is not a non-negative number of seconds is refused.
    pub fn plan_timeout(&self, default_s: f64) -> Result<Duration, Refused> {
        let s = self.plan_timeout.unwrap_or(default_s);
        Duration::try_from_secs_f64(s).map_err(|_| {
            Refused(format!(
                "--plan-timeout {s}: a number of seconds, 0 or more"
            ))
        })
    }
}

/// A process refused before it took part (exit status 2): a bad argument, or a role of the
/// domain another process holds. The message says which.
#[derive(Debug)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// The exit status of a process that ended with `result`; an error is printed on stderr as
/// `<process>: <error>`.
pub fn exit_status(process: &str, result: Result<(), Error>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{process}: {e}");
            ExitCode::from(if e.is::<Refused>() { 2 } else { 1 })
        }
    }
}

/// Runs a member process: arms `--die-with-parent`, parses the domain (a bad one is refused),
/// runs `body` in it, then removes the domain's files if this was the last process there
/// (the body has dropped its claims and ports by then), and returns the exit status. `name`
/// is the binary's and `robot` the one robot the process serves, if one: the log's last line
/// (`agent exiting robot=3 ok=true`) and an error's prefix (`agent 3: ...`) say both.
pub fn run_member(
    name: &str,
    robot: Option<usize>,
    args: &MemberArgs,
    body: impl FnOnce(&Domain) -> Result<(), Error>,
) -> ExitCode {
    let who = robot.map_or(name.to_string(), |r| format!("{name} {r}"));
    if args.die_with_parent {
        die_with_parent();
    }
    let domain = match Domain::parse(&args.domain) {
        Ok(d) => d,
        Err(e) => return exit_status(&who, Err(Refused(format!("--domain: {e}")).into())),
    };
    let result = body(&domain);
    match robot {
        Some(r) => tracing::info!(robot = r, ok = result.is_ok(), "{name} exiting"),
        None => tracing::info!(ok = result.is_ok(), "{name} exiting"),
    }
    remove_domain_leftovers(&domain);
    exit_status(&who, result)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the table of the module's documentation.
    #[test]
    fn refusals_exit_2_and_failures_1() {
        let code = |r: Result<(), Error>| format!("{:?}", exit_status("t", r));
        assert_eq!(code(Ok(())), format!("{:?}", ExitCode::SUCCESS));
        assert_eq!(
            code(Err(Refused("taken".into()).into())),
            format!("{:?}", ExitCode::from(2))
        );
        assert_eq!(
            code(Err("no plan arrived".into())),
            format!("{:?}", ExitCode::from(1))
        );
    }

    #[test]
    fn the_plan_timeout_is_checked() {
        let a = |t| MemberArgs {
            domain: "main".into(),
            die_with_parent: false,
            plan_timeout: t,
        };
        assert_eq!(a(None).plan_timeout(60.0).unwrap(), Duration::from_secs(60));
        assert_eq!(
            a(Some(0.2)).plan_timeout(30.0).unwrap(),
            Duration::from_millis(200)
        );
        for bad in [-1.0, f64::NAN, f64::INFINITY, 1e300] {
            assert!(a(Some(bad)).plan_timeout(30.0).is_err(), "{bad}");
        }
    }

    /// Truth: the domain's own rule (`Domain::parse`): a bad name is refused (2) before the
    /// body runs.
    #[test]
    fn a_bad_domain_is_refused_before_the_body_runs() {
        let a = MemberArgs {
            domain: "no/slashes".into(),
            die_with_parent: false,
            plan_timeout: None,
        };
        let mut ran = false;
        let code = run_member("t", None, &a, |_| {
            ran = true;
            Ok(())
        });
        assert!(!ran);
        assert_eq!(format!("{code:?}"), format!("{:?}", ExitCode::from(2)));
    }
}
