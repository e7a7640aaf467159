//! Each child's command line, written and read by one typed description per role: the
//! supervisor and the latency harness build a value and turn it into arguments
//! ([`ChildArgs::to_args`]), the role's program parses the same type (`clap::Parser`) and checks
//! what clap cannot (`check`, with the messages of bad input) before it calls its runner. Every
//! line but the monitor's begins `SCENARIO --run NAME [--seed N]` ([`ProcessArgs`]); docs/protocol.md describes
//! what the supervisor gives each child.
//!
//! - [`bridge`] takes `--listen ENDPOINT [--zenoh-config FILE]`
//! - [`monitor`] (the mirror's program, and every monitor's) takes `--run NAME [--wait S] ...
//!   [--ros2 --namespace NS [--supervised]]`: no scenario, its own line
//! - [`logger`] takes `[--out DIR] [--duration S] [--lockstep] [--resume]`
//! - [`controller`] takes `[--echo] [--wall-period-ms MS] [--standby] [--law LAW] [--resume]`
//!   (the standby is the controller with `--standby`); it also starts the controller that the
//!   latency harness measures
//! - [`reference`](mod@reference) takes `[--lockstep]`
//! - [`plant`] takes `[--lockstep [--paced-by-logger]] [--duration S]`

use std::ffi::OsString;

use crate::config::Role;
use crate::process::cli::ProcessArgs;

pub mod bridge;
pub mod controller;
pub mod logger;
pub mod monitor;
pub mod plant;
pub mod reference;

pub use bridge::BridgeArgs;
pub use controller::ControllerArgs;
pub use logger::LoggerArgs;
pub use monitor::MonitorArgs;
pub use plant::PlantArgs;
pub use reference::ReferenceArgs;

/// The flags of one role's program, as its command line is written and parsed.
pub trait ChildArgs: clap::Parser {
    /// The role whose program reads them ([`Role::program`]: the standby's is the controller,
    /// the mirror's the monitor).
    const PROGRAM: Role;

    /// The arguments that parse back to `self`, the scenario first (what follows the program).
    fn to_args(&self) -> Vec<OsString>;
}

/// A command line being written, flag by flag.
struct Argv(Vec<OsString>);

impl Argv {
    /// `SCENARIO --run NAME [--seed N] [--realtime]`: how a child's command line begins.
    fn new(process: &ProcessArgs) -> Self {
        let mut argv = Argv::head(process);
        argv.flag(process.realtime, "--realtime");
        argv
    }

    /// `SCENARIO --run NAME [--seed N]`, for a line that has flags before `--realtime`.
    fn head(process: &ProcessArgs) -> Self {
        let mut argv = Argv(vec![process.config.clone().into()]);
        argv.value("--run", &process.run);
        argv.option("--seed", process.seed.map(|seed| seed.to_string()));
        argv
    }

    fn flag(&mut self, on: bool, name: &str) {
        if on {
            self.0.push(name.into());
        }
    }

    fn value(&mut self, name: &str, value: impl Into<OsString>) {
        self.0.extend([name.into(), value.into()]);
    }

    fn option(&mut self, name: &str, value: Option<impl Into<OsString>>) {
        if let Some(value) = value {
            self.value(name, value);
        }
    }
}

/// `args` parsed as the command line of `T`'s program (the tests' way back from an argv).
#[cfg(test)]
pub(crate) fn parsed<T: ChildArgs>(args: &[OsString]) -> T {
    let program = OsString::from(T::PROGRAM.program());
    T::try_parse_from(std::iter::once(program).chain(args.iter().cloned()))
        .unwrap_or_else(|e| panic!("{} {args:?}: {e}", T::PROGRAM))
}

/// Asserts that the flags `with(process, all)` go to an argv and back unchanged, with none set
/// (`all` false, the common ones their defaults) and with every one set.
#[cfg(test)]
pub(crate) fn assert_round_trips<T: ChildArgs + PartialEq + std::fmt::Debug>(
    with: impl Fn(ProcessArgs, bool) -> T,
) {
    for all in [false, true] {
        let value = with(process(all), all);
        assert_eq!(parsed::<T>(&value.to_args()), value);
    }
}

/// What every role's tests start from: the scenario and run names only, or everything set.
#[cfg(test)]
pub(crate) fn process(all: bool) -> ProcessArgs {
    ProcessArgs {
        config: "runs/x/scenario.toml".into(),
        run: if all {
            "x-1".into()
        } else {
            crate::process::bus::DEFAULT_RUN.into()
        },
        seed: all.then_some(18_446_744_073_709_551_615),
        realtime: all,
    }
}
