//! What Foxglove clients send, refused and counted. The server is read-only: it offers no
//! `clientPublish`, so a client's publish (its channel advertised, then its messages) is turned
//! down by the WebSocket server with an error status, as is a frame that is not the protocol's
//! or a subscription to a channel that does not exist; those statuses are counted here, with
//! every write of a parameter. Nothing a client sends reaches the run. Service calls are
//! answered by the server with a failure (it offers no services).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use foxglove::websocket::{
    AnyClient, GetParametersResponder, Parameter, ParameterHandler, ServerListener,
    SetParametersResponder,
};

/// The server's clients and what they sent that was refused.
#[derive(Debug, Default)]
pub struct ClientCounts {
    now: AtomicU64,
    ever: AtomicU64,
    peak: AtomicU64,
    refused: AtomicU64,
}

/// A snapshot of [`ClientCounts`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClientTotals {
    pub now: u64,
    pub ever: u64,
    pub peak: u64,
    pub refused: u64,
}

impl ClientCounts {
    pub fn totals(&self) -> ClientTotals {
        ClientTotals {
            now: self.now.load(Ordering::Relaxed),
            ever: self.ever.load(Ordering::Relaxed),
            peak: self.peak.load(Ordering::Relaxed),
            refused: self.refused.load(Ordering::Relaxed),
        }
    }

    fn refuse(&self) {
        self.refused.fetch_add(1, Ordering::Relaxed);
    }
}

/// The server's listener: counts clients coming and going.
pub struct Gatekeeper {
    pub counts: Arc<ClientCounts>,
}

impl ServerListener for Gatekeeper {
    fn on_client_connect(&self) {
        let now = self.counts.now.fetch_add(1, Ordering::Relaxed) + 1;
        self.counts.ever.fetch_add(1, Ordering::Relaxed);
        self.counts.peak.fetch_max(now, Ordering::Relaxed);
    }

    fn on_client_disconnect(&self) {
        self.counts.now.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The run's read-only parameters: a get answers them, a set is refused (counted) and answered
/// with the values unchanged.
pub struct ReadOnlyParameters {
    pub parameters: Vec<Parameter>,
    pub counts: Arc<ClientCounts>,
}

impl ReadOnlyParameters {
    fn named(&self, names: &[String]) -> Vec<Parameter> {
        self.parameters
            .iter()
            .filter(|p| names.is_empty() || names.contains(&p.name))
            .cloned()
            .collect()
    }
}

impl ParameterHandler for ReadOnlyParameters {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        responder.respond(self.named(&names));
    }

    fn set(
        &self,
        _client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        self.counts.refuse();
        let names: Vec<String> = parameters.into_iter().map(|p| p.name).collect();
        responder.respond(self.named(&names));
    }
}

/// Counts the error statuses the WebSocket server sends its clients (it says each one in a
/// debug event of its own, `Sending error to client ...`): the refusals it makes itself.
pub struct ErrorStatuses {
    pub counts: Arc<ClientCounts>,
}

/// The text the server's error statuses begin with.
const ERROR_STATUS: &str = "Sending error to client";

struct FirstMessage<'a>(&'a mut bool);

impl tracing::field::Visit for FirstMessage<'_> {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            *self.0 = format!("{value:?}").starts_with(ERROR_STATUS);
        }
    }
}

impl tracing::Subscriber for ErrorStatuses {
    fn enabled(&self, metadata: &tracing::Metadata<'_>) -> bool {
        metadata.is_event() && metadata.target().starts_with("foxglove::websocket")
    }

    fn new_span(&self, _span: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }

    fn record(&self, _span: &tracing::span::Id, _values: &tracing::span::Record<'_>) {}

    fn record_follows_from(&self, _span: &tracing::span::Id, _follows: &tracing::span::Id) {}

    fn event(&self, event: &tracing::Event<'_>) {
        let mut refusal = false;
        event.record(&mut FirstMessage(&mut refusal));
        if refusal {
            self.counts.refuse();
        }
    }

    fn enter(&self, _span: &tracing::span::Id) {}

    fn exit(&self, _span: &tracing::span::Id) {}
}
