//! The iceoryx2 topology of a run, in one place: run names and their isolation, the services
//! (publish-subscribe plus an event service of the same name for wake-up), their limits, and
//! typed publisher/subscriber pairs. Every process opens the services through these functions,
//! so the settings always match (on open, mismatching settings are an error in iceoryx2).

use std::fmt;
use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::service_name::ServiceNameError;

use crate::config::Role;
use crate::run::run_folder;
pub use crate::run::run_folder::TOOL_CONFIG_FILE;
use crate::wire::samples;
use crate::wire::schema::WireSample;

mod attributes;
mod error;
pub use attributes::{RunDescription, ServiceInfo, parse_period, period_from_attribute};
pub use error::{BusError, Cause};
mod private;
mod sigbus;
pub use private::{PrivacyError, RunFile, SHARED_MEMORY_DIR, current_uid, transport_root_of};

/// The run name `--run` defaults to.
pub const DEFAULT_RUN: &str = "main";

/// Subscribers each topic admits: logger, supervisor, controller/plant/reference, the latency
/// harness and at least 8 monitors.
pub const MAX_SUBSCRIBERS: usize = 16;
/// Nodes a run may have: the four processes, the supervisor, a harness and the monitors.
pub const MAX_NODES: usize = 24;
/// Samples a subscriber can hold before the oldest is overwritten: 10 s of ticks in real time;
/// in lockstep the plant keeps within half of it of the logger (`LOGGER_PROGRESS`).
pub const SUBSCRIBER_BUFFER: usize = 1024;
/// Samples each topic's publisher keeps for a subscriber that connects later: a whole subscriber
/// buffer. Only the logger asks for all of them ([`Subscriber::open_with_backlog`]), so that a
/// restarted logger gets what was published while it was down (10 s of ticks at T = 10 ms);
/// every other subscriber asks for the newest one only.
pub const HISTORY: usize = SUBSCRIBER_BUFFER;
/// The history every subscriber but the logger asks for: the newest sample.
const LATEST_ONLY: usize = 1;
/// The shortest timeout a listener wait can take (the socket's resolution).
const SHORTEST_WAIT: Duration = Duration::from_micros(1);
/// How many ticks a lockstep plant may run ahead of the logger's progress.
pub const LOGGER_WINDOW: u64 = SUBSCRIBER_BUFFER as u64 / 2;

/// A validated run name: 1-40 ASCII letters, digits and '-'. The iceoryx2 prefix of the run is
/// derived from it, and since '_' cannot occur in a name, no run's prefix is a prefix of another's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunName(String);

/// A `--run` name that cannot name a run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "run name `{name}` is not valid: use 1 to 40 ASCII letters, digits and '-', not starting with '-' (it names shared-memory files and is passed on as an argument)"
)]
pub struct InvalidRunName {
    pub name: String,
}

