//! The connections of the pose server: one port for the page (HTTP GET), WebSocket and JSON
//! lines over plain TCP; the limits every connection lives under (sizes before buffering, the
//! authentication deadline and byte budget, failed-token rate limits, the number of clients),
//! and an accept loop that backs off when it cannot accept (file descriptors exhausted).

use std::collections::{HashMap, VecDeque};
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use futures_util::{SinkExt as _, StreamExt as _};
use serde_json::{json, Value};
use tokio::io::{
    AsyncBufReadExt as _, AsyncRead, AsyncReadExt as _, AsyncWrite, AsyncWriteExt as _, BufReader, ReadBuf,
};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, oneshot};
use tokio_tungstenite::tungstenite::protocol::{Role, WebSocketConfig};
use tokio_tungstenite::tungstenite::Message;

use crate::protocol::{
    error_reply, ok_reply, parse, ErrorCode, Refusal, Request, MAX_ADDRESS_FAILURES, MAX_AUTH_FAILURES, MAX_REQUEST,
    PRE_AUTH_BYTES,
};
use crate::server::{HubMessage, Incoming, MAX_CLIENTS};

/// Largest HTTP request head read, bytes.
const MAX_HEAD: usize = 8 * 1024;
/// How long failures of one address are remembered.
const FAILURE_WINDOW: Duration = Duration::from_secs(60);
/// Unsolicited lines queued for one client before the newest are dropped.
const PUSH_QUEUE: usize = 64;

/// What every connection shares.
pub(crate) struct NetConfig {
    token: Option<Arc<str>>,
    auth_timeout: Duration,
    failures: Mutex<HashMap<IpAddr, VecDeque<Instant>>>,
    slots: Mutex<[bool; MAX_CLIENTS]>,
}

impl NetConfig {
    pub(crate) fn new(token: Option<Arc<str>>, auth_timeout: Duration) -> Self {
        Self { token, auth_timeout, failures: Mutex::new(HashMap::new()), slots: Mutex::new([false; MAX_CLIENTS]) }
    }

    fn take_slot(&self) -> Option<usize> {
        let mut slots = self.slots.lock().ok()?;
        let k = slots.iter().position(|used| !used)?;
        slots[k] = true;
        Some(k)
    }

    fn free_slot(&self, k: usize) {
        if let Ok(mut slots) = self.slots.lock() {
            slots[k] = false;
        }
    }

    /// Failures of `ip` within the window (old ones forgotten).
    fn recent_failures(&self, ip: IpAddr) -> usize {
        let Ok(mut map) = self.failures.lock() else { return usize::MAX };
        let now = Instant::now();
        let entry = map.entry(ip).or_default();
        while entry.front().is_some_and(|&t| now.duration_since(t) > FAILURE_WINDOW) {
            entry.pop_front();
        }
        let n = entry.len();
        if n == 0 {
            map.remove(&ip);
        }
        n
    }

    fn record_failure(&self, ip: IpAddr) -> usize {
        let Ok(mut map) = self.failures.lock() else { return usize::MAX };
        let entry = map.entry(ip).or_default();
        entry.push_back(Instant::now());
        // bounded memory: only the newest failures matter
        while entry.len() > MAX_ADDRESS_FAILURES * 4 {
            entry.pop_front();
        }
        entry.len()
    }
}

