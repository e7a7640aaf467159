//! Zenoh configuration for either side of a remote link. Without a file, each side gets a
//! configuration that talks only to the given endpoint: multicast and gossip scouting off, the
//! monitor listening nowhere, the bridge's pending and open links bounded. With `--zenoh-config
//! FILE` the file is Zenoh's own configuration, passed through (TLS, buffers, ...), and the
//! endpoint of the command line is set over it. Either way the bridge gets its access control
//! ([`BRIDGE_ACCESS_CONTROL`]: egress only), which a file may not set.

use std::path::Path;

use zenoh::{Config, Wait};

use crate::process::cli::Failure;

/// Which side of the link a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The run's bridge: listens on the endpoint.
    Bridge,
    /// A remote monitor: connects to the endpoint, and keeps trying when the link goes.
    Monitor,
}

/// How long a monitor waits before trying the endpoint again, first and at most.
const RETRY_FIRST_MS: u32 = 250;
const RETRY_MAX_MS: u32 = 1000;

/// The bridge's Zenoh access control: egress only. A remote peer may declare subscribers and
/// liveliness subscribers and ask which tokens there are (what a monitor does); everything else
/// it sends is dropped on arrival: puts and deletes (so nothing it puts reaches another
/// monitor), liveliness tokens (so it cannot pass for a bridge), queryables, queries and
/// replies. Out go only the bridge's own puts and tokens, on the project's keys.
pub const BRIDGE_ACCESS_CONTROL: &str = r#"{
  enabled: true,
  default_permission: "deny",
  rules: [
    {
      id: "monitors_read",
      messages: ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
      flows: ["ingress"],
      permission: "allow",
      key_exprs: ["**"],
    },
    {
      id: "bridge_publishes",
      messages: ["put", "liveliness_token"],
      flows: ["egress"],
      permission: "allow",
      key_exprs: ["neuroadaptive/**"],
    },
  ],
  subjects: [{ id: "every_peer" }],
  policies: [{ rules: ["monitors_read", "bridge_publishes"], subjects: ["every_peer"] }],
}"#;

/// The bridge's bounds on links (Zenoh's defaults: 100 pending for 10 s each, 1000 sessions).
/// A link that has not finished its handshake within ACCEPT_TIMEOUT_MS is closed; while
/// ACCEPT_PENDING links are pending, new ones are closed at once; at most MAX_SESSIONS peers
/// are linked at a time, each by one link.
const ACCEPT_TIMEOUT_MS: u32 = 3000;
const ACCEPT_PENDING: u32 = 256;
const MAX_SESSIONS: u32 = 16;

/// The settings of a side when no file is given, as Zenoh configuration keys and JSON5 values.
fn defaults(side: Side) -> Vec<(&'static str, String)> {
    let mut keys = vec![
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ];
    if side == Side::Bridge {
        keys.extend([
            (
                "transport/unicast/accept_timeout",
                ACCEPT_TIMEOUT_MS.to_string(),
            ),
            (
                "transport/unicast/accept_pending",
                ACCEPT_PENDING.to_string(),
            ),
            ("transport/unicast/max_sessions", MAX_SESSIONS.to_string()),
            ("transport/unicast/max_links", "1".into()),
        ]);
    }
    if side == Side::Monitor {
        keys.extend([
            ("listen/endpoints", "[]".to_string()),
            // No time limit and no exit on failure: Zenoh keeps trying in the background (a
            // limit of 0 would try once), and again whenever the link goes.
            ("connect/timeout_ms", "-1".into()),
            ("connect/exit_on_failure", "false".into()),
            (
                "connect/retry",
                format!("{{ period_init_ms: {RETRY_FIRST_MS}, period_max_ms: {RETRY_MAX_MS}, period_increase_factor: 2 }}"),
            ),
        ]);
    }
    keys
}

/// The endpoints a link takes: Zenoh's TCP and TLS links (its others, UDP among them, carry no
/// unicast session a bridge can serve).
const PROTOCOLS: [&str; 2] = ["tcp", "tls"];