impl RunName {
    pub fn new(name: &str) -> Result<Self, InvalidRunName> {
        let valid = (1..=40).contains(&name.len())
            && !name.starts_with('-')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if valid {
            Ok(RunName(name.to_string()))
        } else {
            Err(InvalidRunName {
                name: name.to_string(),
            })
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Prefix of every iceoryx2 file of this run (shared memory and the root path).
    pub fn prefix(&self) -> String {
        format!("{RUN_PREFIX}{}_", self.0)
    }

    /// The run whose file this is, by its prefix (run names hold no '_').
    fn of_file(file_name: &str) -> Option<RunName> {
        let (name, _) = file_name.strip_prefix(RUN_PREFIX)?.split_once('_')?;
        RunName::new(name).ok()
    }
}

/// What every run's prefix starts with.
const RUN_PREFIX: &str = "na_";

impl fmt::Display for RunName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// An attribute of a service that iceoryx2 refused (`what` names it).
fn bus_error(what: impl fmt::Display, error: impl Into<Cause>) -> BusError {
    BusError::Attribute {
        what: what.to_string(),
        error: error.into(),
    }
}

/// The iceoryx2 configuration of a run: its own prefix, so runs never see each other, and this
/// user's own root path (see [`private`]), so other users see none of them.
pub fn config(run: &RunName) -> Result<Config, BusError> {
    let mut config = Config::default();
    let part = |part: &'static str| {
        move |e: SemanticStringError| BusError::RunConfig {
            part,
            run: run.to_string(),
            error: e.into(),
        }
    };
    config.global.prefix = FileName::new(run.prefix().as_bytes()).map_err(part("prefix"))?;
    let root = format!("{}/", private::transport_root()?.display());
    config
        .global
        .set_root_path(&Path::new(root.as_bytes()).map_err(part("root path"))?);
    Ok(config)
}

/// The run's iceoryx2 configuration as a config file, whole (prefix, root path and every other
/// setting exactly as the processes use them).
pub fn tool_config_text(run: &RunName) -> Result<String, BusError> {
    let settings = toml::to_string(&config(run)?).map_err(|e| BusError::RunConfig {
        part: "config",
        run: run.to_string(),
        error: e.into(),
    })?;
    Ok(format!(
        "# iceoryx2 configuration of run `{run}`, written when the run started. Tools of iceoryx2\n\
         # run in this folder use it: `iox2 service list`, `iox2 service details SERVICE`,\n\
         # `iox2 service hz SERVICE`, `iox2 service subscribe SERVICE`, `iox2 node list`.\n\n{settings}"
    ))
}

/// Writes [`TOOL_CONFIG_FILE`] into the run folder `dir` (its folder is new: a run folder holds
/// no other).
pub fn write_tool_config(run: &RunName, dir: &std::path::Path) -> std::io::Result<()> {
    let path = dir.join(TOOL_CONFIG_FILE);
    let text = tool_config_text(run).map_err(std::io::Error::other)?;
    if let Some(folder) = path.parent() {
        run_folder::create_new_dir(folder)?;
    }
    run_folder::write_file(&path, run_folder::Open::New, &text)
}

/// A node of the run. Signal handling is left to the process (ctrlc): iceoryx2's own handler is
/// off, or it would swallow SIGTERM/SIGINT meant for the process's stop flag (docs/process-set.md).
pub fn node(run: &RunName, name: &str) -> Result<Node<ipc::Service>, BusError> {
    // iceoryx2 warns on stderr when it cleans up after a dead node, which a supervised restart
    // does on purpose; errors still show. IOX2_LOG_LEVEL overrides this.
    set_log_level_from_env_or(LogLevel::Error);
    sigbus::name_sigbus();
    let node_name: NodeName = name
        .try_into()
        .map_err(|e: SemanticStringError| BusError::Name {
            kind: "node name",
            name: name.to_string(),
            error: e.into(),
        })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config(run)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| BusError::CreateNode {
            node: name.to_string(),
            run: run.to_string(),
            error: e.into(),
        })
        .and_then(|node| {
            private::make_private(&run.prefix())?;
            Ok(node)
        })
}

/// A WaitSet that leaves signals to the process.
pub fn waitset() -> Result<WaitSet<ipc::Service>, BusError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| BusError::CreateWaitset { error: e.into() })
}

/// Sleeps until a topic attached to `waitset` wakes it, `timeout` passes or a signal arrives
/// (the caller then drains the topics and checks its stop flag).
pub fn wait_for_wakeup(waitset: &WaitSet<ipc::Service>, timeout: Duration) -> Result<(), BusError> {
    waitset
        .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
        .map(|_| ())
        .map_err(|e| BusError::WaitOnWaitset { error: e.into() })
}

/// How many may publish on a topic: one (the checkpoints, not a topic, take two).
const ONE_PUBLISHER: usize = 1;

/// One topic: its service name, payload type, how many may publish, and what it says about
/// itself to the transport's tools (`iox2 service details`).
pub struct Topic<T> {
    pub name: &'static str,
    pub max_publishers: usize,
    /// What the samples are, who sends them and who reads them.
    pub about: &'static str,
    _payload: std::marker::PhantomData<T>,
}

/// A topic's description is an attribute of its service: longer than iceoryx2 keeps, the run
/// could not create it (checked when the topic's constant is compiled).
const fn assert_fits_an_attribute(about: &str) {
    assert!(
        about.len() <= iceoryx2::constants::MAX_ATTRIBUTE_VALUE_LENGTH,
        "a topic's description is longer than an iceoryx2 attribute"
    );
}

impl<T: WireSample> Topic<T> {
    /// The topic of `T`'s service (`neuroadaptive/<topic>` of its schema).
    const fn new(about: &'static str) -> Self {
        assert_fits_an_attribute(about);
        Topic {
            name: T::SCHEMA.service,
            max_publishers: ONE_PUBLISHER,
            about,
            _payload: std::marker::PhantomData,
        }
    }

    /// A second topic of `T`'s payload under its own service name.
    const fn named(name: &'static str, about: &'static str) -> Self {
        assert_fits_an_attribute(about);
        Topic {
            name,
            max_publishers: ONE_PUBLISHER,
            about,
            _payload: std::marker::PhantomData,
        }
    }

    fn info(&self) -> ServiceInfo {
        ServiceInfo::samples::<T>(self.about)
    }
}