/// Accepts connections until the task is dropped. A failed `accept` (EMFILE when the process
/// is out of file descriptors, ENFILE, ENOBUFS, …) is counted and followed by a back-off that
/// doubles from 10 ms to 1 s: the pending connection stays in the backlog, and a retry at once
/// would fail again at once, spinning a core.
pub(crate) async fn accept_loop(
    listener: TcpListener,
    hub: mpsc::UnboundedSender<HubMessage>,
    config: Arc<NetConfig>,
    errors: Arc<AtomicU64>,
) {
    let mut backoff = Duration::ZERO;
    let mut last_log: Option<Instant> = None;
    loop {
        match listener.accept().await {
            Ok((stream, addr)) => {
                backoff = Duration::ZERO;
                let _ = stream.set_nodelay(true);
                tokio::spawn(connection(stream, addr, hub.clone(), config.clone()));
            }
            Err(e) => {
                errors.fetch_add(1, Ordering::Relaxed);
                backoff = (backoff * 2).clamp(Duration::from_millis(10), Duration::from_secs(1));
                if last_log.is_none_or(|t| t.elapsed() > Duration::from_secs(10)) {
                    eprintln!("pose server: cannot accept a connection ({e}); retrying in {} ms", backoff.as_millis());
                    last_log = Some(Instant::now());
                }
                tokio::time::sleep(backoff).await;
            }
        }
    }
}

/// A stream that reads at most `budget` bytes (shared: raised to unlimited after `auth`).
struct Budgeted<S> {
    inner: S,
    budget: Arc<AtomicUsize>,
}

impl<S: AsyncRead + Unpin> AsyncRead for Budgeted<S> {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let budget = self.budget.load(Ordering::Relaxed);
        if budget == 0 {
            return Poll::Ready(Err(io::Error::new(
                io::ErrorKind::PermissionDenied,
                "more bytes than allowed before authentication",
            )));
        }
        // through a small buffer of our own: what the inner stream gives is copied, never more
        // than the budget
        let mut chunk = [0u8; 4096];
        let max = budget.min(buf.remaining()).min(chunk.len());
        let mut sub = ReadBuf::new(&mut chunk[..max]);
        match Pin::new(&mut self.inner).poll_read(cx, &mut sub) {
            Poll::Ready(Ok(())) => {
                let n = sub.filled().len();
                buf.put_slice(sub.filled());
                if budget != usize::MAX {
                    self.budget.fetch_sub(n, Ordering::Relaxed);
                }
                Poll::Ready(Ok(()))
            }
            other => other,
        }
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for Budgeted<S> {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// The parts of an HTTP request head the server reads.
struct Head {
    path: String,
    host: Option<String>,
    origin: Option<String>,
    upgrade: bool,
    key: Option<String>,
}

fn parse_head(text: &str) -> Option<Head> {
    let mut lines = text.split("\r\n");
    let mut first = lines.next()?.split(' ');
    let (method, path) = (first.next()?, first.next()?);
    if method != "GET" {
        return None;
    }
    let mut head = Head { path: path.to_string(), host: None, origin: None, upgrade: false, key: None };
    for line in lines {
        let Some((name, value)) = line.split_once(':') else { continue };
        let value = value.trim();
        match name.trim().to_ascii_lowercase().as_str() {
            "host" => head.host = Some(value.to_string()),
            "origin" => head.origin = Some(value.to_string()),
            "upgrade" => head.upgrade = value.eq_ignore_ascii_case("websocket"),
            "sec-websocket-key" => head.key = Some(value.to_string()),
            _ => {}
        }
    }
    Some(head)
}

/// Reads an HTTP request head byte by byte (nothing after it is consumed), at most
/// [`MAX_HEAD`] bytes.
async fn read_head(stream: &mut TcpStream) -> io::Result<String> {
    let mut head = Vec::with_capacity(512);
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        if head.len() >= MAX_HEAD {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "request head too long"));
        }
        if stream.read(&mut byte).await? == 0 {
            return Err(io::ErrorKind::UnexpectedEof.into());
        }
        head.push(byte[0]);
    }
    String::from_utf8(head).map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "request head not UTF-8"))
}

async fn http_reply(stream: &mut TcpStream, status: &str, content_type: &str, body: &[u8]) {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\n\
         X-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    );
    if stream.write_all(head.as_bytes()).await.is_ok() {
        let _ = stream.write_all(body).await;
    }
    let _ = stream.shutdown().await;
}

