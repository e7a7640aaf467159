//! The Zenoh side of a run: which key carries which topic, in which encoding, and the token that
//! says the run's bridge is reachable (docs/protocol.md, "Reading a run over Zenoh").

use zenoh::bytes::{Encoding, ZBytes};
use zenoh::session::ZenohId;

use crate::process::bus::RunName;
use crate::wire::samples::{Applied, Command, Pose, Reference, RunState, Status};
use crate::wire::schema::{Schema, WireSample};

/// First chunk of every key of the project.
pub const ROOT: &str = "neuroadaptive";

/// The topics a bridge forwards, read-only: what a remote monitor shows or serves to Foxglove
/// (never checkpoints or the logger's progress; nothing goes the other way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RemoteTopic {
    Pose,
    Reference,
    Status,
    RunState,
    Command,
    Applied,
}

impl RemoteTopic {
    pub const ALL: [RemoteTopic; 6] = [
        RemoteTopic::Pose,
        RemoteTopic::Reference,
        RemoteTopic::Status,
        RemoteTopic::RunState,
        RemoteTopic::Command,
        RemoteTopic::Applied,
    ];

    /// The sample's schema: its topic, type name and size.
    fn schema(self) -> &'static Schema {
        match self {
            RemoteTopic::Pose => &Pose::SCHEMA,
            RemoteTopic::Reference => &Reference::SCHEMA,
            RemoteTopic::Status => &Status::SCHEMA,
            RemoteTopic::RunState => &RunState::SCHEMA,
            RemoteTopic::Command => &Command::SCHEMA,
            RemoteTopic::Applied => &Applied::SCHEMA,
        }
    }

    /// The last chunk of the topic's key (also the iceoryx2 service's last name part).
    pub fn suffix(self) -> &'static str {
        self.schema().topic
    }

    /// The sample type's name, carried as the encoding's schema.
    pub fn type_name(self) -> &'static str {
        self.schema().type_name
    }

    /// Bytes of one sample.
    pub fn size(self) -> usize {
        self.schema().size
    }

    /// `neuroadaptive/<run>/<topic>`.
    pub fn key(self, run: &RunName) -> String {
        format!("{ROOT}/{run}/{}", self.suffix())
    }

    /// `application/octet-stream` with the type name as schema, e.g.
    /// `application/octet-stream;neuroadaptive.Pose.v1`: a reader checks it before decoding.
    pub fn encoding(self) -> Encoding {
        Encoding::APPLICATION_OCTET_STREAM.with_schema(self.type_name())
    }
}

/// The liveliness token a run's bridge holds while it runs: remote monitors see it come and go
/// with the link.
pub fn bridge_token(run: &RunName) -> String {
    format!("{ROOT}/{run}/bridge")
}

/// The token that names the Zenoh session of the run's bridge:
/// `neuroadaptive/<run>/bridge/<zenoh id>`. Every sample the bridge puts carries the same id,
/// as text, in its attachment ([`bridge_attachment`]).
pub fn bridge_id_token(run: &RunName, id: &ZenohId) -> String {
    format!("{ROOT}/{run}/bridge/{id}")
}

/// The bridge-id tokens of `run` (a key expression).
pub fn bridge_id_tokens(run: &RunName) -> String {
    format!("{ROOT}/{run}/bridge/*")
}

/// The id a bridge-id token names.
pub fn bridge_id_of_token(key: &str) -> Option<ZenohId> {
    key.rsplit_once("/bridge/")?.1.parse().ok()
}

/// The attachment of every sample a bridge of session `id` puts: the id as text.
pub fn bridge_attachment(id: &ZenohId) -> ZBytes {
    ZBytes::from(id.to_string())
}

/// The bridge id an attachment names, if it names one.
pub fn bridge_id_of_attachment(attachment: &ZBytes) -> Option<ZenohId> {
    attachment.try_to_string().ok()?.parse().ok()
}

/// The token that carries the run's tick period: `neuroadaptive/<run>/period/<seconds>`.
pub fn period_token(run: &RunName, period_s: f64) -> String {
    format!("{ROOT}/{run}/period/{period_s}")
}