/// q_k from the plant.
pub const POSE: Topic<samples::Pose> = Topic::new(
    "pose q_k of the simulated unicycle (wheeled robot) at the start of tick k; sent by the plant once per tick; read by controller, reference, logger, monitors",
);
/// Reference sample k, one tick ahead, from the reference generator.
pub const REFERENCE: Topic<samples::Reference> = Topic::new(
    "reference sample k of the figure-of-eight to track, eq (37); sent by the reference generator one tick ahead (on pose k-1); read by logger (run.mcap), monitors and programs in the controller slot",
);
/// The reference samples the loop will need, `reference.horizon_ticks` ahead of the newest pose.
pub const REFERENCE_AHEAD: Topic<samples::Reference> = Topic::named(
    "neuroadaptive/reference_ahead",
    "reference samples k+1..k+H ahead of pose k (H = reference.horizon_ticks), same layout as reference, each tick once in order; sent by the reference generator; read by controller, standby and logger, so that a late reference process costs no tick",
);
// The ahead topic's unread samples fit a subscriber's buffer beside a lockstep logger's window.
const _: () = assert!(crate::config::MAX_HORIZON_TICKS + LOGGER_WINDOW < SUBSCRIBER_BUFFER as u64);
/// u_k to the plant: exactly one publisher may command it.
pub const COMMAND: Topic<samples::Command> = Topic::new(
    "command u_k = (v, w) for the robot over [k, k+1); sent by the controller on pose k (exactly one publisher may command the plant); read by plant and logger",
);
/// The controller's report of each tick.
pub const STATUS: Topic<samples::Status> = Topic::new(
    "what the controller computed on tick k: tracking errors, command, EKF state, timings; sent by the controller after each command; read by logger, supervisor, monitors",
);
/// The command the plant applied over each tick's interval (sent without waking anyone).
pub const APPLIED: Topic<samples::Applied> = Topic::new(
    "the command the plant actually applied over [k, k+1): u_k when it came in time, else the held command or the braking step; sent by the plant at the end of each tick, waking nobody; read by the logger",
);
/// The standby controller's u_k, which the plant applies when the controller's is late.
pub const STANDBY_COMMAND: Topic<samples::Command> = Topic::named(
    "neuroadaptive/standby_command",
    "the standby controller's command u_k = (v, w) for [k, k+1), same layout as command; sent by the standby on pose k; the plant applies it only when command k missed its deadline (late_command = standby); the logger logs it (run.mcap)",
);
/// Where the run is (running, finished, ...), from the plant.
pub const RUN_STATE: Topic<samples::RunState> = Topic::new(
    "where the run is: sent by the plant at the start, once a second and at the end; everyone reads it to know when to stop",
);

/// The logger's progress, which paces a lockstep plant.
pub const LOGGER_PROGRESS: Topic<samples::LoggerProgress> = Topic::new(
    "the newest tick the logger has taken in; a lockstep plant keeps within 512 ticks of it so the logger loses no sample",
);

/// Estimator checkpoints from the controller; the supervisor keeps the latest for a restart.
pub const CHECKPOINT: &str = samples::CheckpointHeader::SCHEMA.service;
/// Who may publish checkpoints: the controller, and the supervisor handing one over.
const CHECKPOINT_PUBLISHERS: usize = 2;
/// What the checkpoint service says about itself.
const CHECKPOINT_ABOUT: &str = "estimator checkpoint: the adaptive controller's network weights z and covariance P, every supervision.checkpoint_every_ticks ticks; the supervisor keeps the latest and hands it to a restarted controller";
/// What a checkpoint's payload holds.
const CHECKPOINT_PAYLOAD: &str = "the weights z, then P's upper triangle row by row";

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type CheckpointService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [f64],
    samples::CheckpointHeader,
>;

fn service_name(name: &str) -> Result<ServiceName, BusError> {
    name.try_into()
        .map_err(|e: ServiceNameError| BusError::Name {
            kind: "service name",
            name: name.to_string(),
            error: e.into(),
        })
}

type PubSubBuilder<T> = iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service>;
type EventBuilder = iceoryx2::service::builder::event::Builder<ipc::Service>;
type CheckpointBuilder = iceoryx2::service::builder::publish_subscribe::Builder<
    [f64],
    samples::CheckpointHeader,
    ipc::Service,
>;

/// The settings of a topic's publish-subscribe service (on open, they must match).
fn pubsub_builder<T: Debug + Copy + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    topic: &Topic<T>,
) -> Result<PubSubBuilder<T>, BusError> {
    Ok(node
        .service_builder(&service_name(topic.name)?)
        .publish_subscribe::<T>()
        .max_publishers(topic.max_publishers)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .history_size(HISTORY)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .enable_safe_overflow(true))
}

/// The settings of a topic's event service.
fn event_builder<T>(node: &Node<ipc::Service>, topic: &Topic<T>) -> Result<EventBuilder, BusError> {
    Ok(node
        .service_builder(&service_name(topic.name)?)
        .event()
        .max_notifiers(topic.max_publishers + 1)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES))
}

/// Checkpoints: the controller and the supervisor (re-publishing the latest to a restarted
/// controller) may publish; history 1, so a new subscriber gets the latest at once.
fn checkpoint_builder(node: &Node<ipc::Service>) -> Result<CheckpointBuilder, BusError> {
    Ok(node
        .service_builder(&service_name(CHECKPOINT)?)
        .publish_subscribe::<[f64]>()
        .user_header::<samples::CheckpointHeader>()
        .max_publishers(CHECKPOINT_PUBLISHERS)
        .max_subscribers(4)
        .max_nodes(MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true))
}

