//! `--foxglove [ADDR]` of `dart run` and `dart sim`: every wire of the graph served
//! live over the Foxglove WebSocket protocol, so that Foxglove (Open connection,
//! `ws://ADDR`) or any client of the protocol shows the flight while it runs: the
//! thesis's `--plot` and `--ssh` windows, in one viewer.
//!
//! * **Channels.** One per output wire (`block.port`), with the same schema as the log:
//!   `ros2msg` text `dart_msgs/msg/TYPE` and CDR payloads, the very bytes the recorder
//!   writes (Foxglove decodes `ros2msg` + `cdr` natively, so no JSON twin is needed).
//!   Log time = logical time (tick in ns, as in the log). Plus `/camera/overlay`, a
//!   `foxglove.CompressedImage` (JPEG) of the display sink's frame with the telemetry
//!   overlay of Fig. 5.8 (`dart_vision::display`), when the graph has images or marker
//!   detections.
//! * **The protocol.** The messages (serverInfo, advertise, status, subscribe,
//!   unsubscribe, binary message data) are encoded and parsed by the `foxglove` SDK's
//!   `ws_protocol` types; the WebSocket is `tungstenite`'s. The transport is ours, not the
//!   SDK's server: the SDK's per-client queue drops the oldest messages of a client that
//!   falls behind without counting them (it only logs "outbox full", at most every 30 s),
//!   and the issue asks for the drops counted, per client, exactly.
//! * **Never blocking the run.** The executor's observer only checks whether any client
//!   subscribed to anything, encodes the message and hands it to a bounded queue
//!   ([`QUEUE_MESSAGES`] messages, 64 MB, at most 2 overlay frames in flight); what that
//!   queue drops is counted. The server thread fans each message out to the clients
//!   subscribed to its channel: each client has its own bounded queue
//!   ([`CLIENT_BACKLOG`] messages, [`CLIENT_BYTES`]) that keeps the oldest messages and
//!   drops (and counts) new ones while it is full, and its own thread that writes one
//!   message at a time to a non-blocking socket. Per client, every message offered is
//!   either sent (wholly written to the socket) or dropped: the count is exact. A client
//!   that falls behind gets a `status` warning with its count once it catches up. In
//!   real time the observer runs on the caller's thread, not on the rate threads.
//! * **Pacing.** A lockstep run with `--foxglove` is paced to the wall clock (logical
//!   time never runs ahead of real time), so that the flight is watched at its speed;
//!   the bits are those of any lockstep run.

use dart_framework::Graph;
use dart_framework::exec::{Observer, Wiring};
use dart_framework::msg::AnySlot;
use dart_framework::time::{Tick, TimeBase};
use dart_vision::display::Display;
use foxglove::Encode;
use foxglove::messages::{CompressedImage, Timestamp};
use foxglove::ws_protocol::client::ClientMessage;
use foxglove::ws_protocol::server::{Advertise, Channel, MessageData, ServerInfo, Status};
use foxglove::ws_protocol::{BinaryMessage, JsonMessage};
use std::cell::Cell;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::ErrorKind;
use std::net::{TcpListener, TcpStream};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::{Message, WebSocket};

/// Where `--foxglove` without a value serves: Foxglove's default port, this machine only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The overlay video's topic.
pub const IMAGE_TOPIC: &str = "/camera/overlay";
/// Messages the observer's queue to the server thread holds.
pub const QUEUE_MESSAGES: usize = 8192;
const QUEUE_BYTES: usize = 64 << 20;
const FRAMES_IN_FLIGHT: usize = 2;
/// Messages queued per client; beyond, new messages for that client are dropped.
pub const CLIENT_BACKLOG: usize = 4096;
/// Bytes queued per client (the overlay frames are the large ones).
pub const CLIENT_BYTES: usize = 32 << 20;
/// Clients served at once; one more is refused (and counted).
pub const MAX_CLIENTS: usize = 8;
/// The kernel's send buffer per client (Linux doubles it; no autotuning): what a client
/// has not read waits in its counted queue, not in the kernel. 256 kB is 5 MB/s at 50 ms
/// of round trip.
pub const SOCKET_SEND_BUFFER: usize = 256 << 10;
/// How long the end of a run waits for a client to take what is queued for it.
pub const STOP_WAIT: Duration = Duration::from_secs(3);
/// The WebSocket subprotocols served, preferred first: the SDK's name for protocol v1
/// (what Foxglove asks for) and its older name.
const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
/// How often an idle client thread looks at its socket.
const POLL: Duration = Duration::from_millis(5);
/// At most one "you fell behind" status per client this often.
const STATUS_EVERY: Duration = Duration::from_secs(1);