/// The period tokens of `run` (a key expression).
pub fn period_tokens(run: &RunName) -> String {
    format!("{ROOT}/{run}/period/*")
}

/// The period a period token carries.
pub fn period_of_token(key: &str) -> Option<f64> {
    let (_, seconds) = key.rsplit_once("/period/")?;
    crate::process::bus::parse_period(seconds)
}

/// Every run's bridge token (a key expression).
pub const ANY_BRIDGE_TOKEN: &str = "neuroadaptive/*/bridge";

/// The run a bridge token names (`neuroadaptive/<run>/bridge`).
pub fn run_of_bridge_token(key: &str) -> Option<&str> {
    key.strip_prefix(ROOT)?
        .strip_prefix('/')?
        .strip_suffix("/bridge")
        .filter(|run| !run.is_empty() && !run.contains('/'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_period_token_carries_the_period_and_reads_back() {
        let run = RunName::new("lab").unwrap();
        let token = period_token(&run, 0.02);
        assert_eq!(token, "neuroadaptive/lab/period/0.02");
        assert_eq!(period_of_token(&token), Some(0.02));
        assert_eq!(period_of_token(&period_token(&run, 0.001)), Some(0.001));
        assert_eq!(period_of_token("neuroadaptive/lab/bridge"), None);
        assert_eq!(period_tokens(&run), "neuroadaptive/lab/period/*");
        assert_eq!(run_of_bridge_token("neuroadaptive/lab/bridge"), Some("lab"));
        assert_eq!(run_of_bridge_token("neuroadaptive/lab/period/0.01"), None);
    }

    #[test]
    fn the_bridge_id_reads_back_from_its_token_and_its_attachment() {
        let run = RunName::new("lab").unwrap();
        let id: ZenohId = "38a4829bce9166ee".parse().unwrap();
        let token = bridge_id_token(&run, &id);
        assert_eq!(token, "neuroadaptive/lab/bridge/38a4829bce9166ee");
        assert_eq!(bridge_id_of_token(&token), Some(id));
        assert_eq!(bridge_id_tokens(&run), "neuroadaptive/lab/bridge/*");
        assert_eq!(
            run_of_bridge_token(&token),
            None,
            "not the run's bridge token"
        );
        assert_eq!(bridge_id_of_attachment(&bridge_attachment(&id)), Some(id));
        for other in ["", "not an id", "38a4829bce9166ee0000000000000000ff"] {
            assert_eq!(
                bridge_id_of_attachment(&ZBytes::from(other)),
                None,
                "{other}"
            );
        }
        assert_eq!(
            bridge_id_of_attachment(&ZBytes::from(vec![0xff, 0xfe])),
            None
        );
    }

    #[test]
    fn keys_name_the_run_and_the_topic() {
        let run = RunName::new("lab-3").unwrap();
        let keys: Vec<String> = RemoteTopic::ALL.iter().map(|t| t.key(&run)).collect();
        assert_eq!(
            keys,
            [
                "neuroadaptive/lab-3/pose",
                "neuroadaptive/lab-3/reference",
                "neuroadaptive/lab-3/status",
                "neuroadaptive/lab-3/run_state",
                "neuroadaptive/lab-3/command",
                "neuroadaptive/lab-3/applied"
            ]
        );
        assert_eq!(bridge_token(&run), "neuroadaptive/lab-3/bridge");
        for topic in RemoteTopic::ALL {
            assert!(zenoh::key_expr::KeyExpr::try_from(topic.key(&run)).is_ok());
        }
    }

    #[test]
    fn encodings_carry_the_versioned_type_name() {
        assert_eq!(
            RemoteTopic::Status.encoding().to_string(),
            "application/octet-stream;neuroadaptive.Status.v2"
        );
        assert_eq!(RemoteTopic::Status.size(), std::mem::size_of::<Status>());
        assert_ne!(
            RemoteTopic::Pose.encoding(),
            RemoteTopic::Reference.encoding()
        );
    }
}
