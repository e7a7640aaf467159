//! One process's place in the ROS 2 graph: a DDS participant on the domain `ROS_DOMAIN_ID`
//! says, one node under a namespace, and its publishers with the QoS ROS users expect of each
//! kind of topic. Pure Rust (`ros2-client` on `rustdds`): no ROS installation is needed to build
//! or run it, and it speaks the DDS wire protocol of ROS 2 Jazzy and Kilted (Fast DDS, Cyclone
//! DDS). Publishing never waits: a reader that does not keep up loses samples, the writer goes
//! on ([`WhenFull::Fail`]). Subscriptions are taken from without waiting; a [`Wakeup`] sleeps
//! until one of them has data (or a timeout), for the slots that wait on a ROS 2 answer.

use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, Gid, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile,
    ReadError, WriteError,
};
use serde::de::DeserializeOwned;

use super::msgs::RosMessage;
use crate::process::cli::Failure;

/// The environment variable that picks the DDS domain, as every ROS 2 program reads it.
pub const DOMAIN_VARIABLE: &str = "ROS_DOMAIN_ID";
/// The largest domain ROS 2 allows (its port mapping has room for no more).
pub const MAX_DOMAIN: u16 = 232;

/// The QoS of a topic, by what it carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// A stream of the latest values (poses, commands): best effort, volatile, the last 5, as
    /// rclpy's `qos_profile_sensor_data`. A late reader gets the next one, never an old one.
    SensorData,
    /// Every message matters (`/diagnostics`, `/tf`): reliable, volatile, the last `depth`.
    Reliable { depth: usize },
    /// The latest one matters to whoever joins later (paths): reliable, transient local, the
    /// last one (ROS's "latched").
    Latched,
}

impl Qos {
    fn profile(self) -> QosProfile {
        let base = QosProfile::publisher_default();
        match self {
            Qos::SensorData => base
                .reliability_best_effort()
                .history(History::KeepLast { depth: 5 }),
            Qos::Reliable { depth } => base
                .reliability_reliable(WhenFull::Fail)
                .history(History::KeepLast { depth }),
            Qos::Latched => base
                .reliability_reliable(WhenFull::Fail)
                .durability(Durability::TransientLocal)
                .history(History::KeepLast { depth: 1 }),
        }
    }

    /// How the docs name it.
    pub fn describe(self) -> String {
        match self {
            Qos::SensorData => "best effort, volatile, keep last 5".into(),
            Qos::Reliable { depth } => format!("reliable, volatile, keep last {depth}"),
            Qos::Latched => "reliable, transient local, keep last 1".into(),
        }
    }
}

/// The domain `ROS_DOMAIN_ID` names (0 when it is unset or empty, as in ROS 2).
pub fn domain_from_environment() -> Result<u16, Failure> {
    match std::env::var(DOMAIN_VARIABLE) {
        Err(std::env::VarError::NotPresent) => Ok(0),
        Err(std::env::VarError::NotUnicode(value)) => Err(Failure::bad_input(format!(
            "{DOMAIN_VARIABLE}={value:?}: not a number"
        ))),
        Ok(text) => domain_id(&text),
    }
}

/// `text` as a ROS 2 domain id (0 to [`MAX_DOMAIN`]; empty is 0).
pub fn domain_id(text: &str) -> Result<u16, Failure> {
    if text.trim().is_empty() {
        return Ok(0);
    }
    text.trim()
        .parse::<u16>()
        .ok()
        .filter(|&domain| domain <= MAX_DOMAIN)
        .ok_or_else(|| {
            Failure::bad_input(format!(
                "{DOMAIN_VARIABLE}={text}: not a ROS 2 domain (a whole number from 0 to {MAX_DOMAIN})"
            ))
        })
}

/// A ROS 2 namespace as a user writes it (`/`, `robot1`, `/lab/robot1`), made absolute; an error
/// naming what is wrong otherwise.
pub fn namespace(text: &str) -> Result<String, Failure> {
    crate::config::ros2::absolute_namespace(text)
        .map_err(|why| Failure::bad_input(format!("--namespace {text}: {why}")))
}