enum Item {
    Msg {
        wire: usize,
        ns: u64,
        bytes: Vec<u8>,
    },
    Frame {
        ns: u64,
        w: u32,
        h: u32,
        bgr: Vec<u8>,
    },
}

/// What one client was offered (messages published on its subscribed channels while it
/// was connected), how many of them were sent (wholly written to its socket) and how
/// many were dropped: `offered = sent + dropped`.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ClientReport {
    /// The client's address (`IP:PORT`).
    pub addr: String,
    pub offered: u64,
    pub sent: u64,
    /// Dropped because its queue was full (it read slower than the run published), or
    /// still queued when it went away or when the run ended.
    pub dropped: u64,
    /// It did not take what was queued for it within [`STOP_WAIT`] of the end.
    pub left_behind: bool,
}

/// What the live view did, printed at the end of the run (and in `dart sim --json`).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LiveReport {
    /// Wire messages the server thread fanned out.
    pub messages: u64,
    /// Overlay frames it fanned out.
    pub frames: u64,
    /// Dropped by the observer's queue (before any client: the server thread was behind).
    pub dropped_messages: u64,
    pub dropped_frames: u64,
    pub jpeg_errors: u64,
    /// Every client that connected, in order.
    pub clients: Vec<ClientReport>,
    /// Connections refused beyond [`MAX_CLIENTS`] or failing the WebSocket handshake.
    pub refused: u64,
}

impl LiveReport {
    /// Messages dropped anywhere: the observer's queue and every client's.
    pub fn dropped(&self) -> u64 {
        self.dropped_messages
            + self.dropped_frames
            + self.clients.iter().map(|c| c.dropped).sum::<u64>()
    }
}

struct Shared {
    bytes: AtomicUsize,
    frames: AtomicUsize,
    /// Subscriptions of all clients: the observer encodes nothing while there are none.
    /// One count for every channel (not one per channel), so that a message is queued
    /// whenever any client could be offered it: a client's offered count is then exactly
    /// what was published on its channels from its subscription on.
    subscriptions: AtomicUsize,
    /// Subscriptions to the overlay: no frame is encoded to JPEG while there are none.
    image_subscriptions: AtomicUsize,
    /// The overlay's channel id.
    image: Option<u64>,
    stop: AtomicBool,
}

/// One connection's state, shared by the server thread (which offers) and the
/// connection's thread (which sends).
struct Conn {
    state: Mutex<ConnState>,
    wake: Condvar,
}

#[derive(Default)]
struct ConnState {
    /// channel id -> the client's subscription id
    subs: HashMap<u64, u32>,
    /// message data frames, oldest first
    queue: VecDeque<Vec<u8>>,
    bytes: usize,
    /// JSON messages (serverInfo, advertise, status), sent before the data, never dropped
    control: VecDeque<String>,
    /// the WebSocket handshake succeeded
    upgraded: bool,
    /// the connection ended: nothing more is offered
    closed: bool,
    report: ClientReport,
}

fn lock(c: &Conn) -> MutexGuard<'_, ConnState> {
    c.state.lock().unwrap_or_else(|e| e.into_inner())
}

impl Conn {
    /// Offers a message of `channel` to this client if it subscribed to it.
    fn offer(&self, channel: u64, ns: u64, payload: &[u8]) {
        let mut s = lock(self);
        let Some(&sub) = s.subs.get(&channel) else {
            return;
        };
        if s.closed {
            return;
        }
        s.report.offered += 1;
        let frame = MessageData::new(sub, ns, payload).to_bytes();
        if s.queue.len() >= CLIENT_BACKLOG || s.bytes + frame.len() > CLIENT_BYTES {
            s.report.dropped += 1;
            return;
        }
        s.bytes += frame.len();
        s.queue.push_back(frame);
        drop(s);
        self.wake.notify_one();
    }
}

/// The connections so far, with their threads (a finished one stays, for its report).
type ConnList = Mutex<Vec<(Arc<Conn>, Option<JoinHandle<()>>)>>;
type Conns = Arc<ConnList>;
/// serverInfo and advertise, as sent to every client.
type Hello = Arc<[String; 2]>;

/// The live view: an executor [`Observer`] feeding a WebSocket server thread.
pub struct LiveView {
    /// Per runtime channel: the index of its wire (channel id - 1).
    wires: Vec<Option<usize>>,
    tx: Option<SyncSender<Item>>,
    shared: Arc<Shared>,
    display: Option<Display>,
    dropped_frames: Rc<Cell<u64>>,
    report: LiveReport,
    time: TimeBase,
    pace: Option<Instant>,
    server: Option<JoinHandle<(u64, u64, u64)>>,
    acceptor: Option<JoinHandle<u64>>,
    conns: Conns,
    pub url: String,
}