/// A browser's WebSocket must come from the page this server served: its `Origin` names the
/// `Host` it asked. Clients that are not browsers send no `Origin`.
fn same_origin(head: &Head) -> bool {
    match (&head.origin, &head.host) {
        (None, _) => true,
        (Some(origin), Some(host)) => {
            origin.strip_prefix("http://").or_else(|| origin.strip_prefix("https://")) == Some(host.as_str())
        }
        (Some(_), None) => false,
    }
}

async fn connection(
    mut stream: TcpStream,
    addr: SocketAddr,
    hub: mpsc::UnboundedSender<HubMessage>,
    config: Arc<NetConfig>,
) {
    let mut first = [0u8; 4];
    let peeked = tokio::time::timeout(config.auth_timeout.max(Duration::from_secs(1)), stream.peek(&mut first)).await;
    let is_http = matches!(peeked, Ok(Ok(4)) if &first == b"GET ");
    let budget = Arc::new(AtomicUsize::new(if config.token.is_some() { PRE_AUTH_BYTES } else { usize::MAX }));
    if is_http {
        let head = match tokio::time::timeout(Duration::from_secs(5), read_head(&mut stream)).await {
            Ok(Ok(text)) => parse_head(&text),
            _ => None,
        };
        let Some(head) = head else {
            http_reply(&mut stream, "400 Bad Request", "text/plain", b"bad request\n").await;
            return;
        };
        if !head.upgrade {
            let (status, content_type, body) = match crate::web::asset(&head.path) {
                Some((content_type, body)) => ("200 OK", content_type, body.as_bytes()),
                None => ("404 Not Found", "text/plain", &b"not found\n"[..]),
            };
            http_reply(&mut stream, status, content_type, body).await;
            return;
        }
        let Some(key) = head.key.as_deref().filter(|_| same_origin(&head)) else {
            http_reply(&mut stream, "403 Forbidden", "text/plain", b"WebSocket from another origin\n").await;
            return;
        };
        let Some(slot) = config.take_slot() else {
            http_reply(&mut stream, "503 Service Unavailable", "text/plain", b"too many clients\n").await;
            return;
        };
        let accept = tokio_tungstenite::tungstenite::handshake::derive_accept_key(key.as_bytes());
        let response = format!(
            "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Accept: {accept}\r\n\r\n"
        );
        if stream.write_all(response.as_bytes()).await.is_ok() {
            // frames and messages are capped at the protocol's limit before they are buffered
            let ws_config = WebSocketConfig::default()
                .max_message_size(Some(MAX_REQUEST))
                .max_frame_size(Some(MAX_REQUEST))
                .read_buffer_size(8 * 1024)
                .write_buffer_size(0);
            let stream = Budgeted { inner: stream, budget: budget.clone() };
            let ws = tokio_tungstenite::WebSocketStream::from_raw_socket(stream, Role::Server, Some(ws_config)).await;
            websocket(ws, Session::new(hub.clone(), config.clone(), addr, slot, budget)).await;
        }
        let _ = hub.send(HubMessage::Disconnected { client: slot });
        config.free_slot(slot);
    } else {
        let Some(slot) = config.take_slot() else {
            let refusal = Refusal::new(ErrorCode::Timeout, format!("too many clients (at most {MAX_CLIENTS})"));
            let _ = stream.write_all(format!("{}\n", error_reply(&Value::Null, &refusal)).as_bytes()).await;
            return;
        };
        let stream = Budgeted { inner: stream, budget: budget.clone() };
        lines(stream, Session::new(hub.clone(), config.clone(), addr, slot, budget)).await;
        let _ = hub.send(HubMessage::Disconnected { client: slot });
        config.free_slot(slot);
    }
}

/// Sleeps until the authentication deadline when it applies, forever otherwise.
async fn deadline(until: Option<Instant>) {
    match until {
        Some(t) => tokio::time::sleep_until(t.into()).await,
        None => std::future::pending().await,
    }
}