/// `<role>_of_<run>`: a node name for the run's process of a role (a run's name may hold
/// characters a ROS 2 name may not: each run of them becomes one `_`).
pub fn node_name(role: &str, run: &crate::process::bus::RunName) -> String {
    let mut name = format!("{role}_of_");
    for c in run.as_str().chars() {
        match c.is_ascii_alphanumeric() {
            true => name.push(c),
            false if !name.ends_with('_') => name.push('_'),
            false => {}
        }
    }
    name.trim_end_matches('_').to_string()
}

/// Where a program is to join the graph, checked before it does anything else: the domain
/// `ROS_DOMAIN_ID` names and `namespace` made absolute (the monitor's and the supervisor's flags).
pub fn place(namespace_text: &str) -> Result<(u16, String), Failure> {
    Ok((domain_from_environment()?, namespace(namespace_text)?))
}

/// One node in the ROS 2 graph, with its participant.
pub struct Participant {
    node: Node,
    domain: u16,
    /// The participant lives as long as its node.
    _context: Context,
}

fn ros_failure(what: &str, error: impl std::fmt::Debug) -> Failure {
    Failure::runtime(format!("ROS 2: {what}: {error:?}"))
}

impl Participant {
    /// Joins `domain` as the node `name` in `namespace` (absolute, as [`namespace`] gives it).
    pub fn join(domain: u16, namespace: &str, name: &str) -> Result<Participant, Failure> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain))
            .map_err(|e| ros_failure(&format!("joining domain {domain}"), e))?;
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| ros_failure(&format!("the node name {namespace}/{name}"), e))?;
        let node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| ros_failure(&format!("the node {namespace}/{name}"), e))?;
        Ok(Participant {
            node,
            domain,
            _context: context,
        })
    }

    pub fn domain(&self) -> u16 {
        self.domain
    }

    /// The node's namespace (absolute).
    pub fn namespace(&self) -> String {
        self.node.namespace().to_string()
    }

    /// The node's full name (`/namespace/name`).
    pub fn node_name(&self) -> String {
        self.node.fully_qualified_name()
    }

    /// A publisher of `M` on `topic` (relative names are in the node's namespace, absolute
    /// ones, `/tf`, are not).
    pub fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, Failure> {
        let ros_topic = self.topic::<M>(topic, qos)?;
        let writer = self
            .node
            .create_publisher::<M>(&ros_topic, None)
            .map_err(|e| ros_failure(&format!("a publisher on {topic}"), e))?;
        Ok(Publisher { writer, dropped: 0 })
    }

    /// A reader of `topic` (relative to the node's namespace unless it starts with `/`).
    /// `Qos::SensorData` (best effort) takes from reliable and best-effort writers alike.
    pub fn subscription<M: RosMessage + DeserializeOwned + 'static>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, Failure> {
        let ros_topic = self.topic::<M>(topic, qos)?;
        let reader = self
            .node
            .create_subscription::<M>(&ros_topic, None)
            .map_err(|e| ros_failure(&format!("a subscription to {topic}"), e))?;
        Ok(Subscription { reader })
    }

    /// `topic` made absolute in the node's namespace.
    pub fn full_name(&self, topic: &str) -> String {
        match topic.starts_with('/') {
            true => topic.to_string(),
            false => format!("{}/{topic}", self.node.namespace().trim_end_matches('/')),
        }
    }

    fn topic<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<ros2_client::dds::rustdds::Topic, Failure> {
        let full = self.full_name(topic);
        let name =
            Name::parse(&full).map_err(|e| ros_failure(&format!("the topic name {full}"), e))?;
        self.node
            .create_topic(
                &name,
                MessageTypeName::new(M::PACKAGE, M::NAME),
                &qos.profile(),
            )
            .map_err(|e| ros_failure(&format!("the topic {topic}"), e))
    }

    /// Writers on `topic` (relative to the namespace) the participant has discovered.
    pub fn writers_on(&self, topic: &str) -> usize {
        self.node.publisher_count(&self.full_name(topic))
    }

    /// Readers of `topic` (relative to the namespace) the participant has discovered.
    pub fn readers_of(&self, topic: &str) -> usize {
        self.node.subscription_count(&self.full_name(topic))
    }
}

