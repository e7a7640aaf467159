//! What failed on the bus: [`BusError`] says what was being done and where, and keeps
//! iceoryx2's own error, typed, as its [`Cause`], so a caller can ask what it was
//! ([`BusError::is_publisher_limit`]) instead of guessing from the text.

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::attribute::AttributeDefinitionError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

use super::PrivacyError;

/// Something on the bus failed: what was being done, on which service, node or run, and
/// iceoryx2's own error as its [`Cause`] (the message shows its `Debug` form: the variant's
/// name, e.g. `ExceedsMaxSupportedPublishers`; `source()` gives it typed).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The run's iceoryx2 configuration: its prefix, or its text for the tools.
    #[error("{part} of run {run}: {error}")]
    RunConfig {
        part: &'static str,
        run: String,
        #[source]
        error: Cause,
    },
    /// A name iceoryx2 does not accept.
    #[error("{kind} {name}: {error}")]
    Name {
        kind: &'static str,
        name: String,
        #[source]
        error: Cause,
    },
    #[error("creating node {node} of run {run}: {error}")]
    CreateNode {
        node: String,
        run: String,
        #[source]
        error: Cause,
    },
    #[error("listing the nodes of run {run}: {error}")]
    ListNodes {
        run: String,
        #[source]
        error: Cause,
    },
    #[error("creating a waitset: {error}")]
    CreateWaitset {
        #[source]
        error: Cause,
    },
    #[error("waiting on a waitset: {error}")]
    WaitOnWaitset {
        #[source]
        error: Cause,
    },
    /// The supervisor creating a service of the run.
    #[error("creating service {service}: {error}")]
    CreateService {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("opening service {service}: {error}")]
    OpenService {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("opening event service {service}: {error}")]
    OpenEventService {
        service: &'static str,
        #[source]
        error: Cause,
    },
    /// A publisher port (refused above all when the service's publishers are all taken).
    #[error("publishing on {service} (at most {max_publishers} publisher(s) per run): {error}")]
    Publish {
        service: &'static str,
        max_publishers: usize,
        #[source]
        error: Cause,
    },
    #[error("subscribing to {service}: {error}")]
    Subscribe {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("notifier of {service}: {error}")]
    Notifier {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("listener of {service}: {error}")]
    Listener {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("loaning on {service}: {error}")]
    Loan {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("sending on {service}: {error}")]
    Send {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("notifying {service}: {error}")]
    Notify {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("receiving on {service}: {error}")]
    Receive {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("waiting on {service}: {error}")]
    Wait {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("attaching {service} to a waitset: {error}")]
    Attach {
        service: &'static str,
        #[source]
        error: Cause,
    },
    #[error("{service} was subscribed without a listener: nothing to attach to a waitset")]
    NoListener { service: &'static str },
    /// A service's attribute (its description, [`RunDescription`](super::RunDescription)).
    #[error("{what}: {error}")]
    Attribute {
        what: String,
        #[source]
        error: Cause,
    },
    /// Cleaning up after dead nodes did not end in time (iceoryx2 waits on a file of the run).
    #[error(
        "cleaning up after the dead processes of run {run} did not end within {seconds} s: \
         iceoryx2 is stuck on a file of the run ({suspect})"
    )]
    Stuck {
        run: String,
        seconds: u64,
        suspect: String,
    },
    /// A transport file or folder of the run that is not this user's own.
    #[error(transparent)]
    Privacy(#[from] PrivacyError),
}

impl BusError {
    /// Whether a publisher was refused because the service's publishers are all taken (another
    /// process of the run holds the port), not for any other reason.
    pub fn is_publisher_limit(&self) -> bool {
        matches!(
            self,
            BusError::Publish {
                error: Cause::PublisherCreate(PublisherCreateError::ExceedsMaxSupportedPublishers),
                ..
            }
        )
    }
}