async fn websocket(ws: tokio_tungstenite::WebSocketStream<Budgeted<TcpStream>>, mut session: Session) {
    let (mut sink, mut source) = ws.split();
    let mut push = session.connect();
    loop {
        let until = session.auth_deadline();
        let reply = tokio::select! {
            message = source.next() => match message {
                Some(Ok(Message::Text(text))) => session.handle(text.as_str(), Instant::now()).await,
                Some(Ok(Message::Binary(_))) => (
                    error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "binary message: send JSON text")),
                    false,
                ),
                Some(Ok(Message::Close(_))) | None => break,
                Some(Ok(_)) => continue,
                Some(Err(e)) => {
                    // a frame or message over the limit, the pre-auth budget, a broken stream
                    let refusal = Refusal::new(ErrorCode::BadRequest, format!("connection closed: {e}"));
                    let _ = sink.send(Message::Text(error_reply(&Value::Null, &refusal).into())).await;
                    break;
                }
            },
            Some(line) = push.recv() => (line, false),
            _ = deadline(until) => {
                let refusal = Refusal::new(ErrorCode::Unauthorised, "no `auth` in time: connection closed");
                let _ = sink.send(Message::Text(error_reply(&Value::Null, &refusal).into())).await;
                break;
            }
        };
        let (text, close) = reply;
        if sink.send(Message::Text(text.into())).await.is_err() || close {
            break;
        }
    }
    let _ = sink.close().await;
}

/// Reads one line, at most [`MAX_REQUEST`] bytes kept: `Ok(None)` at the end of the stream,
/// `Ok(Some(Err(())))` for a line that was too long (skipped).
async fn read_line<R: AsyncRead + Unpin>(
    reader: &mut BufReader<R>,
    line: &mut Vec<u8>,
) -> io::Result<Option<Result<(), ()>>> {
    line.clear();
    let mut too_long = false;
    loop {
        let buf = reader.fill_buf().await?;
        if buf.is_empty() {
            return Ok(None);
        }
        match buf.iter().position(|&b| b == b'\n') {
            Some(i) => {
                if !too_long {
                    line.extend_from_slice(&buf[..i]);
                }
                reader.consume(i + 1);
                return Ok(Some(if too_long { Err(()) } else { Ok(()) }));
            }
            None => {
                let n = buf.len();
                if !too_long {
                    line.extend_from_slice(buf);
                }
                reader.consume(n);
                if line.len() > MAX_REQUEST {
                    too_long = true;
                    line.clear();
                }
            }
        }
    }
}

async fn lines(stream: Budgeted<TcpStream>, mut session: Session) {
    let (read, mut write) = tokio::io::split(stream);
    let mut reader = BufReader::with_capacity(4096, read);
    let mut push = session.connect();
    let mut line = Vec::new();
    loop {
        let until = session.auth_deadline();
        let (text, close) = tokio::select! {
            read = read_line(&mut reader, &mut line) => match read {
                Ok(None) => break,
                Err(e) => {
                    let refusal = Refusal::new(ErrorCode::BadRequest, format!("connection closed: {e}"));
                    let _ = write.write_all(format!("{}\n", error_reply(&Value::Null, &refusal)).as_bytes()).await;
                    break;
                }
                Ok(Some(Err(()))) => (
                    error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "request line too long")),
                    false,
                ),
                Ok(Some(Ok(()))) => match std::str::from_utf8(&line) {
                    Ok(text) if text.trim().is_empty() => continue,
                    Ok(text) => {
                        let text = text.trim_end_matches('\r').to_owned();
                        session.handle(&text, Instant::now()).await
                    }
                    Err(_) => (error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "not UTF-8")), false),
                },
            },
            Some(pushed) = push.recv() => (pushed, false),
            _ = deadline(until) => {
                let refusal = Refusal::new(ErrorCode::Unauthorised, "no `auth` in time: connection closed");
                let _ = write.write_all(format!("{}\n", error_reply(&Value::Null, &refusal)).as_bytes()).await;
                break;
            }
        };
        if write.write_all(format!("{text}\n").as_bytes()).await.is_err() || close {
            break;
        }
    }
    let _ = write.shutdown().await;
}

