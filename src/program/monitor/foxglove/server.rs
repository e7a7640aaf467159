//! The WebSocket server a Foxglove client connects to: one channel per logged sample type, as
//! in `run.mcap` (topic, schema name, JSON Schema, `json` encoding, the sample's stamp as log
//! time), the scene's channels, the run's time broadcast with every pose, and the run's
//! description as read-only parameters. Each client has a queue of its own
//! ([`CLIENT_BACKLOG`] messages): a client that reads too slowly or not at all loses its oldest
//! messages, and neither the loop (the monitor never waits for a client) nor the other clients
//! notice.

use std::net::{Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use foxglove::websocket::{Capability, Parameter};
use foxglove::{Context, RawChannel, Schema, WebSocketServerHandle};

use super::refusals::{ClientCounts, ClientTotals, ErrorStatuses, Gatekeeper, ReadOnlyParameters};
use super::scene::Scene;
use super::subprotocol;
use crate::process::cli::Failure;
use crate::program::monitor::source::{AnySample, SampleTap};
use crate::wire::json;
use crate::wire::samples::{Applied, Command, Pose, Reference, RunState, Status};
use crate::wire::schema::Logged;

/// The address served when none is given: this machine only.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";
/// Messages queued per client before its oldest are dropped: about four seconds of a 100 Hz run.
pub const CLIENT_BACKLOG: usize = 4096;
/// How long the server stays up after the run's final state, so that clients receive it.
const FINAL_GRACE: Duration = Duration::from_millis(500);
/// How long the clients get to take the server's closing frame; a client that has stopped
/// reading would hold a graceful close for ever, and is cut off past this.
const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// The log's channels, one per sample type.
struct LoggedChannels {
    pose: Arc<RawChannel>,
    reference: Arc<RawChannel>,
    status: Arc<RawChannel>,
    run_state: Arc<RawChannel>,
    command: Arc<RawChannel>,
    applied: Arc<RawChannel>,
}

fn logged_channel<S: Logged>(context: &Arc<Context>) -> Result<Arc<RawChannel>, Failure> {
    let schema = serde_json::to_vec(&json::schema::<S>())
        .map_err(|e| Failure::runtime(format!("the schema of {}: {e}", S::CHANNEL)))?;
    context
        .channel_builder(S::CHANNEL)
        .message_encoding("json")
        .schema(Schema::new(S::SCHEMA.type_name, "jsonschema", schema))
        .build_raw()
        .map_err(|e| Failure::runtime(format!("the Foxglove channel {}: {e}", S::CHANNEL)))
}

impl LoggedChannels {
    fn new(context: &Arc<Context>) -> Result<Self, Failure> {
        Ok(LoggedChannels {
            pose: logged_channel::<Pose>(context)?,
            reference: logged_channel::<Reference>(context)?,
            status: logged_channel::<Status>(context)?,
            run_state: logged_channel::<RunState>(context)?,
            command: logged_channel::<Command>(context)?,
            applied: logged_channel::<Applied>(context)?,
        })
    }
}

/// A Foxglove WebSocket server for one run; samples go in through [`SampleTap`].
pub struct FoxgloveServer {
    /// The channels' context: the server holds it weakly, so it lives as long as the server.
    _context: Arc<Context>,
    handle: WebSocketServerHandle,
    address: SocketAddr,
    logged: LoggedChannels,
    scene: Scene,
    counts: Arc<ClientCounts>,
    body: Vec<u8>,
}

impl FoxgloveServer {
    /// Serves on `address` (port 0: one the system picks); `description` (the run's name,
    /// scenario, seed, period, controller) becomes the read-only parameters.
    pub fn start(address: SocketAddr, description: &[(String, String)]) -> Result<Self, Failure> {
        let context = Context::new();
        let counts = Arc::new(ClientCounts::default());
        // The first server of the process counts the WebSocket server's own refusals.
        let _ = tracing::subscriber::set_global_default(ErrorStatuses {
            counts: counts.clone(),
        });
        let logged = LoggedChannels::new(&context)?;
        let scene = Scene::new(&context);
        let parameters = description
            .iter()
            .map(|(name, value)| Parameter::string(name.as_str(), value.as_str()))
            .collect();
        // The SDK's server listens on the loopback, behind the monitor's own listener, which
        // takes the protocol under both its names (see `subprotocol`).
        let handle = context
            .websocket_server()
            .name(concat!("neuroadaptive ", env!("CARGO_PKG_VERSION")))
            .bind(Ipv4Addr::LOCALHOST.to_string(), 0)
            .capabilities([Capability::Time])
            .listener(Arc::new(Gatekeeper {
                counts: counts.clone(),
            }))
            .parameter_handler(Arc::new(ReadOnlyParameters {
                parameters,
                counts: counts.clone(),
            }))
            .message_backlog_size(CLIENT_BACKLOG)
            .start_blocking()
            .map_err(|e| Failure::runtime(format!("serving Foxglove on {address}: {e}")))?;
        let inner = SocketAddr::from((Ipv4Addr::LOCALHOST, handle.port()));
        let address = subprotocol::listen(address, inner)
            .map_err(|e| Failure::runtime(format!("serving Foxglove on {address}: {e}")))?;
        Ok(FoxgloveServer {
            _context: context,
            handle,
            address,
            logged,
            scene,
            counts,
            body: Vec::new(),
        })
    }

    /// The address clients connect to (`ws://` it).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    pub fn clients(&self) -> ClientTotals {
        self.counts.totals()
    }

    fn log<S: Logged>(body: &mut Vec<u8>, channel: &RawChannel, sample: &S) {
        // A sample's message always serialises (numbers, integers and fixed names).
        if json::write_message(sample, body).is_ok() {
            channel.log_with_meta(
                body,
                foxglove::PartialMetadata::with_log_time(sample.stamp_ns()),
            );
        }
    }

    /// Stops serving once the clients had time to receive the last samples; the totals, and
    /// whether clients that did not read were cut off rather than closed gracefully.
    pub fn finish(self) -> (ClientTotals, bool) {
        std::thread::sleep(FINAL_GRACE);
        let totals = self.counts.totals();
        let shutdown = self.handle.stop();
        let (closed, wait) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            shutdown.wait_blocking();
            let _ = closed.send(());
        });
        // Past the grace the waiting thread is left behind: the process ends, and with it the
        // connections.
        let cut_off = wait.recv_timeout(CLOSE_GRACE).is_err();
        (totals, cut_off)
    }
}

impl SampleTap for FoxgloveServer {
    fn take(&mut self, sample: AnySample) {
        let (body, logged) = (&mut self.body, &self.logged);
        match sample {
            AnySample::Pose(pose) => {
                Self::log(body, &logged.pose, &pose);
                self.scene.pose(&pose);
                self.handle.broadcast_time(pose.stamp_ns);
            }
            AnySample::Reference(reference) => {
                Self::log(body, &logged.reference, &reference);
                self.scene.reference(&reference);
            }
            AnySample::Status(status) => Self::log(body, &logged.status, &status),
            AnySample::RunState(state) => Self::log(body, &logged.run_state, &state),
            AnySample::Command(command) => Self::log(body, &logged.command, &command),
            AnySample::Applied(applied) => Self::log(body, &logged.applied, &applied),
        }
    }
}
