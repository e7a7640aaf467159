//! Where a monitor's samples come from: the run's own iceoryx2 topics on its machine
//! ([`LocalSource`]) or, from another machine, the run's bridge over Zenoh
//! (`remote::source::RemoteSource`, cargo feature `remote`). Both fill the same
//! [`RunView`], so a remote monitor shows exactly what a local one does; a [`SampleTap`] (the
//! Foxglove server) gets every sample as it came.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::{LogLevel, Node, ZeroCopySend, ipc, set_log_level};

use crate::process::bus::{self, RunName, Subscriber};
use crate::process::cli::Failure;
use crate::view::{Health, NODE_NAME, PoseAges, Presence, RunView, judge, no_run_message};
use crate::wire::samples::{Applied, Command, Pose, Reference, RunState, Status};

/// One sample of any of the run's logged topics, as a source took it in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnySample {
    Pose(Pose),
    Reference(Reference),
    Status(Status),
    RunState(RunState),
    Command(Command),
    Applied(Applied),
}

/// Takes every sample a source delivers, in the order it came.
pub trait SampleTap {
    fn take(&mut self, sample: AnySample);

    /// Called at each refresh of the view (four times a second) with what it shows.
    fn refresh(&mut self, _view: &RunView, _health: &Health) {}

    /// How often the tap wants the samples looked for, when more often than the view's refresh.
    fn poll_every(&self) -> Option<Duration> {
        None
    }
}

/// Which topics a source takes in: those the view shows (pose, reference, status, run state),
/// or every logged one (also command and applied, which only a Foxglove server forwards: the
/// terminal monitor adds no subscriber to the controller's command).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topics {
    Viewed,
    Logged,
}

/// Where the samples a source takes in go: the view, the poses' ages on arrival, and the tap.
pub struct Delivery<'a> {
    pub view: &'a mut RunView,
    pub ages: &'a mut PoseAges,
    pub tap: Option<&'a mut (dyn SampleTap + 'static)>,
}

impl Delivery<'_> {
    fn tap(&mut self, sample: AnySample) {
        if let Some(tap) = self.tap.as_mut() {
            tap.take(sample);
        }
    }

    pub fn pose(&mut self, pose: Pose) {
        self.view.push_pose(pose);
        self.tap(AnySample::Pose(pose));
    }

    /// A pose the transport handed over at `arrived_ns` (CLOCK_MONOTONIC), whose age then counts.
    pub fn pose_arrived(&mut self, pose: Pose, arrived_ns: u64) {
        self.ages.record_arrival(pose.stamp_ns, arrived_ns);
        self.pose(pose);
    }

    pub fn reference(&mut self, reference: Reference) {
        self.view.push_reference(reference);
        self.tap(AnySample::Reference(reference));
    }

    pub fn status(&mut self, status: Status) {
        self.view.push_status(status);
        self.tap(AnySample::Status(status));
    }

    pub fn run_state(&mut self, state: RunState) {
        self.view.push_run_state(state);
        self.tap(AnySample::RunState(state));
    }

    pub fn command(&mut self, command: Command) {
        self.tap(AnySample::Command(command));
    }

    pub fn applied(&mut self, applied: Applied) {
        self.tap(AnySample::Applied(applied));
    }
}

/// A monitor's feed of one run.
pub trait SampleSource {
    /// What the monitor says once attached.
    fn attached_line(&self) -> String;
    /// Why the run has not been reached yet, where the source can tell (remote monitors).
    fn unreached_hint(&mut self) -> Option<String> {
        None
    }
    /// The run's tick period, where the source can tell.
    fn period_s(&self) -> Option<f64> {
        None
    }
    /// What the source knows of the run (name, scenario, seed, period, controller), as names
    /// and values.
    fn description(&self) -> Vec<(String, String)>;
    /// Moves every pending sample into `into`; true when any arrived.
    fn pump(&mut self, into: &mut Delivery) -> Result<bool, Failure>;
    /// Waits up to `timeout`, less when the run state changes (or a signal comes).
    fn wait(&mut self, timeout: Duration) -> Result<(), Failure>;
    /// What a silence of `silent` means (`received_any`: whether a sample ever came).
    fn health(&mut self, silent: Duration, received_any: bool) -> Result<Health, Failure>;
    /// The run's own processes alive now, as (role, pid), where the source can see them (on the
    /// run's machine).
    fn processes(&mut self) -> Result<Option<Vec<(String, u32)>>, Failure> {
        Ok(None)
    }
    /// Leaves the run once it has ended, quietly.
    fn leave(self: Box<Self>);
}

