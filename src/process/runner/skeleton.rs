//! What every runner starts from: its role's node on the bus, its ready line (having applied
//! its real-time profile with `--realtime`), and its waits as its profile sets them.

use std::time::Duration;

use iceoryx2::prelude::{Node, ipc};

use crate::config::{Role, Scenario};
use crate::process::bus;
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::wait::{self, Waiter};

/// One role's process on the bus.
pub struct Skeleton<'s> {
    setup: &'s ProcessSetup,
    role: Role,
    node: Node<ipc::Service>,
}

impl<'s> Skeleton<'s> {
    /// Opens the node of `role` in the run of `setup`.
    pub fn open(setup: &'s ProcessSetup, role: Role) -> Result<Self, Failure> {
        let node = bus::node(&setup.run, role.as_str())?;
        Ok(Skeleton { setup, role, node })
    }

    pub fn setup(&self) -> &'s ProcessSetup {
        self.setup
    }

    pub fn scenario(&self) -> &'s Scenario {
        &self.setup.scenario
    }

    pub fn role(&self) -> Role {
        self.role
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The scenario's period `timing.period_s` in ns.
    pub fn period_ns(&self) -> u64 {
        (self.setup.scenario.timing.period_s * 1e9).round() as u64
    }

    /// Says this process is ready, having applied its real-time profile with `--realtime`.
    pub fn announce_ready(&self) {
        self.setup.announce_ready(self.role.as_str());
    }

    /// With `--realtime`, the role's poll window (`[realtime.<role>] wait = "spin"`); none
    /// without, or with `wait = "event"`.
    pub fn poll_window(&self) -> Option<Duration> {
        let realtime = &self.setup.scenario.realtime;
        self.setup
            .realtime
            .then(|| wait::poll_window_of(realtime, self.role))
            .flatten()
    }

    /// With `--realtime`, `realtime.deadline_spin_us`; zero without.
    pub fn deadline_spin(&self) -> Duration {
        match self.setup.realtime {
            true => wait::deadline_spin_of(&self.setup.scenario.realtime),
            false => Duration::ZERO,
        }
    }

    /// The role's waits: its [`poll_window`](Self::poll_window), and no deadline spin (the
    /// plant adds [`deadline_spin`](Self::deadline_spin)).
    pub fn waiter(&self) -> Waiter {
        Waiter::new(self.poll_window())
    }
}