/// One client's session: its slot, whether it authenticated, its failed attempts.
struct Session {
    hub: mpsc::UnboundedSender<HubMessage>,
    config: Arc<NetConfig>,
    addr: SocketAddr,
    client: usize,
    authorised: bool,
    failures: u32,
    started: Instant,
    budget: Arc<AtomicUsize>,
}

impl Session {
    fn new(
        hub: mpsc::UnboundedSender<HubMessage>,
        config: Arc<NetConfig>,
        addr: SocketAddr,
        client: usize,
        budget: Arc<AtomicUsize>,
    ) -> Self {
        let authorised = config.token.is_none();
        Self { hub, config, addr, client, authorised, failures: 0, started: Instant::now(), budget }
    }

    /// Registers with the hub; returns where its unsolicited lines arrive.
    fn connect(&mut self) -> mpsc::Receiver<String> {
        let (tx, rx) = mpsc::channel(PUSH_QUEUE);
        let _ = self.hub.send(HubMessage::Connected { client: self.client, push: tx });
        rx
    }

    fn auth_deadline(&self) -> Option<Instant> {
        (!self.authorised).then(|| self.started + self.config.auth_timeout)
    }

    /// The reply to one request, and whether to close the connection after it.
    async fn handle(&mut self, text: &str, received: Instant) -> (String, bool) {
        if !self.authorised {
            return self.authenticate(text).await;
        }
        let (tx, rx) = oneshot::channel();
        let incoming = Incoming { text: text.to_owned(), received, client: self.client, reply: tx };
        if self.hub.send(HubMessage::Request(incoming)).is_err() {
            return (error_reply(&Value::Null, &Refusal::new(ErrorCode::Timeout, "the server is stopping")), false);
        }
        // a save waits for the robot to settle (3 s at most)
        match tokio::time::timeout(Duration::from_secs(5), rx).await {
            Ok(Ok((reply, _moved))) => (reply, false),
            _ => (
                error_reply(
                    &Value::Null,
                    &Refusal::new(ErrorCode::Timeout, "the control loop did not take the command"),
                ),
                false,
            ),
        }
    }

    /// Before `auth`: only `auth` is answered; a wrong token costs a growing delay, a few
    /// close the connection, and an address with too many recent failures is refused.
    async fn authenticate(&mut self, text: &str) -> (String, bool) {
        let Some(token) = self.config.token.clone() else { return (String::new(), true) };
        let (id, request) = parse(text);
        let ip = self.addr.ip();
        match request {
            Ok(Request::Auth { token: given }) => {
                let recent = self.config.recent_failures(ip);
                if recent >= MAX_ADDRESS_FAILURES {
                    eprintln!("pose server: `auth` from {ip} refused: {recent} failures within a minute");
                    let refusal = Refusal::new(
                        ErrorCode::Unauthorised,
                        format!("too many failed `auth` from {ip}: refused for a minute"),
                    );
                    return (error_reply(&id, &refusal), true);
                }
                if constant_time_eq(given.as_bytes(), token.as_bytes()) {
                    self.authorised = true;
                    self.budget.store(usize::MAX, Ordering::Relaxed);
                    return (ok_reply(&id, json!({})), false);
                }
                self.failures += 1;
                let from_address = self.config.record_failure(ip);
                eprintln!(
                    "pose server: wrong token from {} (failure {} of this connection, {from_address} from {ip} \
                     within a minute)",
                    self.addr, self.failures
                );
                // each failure of a connection costs more time than the last
                tokio::time::sleep(Duration::from_millis(100) * self.failures).await;
                let close = self.failures >= MAX_AUTH_FAILURES;
                let message = if close { "wrong token: connection closed" } else { "wrong token" };
                (error_reply(&id, &Refusal::new(ErrorCode::Unauthorised, message)), close)
            }
            Ok(_) => (
                error_reply(&id, &Refusal::new(ErrorCode::Unauthorised, "send {\"op\":\"auth\",\"token\":…} first")),
                false,
            ),
            Err(refusal) => (error_reply(&id, &refusal), false),
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