fn open_pubsub<T: Debug + Copy + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    topic: &Topic<T>,
) -> Result<PubSub<T>, BusError> {
    pubsub_builder(node, topic)?
        .open_or_create()
        .map_err(|e| BusError::OpenService {
            service: topic.name,
            error: e.into(),
        })
}

fn open_event<T>(node: &Node<ipc::Service>, topic: &Topic<T>) -> Result<EventService, BusError> {
    event_builder(node, topic)?
        .open_or_create()
        .map_err(|e| BusError::OpenEventService {
            service: topic.name,
            error: e.into(),
        })
}

fn open_checkpoint_service(node: &Node<ipc::Service>) -> Result<CheckpointService, BusError> {
    checkpoint_builder(node)?
        .open_or_create()
        .map_err(|e| BusError::OpenService {
            service: CHECKPOINT,
            error: e.into(),
        })
}

/// A service just created with the run's attributes, or, when some other program created it
/// before the run (a tool waiting for it), the existing one opened as it is, without them (then
/// the flag is true).
fn created_or_existing<S, E: Into<Cause>>(
    name: &'static str,
    created: Result<S, E>,
    already_exists: impl FnOnce(&E) -> bool,
    open: impl FnOnce() -> Result<S, BusError>,
) -> Result<(S, bool), BusError> {
    match created {
        Ok(service) => Ok((service, false)),
        Err(e) if already_exists(&e) => Ok((open()?, true)),
        Err(e) => Err(BusError::CreateService {
            service: name,
            error: e.into(),
        }),
    }
}

/// Says (once per service name) that another program created it first.
fn warn_created_elsewhere(name: &str) {
    eprintln!(
        "supervisor: service {name} was created before the run by another program; it carries no description"
    );
}

/// A topic's publish-subscribe and event services, created with the run's attributes.
fn create_topic<T: Debug + WireSample + 'static>(
    node: &Node<ipc::Service>,
    topic: &Topic<T>,
    run: &RunDescription,
) -> Result<(PubSub<T>, EventService), BusError> {
    use iceoryx2::service::builder::event::EventCreateError;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;
    let (pubsub, pubsub_existed) = created_or_existing(
        topic.name,
        pubsub_builder(node, topic)?.create_with_attributes(&run.attributes(&topic.info())?),
        |e| matches!(e, PublishSubscribeCreateError::AlreadyExists),
        || open_pubsub(node, topic),
    )?;
    // The topic's samples and its wake-up events share the name: one warning for both.
    let (event, event_existed) = created_or_existing(
        topic.name,
        event_builder(node, topic)?
            .create_with_attributes(&run.attributes(&ServiceInfo::wake_up(topic.name))?),
        |e| matches!(e, EventCreateError::AlreadyExists),
        || open_event(node, topic),
    )?;
    if pubsub_existed || event_existed {
        warn_created_elsewhere(topic.name);
    }
    Ok((pubsub, event))
}

fn create_checkpoint_service(
    node: &Node<ipc::Service>,
    run: &RunDescription,
) -> Result<CheckpointService, BusError> {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;
    let info =
        ServiceInfo::checkpoints::<samples::CheckpointHeader>(CHECKPOINT_ABOUT, CHECKPOINT_PAYLOAD);
    let (service, existed) = created_or_existing(
        CHECKPOINT,
        checkpoint_builder(node)?.create_with_attributes(&run.attributes(&info)?),
        |e| matches!(e, PublishSubscribeCreateError::AlreadyExists),
        || open_checkpoint_service(node),
    )?;
    if existed {
        warn_created_elsewhere(CHECKPOINT);
    }
    Ok(service)
}

/// Creates every service of the run with its limits and its description: what the supervisor
/// does first.
pub fn create_services(
    node: &Node<ipc::Service>,
    run: &RunDescription,
) -> Result<ServiceHandles, BusError> {
    Ok(ServiceHandles {
        _pose: create_topic(node, &POSE, run)?,
        _reference: create_topic(node, &REFERENCE, run)?,
        _reference_ahead: create_topic(node, &REFERENCE_AHEAD, run)?,
        _command: create_topic(node, &COMMAND, run)?,
        _standby_command: create_topic(node, &STANDBY_COMMAND, run)?,
        _status: create_topic(node, &STATUS, run)?,
        _applied: create_topic(node, &APPLIED, run)?,
        _run_state: create_topic(node, &RUN_STATE, run)?,
        _checkpoint: create_checkpoint_service(node, run)?,
        _logger_progress: create_topic(node, &LOGGER_PROGRESS, run)?,
    })
}