/// `HOST:PORT` of `--foxglove`.
pub fn parse_addr(addr: &str) -> Result<(String, u16), String> {
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| {
        format!(
            "--foxglove {addr}: expected HOST:PORT, e.g. {DEFAULT_ADDR} (port 0: any free port)"
        )
    })?;
    let port = port
        .parse::<u16>()
        .map_err(|_| format!("--foxglove {addr}: port `{port}` is not a number from 0 to 65535"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(format!(
            "--foxglove {addr}: no host (use 127.0.0.1, or 0.0.0.0 for every interface)"
        ));
    }
    Ok((host.to_string(), port))
}

/// The `advertise` message of `graph`'s wires (ids 1..=n) and, with `image`, of the
/// overlay (id n + 1).
fn advertisement(graph: &Graph, wiring: &Wiring, image: bool) -> Result<String, String> {
    let mut channels = Vec::new();
    for (i, c) in wiring.channels.iter().enumerate() {
        let b = &graph.blocks[c.block];
        let schema =
            foxglove::Schema::new(c.msg.ros2_name(), "ros2msg", c.msg.schema().into_bytes());
        let ch = Channel::builder(i as u64 + 1, c.name.as_str(), "cdr")
            .with_schema((&schema).into())
            .with_metadata(BTreeMap::from([
                ("block".to_string(), b.name.clone()),
                ("kind".to_string(), b.kind.clone()),
            ]))
            .build()
            .map_err(|e| format!("--foxglove: channel {}: {e}", c.name))?;
        channels.push(ch.into_owned());
    }
    if image {
        let schema = CompressedImage::get_schema()
            .ok_or("--foxglove: the SDK gives no schema for CompressedImage")?;
        let ch = Channel::builder(
            wiring.len() as u64 + 1,
            IMAGE_TOPIC,
            CompressedImage::get_message_encoding(),
        )
        .with_schema((&schema).into())
        .build()
        .map_err(|e| format!("--foxglove: channel {IMAGE_TOPIC}: {e}"))?;
        channels.push(ch.into_owned());
    }
    Ok(Advertise::new(channels).to_string())
}

impl LiveView {
    /// Starts the server on `addr` and advertises every output of `graph`; `prefer`
    /// picks the overlay's telemetry channels (as `--rec`). `pace`: hold logical time
    /// to the wall clock (lockstep).
    pub fn start(graph: &Graph, addr: &str, prefer: &[&str], pace: bool) -> Result<Self, String> {
        let (host, port) = parse_addr(addr)?;
        let wiring = Wiring::new(graph);
        let wires = (0..wiring.len()).map(Some).collect();
        // none when there is nothing to draw (no image channel)
        let mut display = Display::new(graph, prefer).ok();
        let image_id = display.as_ref().map(|_| wiring.len() as u64 + 1);
        // what every client gets first: serverInfo (the session: this run) and advertise
        let session = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let advertise: Hello = Arc::new([
            ServerInfo::new("dart")
                .with_session_id(session.to_string())
                .to_string(),
            advertisement(graph, &wiring, image_id.is_some())?,
        ]);
        let listener = TcpListener::bind((host.as_str(), port))
            .and_then(|l| l.set_nonblocking(true).map(|()| l))
            .map_err(|e| format!("--foxglove {addr}: cannot serve: {e}"))?;
        let port = listener
            .local_addr()
            .map_err(|e| format!("--foxglove {addr}: cannot serve: {e}"))?
            .port();
        let url = if host.contains(':') {
            format!("ws://[{host}]:{port}")
        } else {
            format!("ws://{host}:{port}")
        };
        let (tx, rx) = sync_channel(QUEUE_MESSAGES);
        let shared = Arc::new(Shared {
            bytes: AtomicUsize::new(0),
            frames: AtomicUsize::new(0),
            subscriptions: AtomicUsize::new(0),
            image_subscriptions: AtomicUsize::new(0),
            image: image_id,
            stop: AtomicBool::new(false),
        });
        let dropped_frames = Rc::new(Cell::new(0));
        if let Some(d) = display.as_mut() {
            let (tx, shared, dropped) = (tx.clone(), shared.clone(), dropped_frames.clone());
            let time = graph.time;
            d.stream(Box::new(move |tick: Tick, w, h, bgr: &[u8]| {
                if shared.image_subscriptions.load(Ordering::Acquire) == 0 {
                    return;
                }
                if shared.frames.fetch_add(1, Ordering::AcqRel) >= FRAMES_IN_FLIGHT {
                    shared.frames.fetch_sub(1, Ordering::AcqRel);
                    dropped.set(dropped.get() + 1);
                    return;
                }
                let item = Item::Frame {
                    ns: time.nanos(tick),
                    w,
                    h,
                    bgr: bgr.to_vec(),
                };
                if tx.try_send(item).is_err() {
                    shared.frames.fetch_sub(1, Ordering::AcqRel);
                    dropped.set(dropped.get() + 1);
                }
            }));
        }
        let conns: Conns = Arc::default();
        let thread = |name: &str| std::thread::Builder::new().name(name.into());
        let cannot = |e: std::io::Error| format!("--foxglove: cannot start the server: {e}");
        let acceptor = {
            let (shared, conns, advertise) = (shared.clone(), conns.clone(), advertise.clone());
            thread("foxglove-accept")
                .spawn(move || accept(&listener, &shared, &conns, &advertise))
                .map_err(cannot)?
        };
        let server = {
            let (shared, conns) = (shared.clone(), conns.clone());
            thread("foxglove")
                .spawn(move || serve(rx, image_id, &shared, &conns))
                .map_err(cannot)?
        };
        Ok(Self {
            wires,
            tx: Some(tx),
            shared,
            display,
            dropped_frames,
            report: LiveReport::default(),
            time: graph.time,
            pace: pace.then(Instant::now),
            server: Some(server),
            acceptor: Some(acceptor),
            conns,
            url,
        })
    }

