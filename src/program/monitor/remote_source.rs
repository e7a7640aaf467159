//! A remote monitor's feed: the run's keys over Zenoh, from its bridge. Each sample's origin is
//! checked first: it must carry the id of a session that holds the run's bridge-id token
//! (`neuroadaptive/<run>/bridge/<id>`); then its encoding and length, before it is decoded (a
//! peer may put anything on a key). The bridge's liveliness token tells when the link is there,
//! lost, and back.

use std::collections::{HashSet, VecDeque};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};
use zenoh::session::ZenohId;

use crate::process::bus::RunName;
use crate::process::cli::Failure;
use crate::process::clock::monotonic_ns;
use crate::process::remote::diagnosis::{Unreached, probe_tcp};
use crate::process::remote::drop_oldest::DropOldest;
use crate::process::remote::keys::{
    ANY_BRIDGE_TOKEN, RemoteTopic, bridge_id_of_attachment, bridge_id_of_token, bridge_id_tokens,
    bridge_token, period_of_token, period_tokens, run_of_bridge_token,
};
use crate::process::remote::session::{self, Side};
use crate::program::monitor::source::{Delivery, SampleSource};
use crate::view::{Health, Presence, judge};
use crate::wire::samples::{Applied, Command, Pose, Reference, RunState, Status, from_bytes};

/// Samples kept between two looks (oldest dropped first): 40 s of a 100 Hz run's four topics,
/// and the monitor looks every 100 ms.
const QUEUE: usize = 16_384;

/// How long a sample whose id is not a bridge's yet waits for that id's token (a bridge's first
/// samples may come before its token does), in ns.
const ORIGIN_GRACE_NS: u64 = 2_000_000_000;

/// Who put a sample, as far as the monitor can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Origin {
    /// A session that holds, or held, the run's bridge-id token.
    Bridge,
    /// A session that has not held it (yet).
    Unknown(ZenohId),
    /// No bridge id attached.
    Unnamed,
}

/// The ids of the sessions that have held the run's bridge-id token while this monitor watched
/// (kept after the token goes: a bridge's last samples may be taken after that).
#[derive(Default)]
struct Bridges(HashSet<ZenohId>);

impl Bridges {
    /// Who put a sample with `attachment`.
    fn origin(&self, attachment: Option<&ZBytes>) -> Origin {
        match attachment.and_then(bridge_id_of_attachment) {
            Some(id) if self.0.contains(&id) => Origin::Bridge,
            Some(id) => Origin::Unknown(id),
            None => Origin::Unnamed,
        }
    }
}

/// A sample as Zenoh handed it over, and when (CLOCK_MONOTONIC ns).
struct Arrival {
    topic: RemoteTopic,
    at_ns: u64,
    sample: Sample,
}

/// Whether the run's bridge is reachable, and since when that is so.
struct Link {
    up: bool,
    ever_up: bool,
    since: Instant,
}

pub struct RemoteSource {
    run: RunName,
    endpoint: String,
    session: zenoh::Session,
    arrivals: Arc<DropOldest<Arrival>>,
    _feeds: Vec<Subscriber<()>>,
    bridge: Subscriber<RingChannelHandler<Sample>>,
    /// The bridge's period token, and the period it carried.
    periods: Subscriber<RingChannelHandler<Sample>>,
    period_s: Option<f64>,
    /// The bridge-id tokens, and the ids they named.
    ids: Subscriber<RingChannelHandler<Sample>>,
    bridges: Bridges,
    /// Samples of ids whose token has not come (yet), oldest first.
    unplaced: VecDeque<Arrival>,
    link: Link,
    /// Topics a sample was refused on already (each is reported once).
    refused_on: HashSet<RemoteTopic>,
    refused: u64,
    /// Samples ignored because the run's bridge did not put them.
    foreign: u64,
}

