//! The bridge's network half: samples taken from iceoryx2 are offered to a [`DropOldest`] queue
//! (never waiting), and a thread of its own puts them on Zenoh. A slow or lost network stalls
//! that thread alone; the queue then drops the oldest samples.

use std::collections::HashMap;
use std::sync::Arc;
use std::thread::JoinHandle;

use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;

use super::drop_oldest::DropOldest;
use super::keys::RemoteTopic;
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
}

impl Totals {
    pub fn line(&self) -> String {
        format!(
            "forwarded {} sample(s), {} payload byte(s); {} dropped (network too slow), {} failed",
            self.samples, self.bytes, self.dropped, self.failed
        )
    }
}

/// The sending half; [`Forwarder::finish`] sends what is queued and returns the totals.
pub struct Forwarder {
    queue: Arc<DropOldest<Outgoing>>,
    sender: JoinHandle<Totals>,
}

impl Forwarder {
    /// Declares a publisher per topic of `run` on `session` and starts the sending thread.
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
        let queue = Arc::new(DropOldest::new(QUEUE_CAPACITY));
        let sender = {
            let queue = queue.clone();
            std::thread::Builder::new()
                .name("zenoh-sender".into())
                .spawn(move || send_until_closed(&queue, &publishers))
                .map_err(|e| format!("starting the sending thread: {e}"))?
        };
        Ok(Forwarder { queue, sender })
    }

    /// Queues one sample's bytes for sending; never waits for the network.
    pub fn offer(&self, topic: RemoteTopic, bytes: &[u8]) {
        self.queue.push(Outgoing {
            topic,
            bytes: bytes.to_vec(),
        });
    }

    /// Sends what is still queued, ends the thread and returns what was sent.
    pub fn finish(self) -> Totals {
        self.queue.close();
        let mut totals = self.sender.join().unwrap_or_default();
        totals.dropped = self.queue.dropped();
        totals
    }
}

fn send_until_closed(
    queue: &DropOldest<Outgoing>,
    publishers: &HashMap<RemoteTopic, Publisher<'static>>,
) -> Totals {
    let mut totals = Totals::default();
    while let Some(batch) = queue.take_all() {
        for item in batch {
            match publishers[&item.topic].put(item.bytes.as_slice()).wait() {
                Ok(()) => {
                    totals.samples += 1;
                    totals.bytes += item.bytes.len() as u64;
                }
                Err(_) => totals.failed += 1,
            }
        }
    }
    totals
}
