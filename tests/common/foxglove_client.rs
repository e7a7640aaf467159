//! A client of the Foxglove WebSocket protocol (subprotocol `foxglove.sdk.v1`, the one Foxglove's SDK speaks; the same
//! protocol as the older `foxglove.websocket.v1`), as Foxglove or
//! Lichtblick is one: it reads the server's info and channels, subscribes to channels, and keeps
//! every message it receives with the channel's topic and the message's log time. It can also
//! send what a client should not (a publish, a parameter write, garbage), to see it refused.

use std::collections::HashMap;
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;
use tungstenite::protocol::WebSocket;
use tungstenite::{Error, Message};

pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// The server's binary opcodes.
const MESSAGE_DATA: u8 = 0x01;
const TIME: u8 = 0x02;

/// A channel the server advertised.
#[derive(Debug, Clone)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: String,
}

/// One message received on a subscription.
#[derive(Debug, Clone)]
pub struct Received {
    pub topic: String,
    pub log_time: u64,
    pub payload: Vec<u8>,
}

pub struct FoxgloveClient {
    socket: WebSocket<TcpStream>,
    pub server_info: Option<serde_json::Value>,
    pub channels: HashMap<u64, Channel>,
    /// Subscription id → channel id.
    subscriptions: HashMap<u32, u64>,
    pub received: Vec<Received>,
    /// The server's time broadcasts, in order.
    pub times: Vec<u64>,
    /// The server's text messages other than its info and channels (status, parameterValues...).
    pub replies: Vec<serde_json::Value>,
    pub closed: bool,
}

impl FoxgloveClient {
    /// Connects to `address`, trying until `timeout` (the server may not be up yet).
    pub fn connect(address: SocketAddr, timeout: Duration) -> FoxgloveClient {
        Self::connect_offering(address, SUBPROTOCOL, timeout)
    }

    /// [`FoxgloveClient::connect`], offering the protocol as `subprotocol` only (its earlier
    /// name `foxglove.websocket.v1`, as npm's `@foxglove/ws-protocol` client does).
    pub fn connect_offering(
        address: SocketAddr,
        subprotocol: &str,
        timeout: Duration,
    ) -> FoxgloveClient {
        let started = Instant::now();
        let stream = loop {
            match TcpStream::connect(address) {
                Ok(stream) => break stream,
                Err(e) if started.elapsed() < timeout => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("connecting to ws://{address}: {e}"),
            }
        };
        let mut request = format!("ws://{address}").into_client_request().unwrap();
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", subprotocol.parse().unwrap());
        let (socket, response) = tungstenite::client(request, stream).expect("the handshake");
        assert_eq!(
            response.headers()["Sec-WebSocket-Protocol"],
            subprotocol,
            "the server speaks the protocol under the name offered"
        );
        socket
            .get_ref()
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        FoxgloveClient {
            socket,
            server_info: None,
            channels: HashMap::new(),
            subscriptions: HashMap::new(),
            received: Vec::new(),
            times: Vec::new(),
            replies: Vec::new(),
            closed: false,
        }
    }

    fn send_json(&mut self, message: serde_json::Value) {
        self.socket
            .send(Message::text(message.to_string()))
            .expect("sent");
    }

    /// Sends raw bytes as a binary frame, or text as a text frame.
    pub fn send_raw(&mut self, message: Message) {
        self.socket.send(message).expect("sent");
    }

    /// Reads until the server has advertised every one of `topics` (or panics after `timeout`).
    pub fn await_channels(&mut self, topics: &[&str], timeout: Duration) {
        let started = Instant::now();
        while !topics
            .iter()
            .all(|t| self.channels.values().any(|c| c.topic == *t))
        {
            assert!(
                started.elapsed() < timeout && !self.closed,
                "channels {topics:?} not all advertised: {:?} (closed: {}, info: {:?}, other: {:?})",
                self.channels.values().map(|c| &c.topic).collect::<Vec<_>>(),
                self.closed,
                self.server_info,
                self.replies
            );
            self.read_one();
        }
    }