/// What a subscription gave.
#[derive(Debug)]
pub enum Received<M> {
    /// A message, and the writer that sent it.
    Message(M, Gid),
    /// A sample that is not a message of the topic's type (what was wrong).
    Undecodable(String),
}

/// A topic's reader.
pub struct Subscription<M: RosMessage> {
    reader: ros2_client::Subscription<M>,
}

impl<M: RosMessage + DeserializeOwned + 'static> Subscription<M> {
    /// The next sample received, without waiting (None: nothing more now).
    pub fn take(&self) -> Result<Option<Received<M>>, Failure> {
        match self.reader.take() {
            Ok(Some((message, info))) => Ok(Some(Received::Message(message, info.publisher_gid()))),
            Ok(None) => Ok(None),
            Err(ReadError::Deserialization { reason }) => Ok(Some(Received::Undecodable(reason))),
            Err(e) => Err(ros_failure("reading a subscription", e)),
        }
    }
}

/// Sleeps until one of the subscriptions registered with it has data, or a timeout.
pub struct Wakeup {
    poll: mio::Poll,
    events: mio::Events,
}

impl Wakeup {
    pub fn new() -> Result<Self, Failure> {
        Ok(Wakeup {
            poll: mio::Poll::new().map_err(|e| ros_failure("a poll for DDS readers", e))?,
            events: mio::Events::with_capacity(8),
        })
    }

    /// Wakes on data on `subscription`.
    pub fn watch<M: RosMessage + DeserializeOwned + 'static>(
        &self,
        subscription: &mut Subscription<M>,
        token: usize,
    ) -> Result<(), Failure> {
        self.poll
            .registry()
            .register(
                &mut subscription.reader,
                mio::Token(token),
                mio::Interest::READABLE,
            )
            .map_err(|e| ros_failure("watching a DDS reader", e))
    }

    /// Sleeps until a watched subscription has data (or `timeout`). The readiness is an edge:
    /// take from every watched subscription until it gives nothing before sleeping again.
    pub fn sleep(&mut self, timeout: Duration) -> Result<(), Failure> {
        match self.poll.poll(&mut self.events, Some(timeout)) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(()),
            Err(e) => Err(ros_failure("waiting on DDS readers", e)),
        }
    }
}

/// A topic's writer, counting the messages it could not hand to DDS.
pub struct Publisher<M: RosMessage> {
    writer: ros2_client::Publisher<M>,
    dropped: u64,
}

impl<M: RosMessage> Publisher<M> {
    /// Hands `message` to DDS, never waiting: one that cannot go now is dropped and counted.
    pub fn publish(&mut self, message: M) {
        match self.writer.publish(message) {
            Ok(()) => {}
            Err(WriteError::WouldBlock { .. }) | Err(_) => self.dropped += 1,
        }
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_domain_is_a_number_ros_allows() {
        assert_eq!(domain_id("").unwrap(), 0);
        assert_eq!(domain_id(" 42 ").unwrap(), 42);
        assert_eq!(domain_id("232").unwrap(), 232);
        for bad in ["233", "-1", "x", "1.5"] {
            let failure = domain_id(bad).unwrap_err();
            assert!(
                failure
                    .message
                    .starts_with(&format!("ROS_DOMAIN_ID={bad}: not a ROS 2 domain")),
                "{}",
                failure.message
            );
        }
    }

    #[test]
    fn a_bad_namespace_is_refused_naming_the_flag() {
        assert_eq!(namespace("lab/robot_1/").unwrap(), "/lab/robot_1");
        let failure = namespace("a b").unwrap_err();
        assert!(
            failure
                .message
                .starts_with("--namespace a b: not a ROS 2 namespace"),
            "{}",
            failure.message
        );
    }
}
