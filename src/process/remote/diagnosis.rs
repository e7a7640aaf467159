//! Why a remote monitor has not reached its run's bridge: told apart where the monitor can tell.
//! With a Zenoh peer linked, the bridge there serves other runs (or none); with none, a plain TCP
//! connection to the endpoint says whether anything listens there at all, and if something does,
//! the link is refused above TCP (a TLS bridge reached with `tcp/` or the reverse, or a
//! certificate the other side does not accept).

use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Longest wait for the TCP probe.
const PROBE_TIMEOUT: Duration = Duration::from_secs(1);

/// What the monitor found about the link, in order of what it looks at.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unreached {
    /// A peer is linked and a bridge answers, but for other runs (their names) or none.
    OtherRuns(Vec<String>),
    /// Nothing accepts a TCP connection at the endpoint's address.
    NothingListens { address: String, error: String },
    /// The endpoint's host does not resolve, or no route reaches it.
    NotReachable { address: String, error: String },
    /// Something accepts TCP connections there, yet no Zenoh link comes up.
    LinkRefused { address: String, tls: bool },
}

impl Unreached {
    /// The hint the monitor prints, saying what to check.
    pub fn hint(&self, run: &str, endpoint: &str) -> String {
        match self {
            Unreached::OtherRuns(runs) if runs.is_empty() => format!(
                "the link to {endpoint} is up, but it serves no run (is run `{run}` started with --remote there?)"
            ),
            Unreached::OtherRuns(runs) => format!(
                "the link to {endpoint} is up, but its bridge serves {}, not `{run}`: check --run",
                runs.iter()
                    .map(|r| format!("`{r}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Unreached::NothingListens { address, error } => format!(
                "nothing listens at {address} ({error}): check the port, and that the run is started with --remote there"
            ),
            Unreached::NotReachable { address, error } => {
                format!(
                    "{address} cannot be reached ({error}): check the host name and the network"
                )
            }
            Unreached::LinkRefused {
                address,
                tls: false,
            } => format!(
                "{address} accepts connections but no Zenoh link comes up over tcp/: is the bridge on tls/? (RUST_LOG=zenoh=debug tells more)"
            ),
            Unreached::LinkRefused { address, tls: true } => format!(
                "{address} accepts connections but the TLS link does not come up: check the CA and this monitor's certificate in --zenoh-config, that the host in the endpoint is the name the bridge's certificate is for (an IP address only if the certificate has it), and that the bridge is on tls/ (RUST_LOG=zenoh=debug tells why)"
            ),
        }
    }
}

/// `tcp/HOST:PORT` or `tls/HOST:PORT` (suffixes after `#` or `?` dropped): whether it is TLS,
/// and HOST:PORT.
fn address_of(endpoint: &str) -> Option<(bool, &str)> {
    let (protocol, rest) = endpoint.split_once('/')?;
    let address = rest.split(['#', '?']).next()?;
    Some((protocol == "tls", address))
}

/// With no Zenoh peer linked: what a TCP connection to the endpoint finds.
pub fn probe_tcp(endpoint: &str) -> Option<Unreached> {
    let (tls, address) = address_of(endpoint)?;
    let unreachable = |error: String| Unreached::NotReachable {
        address: address.to_string(),
        error,
    };
    let resolved = match address.to_socket_addrs() {
        Ok(mut addresses) => addresses.next(),
        Err(e) => return Some(unreachable(e.to_string())),
    };
    let Some(socket) = resolved else {
        return Some(unreachable("no address".into()));
    };
    Some(match TcpStream::connect_timeout(&socket, PROBE_TIMEOUT) {
        Ok(_) => Unreached::LinkRefused {
            address: address.to_string(),
            tls,
        },
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Unreached::NothingListens {
            address: address.to_string(),
            error: "connection refused".into(),
        },
        Err(e) => unreachable(e.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tcp_probe_tells_nothing_listening_from_something_that_does() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let open = probe_tcp(&format!("tls/127.0.0.1:{port}")).unwrap();
        assert_eq!(
            open,
            Unreached::LinkRefused {
                address: format!("127.0.0.1:{port}"),
                tls: true
            }
        );
        assert!(open.hint("r", "e").contains("certificate"));
        drop(listener);
        let closed = probe_tcp(&format!("tcp/127.0.0.1:{port}")).unwrap();
        assert!(
            matches!(&closed, Unreached::NothingListens { error, .. } if error == "connection refused"),
            "{closed:?}"
        );
        assert!(
            closed
                .hint("r", "e")
                .starts_with("nothing listens at 127.0.0.1:")
        );
        let nowhere = probe_tcp("tcp/no-such-host.invalid:7447").unwrap();
        assert!(
            matches!(nowhere, Unreached::NotReachable { .. }),
            "{nowhere:?}"
        );
    }

    #[test]
    fn other_runs_are_named() {
        let hint = Unreached::OtherRuns(vec!["lab".into(), "lab2".into()]).hint("lob", "tcp/h:1");
        assert_eq!(
            hint,
            "the link to tcp/h:1 is up, but its bridge serves `lab`, `lab2`, not `lob`: check --run"
        );
        assert!(
            Unreached::OtherRuns(vec![])
                .hint("lob", "tcp/h:1")
                .contains("serves no run")
        );
    }
}