    /// Whether an overlay image channel is served.
    pub fn has_image(&self) -> bool {
        self.display.is_some()
    }

    /// Drains the queue, gives every client up to [`STOP_WAIT`] to take what is queued
    /// for it, closes the connections and says what was served.
    pub fn finish(mut self) -> LiveReport {
        // the server thread ends when the queue is drained and every sender is gone:
        // this one and the overlay's, inside the display
        self.tx = None;
        self.display = None;
        if let Some(s) = self.server.take()
            && let Ok((m, f, j)) = s.join()
        {
            self.report.messages = m;
            self.report.frames = f;
            self.report.jpeg_errors = j;
        }
        // every message is now offered: the connections finish (each within STOP_WAIT)
        self.shared.stop.store(true, Ordering::Release);
        if let Some(a) = self.acceptor.take() {
            self.report.refused = a.join().unwrap_or(0);
        }
        let conns = std::mem::take(&mut *self.conns.lock().unwrap_or_else(|e| e.into_inner()));
        for (c, _) in &conns {
            c.wake.notify_one();
        }
        for (c, h) in conns {
            if let Some(h) = h {
                let _ = h.join();
            }
            let s = lock(&c);
            if s.upgraded {
                self.report.clients.push(s.report.clone());
            } else {
                self.report.refused += 1;
            }
        }
        self.report.dropped_frames = self.dropped_frames.get();
        self.report
    }

    fn pace(&self, tick: Tick) {
        let Some(start) = self.pace else { return };
        let due = Duration::from_nanos(self.time.nanos(tick));
        let now = start.elapsed();
        // sleep in steps of at least 2 ms: the flight stays smooth, the VM stays idle
        if due > now + Duration::from_millis(2) {
            std::thread::sleep(due - now);
        }
    }
}

impl Observer for LiveView {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        self.pace(tick);
        if let Some(d) = self.display.as_mut() {
            d.published(tick, ch, slot);
        }
        let (Some(Some(wire)), Some(tx)) = (self.wires.get(ch), self.tx.as_ref()) else {
            return;
        };
        if self.shared.subscriptions.load(Ordering::Acquire) == 0 {
            return;
        }
        let mut bytes = Vec::with_capacity(64);
        slot.encode(&mut bytes);
        let n = bytes.len();
        if self.shared.bytes.fetch_add(n, Ordering::AcqRel) + n > QUEUE_BYTES {
            self.shared.bytes.fetch_sub(n, Ordering::AcqRel);
            self.report.dropped_messages += 1;
            return;
        }
        let item = Item::Msg {
            wire: *wire,
            ns: self.time.nanos(tick),
            bytes,
        };
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.bytes.fetch_sub(n, Ordering::AcqRel);
                self.report.dropped_messages += 1;
            }
        }
    }
}