impl RemoteSource {
    /// Subscribes to `run`'s keys through `endpoint` (returns at once: the link may come later).
    pub fn open(
        run: &RunName,
        endpoint: &str,
        zenoh_config: Option<&Path>,
    ) -> Result<Self, Failure> {
        let session = session::open(Side::Monitor, "--remote", endpoint, zenoh_config)?;
        let watch = |key: String, capacity: usize| {
            session
                .liveliness()
                .declare_subscriber(&key)
                .history(true)
                .with(RingChannel::new(capacity))
                .wait()
                .map_err(|e| Failure::runtime(format!("watching {key}: {e}")))
        };
        // Who the bridge is, before any sample can come.
        let ids = watch(bridge_id_tokens(run), 64)?;
        let bridge = watch(bridge_token(run), 64)?;
        let periods = watch(period_tokens(run), 4)?;
        let arrivals = Arc::new(DropOldest::new(QUEUE));
        let mut feeds = Vec::new();
        for topic in RemoteTopic::ALL {
            let key = topic.key(run);
            let queue = arrivals.clone();
            // Stamped in Zenoh's own thread, as it hands the sample over: the age on arrival.
            let subscriber = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    queue.push(Arrival {
                        topic,
                        at_ns: monotonic_ns(),
                        sample,
                    })
                })
                .wait()
                .map_err(|e| Failure::runtime(format!("subscribing to {key}: {e}")))?;
            feeds.push(subscriber);
        }
        Ok(RemoteSource {
            run: run.clone(),
            endpoint: endpoint.to_string(),
            session,
            arrivals,
            _feeds: feeds,
            bridge,
            periods,
            period_s: None,
            ids,
            bridges: Bridges::default(),
            unplaced: VecDeque::new(),
            link: Link {
                up: false,
                ever_up: false,
                since: Instant::now(),
            },
            refused_on: HashSet::new(),
            refused: 0,
            foreign: 0,
        })
    }

    fn follow_the_link(&mut self) -> Result<(), Failure> {
        while let Some(token) = self.ids.try_recv().map_err(receive_error)? {
            if token.kind() == SampleKind::Put {
                self.bridges
                    .0
                    .extend(bridge_id_of_token(token.key_expr().as_str()));
            }
        }
        while let Some(token) = self.periods.try_recv().map_err(receive_error)? {
            if token.kind() == SampleKind::Put {
                self.period_s = period_of_token(token.key_expr().as_str()).or(self.period_s);
            }
        }
        while let Some(event) = self.bridge.try_recv().map_err(receive_error)? {
            let up = event.kind() == SampleKind::Put;
            if up != self.link.up {
                self.link = Link {
                    up,
                    ever_up: self.link.ever_up || up,
                    since: Instant::now(),
                };
            }
        }
        Ok(())
    }

    /// Decodes one sample of `topic` into `into`; false (and a one-time warning) when it is not
    /// a sample of that topic.
    fn deliver(&mut self, arrival: &Arrival, into: &mut Delivery) -> bool {
        let (topic, sample) = (arrival.topic, &arrival.sample);
        let bytes = sample.payload().to_bytes();
        let delivered = *sample.encoding() == topic.encoding()
            && match topic {
                RemoteTopic::Pose => {
                    from_bytes::<Pose>(&bytes).map(|s| into.pose_arrived(s, arrival.at_ns))
                }
                RemoteTopic::Reference => {
                    from_bytes::<Reference>(&bytes).map(|s| into.reference(s))
                }
                RemoteTopic::Status => from_bytes::<Status>(&bytes).map(|s| into.status(s)),
                RemoteTopic::RunState => from_bytes::<RunState>(&bytes).map(|s| into.run_state(s)),
                RemoteTopic::Command => from_bytes::<Command>(&bytes).map(|s| into.command(s)),
                RemoteTopic::Applied => from_bytes::<Applied>(&bytes).map(|s| into.applied(s)),
            }
            .is_some();
        if !delivered {
            self.refused += 1;
            if self.refused_on.insert(topic) {
                eprintln!(
                    "monitor: ignored a sample on {}: encoding {}, {} byte(s) (expected {}, {} bytes); further ones are counted",
                    sample.key_expr(),
                    sample.encoding(),
                    bytes.len(),
                    topic.encoding(),
                    topic.size()
                );
            }
        }
        delivered
    }
}

impl RemoteSource {
    /// Counts a sample the run's bridge did not put; the first is reported.
    fn ignore_foreign(&mut self, arrival: &Arrival, origin: Origin) {
        self.foreign += 1;
        if self.foreign == 1 {
            let claim = match origin {
                Origin::Unknown(id) => {
                    format!("it names {id}, which holds no bridge token of the run")
                }
                _ => "it names no bridge".to_string(),
            };
            eprintln!(
                "monitor: ignored a sample on {} not put by the run's bridge ({claim}); further ones are counted",
                arrival.sample.key_expr()
            );
        }
    }
}

/// Longest wait for the bridges to answer who they serve (once, when the hint is first needed;
/// a loaded machine answers late).
const BRIDGES_TIMEOUT: Duration = Duration::from_secs(2);

