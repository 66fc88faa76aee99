//! `--foxglove [ADDR]` of `dart run` and `dart sim`: every wire of the graph served
//! live over the Foxglove WebSocket protocol (the `foxglove` SDK's server), so that
//! Foxglove (Open connection, `ws://ADDR`) or any client of the protocol shows the
//! flight while it runs: the thesis's `--plot` and `--ssh` windows, in one viewer.
//!
//! * **Channels.** One per output wire (`block.port`), with the same schema as the log:
//!   `ros2msg` text `dart_msgs/msg/TYPE` and CDR payloads, the very bytes the recorder
//!   writes (the SDK takes any schema and message encoding; Foxglove decodes
//!   `ros2msg` + `cdr` natively, so no JSON twin is needed). Log time = logical time
//!   (tick in ns, as in the log). Plus `/camera/overlay`, a `foxglove.CompressedImage`
//!   (JPEG) of the display sink's frame with the telemetry overlay of Fig. 5.8
//!   (`dart_vision::display`), when the graph has images or marker detections.
//! * **Never blocking the run.** The executor's observer only checks whether anyone
//!   subscribed to a wire, encodes it and hands it to a bounded queue (8192 messages,
//!   64 MB, at most 2 overlay frames in flight); the server thread drains the queue into
//!   the SDK, whose per-client queues are lossy too (each client's backlog keeps the
//!   newest [`CLIENT_BACKLOG`] messages, the SDK drops the oldest). What the queue had to
//!   drop is counted and reported at the end of the run. The SDK does not count what it
//!   drops for a client that falls behind (a slow network, a client that stopped
//!   reading); it only logs "outbox for client ... full" (at most every 30 s), which
//!   [`OutboxWatch`] notices, so the end of the run says that a client fell behind
//!   instead of "none dropped". In real time the observer already runs on the caller's
//!   thread, not on the rate threads.
//! * **Pacing.** A lockstep run with `--foxglove` is paced to the wall clock (logical
//!   time never runs ahead of real time), so that the flight is watched at its speed;
//!   the bits are those of any lockstep run.

use dart_framework::Graph;
use dart_framework::exec::{Observer, Wiring};
use dart_framework::msg::AnySlot;
use dart_framework::time::{Tick, TimeBase};
use dart_vision::display::Display;
use foxglove::messages::{CompressedImage, Timestamp};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use std::cell::Cell;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

/// Where `--foxglove` without a value serves: Foxglove's default port, this machine only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The overlay video's topic.
pub const IMAGE_TOPIC: &str = "/camera/overlay";
const QUEUE_MESSAGES: usize = 8192;
const QUEUE_BYTES: usize = 64 << 20;
const FRAMES_IN_FLIGHT: usize = 2;
/// How long the end of a run waits for the clients to take the close.
const STOP_WAIT: Duration = Duration::from_secs(2);
/// Messages the SDK queues per client (the newest; it drops the oldest beyond).
pub const CLIENT_BACKLOG: usize = 1024;

/// "outbox for client ... full" events of the SDK seen in this process.
static OUTBOX_FULL: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A `tracing` subscriber that sees only the foxglove SDK's events and counts the one
/// it logs when a client's queue overflows (`send_lossy`: the oldest messages dropped).
/// The SDK throttles that event to one per 30 s, so the count says that, and about when,
/// a client fell behind, not how many messages it lost.
pub struct OutboxWatch;

impl tracing::Subscriber for OutboxWatch {
    fn enabled(&self, m: &tracing::Metadata<'_>) -> bool {
        m.is_event() && m.target().starts_with("foxglove") && *m.level() <= tracing::Level::INFO
    }
    fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }
    fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}
    fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}
    fn event(&self, e: &tracing::Event<'_>) {
        struct Message(String);
        impl tracing::field::Visit for Message {
            fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                if f.name() == "message" {
                    self.0 = format!("{v:?}");
                }
            }
        }
        let mut m = Message(String::new());
        e.record(&mut m);
        if m.0.starts_with("outbox for client") && m.0.ends_with("full") {
            OUTBOX_FULL.fetch_add(1, Ordering::AcqRel);
        }
    }
    fn enter(&self, _: &tracing::span::Id) {}
    fn exit(&self, _: &tracing::span::Id) {}
}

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

