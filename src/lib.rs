//! Neuro-adaptive trajectory tracking of a unicycle (Bugeja & Fabri, ICINCO 2005): the domain
//! library shared by every process. Nothing here knows about processes, transport or clocks.
//!
//! - [`robot`]: kinematics and the discrete error model (eqs 1-7)
//! - [`reference`]: the figure of eight (eq 37), one step ahead
//! - [`mlp`], [`networks`]: the sigmoidal MLPs and their Jacobians (eqs 8-27)
//! - [`ekf`]: the weight estimator (eqs 28-32)
//! - [`control`]: the law (eqs 33-36), adaptive and nominal controllers
//! - [`plant`]: the simulated robot with noise and model changes
//! - [`sim`]: the whole loop in one process; [`trace`], [`summary`], [`run_folder`]: its record
//! - [`figure`]: `figure.png` (the paper's Figure 1 from a run) and `sweep.png`;
//!   [`mcap_log`]: `run.mcap`, every sample as JSON messages for Foxglove and PlotJuggler
//! - [`monitor_view`]: what the `monitor` process shows (windowed statistics, its text)

pub mod bus;
pub mod cli;
pub mod clock;
pub mod config;
pub mod control;
pub mod ekf;
pub mod figure;
pub mod flags;
pub mod launch;
pub mod mcap_log;
pub mod mlp;
pub mod monitor_view;
pub mod networks;
pub mod pacing;
pub mod pairing;
pub mod plant;
pub mod record;
pub mod reference;
pub mod robot;
pub mod run_folder;
pub mod samples;
pub mod sim;
pub mod stats;
pub mod streams;
pub mod summary;
pub mod trace;