/// The server thread: offers what the observer queued to every connection. Returns
/// (messages, frames, frames that failed to encode).
fn serve(
    rx: Receiver<Item>,
    image: Option<u64>,
    shared: &Shared,
    conns: &ConnList,
) -> (u64, u64, u64) {
    let (mut messages, mut frames, mut errors) = (0, 0, 0);
    let offer = |channel: u64, ns: u64, payload: &[u8]| {
        for (c, _) in conns.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            c.offer(channel, ns, payload);
        }
    };
    while let Ok(item) = rx.recv() {
        match item {
            Item::Msg { wire, ns, bytes } => {
                offer(wire as u64 + 1, ns, &bytes);
                shared.bytes.fetch_sub(bytes.len(), Ordering::AcqRel);
                messages += 1;
            }
            Item::Frame { ns, w, h, bgr } => {
                match (dart_vision::display::jpeg(w, h, &bgr), image) {
                    (Ok(jpeg), Some(id)) => {
                        let msg = CompressedImage {
                            timestamp: Some(Timestamp::new(
                                (ns / 1_000_000_000) as u32,
                                (ns % 1_000_000_000) as u32,
                            )),
                            frame_id: "camera".into(),
                            data: jpeg.into(),
                            format: "jpeg".into(),
                        };
                        let mut buf = Vec::with_capacity(msg.data.len() + 64);
                        if msg.encode(&mut buf).is_ok() {
                            offer(id, ns, &buf);
                            frames += 1;
                        } else {
                            errors += 1;
                        }
                    }
                    _ => errors += 1,
                }
                shared.frames.fetch_sub(1, Ordering::AcqRel);
            }
        }
    }
    (messages, frames, errors)
}

/// The accepting thread: a thread per connection, until the run ends. Returns the
/// connections refused.
fn accept(listener: &TcpListener, shared: &Arc<Shared>, conns: &Conns, advertise: &Hello) -> u64 {
    let mut refused = 0;
    while !shared.stop.load(Ordering::Acquire) {
        let (stream, addr) = match listener.accept() {
            Ok(s) => s,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            Err(_) => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        };
        let _ = socket2::SockRef::from(&stream).set_send_buffer_size(SOCKET_SEND_BUFFER);
        let mut all = conns.lock().unwrap_or_else(|e| e.into_inner());
        // the threads of connections that ended are joined now, not at the end of the
        // run (a viewer that reconnects often leaves no threads behind)
        for (_, h) in all.iter_mut() {
            if h.as_ref().is_some_and(JoinHandle::is_finished)
                && let Some(h) = h.take()
            {
                let _ = h.join();
            }
        }
        let open = all.iter().filter(|(c, _)| !lock(c).closed).count();
        if open >= MAX_CLIENTS {
            refused += 1;
            continue; // (dropping the stream closes it)
        }
        let conn = Arc::new(Conn {
            state: Mutex::new(ConnState {
                report: ClientReport {
                    addr: addr.to_string(),
                    ..ClientReport::default()
                },
                ..ConnState::default()
            }),
            wake: Condvar::new(),
        });
        let (c, shared, advertise) = (conn.clone(), shared.clone(), advertise.clone());
        let h = std::thread::Builder::new()
            .name("foxglove-client".into())
            .spawn(move || {
                if !client(stream, &c, &shared, &advertise[..]) {
                    lock(&c).closed = true;
                }
            });
        match h {
            Ok(h) => all.push((conn, Some(h))),
            Err(_) => refused += 1,
        }
    }
    refused
}

/// The WebSocket handshake: picks the first of [`SUBPROTOCOLS`] that the client offers.
fn handshake(stream: TcpStream) -> Option<WebSocket<TcpStream>> {
    stream.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    stream
        .set_write_timeout(Some(Duration::from_secs(5)))
        .ok()?;
    let pick = |req: &Request, mut resp: Response| -> Result<Response, ErrorResponse> {
        let offered: Vec<&str> = req
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .map(str::trim)
            .collect();
        match SUBPROTOCOLS.iter().find(|p| offered.contains(p)) {
            Some(p) => {
                resp.headers_mut()
                    .insert("sec-websocket-protocol", p.parse().expect("a header value"));
                Ok(resp)
            }
            None => {
                let mut e = ErrorResponse::new(Some(format!(
                    "dart serves the Foxglove WebSocket protocol: subprotocol {}",
                    SUBPROTOCOLS.join(" or ")
                )));
                *e.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
                Err(e)
            }
        }
    };
    let ws = tungstenite::accept_hdr(stream, pick).ok()?;
    ws.get_ref().set_nonblocking(true).ok()?;
    Some(ws)
}

/// How writing a message to the socket went.
enum Wrote {
    /// wholly written to the socket
    Done,
    /// partly written: the rest waits in the WebSocket's buffer
    Pending,
    /// the connection is gone
    Gone,
}

fn flush(ws: &mut WebSocket<TcpStream>, msg: Option<Message>) -> Wrote {
    let r = match msg {
        Some(m) => ws.write(m).and_then(|()| ws.flush()),
        None => ws.flush(),
    };
    match r {
        Ok(()) => Wrote::Done,
        Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => Wrote::Pending,
        Err(_) => Wrote::Gone,
    }
}

