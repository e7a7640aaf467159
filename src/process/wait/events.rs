//! Event waits: the inputs whose events wake a process, attached to one WaitSet. Its timed wait
//! ends on time (select(2), a high-resolution timer), where a listener's own timed wait is
//! rounded up to the kernel's tick (SO_RCVTIMEO: up to 4 ms at HZ = 250).

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::{WaitSet, WaitSetGuard, ZeroCopySend, ipc};

use crate::process::bus::{self, BusError, Subscriber};

/// An input whose events can wake a WaitSet.
pub trait Woken {
    fn attach<'w, 's>(
        &'s self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> Result<WaitSetGuard<'w, 's, ipc::Service>, BusError>;
    /// Consumes its pending wake-ups.
    fn drain_events(&self) -> Result<(), BusError>;
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Woken for Subscriber<T> {
    fn attach<'w, 's>(
        &'s self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> Result<WaitSetGuard<'w, 's, ipc::Service>, BusError> {
        self.attach_to(waitset)
    }

    fn drain_events(&self) -> Result<(), BusError> {
        Subscriber::drain_events(self)
    }
}

/// The inputs that wake a process, attached to its WaitSet while this lives.
pub struct Events<'w, 's> {
    waitset: &'w WaitSet<ipc::Service>,
    inputs: Vec<&'s dyn Woken>,
    _guards: Vec<WaitSetGuard<'w, 's, ipc::Service>>,
}

impl<'w, 's> Events<'w, 's> {
    /// Attaches `inputs` to `waitset` (a [`bus::waitset`]).
    pub fn attach(
        waitset: &'w WaitSet<ipc::Service>,
        inputs: &[&'s dyn Woken],
    ) -> Result<Self, BusError> {
        let guards = inputs
            .iter()
            .map(|input| input.attach(waitset))
            .collect::<Result<_, _>>()?;
        Ok(Events {
            waitset,
            inputs: inputs.to_vec(),
            _guards: guards,
        })
    }

    /// Sleeps until one of the inputs wakes it, `timeout` passes or a signal arrives, then
    /// consumes every input's wake-ups (the caller receives and looks at its stop flag).
    pub(super) fn sleep(&self, timeout: Duration) -> Result<(), BusError> {
        bus::wait_for_wakeup(self.waitset, timeout)?;
        self.inputs
            .iter()
            .try_for_each(|input| input.drain_events())
    }
}
