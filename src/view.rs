//! What the `monitor` shows, with no transport in it: the layer above [`crate::run`] (whose
//! statistics it uses) and below [`crate::process`] (whose sources feed it). Samples go in
//! ([`RunView`]'s `push_*`, from whatever source: iceoryx2 on the run's machine, Zenoh from
//! another, see `program::monitor::source`), the state keeps the latest numbers and the charts'
//! bounded [`history`], and [`screen::render`] draws the full-screen view into any ratatui
//! buffer (a terminal, or a test's buffer).
//!
//! - [`health`]: what the silence of a run means, and the messages the monitor ends with
//! - [`latest`]: the state ([`RunView`]) and its rows of numbers (`--plain` prints them)
//! - [`history`]: per-tick points over the longest chart window, in rings of fixed size
//! - [`series`]: chart points from history, thinned to the columns there are
//! - [`layout`]: where each panel goes for the terminal's size
//! - [`numbers`], [`charts`], [`path`]: the panels
//! - [`screen`]: the whole view, and what the keys change
//! - [`staleness`]: how old the poses are on arrival and on display
//! - [`trail`]: a path so far, thinned to a bound (the Foxglove scene's and the ROS 2 mirror's)

pub mod charts;
pub mod health;
pub mod history;
pub mod latest;
pub mod layout;
pub mod numbers;
pub mod path;
pub mod screen;
pub mod series;
pub mod staleness;
pub mod trail;

pub use health::{
    Health, NODE_NAME, Presence, SILENCE_LIMIT, STARTUP_LIMIT, ending_message, judge,
    no_run_message, vanished_message,
};
pub use latest::{RecentDurations, RunView, WINDOW_NS};
pub use screen::{ViewOptions, render};
pub use staleness::PoseAges;