/// A connection's thread: reads the client's subscriptions, writes what is queued for it
/// one message at a time (a message counts as sent once wholly written to the socket),
/// and at the end of the run sends the rest and closes, or gives up after [`STOP_WAIT`]
/// and counts the rest as dropped. Returns false when the handshake failed.
fn client(stream: TcpStream, c: &Conn, shared: &Shared, hello: &[String]) -> bool {
    let Some(mut ws) = handshake(stream) else {
        return false;
    };
    {
        let mut s = lock(c);
        s.upgraded = true;
        s.control.extend(hello.iter().cloned());
    }
    // the message being written: (is data, not yet wholly on the socket)
    let mut pending: Option<bool> = None;
    let mut stop_at: Option<Instant> = None;
    let mut status_at: Option<Instant> = None;
    let mut told = 0;
    'run: loop {
        // what the client says
        loop {
            match ws.read() {
                Ok(Message::Text(t)) => subscriptions(c, shared, &t),
                Ok(Message::Close(_)) => break 'run,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => break,
                Err(_) => break 'run,
            }
        }
        // what is queued for it
        loop {
            if let Some(data) = pending {
                match flush(&mut ws, None) {
                    Wrote::Done => {
                        pending = None;
                        if data {
                            lock(c).report.sent += 1;
                        }
                    }
                    Wrote::Pending => break,
                    Wrote::Gone => break 'run,
                }
            }
            let next = {
                let mut s = lock(c);
                if let Some(t) = s.control.pop_front() {
                    Some((false, Message::text(t)))
                } else if let Some(f) = s.queue.pop_front() {
                    s.bytes -= f.len();
                    Some((true, Message::binary(f)))
                } else {
                    // caught up: say what it missed since the last time
                    let dropped = s.report.dropped;
                    if dropped > told && status_at.is_none_or(|t| t.elapsed() >= STATUS_EVERY) {
                        told = dropped;
                        status_at = Some(Instant::now());
                        let m = Status::warning(format!(
                            "dart: this client fell behind and missed {dropped} messages so \
                             far (at most {CLIENT_BACKLOG} are queued per client)"
                        ))
                        .with_id("dart.dropped")
                        .to_string();
                        Some((false, Message::text(m)))
                    } else {
                        None
                    }
                }
            };
            let Some((data, msg)) = next else { break };
            match flush(&mut ws, Some(msg)) {
                Wrote::Done => {
                    if data {
                        lock(c).report.sent += 1;
                    }
                }
                Wrote::Pending => {
                    pending = Some(data);
                    break;
                }
                Wrote::Gone => {
                    if data {
                        lock(c).report.dropped += 1;
                    }
                    break 'run;
                }
            }
        }
        // the end of the run
        if shared.stop.load(Ordering::Acquire) {
            let deadline = *stop_at.get_or_insert_with(|| Instant::now() + STOP_WAIT);
            let empty = {
                let s = lock(c);
                s.queue.is_empty() && s.control.is_empty()
            };
            if empty && pending.is_none() {
                let _ = ws.close(None);
                let end = Instant::now() + Duration::from_millis(200).min(STOP_WAIT);
                while matches!(flush(&mut ws, None), Wrote::Pending) && Instant::now() < end {
                    std::thread::sleep(POLL);
                }
                break;
            }
            if Instant::now() >= deadline {
                lock(c).report.left_behind = true;
                break;
            }
        }
        // wait for more to send, or poll the socket
        let s = lock(c);
        if pending.is_some() || (s.queue.is_empty() && s.control.is_empty()) {
            let _ = c.wake.wait_timeout(s, POLL);
        }
    }
    // what was not wholly written is dropped: the rest of the queue, and the message in
    // the WebSocket's buffer (the client receives at most a part of it, not a message)
    let mut s = lock(c);
    s.closed = true;
    let rest = s.queue.len() as u64 + u64::from(pending == Some(true));
    s.report.dropped += rest;
    s.queue.clear();
    s.control.clear();
    s.bytes = 0;
    let subs = std::mem::take(&mut s.subs);
    shared.subscriptions.fetch_sub(subs.len(), Ordering::AcqRel);
    if shared.image.is_some_and(|i| subs.contains_key(&i)) {
        shared.image_subscriptions.fetch_sub(1, Ordering::AcqRel);
    }
    true
}