impl RemoteSource {
    /// The runs whose bridges answer on the linked peers.
    fn runs_served(&self) -> Vec<String> {
        let Ok(replies) = self
            .session
            .liveliness()
            .get(ANY_BRIDGE_TOKEN)
            .timeout(BRIDGES_TIMEOUT)
            .wait()
        else {
            return Vec::new();
        };
        let mut runs: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
            .filter_map(|reply| {
                let sample = reply.result().ok()?;
                run_of_bridge_token(sample.key_expr().as_str()).map(String::from)
            })
            .collect();
        runs.sort();
        runs.dedup();
        runs
    }
}

fn receive_error(e: zenoh::Error) -> Failure {
    Failure::runtime(format!("receiving over Zenoh: {e}"))
}

impl SampleSource for RemoteSource {
    fn attached_line(&self) -> String {
        format!(
            "watching run `{}` through its bridge at {} over Zenoh (read-only)",
            self.run, self.endpoint
        )
    }

    /// What the bridge's period token said, once it has come.
    fn period_s(&self) -> Option<f64> {
        self.period_s
    }

    fn description(&self) -> Vec<(String, String)> {
        let mut known = vec![
            ("run".to_string(), self.run.to_string()),
            ("bridge".to_string(), self.endpoint.clone()),
        ];
        if let Some(period) = self.period_s {
            known.push(("period".to_string(), format!("{period} s per tick")));
        }
        known
    }

    fn pump(&mut self, into: &mut Delivery) -> Result<bool, Failure> {
        // The samples first, then the tokens: a token that came before a sample is then known.
        let arrived = self.arrivals.take_ready();
        self.follow_the_link()?;
        let now = monotonic_ns();
        let mut any = false;
        let waiting = std::mem::take(&mut self.unplaced);
        for arrival in waiting.into_iter().chain(arrived) {
            match self.bridges.origin(arrival.sample.attachment()) {
                Origin::Bridge => any |= self.deliver(&arrival, into),
                Origin::Unknown(_)
                    if now.saturating_sub(arrival.at_ns) < ORIGIN_GRACE_NS
                        && self.unplaced.len() < QUEUE =>
                {
                    self.unplaced.push_back(arrival)
                }
                origin => self.ignore_foreign(&arrival, origin),
            }
        }
        Ok(any)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), Failure> {
        std::thread::sleep(timeout);
        Ok(())
    }

    /// Tells apart a bridge serving other runs, nothing listening, and a link refused above
    /// TCP.
    fn unreached_hint(&mut self) -> Option<String> {
        let linked = self.session.info().peers_zid().wait().next().is_some();
        let found = if linked {
            Unreached::OtherRuns(self.runs_served())
        } else {
            probe_tcp(&self.endpoint)?
        };
        Some(found.hint(self.run.as_str(), &self.endpoint))
    }

    fn health(&mut self, silent: Duration, received_any: bool) -> Result<Health, Failure> {
        Ok(match (self.link.up, self.link.ever_up) {
            (false, false) => Health::Connecting(self.link.since.elapsed()),
            (false, true) => Health::LinkLost(self.link.since.elapsed()),
            // The bridge is one of the run's processes: while it is there, so is the run.
            (true, _) => judge(silent, received_any, || {
                Ok::<_, Failure>(Presence::PlantAlive)
            })?,
        })
    }

    fn leave(self: Box<Self>) {
        if self.refused > 0 {
            eprintln!(
                "monitor: {} sample(s) ignored that were not of their key's type",
                self.refused
            );
        }
        let foreign = self.foreign + self.unplaced.len() as u64;
        if foreign > 0 {
            eprintln!("monitor: {foreign} sample(s) ignored that were not put by the run's bridge");
        }
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::remote::keys::bridge_attachment;

    #[test]
    fn only_the_ids_of_bridge_tokens_are_the_bridge() {
        let bridge: ZenohId = "38a4829bce9166ee".parse().unwrap();
        let other: ZenohId = "1234".parse().unwrap();
        let bridges = Bridges(HashSet::from([bridge]));
        assert_eq!(
            bridges.origin(Some(&bridge_attachment(&bridge))),
            Origin::Bridge
        );
        assert_eq!(
            bridges.origin(Some(&bridge_attachment(&other))),
            Origin::Unknown(other)
        );
        assert_eq!(bridges.origin(None), Origin::Unnamed);
        assert_eq!(
            bridges.origin(Some(&ZBytes::from("not an id"))),
            Origin::Unnamed
        );
        assert_eq!(
            Bridges::default().origin(Some(&bridge_attachment(&bridge))),
            Origin::Unknown(bridge)
        );
    }
}
