//! The paper's algorithm (Bugeja & Fabri 2005). Nothing here knows about processes, clocks or files:
//! every module is plain state and pure steps, driven by [`crate::run::sim`] in one process and by
//! the `controller` and `plant` programs across processes.
//!
//! - [`robot`]: kinematics and the discrete error model (eqs 1-7)
//! - [`reference`](mod@reference): the figure of eight (eq 37), one step ahead
//! - [`mlp`], [`networks`]: the sigmoidal MLPs and their Jacobians (eqs 8-27)
//! - [`ekf`]: the weight estimator (eqs 28-32); [`ukf`]: the square-root UKF beyond the paper;
//!   [`estimator`]: the choice between them
//! - [`control`]: the law (eqs 33-36), adaptive and nominal controllers; [`re_entry`]: its
//!   feedback eased after a gap (beyond the paper, whose loop has none)
//! - [`plant`]: the simulated robot with noise and model changes
//! - [`streams`]: the seeded random streams; [`flags`]: the per-tick flag bits

pub mod control;
pub mod ekf;
pub mod estimator;
pub mod flags;
pub mod mlp;
pub mod networks;
pub mod plant;
pub mod re_entry;
pub mod reference;
pub mod robot;
pub mod streams;
pub mod ukf;