    /// Subscribes to every advertised channel.
    pub fn subscribe_all(&mut self) {
        let mut ids: Vec<u64> = self.channels.keys().copied().collect();
        ids.sort();
        let subscriptions: Vec<serde_json::Value> = ids
            .iter()
            .enumerate()
            .map(|(i, channel)| {
                let id = i as u32 + 1;
                self.subscriptions.insert(id, *channel);
                serde_json::json!({ "id": id, "channelId": channel })
            })
            .collect();
        self.send_json(serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions }));
    }

    /// Advertises a channel of its own and publishes one message on it.
    pub fn publish(&mut self, topic: &str, payload: &[u8]) {
        self.send_json(serde_json::json!({
            "op": "advertise",
            "channels": [{ "id": 7, "topic": topic, "encoding": "json", "schemaName": "x" }]
        }));
        let mut frame = vec![MESSAGE_DATA];
        frame.extend_from_slice(&7u32.to_le_bytes());
        frame.extend_from_slice(payload);
        self.send_raw(Message::binary(frame));
    }

    pub fn set_parameter(&mut self, name: &str, value: &str) {
        self.send_json(serde_json::json!({
            "op": "setParameters",
            "parameters": [{ "name": name, "value": value }],
            "id": "set-1"
        }));
    }

    pub fn get_parameters(&mut self) {
        self.send_json(serde_json::json!({
            "op": "getParameters", "parameterNames": [], "id": "get-1"
        }));
    }

    /// Reads one frame (or waits up to the read timeout for one).
    pub fn read_one(&mut self) {
        match self.socket.read() {
            Ok(Message::Text(text)) => self.on_text(&text),
            Ok(Message::Binary(bytes)) => self.on_binary(&bytes),
            Ok(Message::Close(_)) => self.closed = true,
            Ok(_) => {}
            Err(Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(Error::ConnectionClosed | Error::AlreadyClosed) => self.closed = true,
            Err(Error::Io(e)) if e.kind() == std::io::ErrorKind::ConnectionReset => {
                self.closed = true
            }
            Err(e) => panic!("reading from the server: {e}"),
        }
    }

    /// Reads until the server closes the connection (or panics after `timeout`).
    pub fn read_to_end(&mut self, timeout: Duration) {
        let started = Instant::now();
        while !self.closed {
            assert!(started.elapsed() < timeout, "the server did not close");
            self.read_one();
        }
    }

    fn on_text(&mut self, text: &str) {
        let message: serde_json::Value = serde_json::from_str(text).expect("JSON from the server");
        match message["op"].as_str() {
            Some("serverInfo") => self.server_info = Some(message),
            Some("advertise") => {
                for c in message["channels"].as_array().unwrap() {
                    let text = |name: &str| c[name].as_str().unwrap_or_default().to_string();
                    let channel = Channel {
                        id: c["id"].as_u64().unwrap(),
                        topic: text("topic"),
                        encoding: text("encoding"),
                        schema_name: text("schemaName"),
                        schema_encoding: text("schemaEncoding"),
                        schema: text("schema"),
                    };
                    self.channels.insert(channel.id, channel);
                }
            }
            _ => self.replies.push(message),
        }
    }

    fn on_binary(&mut self, bytes: &[u8]) {
        match bytes.first() {
            Some(&MESSAGE_DATA) => {
                let subscription = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
                let log_time = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
                let channel = self.subscriptions[&subscription];
                self.received.push(Received {
                    topic: self.channels[&channel].topic.clone(),
                    log_time,
                    payload: bytes[13..].to_vec(),
                });
            }
            Some(&TIME) => self
                .times
                .push(u64::from_le_bytes(bytes[1..9].try_into().unwrap())),
            _ => {}
        }
    }

    /// The messages received on `topic`, in order.
    pub fn on(&self, topic: &str) -> Vec<&Received> {
        self.received.iter().filter(|r| r.topic == topic).collect()
    }
}
