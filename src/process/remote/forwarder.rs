//! The bridge's network half: samples taken from iceoryx2 are offered to a [`DropOldest`] queue
//! (never waiting), and a thread of its own puts them on Zenoh, each with the session's id as its
//! attachment (the monitors' check of who put it). A slow or lost network stalls that thread
//! alone; the queue then drops the oldest samples.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;

use super::drop_oldest::DropOldest;
use super::keys::{RemoteTopic, bridge_attachment};
use crate::process::bus::RunName;

/// Samples the queue holds (about three seconds of a 100 Hz run's four topics).
pub const QUEUE_CAPACITY: usize = 1024;

/// One sample on its way: its topic and the bytes of its layout.
struct Outgoing {
    topic: RemoteTopic,
    bytes: Vec<u8>,
}

/// What the bridge sent, for its closing line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Totals {
    pub samples: u64,
    pub bytes: u64,
    /// Dropped oldest-first because the network did not keep up.
    pub dropped: u64,
    /// Puts Zenoh refused.
    pub failed: u64,
    /// Still queued when the bridge ended (the link was blocked).
    pub unsent: u64,
}

impl Totals {
    pub fn line(&self) -> String {
        format!(
            "forwarded {} sample(s), {} payload byte(s); {} dropped (network too slow), {} failed, {} unsent at the end",
            self.samples, self.bytes, self.dropped, self.failed, self.unsent
        )
    }
}

/// What the sending thread has done so far.
#[derive(Default)]
struct Sent {
    samples: AtomicU64,
    bytes: AtomicU64,
    failed: AtomicU64,
}

/// The sending half; [`Forwarder::finish`] sends what is queued and returns the totals.
pub struct Forwarder {
    queue: Arc<DropOldest<Outgoing>>,
    sent: Arc<Sent>,
    sender: JoinHandle<()>,
}

impl Forwarder {
    /// Declares a publisher per topic of `run` on `session` and starts the sending thread,
    /// which puts every sample with the session's id attached.
    pub fn start(session: &zenoh::Session, run: &RunName) -> Result<Self, String> {
        let mut publishers = HashMap::new();
        for topic in RemoteTopic::ALL {
            let key = topic.key(run);
            let publisher = session
                .declare_publisher(key.clone())
                .encoding(topic.encoding())
                // Waits for a slow link rather than dropping the newest: the queue in front
                // drops the oldest instead.
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(|e| format!("declaring the Zenoh publisher {key}: {e}"))?;
            publishers.insert(topic, publisher);
        }
        let attachment = bridge_attachment(&session.zid());
        let queue = Arc::new(DropOldest::new(QUEUE_CAPACITY));
        let sent = Arc::new(Sent::default());
        let sender = {
            let (queue, sent) = (queue.clone(), sent.clone());
            std::thread::Builder::new()
                .name("zenoh-sender".into())
                .spawn(move || send_until_closed(&queue, &publishers, &attachment, &sent))
                .map_err(|e| format!("starting the sending thread: {e}"))?
        };
        Ok(Forwarder {
            queue,
            sent,
            sender,
        })
    }

    /// Queues one sample's bytes for sending; never waits for the network.
    pub fn offer(&self, topic: RemoteTopic, bytes: &[u8]) {
        self.queue.push(Outgoing {
            topic,
            bytes: bytes.to_vec(),
        });
    }

    /// Sends what is still queued, giving the link at most `limit` (a blocked one gets no
    /// more: the process is ending), and returns the totals.
    pub fn finish(self, limit: Duration) -> Totals {
        self.queue.close();
        let until = Instant::now() + limit;
        while !self.sender.is_finished() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        if self.sender.is_finished() {
            let _ = self.sender.join();
        }
        let count = |counter: &AtomicU64| counter.load(Ordering::Relaxed);
        Totals {
            samples: count(&self.sent.samples),
            bytes: count(&self.sent.bytes),
            dropped: self.queue.dropped(),
            failed: count(&self.sent.failed),
            unsent: self.queue.len() as u64,
        }
    }
}

/// Puts the queued samples one by one, oldest first, each with `attachment`: while a put waits
/// for a slow link, the rest stay in the queue, where the oldest give way to new ones.
fn send_until_closed(
    queue: &DropOldest<Outgoing>,
    publishers: &HashMap<RemoteTopic, Publisher<'static>>,
    attachment: &ZBytes,
    sent: &Sent,
) {
    while let Some(item) = queue.next() {
        let put = publishers[&item.topic]
            .put(item.bytes.as_slice())
            .attachment(attachment.clone());
        match put.wait() {
            Ok(()) => {
                sent.samples.fetch_add(1, Ordering::Relaxed);
                sent.bytes
                    .fetch_add(item.bytes.len() as u64, Ordering::Relaxed);
            }
            Err(_) => {
                sent.failed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}