/// The error iceoryx2 (or the run's configuration text) gave, one variant per kind, shown as
/// its `Debug` form as the messages always had it; `source()` is the error itself.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Cause {
    /// A name, prefix, path or attribute text iceoryx2 does not accept.
    #[error("{0:?}")]
    Text(#[from] SemanticStringError),
    #[error("{0:?}")]
    ServiceName(#[from] ServiceNameError),
    #[error("{0:?}")]
    AttributeDefinition(#[from] AttributeDefinitionError),
    /// Writing the run's configuration as TOML.
    #[error("{0:?}")]
    ConfigText(#[from] toml::ser::Error),
    #[error("{0:?}")]
    NodeCreation(#[from] NodeCreationFailure),
    #[error("{0:?}")]
    NodeList(#[from] NodeListFailure),
    /// The thread that cleans up after dead nodes could not start (the system's message).
    #[error("{0}")]
    Thread(String),
    #[error("{0:?}")]
    WaitSetCreate(#[from] WaitSetCreateError),
    #[error("{0:?}")]
    WaitSetRun(#[from] WaitSetRunError),
    #[error("{0:?}")]
    WaitSetAttachment(#[from] WaitSetAttachmentError),
    #[error("{0:?}")]
    PubSubCreate(#[from] PublishSubscribeCreateError),
    #[error("{0:?}")]
    PubSubOpen(#[from] PublishSubscribeOpenOrCreateError),
    #[error("{0:?}")]
    EventCreate(#[from] EventCreateError),
    #[error("{0:?}")]
    EventOpen(#[from] EventOpenOrCreateError),
    #[error("{0:?}")]
    PublisherCreate(#[from] PublisherCreateError),
    #[error("{0:?}")]
    SubscriberCreate(#[from] SubscriberCreateError),
    #[error("{0:?}")]
    NotifierCreate(#[from] NotifierCreateError),
    #[error("{0:?}")]
    ListenerCreate(#[from] ListenerCreateError),
    #[error("{0:?}")]
    Loan(#[from] LoanError),
    #[error("{0:?}")]
    Send(#[from] SendError),
    #[error("{0:?}")]
    Notify(#[from] NotifierNotifyError),
    #[error("{0:?}")]
    Receive(#[from] ReceiveError),
    #[error("{0:?}")]
    ListenerWait(#[from] ListenerWaitError),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn publishing(error: PublisherCreateError) -> BusError {
        BusError::Publish {
            service: "neuroadaptive/command",
            max_publishers: 1,
            error: error.into(),
        }
    }

    #[test]
    fn only_a_full_service_is_a_publisher_limit() {
        assert!(
            publishing(PublisherCreateError::ExceedsMaxSupportedPublishers).is_publisher_limit()
        );
        let other = publishing(PublisherCreateError::UnableToCreateDataSegment);
        assert!(!other.is_publisher_limit());
        assert_eq!(
            other.to_string(),
            "publishing on neuroadaptive/command (at most 1 publisher(s) per run): UnableToCreateDataSegment"
        );
        let subscribing = BusError::Subscribe {
            service: "neuroadaptive/command",
            error: SubscriberCreateError::ExceedsMaxSupportedSubscribers.into(),
        };
        assert!(!subscribing.is_publisher_limit());
    }

    #[test]
    fn the_cause_is_the_source_and_keeps_the_messages_text() {
        let error = BusError::CreateWaitset {
            error: WaitSetCreateError::InternalError.into(),
        };
        assert_eq!(error.to_string(), "creating a waitset: InternalError");
        let source = std::error::Error::source(&error).expect("a source");
        let cause = source.downcast_ref::<Cause>().expect("the cause");
        assert_eq!(
            cause,
            &Cause::WaitSetCreate(WaitSetCreateError::InternalError)
        );
        let iceoryx2 = std::error::Error::source(cause).expect("iceoryx2's error");
        assert!(iceoryx2.downcast_ref::<WaitSetCreateError>().is_some());
    }
}
