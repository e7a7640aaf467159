//! Supervising the process set: starting the four processes (and a bridge for remote monitors) in order, watching and reaping them,
//! restarting or stopping per the scenario's `[supervision]` policy, keeping the controller's
//! latest checkpoint, and adding what only the supervisor knows to `summary.json`. The `supervisor`
//! program is the thin main around it.
//!
//! - [`decision`]: the pure decisions (restart or stop, when the run has ended), unit-tested
//! - [`process_set`]: the children, their start plan, RSS samples and stopping
//! - [`checkpoints`]: the latest checkpoint of weights and P, handed to a restarted controller
//! - [`watch`]: the loop that watches a running set until it ends
//! - [`report`]: the supervisor's fields in `summary.json` and its printed lines
//! - [`run_files`]: the run's iceoryx2 files (stale ones cleared, its own released) and the
//!   folder of a set that never started
//! - [`space`]: room in shared memory and on the folder's disk, checked before a start or a
//!   restart, and the room kept back for the summary
//! - [`supervise`]: a supervised run from its set-up to its ending (the `supervisor` program)
//! - [`watcher`]: what a run can be given to do beside the watch ([`SetWatcher`]); [`soak`]:
//!   the chaos soak as one, from [`chaos`] (`--chaos SEED`, faults injected at moments drawn
//!   from the seed, among them bursts of load from [`load_burst`]) and [`chaos_check`] (the
//!   invariants a soak must leave true, `chaos.json`)

pub mod chaos;
pub mod chaos_check;
pub mod checkpoints;
pub mod decision;
pub mod load_burst;
pub mod process_set;
pub mod report;
pub mod run_files;
pub mod soak;
pub mod space;
pub mod supervise;
pub mod watch;
pub mod watcher;

pub use decision::Ending;
pub use process_set::{ChildPlan, LaunchPlan, ProcessSet, RemoteLink, ResolvedScenario, RoleFlags};
pub use supervise::{SupervisorArgs, supervise};
pub use watch::Watch;
pub use watcher::SetWatcher;