/// Checks that `endpoint`, given as `flag`, is `tcp/HOST:PORT` or `tls/HOST:PORT` (Zenoh's
/// `#...` and `?...` suffixes allowed), before Zenoh sees it: its own errors for these name its
/// sources, not the flag.
pub fn check_endpoint(flag: &str, endpoint: &str) -> Result<(), String> {
    let wrong = |why: &str| {
        format!(
            "{flag} {endpoint}: {why}; an endpoint is tcp/HOST:PORT or tls/HOST:PORT (e.g. \
             tcp/127.0.0.1:7447)"
        )
    };
    let (protocol, address) = endpoint
        .split_once('/')
        .ok_or_else(|| wrong("no protocol"))?;
    if !PROTOCOLS.contains(&protocol) {
        return Err(wrong(&format!(
            "`{protocol}` is not a protocol a link takes"
        )));
    }
    let address = address.split(['#', '?']).next().unwrap_or_default();
    let (host, port) = address.rsplit_once(':').ok_or_else(|| wrong("no port"))?;
    if host.is_empty()
        || host
            .trim_start_matches('[')
            .trim_end_matches(']')
            .is_empty()
    {
        return Err(wrong("no host"));
    }
    port.parse::<u16>()
        .map_err(|_| wrong(&format!("`{port}` is not a port (0-65535)")))?;
    Ok(())
}

/// The configuration of `side` for `endpoint` (e.g. `tcp/127.0.0.1:7447`, given as `flag`),
/// from `file` when given. Errors name the flag, the file, the endpoint or the key that was
/// wrong.
pub fn config(
    side: Side,
    flag: &str,
    endpoint: &str,
    file: Option<&Path>,
) -> Result<Config, String> {
    check_endpoint(flag, endpoint)?;
    let mut config = match file {
        Some(path) => {
            let config = Config::from_file(path)
                .map_err(|e| format!("--zenoh-config {}: {e}", path.display()))?;
            if side == Side::Bridge
                && config
                    .get_json("access_control/enabled")
                    .is_ok_and(|enabled| enabled == "true")
            {
                return Err(format!(
                    "--zenoh-config {}: access_control/enabled is true, but the bridge sets its \
                     own access control (egress only, docs/remote.md); remove access_control \
                     from the file",
                    path.display()
                ));
            }
            config
        }
        None => {
            let mut config = Config::default();
            for (key, value) in defaults(side) {
                config
                    .insert_json5(key, &value)
                    .map_err(|e| format!("zenoh configuration {key} = {value}: {e}"))?;
            }
            config
        }
    };
    if side == Side::Bridge {
        config
            .insert_json5("access_control", BRIDGE_ACCESS_CONTROL)
            .map_err(|e| format!("the bridge's access control: {e}"))?;
    }
    let key = match side {
        Side::Bridge => "listen/endpoints",
        Side::Monitor => "connect/endpoints",
    };
    let list = serde_json::to_string(&[endpoint]).unwrap_or_default();
    config
        .insert_json5(key, &list)
        .map_err(|e| format!("endpoint `{endpoint}`: {e} (e.g. tcp/127.0.0.1:7447)"))?;
    Ok(config)
}