/// What the live view did, printed at the end of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiveReport {
    pub messages: u64,
    pub frames: u64,
    pub dropped_messages: u64,
    pub dropped_frames: u64,
    pub jpeg_errors: u64,
    /// The SDK's "a client's queue is full" events ([`OutboxWatch`]): a client fell
    /// behind and lost messages that nobody counted.
    pub client_overflows: u64,
    /// A client did not take the end of the stream within [`STOP_WAIT`].
    pub stuck_clients: bool,
}

struct Shared {
    bytes: AtomicUsize,
    frames: AtomicUsize,
}

/// The live view: an executor [`Observer`] feeding a WebSocket server thread.
pub struct LiveView {
    /// Per runtime channel: (index into `channels`, the SDK channel).
    wires: Vec<Option<(usize, Arc<RawChannel>)>>,
    tx: Option<SyncSender<Item>>,
    shared: Arc<Shared>,
    display: Option<Display>,
    dropped_frames: Rc<Cell<u64>>,
    report: LiveReport,
    overflows_before: u64,
    time: TimeBase,
    pace: Option<Instant>,
    server: Option<std::thread::JoinHandle<(u64, u64, u64)>>,
    handle: Option<WebSocketServerHandle>,
    /// The SDK context the channels and the server belong to: alive as long as they are.
    _ctx: Arc<Context>,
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

impl LiveView {
    /// Starts the server on `addr` and advertises every output of `graph`; `prefer`
    /// picks the overlay's telemetry channels (as `--rec`). `pace`: hold logical time
    /// to the wall clock (lockstep).
    pub fn start(graph: &Graph, addr: &str, prefer: &[&str], pace: bool) -> Result<Self, String> {
        let (host, port) = parse_addr(addr)?;
        // (a subscriber set before, by a program that embeds this, is kept)
        let _ = tracing::subscriber::set_global_default(OutboxWatch);
        let overflows_before = OUTBOX_FULL.load(Ordering::Acquire);
        let ctx = Context::new();
        let wiring = Wiring::new(graph);
        let mut channels = Vec::new();
        let mut wires = vec![None; wiring.len()];
        for (c, slot) in wiring.channels.iter().zip(wires.iter_mut()) {
            let b = &graph.blocks[c.block];
            let ch = ctx
                .channel_builder(c.name.as_str())
                .message_encoding("cdr")
                .schema(Schema::new(
                    c.msg.ros2_name(),
                    "ros2msg",
                    c.msg.schema().into_bytes(),
                ))
                .add_metadata("block", &b.name)
                .add_metadata("kind", &b.kind)
                .build_raw()
                .map_err(|e| format!("--foxglove: channel {}: {e}", c.name))?;
            *slot = Some((channels.len(), ch.clone()));
            channels.push(ch);
        }
        // none when there is nothing to draw (no image channel)
        let mut display = Display::new(graph, prefer).ok();
        let image: Option<Arc<Channel<CompressedImage>>> = display
            .as_ref()
            .map(|_| Arc::new(ctx.channel_builder(IMAGE_TOPIC).build::<CompressedImage>()));
        let handle = ctx
            .websocket_server()
            .name("dart")
            .message_backlog_size(CLIENT_BACKLOG)
            .bind(host.clone(), port)
            .start_blocking()
            .map_err(|e| format!("--foxglove {addr}: cannot serve: {e}"))?;
        let url = format!("ws://{host}:{}", handle.port());
        let (tx, rx) = sync_channel(QUEUE_MESSAGES);
        let shared = Arc::new(Shared {
            bytes: AtomicUsize::new(0),
            frames: AtomicUsize::new(0),
        });
        let dropped_frames = Rc::new(Cell::new(0));
        if let (Some(d), Some(img)) = (display.as_mut(), image.as_ref()) {
            let (tx, shared, dropped, img) = (
                tx.clone(),
                shared.clone(),
                dropped_frames.clone(),
                img.clone(),
            );
            let time = graph.time;
            d.stream(Box::new(move |tick: Tick, w, h, bgr: &[u8]| {
                if !img.has_sinks() {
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
        let server = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("foxglove".into())
                .spawn(move || serve(rx, &channels, image.as_deref(), &shared))
                .map_err(|e| format!("--foxglove: cannot start the server thread: {e}"))?
        };
        Ok(Self {
            wires,
            tx: Some(tx),
            shared,
            display,
            dropped_frames,
            report: LiveReport::default(),
            overflows_before,
            time: graph.time,
            pace: pace.then(Instant::now),
            server: Some(server),
            handle: Some(handle),
            _ctx: ctx,
            url,
        })
    }

    /// Whether an overlay image channel is served.
    pub fn has_image(&self) -> bool {
        self.display.is_some()
    }

    /// Drains the queue, stops the server and says what was served.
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
        if let Some(h) = self.handle.take() {
            // a graceful stop waits for every client to take the close; one that stopped
            // reading never does (its socket is full): wait a bounded time, then leave it
            // (its task ends with the process)
            let shutdown = h.stop();
            let (tx, rx) = std::sync::mpsc::channel();
            let waiter = std::thread::Builder::new()
                .name("foxglove-stop".into())
                .spawn(move || {
                    shutdown.wait_blocking();
                    let _ = tx.send(());
                });
            if waiter.is_ok() && rx.recv_timeout(STOP_WAIT).is_err() {
                self.report.stuck_clients = true;
            }
        }
        self.report.dropped_frames = self.dropped_frames.get();
        self.report.client_overflows = OUTBOX_FULL.load(Ordering::Acquire) - self.overflows_before;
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
        let (Some(Some((wire, chan))), Some(tx)) = (self.wires.get(ch), self.tx.as_ref()) else {
            return;
        };
        if !chan.has_sinks() {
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

/// The server thread: publishes what the observer queued. Returns (messages, frames,
/// frames that failed to encode).
fn serve(
    rx: Receiver<Item>,
    channels: &[Arc<RawChannel>],
    image: Option<&Channel<CompressedImage>>,
    shared: &Shared,
) -> (u64, u64, u64) {
    let (mut messages, mut frames, mut errors) = (0, 0, 0);
    while let Ok(item) = rx.recv() {
        match item {
            Item::Msg { wire, ns, bytes } => {
                channels[wire].log_with_meta(&bytes, PartialMetadata { log_time: Some(ns) });
                shared.bytes.fetch_sub(bytes.len(), Ordering::AcqRel);
                messages += 1;
            }
            Item::Frame { ns, w, h, bgr } => {
                match (dart_vision::display::jpeg(w, h, &bgr), image) {
                    (Ok(jpeg), Some(img)) => {
                        let msg = CompressedImage {
                            timestamp: Some(Timestamp::new(
                                (ns / 1_000_000_000) as u32,
                                (ns % 1_000_000_000) as u32,
                            )),
                            frame_id: "camera".into(),
                            data: jpeg.into(),
                            format: "jpeg".into(),
                        };
                        img.log_with_meta(&msg, PartialMetadata { log_time: Some(ns) });
                        frames += 1;
                    }
                    _ => errors += 1,
                }
                shared.frames.fetch_sub(1, Ordering::AcqRel);
            }
        }
    }
    (messages, frames, errors)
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

/// Stops the live view and prints what it served (stderr).
pub fn close(v: Option<LiveView>) {
    if let Some(v) = v {
        let url = v.url.clone();
        eprintln!("{}", summary(&v.finish(), &url));
    }
}

/// The end-of-run line.
pub fn summary(r: &LiveReport, url: &str) -> String {
    let mut s = format!(
        "foxglove: served {} messages and {} overlay frames on {url}",
        r.messages, r.frames
    );
    if r.dropped_messages + r.dropped_frames > 0 {
        s.push_str(&format!(
            "; DROPPED {} messages and {} frames (the live view's queue was full: a slow \
             client or server thread)",
            r.dropped_messages, r.dropped_frames
        ));
    } else if r.client_overflows == 0 {
        s.push_str("; none dropped");
    }
    if r.client_overflows > 0 {
        s.push_str(&format!(
            "; A CLIENT FELL BEHIND: its queue of {CLIENT_BACKLOG} messages overflowed and \
             the SDK dropped the oldest (it does not count them; the client missed messages)"
        ));
    }
    if r.stuck_clients {
        s.push_str(&format!(
            "; a client did not take the close within {} s (not reading): left behind",
            STOP_WAIT.as_secs()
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
}