/// Publishes estimator checkpoints of a fixed length.
pub struct CheckpointPublisher {
    publisher: IoxPublisher<ipc::Service, [f64], samples::CheckpointHeader>,
    _service: CheckpointService,
}

impl CheckpointPublisher {
    pub fn open(node: &Node<ipc::Service>, len: usize) -> Result<Self, BusError> {
        let service = open_checkpoint_service(node)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(len)
            .create()
            .map_err(|e| BusError::Publish {
                service: CHECKPOINT,
                max_publishers: CHECKPOINT_PUBLISHERS,
                error: e.into(),
            })?;
        Ok(CheckpointPublisher {
            publisher,
            _service: service,
        })
    }

    pub fn send(&self, header: samples::CheckpointHeader, state: &[f64]) -> Result<(), BusError> {
        let mut sample =
            self.publisher
                .loan_slice_uninit(state.len())
                .map_err(|e| BusError::Loan {
                    service: CHECKPOINT,
                    error: e.into(),
                })?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(state)
            .send()
            .map_err(|e| BusError::Send {
                service: CHECKPOINT,
                error: e.into(),
            })?;
        Ok(())
    }
}

/// Receives estimator checkpoints.
pub struct CheckpointSubscriber {
    subscriber: IoxSubscriber<ipc::Service, [f64], samples::CheckpointHeader>,
    _service: CheckpointService,
}

impl CheckpointSubscriber {
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, BusError> {
        let service = open_checkpoint_service(node)?;
        let subscriber =
            service
                .subscriber_builder()
                .create()
                .map_err(|e| BusError::Subscribe {
                    service: CHECKPOINT,
                    error: e.into(),
                })?;
        Ok(CheckpointSubscriber {
            subscriber,
            _service: service,
        })
    }

    /// Drains what arrived; the newest checkpoint's state goes to `state`, its header is returned.
    pub fn latest(
        &self,
        state: &mut Vec<f64>,
    ) -> Result<Option<samples::CheckpointHeader>, BusError> {
        let mut header = None;
        loop {
            let received = self.subscriber.receive().map_err(|e| BusError::Receive {
                service: CHECKPOINT,
                error: e.into(),
            })?;
            let Some(sample) = received else { break };
            state.clear();
            state.extend_from_slice(sample.payload());
            header = Some(*sample.user_header());
        }
        Ok(header)
    }
}

/// Keeps the run's services alive while held.
pub struct ServiceHandles {
    _pose: (PubSub<samples::Pose>, EventService),
    _reference: (PubSub<samples::Reference>, EventService),
    _reference_ahead: (PubSub<samples::Reference>, EventService),
    _command: (PubSub<samples::Command>, EventService),
    _standby_command: (PubSub<samples::Command>, EventService),
    _status: (PubSub<samples::Status>, EventService),
    _applied: (PubSub<samples::Applied>, EventService),
    _run_state: (PubSub<samples::RunState>, EventService),
    _checkpoint: CheckpointService,
    _logger_progress: (PubSub<samples::LoggerProgress>, EventService),
}

/// Publishes samples of one topic and wakes its listeners.
pub struct Publisher<T: Debug + Copy + ZeroCopySend + 'static> {
    name: &'static str,
    publisher: IoxPublisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    _service: PubSub<T>,
    _event: EventService,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Publisher<T> {
    /// Opens the topic for publishing; fails when its publisher limit is reached.
    pub fn open(node: &Node<ipc::Service>, topic: &Topic<T>) -> Result<Self, BusError> {
        let service = open_pubsub(node, topic)?;
        let event = open_event(node, topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| BusError::Publish {
                service: topic.name,
                max_publishers: topic.max_publishers,
                error: e.into(),
            })?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| BusError::Notifier {
                service: topic.name,
                error: e.into(),
            })?;
        Ok(Publisher {
            name: topic.name,
            publisher,
            notifier,
            _service: service,
            _event: event,
        })
    }

    /// Sends a copy of `sample` and notifies the listeners.
    pub fn send(&self, sample: T) -> Result<(), BusError> {
        self.send_quietly(sample)?;
        self.notify()
    }

    /// Wakes the listeners (a system call per listener).
    pub fn notify(&self) -> Result<(), BusError> {
        self.notifier.notify().map_err(|e| BusError::Notify {
            service: self.name,
            error: e.into(),
        })?;
        Ok(())
    }

    /// Sends a copy of `sample` without waking anyone: subscribers find it when they next look
    /// (a reference published ahead of its tick, read when the pose of that tick wakes them).
    pub fn send_quietly(&self, sample: T) -> Result<(), BusError> {
        self.publisher
            .send_copy(sample)
            .map_err(|e| BusError::Send {
                service: self.name,
                error: e.into(),
            })?;
        Ok(())
    }
}