/// Opens a session of `side` on `endpoint`: a bad configuration is bad input, an endpoint that
/// cannot be listened on (in use, no such address) a failure. `RUST_LOG` (e.g. `zenoh=debug`)
/// turns Zenoh's own log on, on stderr.
pub fn open(
    side: Side,
    flag: &str,
    endpoint: &str,
    file: Option<&Path>,
) -> Result<zenoh::Session, Failure> {
    let config = config(side, flag, endpoint, file).map_err(Failure::bad_input)?;
    // Zenoh's own log on stderr when asked for, e.g. RUST_LOG=zenoh=debug (silent otherwise).
    zenoh::try_init_log_from_env();
    zenoh::open(config)
        .wait()
        .map_err(|e| Failure::runtime(format!("opening a Zenoh session on {endpoint}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(config: &Config, key: &str) -> String {
        config.get_json(key).unwrap()
    }

    #[test]
    fn without_a_file_each_side_talks_to_the_endpoint_alone() {
        let bridge = config(Side::Bridge, "--remote", "tcp/127.0.0.1:7447", None).unwrap();
        assert_eq!(
            value(&bridge, "listen/endpoints"),
            r#"["tcp/127.0.0.1:7447"]"#
        );
        assert_eq!(value(&bridge, "scouting/multicast/enabled"), "false");
        let monitor = config(Side::Monitor, "--remote", "tcp/10.0.0.2:7447", None).unwrap();
        assert_eq!(
            value(&monitor, "connect/endpoints"),
            r#"["tcp/10.0.0.2:7447"]"#
        );
        assert_eq!(value(&monitor, "listen/endpoints"), "[]");
        assert_eq!(value(&monitor, "scouting/gossip/enabled"), "false");
    }

    #[test]
    fn the_bridge_gets_its_access_control_and_bounded_links_and_zenoh_takes_them() {
        let bridge = config(Side::Bridge, "--remote", "tcp/127.0.0.1:0", None).unwrap();
        assert_eq!(value(&bridge, "access_control/enabled"), "true");
        assert_eq!(
            value(&bridge, "access_control/default_permission"),
            r#""deny""#
        );
        assert_eq!(value(&bridge, "transport/unicast/accept_timeout"), "3000");
        assert_eq!(value(&bridge, "transport/unicast/accept_pending"), "256");
        assert_eq!(value(&bridge, "transport/unicast/max_sessions"), "16");
        let monitor = config(Side::Monitor, "--remote", "tcp/127.0.0.1:9", None).unwrap();
        assert_eq!(value(&monitor, "access_control/enabled"), "false");
        // Zenoh checks the rules when the session opens.
        let session = zenoh::open(bridge).wait().unwrap();
        session.close().wait().unwrap();
    }

    #[test]
    fn a_bridge_file_gets_the_access_control_and_may_not_bring_its_own() {
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain.json5");
        std::fs::write(&plain, r#"{ mode: "peer" }"#).unwrap();
        let bridge = config(Side::Bridge, "--remote", "tcp/127.0.0.1:9", Some(&plain)).unwrap();
        assert_eq!(value(&bridge, "access_control/enabled"), "true");
        // The file's own transport settings are its own.
        assert_eq!(value(&bridge, "transport/unicast/accept_pending"), "100");
        let own = dir.path().join("own-acl.json5");
        std::fs::write(
            &own,
            r#"{ access_control: { enabled: true, default_permission: "allow" } }"#,
        )
        .unwrap();
        let error = config(Side::Bridge, "--remote", "tcp/127.0.0.1:9", Some(&own)).unwrap_err();
        assert!(error.starts_with("--zenoh-config "), "{error}");
        assert!(
            error.contains("own-acl.json5: access_control/enabled is true"),
            "{error}"
        );
        // A monitor's file is its own business.
        let monitor = config(Side::Monitor, "--remote", "tcp/127.0.0.1:9", Some(&own)).unwrap();
        assert_eq!(value(&monitor, "access_control/enabled"), "true");
    }

    #[test]
    fn a_file_passes_through_with_the_endpoint_set() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("z.json5");
        std::fs::write(
            &path,
            r#"{ mode: "client", scouting: { multicast: { enabled: false } } }"#,
        )
        .unwrap();
        let monitor = config(Side::Monitor, "--remote", "tcp/127.0.0.1:9", Some(&path)).unwrap();
        assert_eq!(value(&monitor, "mode"), r#""client""#);
        assert_eq!(
            value(&monitor, "connect/endpoints"),
            r#"["tcp/127.0.0.1:9"]"#
        );
    }

    #[test]
    fn bad_files_and_endpoints_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json5");
        std::fs::write(&path, "{ mode: ").unwrap();
        let error =
            config(Side::Bridge, "--remote", "tcp/127.0.0.1:7447", Some(&path)).unwrap_err();
        assert!(error.contains("bad.json5"), "{error}");
        let missing = config(
            Side::Bridge,
            "--remote",
            "tcp/x:1",
            Some(&dir.path().join("none")),
        )
        .unwrap_err();
        assert!(missing.contains("none"), "{missing}");
        let error = config(Side::Monitor, "--remote", "nonsense", None).unwrap_err();
        assert!(error.contains("nonsense"), "{error}");
    }

    #[test]
    fn an_endpoint_is_checked_before_zenoh_sees_it_and_the_error_names_the_flag() {
        for good in [
            "tcp/127.0.0.1:7447",
            "tls/robot.local:7447",
            "tcp/[::1]:7447",
            "tcp/0.0.0.0:0",
            "tls/robot.local:7447#iface=eth0",
        ] {
            assert_eq!(check_endpoint("--remote", good), Ok(()), "{good}");
        }
        for (bad, why) in [
            ("0.0.0.0:7447", "no protocol"),
            ("udp/127.0.0.1:7447", "`udp` is not a protocol a link takes"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/:7447", "no host"),
            ("tcp/host:99999", "`99999` is not a port"),
        ] {
            let error = check_endpoint("--listen", bad).unwrap_err();
            assert!(
                error.starts_with(&format!("--listen {bad}: {why}")),
                "{error}"
            );
            assert!(error.contains("tcp/HOST:PORT or tls/HOST:PORT"), "{error}");
        }
    }
}