/// The run's topics on this machine, read without taking anything from the loop: polled
/// subscribers (publishers spend nothing on them) and the run state's listener alone, woken once
/// a second and at the end.
pub struct LocalSource {
    run: RunName,
    poses: Subscriber<Pose>,
    references: Subscriber<Reference>,
    statuses: Subscriber<Status>,
    states: Subscriber<RunState>,
    /// With [`Topics::Logged`].
    commands: Option<Subscriber<Command>>,
    applied: Option<Subscriber<Applied>>,
    /// From the services' `period` attribute, which the supervisor wrote from the scenario.
    period_s: Option<f64>,
    _node: Node<ipc::Service>,
}

fn presence(run: &RunName) -> Result<Presence, Failure> {
    let nodes = bus::alive_nodes(run)?;
    Ok(Presence::of(nodes.iter().map(|(name, _)| name.as_str())))
}

/// Whether any process of `run` is alive on this machine (a monitor waiting for the run looks).
pub fn run_is_present(run: &RunName) -> Result<bool, Failure> {
    Ok(presence(run)? != Presence::Absent)
}

impl LocalSource {
    /// Attaches to `run`'s `topics`; an error when no such run is going.
    pub fn open(run: &RunName, topics: Topics) -> Result<Self, Failure> {
        // Look before opening anything: opening a service of a run that is not there creates it.
        if presence(run)? == Presence::Absent {
            return Err(Failure::runtime(no_run_message(
                run.as_str(),
                &bus::runs_going(),
            )));
        }
        let node = bus::node(run, NODE_NAME)?;
        let poses = Subscriber::open_polled(&node, &bus::POSE)?;
        let period_s = poses
            .attribute("period")
            .as_deref()
            .and_then(bus::period_from_attribute);
        let logged = topics == Topics::Logged;
        Ok(LocalSource {
            run: run.clone(),
            poses,
            references: Subscriber::open_polled(&node, &bus::REFERENCE)?,
            statuses: Subscriber::open_polled(&node, &bus::STATUS)?,
            states: Subscriber::open(&node, &bus::RUN_STATE)?,
            commands: logged
                .then(|| Subscriber::open_polled(&node, &bus::COMMAND))
                .transpose()?,
            applied: logged
                .then(|| Subscriber::open_polled(&node, &bus::APPLIED))
                .transpose()?,
            period_s,
            _node: node,
        })
    }
}

/// Hands every pending sample of one topic to `push`; true when there was any.
fn take_all<T: Debug + Copy + ZeroCopySend + 'static>(
    subscriber: &Subscriber<T>,
    mut push: impl FnMut(T),
) -> Result<bool, Failure> {
    let mut any = false;
    while let Some(sample) = subscriber.receive()? {
        push(sample);
        any = true;
    }
    Ok(any)
}

impl SampleSource for LocalSource {
    fn attached_line(&self) -> String {
        format!("attached to run `{}` (read-only)", self.run)
    }

    fn period_s(&self) -> Option<f64> {
        self.period_s
    }

    fn description(&self) -> Vec<(String, String)> {
        // The services' attributes, which the supervisor wrote (bus::RunDescription).
        let mut known = vec![("run".to_string(), self.run.to_string())];
        known.extend(
            ["scenario", "seed", "period", "controller"]
                .into_iter()
                .filter_map(|key| Some((key.to_string(), self.poses.attribute(key)?))),
        );
        known
    }

    fn pump(&mut self, into: &mut Delivery) -> Result<bool, Failure> {
        let poses = take_all(&self.poses, |s| into.pose(s))?;
        let references = take_all(&self.references, |s| into.reference(s))?;
        let statuses = take_all(&self.statuses, |s| into.status(s))?;
        let mut others = false;
        if let Some(commands) = &self.commands {
            others |= take_all(commands, |s| into.command(s))?;
        }
        if let Some(applied) = &self.applied {
            others |= take_all(applied, |s| into.applied(s))?;
        }
        // The run state last: the final state comes after the run's last samples.
        let states = take_all(&self.states, |s| into.run_state(s))?;
        Ok(poses || references || statuses || others || states)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), Failure> {
        Ok(self.states.wait(timeout)?)
    }

    fn health(&mut self, silent: Duration, received_any: bool) -> Result<Health, Failure> {
        judge(silent, received_any, || presence(&self.run))
    }

    fn processes(&mut self) -> Result<Option<Vec<(String, u32)>>, Failure> {
        let nodes = bus::alive_nodes(&self.run)?;
        Ok(Some(
            nodes
                .into_iter()
                .filter(|(name, _)| bus::is_run_process_node(name))
                .collect(),
        ))
    }

    fn leave(self: Box<Self>) {
        // The supervisor clears the run's files once its own processes are gone; a monitor
        // leaving at that moment finds some already removed, which is no cause for a warning.
        set_log_level(LogLevel::Error);
        drop(self);
    }
}