/// Receives samples of one topic. A subscriber opened with [`Subscriber::open`] has a listener
/// that wakes a waiting process when a sample is published; one opened with
/// [`Subscriber::open_polled`] has none, so publishing never spends time on it: it is for readers
/// that drain on their own timer (the logger and the monitors in real time, the supervisor).
pub struct Subscriber<T: Debug + Copy + ZeroCopySend + 'static> {
    name: &'static str,
    subscriber: IoxSubscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    _service: PubSub<T>,
    _event: EventService,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Subscriber<T> {
    /// Subscribes with a listener: every sample published wakes this process's waits. The first
    /// sample received is the newest one published before (if any).
    pub fn open(node: &Node<ipc::Service>, topic: &Topic<T>) -> Result<Self, BusError> {
        Self::open_with(node, topic, true, LATEST_ONLY)
    }

    /// Subscribes without a listener: the publisher wakes nobody here; `wait` just sleeps.
    pub fn open_polled(node: &Node<ipc::Service>, topic: &Topic<T>) -> Result<Self, BusError> {
        Self::open_with(node, topic, false, LATEST_ONLY)
    }

    /// Subscribes asking for the publisher's whole history: the first samples received are the
    /// last [`HISTORY`] published before (the logger, which a restart must not cost a row); with
    /// a listener when `woken`.
    pub fn open_with_backlog(
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
        woken: bool,
    ) -> Result<Self, BusError> {
        Self::open_with(node, topic, woken, HISTORY)
    }

    /// Subscribes asking for the last `history` samples published before (at most
    /// [`HISTORY`]), with a listener: a restarted controller gets the reference samples ahead
    /// that were sent while it was down.
    pub fn open_with_history(
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
        history: usize,
    ) -> Result<Self, BusError> {
        Self::open_with(node, topic, true, history.min(HISTORY))
    }

    fn open_with(
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
        woken: bool,
        history: usize,
    ) -> Result<Self, BusError> {
        let service = open_pubsub(node, topic)?;
        let event = open_event(node, topic)?;
        let subscriber = service
            .subscriber_builder()
            .history_request(history)
            .create()
            .map_err(|e| BusError::Subscribe {
                service: topic.name,
                error: e.into(),
            })?;
        let listener = if woken {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| BusError::Listener {
                        service: topic.name,
                        error: e.into(),
                    })?,
            )
        } else {
            None
        };
        Ok(Subscriber {
            name: topic.name,
            subscriber,
            listener,
            _service: service,
            _event: event,
        })
    }

    /// The value of the service's attribute `key` (see [`RunDescription`]), if it has one.
    pub fn attribute(&self, key: &str) -> Option<String> {
        let key: iceoryx2::service::attribute::AttributeKey = key.try_into().ok()?;
        let value = self._service.attributes().key_value(&key, 0)?;
        Some(value.to_string())
    }

    /// The next received sample, if any (a copy: the shared-memory slot is released at once).
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample)),
            Ok(None) => Ok(None),
            Err(e) => Err(BusError::Receive {
                service: self.name,
                error: e.into(),
            }),
        }
    }

    /// Consumes pending wake-ups (call after waking, before receiving).
    pub fn drain_events(&self) -> Result<(), BusError> {
        let Some(listener) = &self.listener else {
            return Ok(());
        };
        listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| BusError::Wait {
                service: self.name,
                error: e.into(),
            })
    }

    /// Blocks until a wake-up arrives, `timeout` passes or a signal interrupts the wait,
    /// consuming the wake-ups. A timeout under a microsecond only polls: iceoryx2 hands it to the
    /// socket in whole microseconds, where 0 means "no timeout" — a monitor or a plant whose
    /// next deadline was a few ns away slept until the next sample, forever when none came,
    /// deaf to SIGTERM (the signal restarts the receive). A polled subscriber sleeps for
    /// `timeout`.
    pub fn wait(&self, timeout: Duration) -> Result<(), BusError> {
        if timeout < SHORTEST_WAIT {
            return self.drain_events();
        }
        let Some(listener) = &self.listener else {
            std::thread::sleep(timeout);
            return Ok(());
        };
        match listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(BusError::Wait {
                service: self.name,
                error: e.into(),
            }),
        }
    }

    /// Attaches this topic's wake-ups to `waitset`; they count while the guard lives. A polled
    /// subscriber has none to attach.
    pub fn attach_to<'w, 's>(
        &'s self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> Result<WaitSetGuard<'w, 's, ipc::Service>, BusError> {
        let listener = self
            .listener
            .as_ref()
            .ok_or(BusError::NoListener { service: self.name })?;
        waitset
            .attach_notification(listener)
            .map_err(|e| BusError::Attach {
                service: self.name,
                error: e.into(),
            })
    }
}

