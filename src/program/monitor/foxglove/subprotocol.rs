//! The protocol's two names. The Foxglove SDK's server negotiates the WebSocket subprotocol
//! `foxglove.sdk.v1` (and `v1.1`) only, and answers a client that offers the protocol under its
//! earlier name, `foxglove.websocket.v1` (npm's `@foxglove/ws-protocol` client, older
//! Lichtblick releases), with a bare "400 Bad Request". It is the same protocol, so the monitor
//! listens itself and hands each connection to the SDK's server on the loopback: a handshake
//! that offers only the earlier name is passed on offering `foxglove.sdk.v1`, and the answer
//! names the subprotocol the client offered. Every other byte goes through unchanged.
//!
//! Bounded: a handshake must arrive within [`HANDSHAKE_TIMEOUT`] and fit in
//! [`MAX_HANDSHAKE_BYTES`], and at most [`MAX_CONNECTIONS`] connections are passed on at once
//! (the ones beyond are closed at once); nothing here reaches the run.

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// The subprotocol's earlier name, which the SDK does not negotiate.
pub const EARLIER_NAME: &str = "foxglove.websocket.v1";
/// The name the SDK's server negotiates for the same protocol.
pub const SDK_NAME: &str = "foxglove.sdk.v1";
/// The names the SDK's server takes as they are.
const SDK_NAMES: [&str; 2] = [SDK_NAME, "foxglove.sdk.v1.1"];
/// How long a client may take to send its handshake.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// The longest handshake taken (an HTTP request's head; a browser's is about 1 KiB).
const MAX_HANDSHAKE_BYTES: usize = 16 * 1024;
/// Connections passed on at once.
const MAX_CONNECTIONS: usize = 64;
const HEADER: &str = "sec-websocket-protocol";

/// Listens on `public` and passes every connection on to the SDK's server at `inner`; returns
/// the address it listens on (port 0: the one the system picked).
pub fn listen(public: SocketAddr, inner: SocketAddr) -> io::Result<SocketAddr> {
    let listener = TcpListener::bind(public)?;
    let address = listener.local_addr()?;
    let open = Arc::new(AtomicUsize::new(0));
    std::thread::Builder::new()
        .name("foxglove-accept".into())
        .spawn(move || {
            for client in listener.incoming().flatten() {
                if open.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                    open.fetch_sub(1, Ordering::SeqCst);
                    let _ = client.shutdown(Shutdown::Both);
                    continue;
                }
                let this_one = open.clone();
                let spawned = std::thread::Builder::new()
                    .name("foxglove-client".into())
                    .spawn(move || {
                        let _ = pass_on(client, inner);
                        this_one.fetch_sub(1, Ordering::SeqCst);
                    });
                if spawned.is_err() {
                    open.fetch_sub(1, Ordering::SeqCst);
                }
            }
        })?;
    Ok(address)
}

/// One connection: its handshake, renamed where it has to be, then both directions as they are.
fn pass_on(mut client: TcpStream, inner: SocketAddr) -> io::Result<()> {
    client.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    let (request, rest) = read_head(&mut client)?;
    let (request, renamed) = offer_the_sdk_name(&request);
    let mut server = TcpStream::connect(inner)?;
    server.write_all(request.as_bytes())?;
    server.write_all(&rest)?;
    let (response, after) = read_head(&mut server)?;
    let response = match renamed {
        true => answer_with_the_earlier_name(&response),
        false => response,
    };
    client.write_all(response.as_bytes())?;
    client.write_all(&after)?;
    client.set_read_timeout(None)?;
    let (mut from_client, mut to_server) = (client.try_clone()?, server.try_clone()?);
    let upstream = std::thread::Builder::new()
        .name("foxglove-upstream".into())
        .spawn(move || {
            let _ = io::copy(&mut from_client, &mut to_server);
            let _ = to_server.shutdown(Shutdown::Write);
        })?;
    let _ = io::copy(&mut server, &mut client);
    let _ = client.shutdown(Shutdown::Both);
    let _ = server.shutdown(Shutdown::Both);
    let _ = upstream.join();
    Ok(())
}