/// Applies a client's `subscribe` / `unsubscribe` (other messages are ignored).
fn subscriptions(c: &Conn, shared: &Shared, text: &str) {
    let Ok(msg) = ClientMessage::parse_json(text) else {
        return;
    };
    let mut s = lock(c);
    match msg {
        ClientMessage::Subscribe(m) => {
            // all at once, under the lock: the server thread offers each message either
            // to all of them or to none
            for sub in m.subscriptions {
                if s.subs.insert(sub.channel_id, sub.id).is_none() {
                    shared.subscriptions.fetch_add(1, Ordering::AcqRel);
                    if Some(sub.channel_id) == shared.image {
                        shared.image_subscriptions.fetch_add(1, Ordering::AcqRel);
                    }
                }
            }
        }
        ClientMessage::Unsubscribe(m) => {
            let before = s.subs.len();
            let image = shared.image.and_then(|i| s.subs.get(&i).copied());
            s.subs.retain(|_, id| !m.subscription_ids.contains(id));
            shared
                .subscriptions
                .fetch_sub(before - s.subs.len(), Ordering::AcqRel);
            if image.is_some_and(|id| m.subscription_ids.contains(&id)) {
                shared.image_subscriptions.fetch_sub(1, Ordering::AcqRel);
            }
        }
        _ => {}
    }
}

/// The live view of `--foxglove [ADDR]`, or None without the flag; says where it
/// serves (stderr).
pub fn open(
    graph: &Graph,
    addr: Option<&str>,
    prefer: &[&str],
    pace: bool,
) -> Result<Option<LiveView>, String> {
    let Some(addr) = addr else { return Ok(None) };
    let v = LiveView::start(graph, addr, prefer, pace)?;
    eprintln!(
        "foxglove: serving {} wires{} on {} (Foxglove: Open connection){}",
        v.wires.iter().flatten().count(),
        if v.has_image() {
            format!(" and {IMAGE_TOPIC}")
        } else {
            String::new()
        },
        v.url,
        if pace {
            ", paced to the wall clock"
        } else {
            ""
        }
    );
    Ok(Some(v))
}

/// Stops the live view, prints what it served (stderr) and returns it.
pub fn close(v: Option<LiveView>) -> Option<LiveReport> {
    let v = v?;
    let url = v.url.clone();
    let r = v.finish();
    eprintln!("{}", summary(&r, &url));
    Some(r)
}

