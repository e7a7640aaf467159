//! `monitor --foxglove`: a running set served live over the Foxglove WebSocket protocol, for
//! Foxglove and Lichtblick (docs/foxglove.md). A monitor like the others, read-only: the
//! samples come from a [`crate::program::monitor::source`] (the run's iceoryx2 topics, or its
//! bridge over Zenoh) and go out on the channels `run.mcap` has, with the same schemas and JSON
//! messages ([`crate::wire::json`]), so that one layout reads a live run and its log alike;
//! plus the robot and the reference as poses in a frame, their paths so far and a transform
//! tree, for the 3D panel ([`scene`]).
//!
//! - [`server`]: the WebSocket server, its channels, the run's time and its read-only
//!   parameters.
//! - [`scene`]: the poses, paths and transforms made from the samples.
//! - [`refusals`]: what clients send (publishes, parameter writes, garbage), refused and counted;
//!   nothing a client sends reaches the run.
//! - [`subprotocol`]: the listener in front of the server, which takes the protocol under its
//!   earlier name too (`foxglove.websocket.v1`).

pub mod refusals;
pub mod scene;
pub mod server;
pub mod subprotocol;