/// The head of an HTTP message (up to and with its blank line), and what came after it.
fn read_head(stream: &mut TcpStream) -> io::Result<(String, Vec<u8>)> {
    let mut buffer = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        if let Some(end) = buffer.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buffer.split_off(end + 4);
            let head = String::from_utf8(buffer)
                .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "a head not UTF-8"))?;
            return Ok((head, rest));
        }
        if buffer.len() > MAX_HANDSHAKE_BYTES {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "a head too long",
            ));
        }
        let read = stream.read(&mut chunk)?;
        if read == 0 {
            return Err(io::ErrorKind::UnexpectedEof.into());
        }
        buffer.extend_from_slice(&chunk[..read]);
    }
}

/// The subprotocols a header line offers, if it is the subprotocol header.
fn offered(line: &str) -> Option<Vec<&str>> {
    let (name, value) = line.split_once(':')?;
    name.trim()
        .eq_ignore_ascii_case(HEADER)
        .then(|| value.split(',').map(str::trim).collect())
}

/// The request as the SDK takes it: a client offering the protocol only under its earlier name
/// offers `foxglove.sdk.v1` instead (true: it was renamed).
pub fn offer_the_sdk_name(request: &str) -> (String, bool) {
    let lines: Vec<&str> = request.split("\r\n").collect();
    let all: Vec<&str> = lines.iter().filter_map(|l| offered(l)).flatten().collect();
    let rename = all.contains(&EARLIER_NAME) && !all.iter().any(|p| SDK_NAMES.contains(p));
    if !rename {
        return (request.to_string(), false);
    }
    let renamed: Vec<String> = lines
        .iter()
        .map(|line| match offered(line) {
            Some(names) if names.contains(&EARLIER_NAME) => {
                format!("Sec-WebSocket-Protocol: {SDK_NAME}")
            }
            _ => line.to_string(),
        })
        .collect();
    (renamed.join("\r\n"), true)
}

/// The SDK's answer to a renamed request, naming the subprotocol the client offered.
pub fn answer_with_the_earlier_name(response: &str) -> String {
    response
        .split("\r\n")
        .map(|line| match offered(line) {
            Some(names) if names == [SDK_NAME] => format!("Sec-WebSocket-Protocol: {EARLIER_NAME}"),
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    const HANDSHAKE: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";

    #[test]
    fn only_a_client_offering_the_earlier_name_alone_is_renamed() {
        let earlier = format!("{HANDSHAKE}sec-websocket-protocol: {EARLIER_NAME}\r\n\r\n");
        let (passed, renamed) = offer_the_sdk_name(&earlier);
        assert!(renamed);
        assert!(
            passed.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{passed}"
        );
        assert!(!passed.contains(EARLIER_NAME), "{passed}");
        assert!(passed.ends_with("\r\n\r\n") && passed.starts_with("GET / HTTP/1.1\r\n"));
        // Offering an SDK name too, or no subprotocol at all: passed on as it is.
        for untouched in [
            format!("{HANDSHAKE}Sec-WebSocket-Protocol: {EARLIER_NAME}, foxglove.sdk.v1.1\r\n\r\n"),
            format!("{HANDSHAKE}Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"),
            format!("{HANDSHAKE}\r\n"),
        ] {
            assert_eq!(offer_the_sdk_name(&untouched), (untouched.clone(), false));
        }
    }

    #[test]
    fn the_answer_names_what_the_client_offered() {
        let answer = "HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\nupgrade: websocket\r\nsec-websocket-protocol: foxglove.sdk.v1\r\nsec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n\r\n";
        let renamed = answer_with_the_earlier_name(answer);
        assert_eq!(
            renamed,
            answer.replace(
                "sec-websocket-protocol: foxglove.sdk.v1",
                "Sec-WebSocket-Protocol: foxglove.websocket.v1"
            )
        );
    }
}