/// Nodes of the run that are alive right now, as (name, pid).
pub fn alive_nodes(run: &RunName) -> Result<Vec<(String, u32)>, BusError> {
    let mut alive = Vec::new();
    Node::<ipc::Service>::list(&config(run)?, |state| {
        if let NodeState::Alive(view) = &state
            && let Some(details) = view.details()
        {
            let pid = details.process_id().value() as u32;
            if !is_zombie(pid) {
                alive.push((details.name().to_string(), pid));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::ListNodes {
        run: run.to_string(),
        error: e.into(),
    })?;
    Ok(alive)
}

/// The supervisor's node (and program) name.
pub const SUPERVISOR_NODE: &str = "supervisor";

/// Whether `name` is the node of one of a run's own processes: the supervisor or a role of the
/// set. Only these make a run "running": a monitor, an `iox2` tool or some other program
/// attached under the run's prefix does not.
pub fn is_run_process_node(name: &str) -> bool {
    name == SUPERVISOR_NODE || Role::ALL.iter().any(|role| role.as_str() == name)
}

/// The names of this user's runs going now (a process of the run's own alive), in order: what a
/// monitor of a run that is not there names instead.
pub fn runs_going() -> Vec<String> {
    let names: std::collections::BTreeSet<String> = std::fs::read_dir(SHARED_MEMORY_DIR)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| RunName::of_file(&entry.file_name().to_string_lossy()))
        .map(|run| run.0)
        .collect();
    names
        .into_iter()
        .filter(|name| {
            RunName::new(name)
                .ok()
                .and_then(|run| run_process_nodes(&run).ok())
                .is_some_and(|alive| !alive.is_empty())
        })
        .collect()
}

/// The run's own processes that are alive right now, as (name, pid).
pub fn run_process_nodes(run: &RunName) -> Result<Vec<(String, u32)>, BusError> {
    let mut alive = alive_nodes(run)?;
    alive.retain(|(name, _)| is_run_process_node(name));
    Ok(alive)
}

/// A process that has exited but was not reaped yet (its parent was killed and init has not
/// collected it): iceoryx2 still counts its node as alive, but it will never do anything again.
fn is_zombie(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            stat.rsplit_once(") ")
                .map(|(_, rest)| rest.starts_with('Z'))
        })
        .unwrap_or(false)
}

/// How long cleaning up after dead nodes may take. It takes milliseconds; iceoryx2 waits without
/// end on a damaged node counter (an empty `…global_mgmt` file), deaf to signals.
pub const CLEANUP_DEADLINE: Duration = Duration::from_secs(5);

/// Removes what dead nodes of the run left behind (a process killed with SIGKILL).
/// Returns how many dead nodes were cleaned up. Bounded by [`CLEANUP_DEADLINE`]: past it the
/// work is left to a thread that ends with the process, and the error says which file is
/// suspect.
pub fn cleanup_dead_nodes(run: &RunName) -> Result<usize, BusError> {
    let config = config(run)?;
    let listed = run.clone();
    let (done, result) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("cleanup".into())
        .spawn(move || {
            let mut cleaned = 0;
            let listing = Node::<ipc::Service>::list(&config, |state| {
                if let NodeState::Dead(view) = state
                    && view.try_remove_stale_resources().is_ok()
                {
                    cleaned += 1;
                }
                CallbackProgression::Continue
            });
            let _ = done.send(listing.map(|_| cleaned).map_err(|e| BusError::ListNodes {
                run: listed.to_string(),
                error: e.into(),
            }));
        })
        .map_err(|e| BusError::ListNodes {
            run: run.to_string(),
            error: Cause::Thread(e.to_string()),
        })?;
    result.recv_timeout(CLEANUP_DEADLINE).unwrap_or_else(|_| {
        Err(BusError::Stuck {
            run: run.to_string(),
            seconds: CLEANUP_DEADLINE.as_secs(),
            suspect: private::damaged_node_counter(&run.prefix()),
        })
    })
}

/// Where a run's files are: shared memory, and its user's root path (searched below it).
fn run_file_places() -> Result<[(std::path::PathBuf, bool); 2], BusError> {
    Ok([
        (std::path::PathBuf::from(SHARED_MEMORY_DIR), false),
        (private::transport_root()?, true),
    ])
}

/// Every file of the run in shared memory and under iceoryx2's root path, whoever owns it.
fn run_files(run: &RunName) -> Result<Vec<(std::path::PathBuf, RunFile)>, BusError> {
    let prefix = run.prefix();
    let mut found = Vec::new();
    for (dir, recursive) in run_file_places()? {
        let files = private::prefixed_files(&dir, &prefix, recursive).map_err(|e| {
            BusError::Privacy(PrivacyError::Io {
                path: dir.display().to_string(),
                error: e.to_string(),
            })
        })?;
        found.extend(files.into_iter().map(|file| (dir.clone(), file)));
    }
    Ok(found)
}

/// The paths of every file of the run left in shared memory or under iceoryx2's root path.
pub fn run_file_paths(run: &RunName) -> Result<Vec<String>, BusError> {
    Ok(run_files(run)?
        .into_iter()
        .map(|(_, file)| file.path.display().to_string())
        .collect())
}

