//! Watching a run from another machine over Zenoh (cargo feature `remote`; docs/remote.md).
//!
//! The `bridge` process of a run is one more *polled* subscriber of its read-only topics (pose,
//! reference, status, run state): it puts each sample, as the bytes of its documented layout, on
//! the Zenoh key `neuroadaptive/<run>/<topic>` with its type name as the encoding's schema. It
//! opens no iceoryx2 publisher and declares no Zenoh subscriber or queryable, so nothing that
//! arrives over the network can reach the run; its Zenoh access control drops whatever a remote
//! peer puts or declares but subscriptions, so nothing reaches another monitor either. Each sample
//! carries the bridge session's id, which its token names: `monitor --remote` takes only those,
//! into the same view a local monitor shows.
//!
//! The `bridge` program is [`crate::program::bridge`]; the remote monitor's source is
//! `crate::program::monitor::remote_source`. Here, what both sides use:
//!
//! - [`keys`]: the key of each topic, the bridge's liveliness tokens (itself, its id, the run's period), the encodings, the attachment
//! - [`session`]: the Zenoh configuration of either side (a file passes through; the bridge's access control is set over it)
//! - [`drop_oldest`]: the bounded queue between the iceoryx2 side and the network
//! - [`forwarder`]: the bridge's sending half (publishers on a thread of their own)
//! - [`diagnosis`]: why a remote monitor has not reached its bridge

pub mod diagnosis;
pub mod drop_oldest;
pub mod forwarder;
pub mod keys;
pub mod session;
