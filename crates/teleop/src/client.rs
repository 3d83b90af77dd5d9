//! A small blocking client of the pose server, over WebSocket (`ws://HOST:PORT`) or plain TCP
//! (`tcp://HOST:PORT` or `HOST:PORT`): one request, one reply. Unsolicited lines (the
//! `{"event":…}` of a hold or a state stream) are kept aside, never taken for a reply
//! ([`Client::take_events`], [`Client::wait_event`]). The `aplomb pose --connect` terminal
//! client and the tests use it.

use std::io::{BufRead as _, BufReader, Write as _};
use std::net::TcpStream;
use std::time::Duration;

use futures_util::{SinkExt as _, StreamExt as _};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;

/// Why a request got no reply.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// Connecting or talking failed.
    #[error("pose client {url}: {message}")]
    Io {
        /// The server's URL.
        url: String,
        /// What failed.
        message: String,
    },
    /// The reply is not JSON.
    #[error("pose client {url}: the reply is not JSON: {reply}")]
    BadReply {
        /// The server's URL.
        url: String,
        /// The reply text.
        reply: String,
    },
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

enum Link {
    Ws(tokio::runtime::Runtime, Box<Ws>),
    Tcp(BufReader<TcpStream>, TcpStream),
}

/// A connection to a pose server.
pub struct Client {
    url: String,
    link: Link,
    events: Vec<Value>,
}

/// The event of an unsolicited line (`{"event": …}`), if it is one.
fn event_of(text: &str) -> Option<Value> {
    let value: Value = serde_json::from_str(text).ok()?;
    value.get("event").is_some().then_some(value)
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client").field("url", &self.url).finish()
    }
}

impl Client {
    /// Connects to `url`: `ws://HOST:PORT` for WebSocket, `tcp://HOST:PORT` or `HOST:PORT`
    /// for plain TCP (JSON lines).
    pub fn connect(url: &str) -> Result<Client, ClientError> {
        let io = |m: String| ClientError::Io { url: url.to_owned(), message: m };
        let link = if url.starts_with("ws://") {
            let runtime =
                tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| io(e.to_string()))?;
            let (ws, _) = runtime.block_on(tokio_tungstenite::connect_async(url)).map_err(|e| io(e.to_string()))?;
            if let tokio_tungstenite::MaybeTlsStream::Plain(s) = ws.get_ref() {
                let _ = s.set_nodelay(true);
            }
            Link::Ws(runtime, Box::new(ws))
        } else {
            let addr = url.strip_prefix("tcp://").unwrap_or(url);
            let stream = TcpStream::connect(addr).map_err(|e| io(e.to_string()))?;
            let _ = stream.set_nodelay(true);
            stream.set_read_timeout(Some(Duration::from_secs(5))).map_err(|e| io(e.to_string()))?;
            let read = stream.try_clone().map_err(|e| io(e.to_string()))?;
            Link::Tcp(BufReader::new(read), stream)
        };
        Ok(Client { url: url.to_owned(), link, events: Vec::new() })
    }

    /// Sends one request text (a JSON object, or anything: the server answers malformed text
    /// with an error reply) and returns the reply text.
    pub fn send_text(&mut self, text: &str) -> Result<String, ClientError> {
        self.write_text(text)?;
        loop {
            let line = self.read_text(Duration::from_secs(10))?;
            match event_of(&line) {
                Some(event) => self.events.push(event),
                None => return Ok(line),
            }
        }
    }

    /// The unsolicited lines received so far (and not yet taken).
    pub fn take_events(&mut self) -> Vec<Value> {
        std::mem::take(&mut self.events)
    }

    /// Waits up to `timeout` for an unsolicited line whose `event` is `kind` (earlier ones
    /// first); other events are kept.
    pub fn wait_event(&mut self, kind: &str, timeout: Duration) -> Result<Value, ClientError> {
        if let Some(k) = self.events.iter().position(|e| e["event"] == kind) {
            return Ok(self.events.remove(k));
        }
        let started = std::time::Instant::now();
        loop {
            let left = timeout.saturating_sub(started.elapsed());
            if left.is_zero() {
                return Err(ClientError::Io { url: self.url.clone(), message: format!("no `{kind}` event in time") });
            }
            let line = self.read_text(left)?;
            match event_of(&line) {
                Some(event) if event["event"] == kind => return Ok(event),
                Some(event) => self.events.push(event),
                None => {
                    return Err(ClientError::BadReply { url: self.url.clone(), reply: line });
                }
            }
        }
    }

    fn write_text(&mut self, text: &str) -> Result<(), ClientError> {
        let url = self.url.clone();
        let io = |m: String| ClientError::Io { url: url.clone(), message: m };
        match &mut self.link {
            Link::Ws(runtime, ws) => {
                runtime.block_on(ws.send(Message::Text(text.to_owned().into()))).map_err(|e| io(e.to_string()))
            }
            Link::Tcp(_, write) => {
                let line = text.replace('\n', " ");
                write.write_all(format!("{line}\n").as_bytes()).map_err(|e| io(e.to_string()))
            }
        }
    }

    /// The next line or text message from the server, within `timeout`.
    fn read_text(&mut self, timeout: Duration) -> Result<String, ClientError> {
        let url = self.url.clone();
        let io = |m: String| ClientError::Io { url: url.clone(), message: m };
        match &mut self.link {
            Link::Ws(runtime, ws) => runtime.block_on(async {
                let deadline = tokio::time::sleep(timeout);
                tokio::pin!(deadline);
                loop {
                    tokio::select! {
                        _ = &mut deadline => return Err(io(format!("no reply in {:.1} s", timeout.as_secs_f64()))),
                        message = ws.next() => match message {
                            Some(Ok(Message::Text(reply))) => return Ok(reply.as_str().to_owned()),
                            Some(Ok(Message::Close(_))) | None => return Err(io("connection closed".into())),
                            Some(Ok(_)) => continue,
                            Some(Err(e)) => return Err(io(e.to_string())),
                        },
                    }
                }
            }),
            Link::Tcp(read, _) => {
                read.get_ref()
                    .set_read_timeout(Some(timeout.max(Duration::from_millis(1))))
                    .map_err(|e| io(e.to_string()))?;
                let mut reply = String::new();
                read.read_line(&mut reply).map_err(|e| io(e.to_string()))?;
                if reply.is_empty() {
                    return Err(io("connection closed".into()));
                }
                Ok(reply.trim_end().to_owned())
            }
        }
    }

    /// Sends a request and parses the reply.
    pub fn request(&mut self, request: &Value) -> Result<Value, ClientError> {
        let reply = self.send_text(&request.to_string())?;
        serde_json::from_str(&reply).map_err(|_| ClientError::BadReply { url: self.url.clone(), reply })
    }
}