/// The end-of-run line.
pub fn summary(r: &LiveReport, url: &str) -> String {
    let mut s = format!(
        "foxglove: served {} messages and {} overlay frames on {url} to {} client{}",
        r.messages,
        r.frames,
        r.clients.len(),
        if r.clients.len() == 1 { "" } else { "s" }
    );
    if r.dropped() == 0 {
        s.push_str("; none dropped");
    }
    if r.dropped_messages + r.dropped_frames > 0 {
        s.push_str(&format!(
            "; DROPPED {} messages and {} frames before any client (the live view's queue \
             was full: the server thread fell behind)",
            r.dropped_messages, r.dropped_frames
        ));
    }
    for c in &r.clients {
        s.push_str(&format!(
            "; client {}: offered {}, sent {}, dropped {}",
            c.addr, c.offered, c.sent, c.dropped
        ));
        if c.dropped > 0 {
            s.push_str(" (IT FELL BEHIND");
            if c.left_behind {
                s.push_str(&format!(
                    ", and did not take the rest within {} s of the end: left behind",
                    STOP_WAIT.as_secs()
                ));
            }
            s.push(')');
        }
    }
    if r.refused > 0 {
        s.push_str(&format!(
            "; refused {} connections (more than {MAX_CLIENTS} clients, or not a WebSocket)",
            r.refused
        ));
    }
    if r.jpeg_errors > 0 {
        s.push_str(&format!("; {} frames failed to encode", r.jpeg_errors));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses() {
        assert_eq!(parse_addr("127.0.0.1:8765"), Ok(("127.0.0.1".into(), 8765)));
        assert_eq!(parse_addr("[::1]:0"), Ok(("::1".into(), 0)));
        assert!(
            parse_addr("localhost")
                .unwrap_err()
                .contains("expected HOST:PORT")
        );
        assert!(
            parse_addr("h:99999")
                .unwrap_err()
                .contains("port `99999` is not a number from 0 to 65535")
        );
        assert!(parse_addr(":80").unwrap_err().contains("no host"));
    }

    /// A client's queue keeps the first [`CLIENT_BACKLOG`] messages and counts the rest
    /// as dropped; a channel it did not subscribe to is not offered.
    #[test]
    fn a_full_client_queue_counts_what_it_drops() {
        let c = Conn {
            state: Mutex::new(ConnState::default()),
            wake: Condvar::new(),
        };
        lock(&c).subs.insert(3, 7);
        for i in 0..CLIENT_BACKLOG as u64 + 10 {
            c.offer(3, i, &[1, 2, 3]);
            c.offer(4, i, &[1, 2, 3]);
        }
        let s = lock(&c);
        assert_eq!(s.report.offered, CLIENT_BACKLOG as u64 + 10);
        assert_eq!(s.report.dropped, 10);
        assert_eq!(s.queue.len(), CLIENT_BACKLOG);
        // message data: opcode 1, the client's subscription id, log time, payload
        assert_eq!(s.queue[5][..5], [1, 7, 0, 0, 0]);
        assert_eq!(u64::from_le_bytes(s.queue[5][5..13].try_into().unwrap()), 5);
        assert_eq!(s.queue[5][13..], [1, 2, 3]);
        assert_eq!(s.bytes, CLIENT_BACKLOG * 16);
    }

    /// A client that reads nothing while more is offered than its queue and the sockets
    /// hold, then reads: it receives part of the messages, in order, then a status
    /// warning whose count is exactly what it did not receive; the end of the run then
    /// closes it, and its report says the same.
    #[test]
    fn a_client_that_catches_up_is_told_exactly_what_it_missed() {
        use tungstenite::client::IntoClientRequest;
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let at = listener.local_addr().unwrap();
        let shared = Arc::new(Shared {
            bytes: AtomicUsize::new(0),
            frames: AtomicUsize::new(0),
            subscriptions: AtomicUsize::new(0),
            image_subscriptions: AtomicUsize::new(0),
            image: None,
            stop: AtomicBool::new(false),
        });
        let conn = Arc::new(Conn {
            state: Mutex::new(ConnState::default()),
            wake: Condvar::new(),
        });
        let server = {
            let (c, shared) = (conn.clone(), shared.clone());
            std::thread::spawn(move || {
                let (s, _) = listener.accept().unwrap();
                socket2::SockRef::from(&s)
                    .set_send_buffer_size(SOCKET_SEND_BUFFER)
                    .unwrap();
                let hello = [
                    ServerInfo::new("t").to_string(),
                    Advertise::new([]).to_string(),
                ];
                client(s, &c, &shared, &hello)
            })
        };
        // a client on a 4 kB receive buffer (set before connecting: a small window)
        let sock =
            socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
        sock.set_recv_buffer_size(4096).unwrap();
        sock.connect(&at.into()).unwrap();
        let mut req = format!("ws://{at}").into_client_request().unwrap();
        req.headers_mut()
            .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
        let (mut ws, resp) = tungstenite::client(req, TcpStream::from(sock)).unwrap();
        assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.sdk.v1");
        ws.get_ref()
            .set_read_timeout(Some(Duration::from_secs(30)))
            .unwrap();
        let ops: Vec<String> = (0..2)
            .map(|_| {
                let t = ws.read().unwrap().into_text().unwrap();
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                v["op"].as_str().unwrap().to_string()
            })
            .collect();
        assert_eq!(ops, ["serverInfo", "advertise"]);
        ws.send(Message::text(
            r#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":1}]}"#,
        ))
        .unwrap();
        let t0 = Instant::now();
        while shared.subscriptions.load(Ordering::Acquire) == 0 {
            assert!(t0.elapsed() < Duration::from_secs(30), "never subscribed");
            std::thread::sleep(Duration::from_millis(1));
        }
        // 20 MB: far beyond the queue (4096 messages) and the sockets' buffers
        const N: u64 = 20_000;
        for i in 0..N {
            conn.offer(1, i, &[7; 1000]);
            conn.offer(2, i, &[7; 1000]); // not subscribed: not offered
        }
        let (mut got, mut last) = (0u64, None);
        let missed: u64 = loop {
            match ws.read().unwrap() {
                Message::Binary(b) => {
                    assert_eq!(b[..5], [1, 9, 0, 0, 0]);
                    let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    assert!(t < N && last.is_none_or(|l| t > l), "{t} after {last:?}");
                    assert_eq!(b.len(), 1013);
                    last = Some(t);
                    got += 1;
                }
                Message::Text(t) => {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    assert_eq!(v["op"], "status");
                    assert_eq!(v["level"], 1, "a warning");
                    assert_eq!(v["id"], "dart.dropped");
                    let m = v["message"].as_str().unwrap();
                    let n = m.split("missed ").nth(1).unwrap();
                    break n.split(' ').next().unwrap().parse().unwrap();
                }
                m => panic!("{m:?}"),
            }
        };
        assert!(missed > 0 && got > 0, "got {got}, missed {missed}");
        assert_eq!(got + missed, N);
        // the end of the run: nothing queued, so a close
        shared.stop.store(true, Ordering::Release);
        conn.wake.notify_one();
        assert!(matches!(ws.read(), Ok(Message::Close(_))));
        assert!(server.join().unwrap());
        let s = lock(&conn);
        assert_eq!(
            (s.report.offered, s.report.sent, s.report.dropped),
            (N, got, missed)
        );
        assert!(!s.report.left_behind);
        assert_eq!(shared.subscriptions.load(Ordering::Acquire), 0);
    }
}