/// Deletes every file of the run in shared memory and under iceoryx2's root path, then the
/// folders below the root path that this left empty. Only for a run with no live node left (the
/// supervisor at the very end, or before a restart after SIGKILL). Files of the run's name that
/// another user owns are left alone ([`foreign_run_files`] names them).
pub fn remove_run_files(run: &RunName) -> std::io::Result<usize> {
    let mut removed = 0;
    let mut emptied = Vec::new();
    for (place, file) in run_files(run).map_err(std::io::Error::other)? {
        if !file.is_own() {
            continue;
        }
        match std::fs::remove_file(&file.path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => {
                let message = format!("{}: {e}", file.path.display());
                return Err(std::io::Error::new(e.kind(), message));
            }
        }
        emptied.extend(
            file.path
                .ancestors()
                .skip(1)
                .take_while(|folder| *folder != place)
                .map(std::path::Path::to_path_buf),
        );
    }
    // Deepest first; a folder still in use is not empty and stays.
    emptied.sort_by(|a, b| (b.components().count(), b).cmp(&(a.components().count(), a)));
    emptied.dedup();
    for folder in emptied {
        let _ = std::fs::remove_dir(folder);
    }
    Ok(removed)
}

/// Files under the run's prefix that another user owns: someone else holds the run's name.
pub fn foreign_run_files(run: &RunName) -> Result<Vec<RunFile>, BusError> {
    Ok(run_files(run)?
        .into_iter()
        .map(|(_, file)| file)
        .filter(|file| !file.is_own())
        .collect())
}

/// A run of its own for a unit test (`tag` and the test process's id name it); its files are
/// removed when it is dropped, after a failed assertion too.
#[cfg(test)]
pub(crate) struct TestRun(pub RunName);

#[cfg(test)]
impl TestRun {
    pub(crate) fn new(tag: &str) -> Self {
        TestRun(RunName::new(&format!("{tag}-{}", std::process::id())).expect("a valid tag"))
    }
}

#[cfg(test)]
impl Drop for TestRun {
    fn drop(&mut self) {
        let _ = remove_run_files(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_names_are_checked() {
        assert!(RunName::new("main").is_ok());
        assert!(RunName::new("test-42-abc").is_ok());
        for bad in ["", "a_b", "a.b", "a/b", "spaced name", "é", &"x".repeat(41)] {
            let error = RunName::new(bad).unwrap_err();
            assert_eq!(error.name, bad);
            assert!(error.to_string().contains("not valid"), "{error}");
        }
    }

    #[test]
    fn the_tool_config_file_is_the_runs_own_configuration() {
        let run = RunName::new("tools-7").unwrap();
        let text = tool_config_text(&run).unwrap();
        assert!(text.contains("prefix = \"na_tools-7_\""), "{text}");
        let parsed: Config = toml::from_str(&text).expect("iceoryx2 reads it back");
        assert_eq!(parsed, config(&run).unwrap());
    }

    #[test]
    fn a_second_publisher_is_refused_with_the_service_and_the_limit() {
        let run = TestRun::new("bus-error");
        {
            let node = node(&run.0, SUPERVISOR_NODE).unwrap();
            let _first = Publisher::open(&node, &COMMAND).unwrap();
            let Err(error) = Publisher::open(&node, &COMMAND) else {
                panic!("a second publisher of the command was accepted");
            };
            let BusError::Publish {
                service,
                max_publishers,
                ..
            } = &error
            else {
                panic!("not a publishing error: {error:?}");
            };
            assert_eq!((*service, *max_publishers), (COMMAND.name, 1));
            assert!(error.is_publisher_limit(), "{error:?}");
            assert_eq!(
                error.to_string(),
                "publishing on neuroadaptive/command (at most 1 publisher(s) per run): ExceedsMaxSupportedPublishers"
            );
            let cause = std::error::Error::source(&error).expect("iceoryx2's error");
            assert_eq!(
                cause.downcast_ref::<Cause>(),
                Some(&Cause::PublisherCreate(
                    iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers
                ))
            );
            let polled = Subscriber::open_polled(&node, &COMMAND).unwrap();
            let waitset = waitset().unwrap();
            assert_eq!(
                polled.attach_to(&waitset).err(),
                Some(BusError::NoListener {
                    service: COMMAND.name
                })
            );
        }
    }

    #[test]
    fn every_role_of_the_set_makes_a_run_running() {
        for role in crate::config::Role::ALL {
            assert!(is_run_process_node(role.as_str()), "{role}");
        }
    }

    #[test]
    fn no_run_prefix_is_a_prefix_of_another() {
        let a = RunName::new("a").unwrap().prefix();
        let ab = RunName::new("a-b").unwrap().prefix();
        assert!(!ab.starts_with(&a) && !a.starts_with(&ab));
    }
}
