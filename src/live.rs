//! Live view in Foxglove without a ROS install: `palpate serve --foxglove [ADDR]`.
//!
//! A WebSocket server speaking the Foxglove WebSocket protocol (subprotocol
//! `foxglove.websocket.v1`), served by the Foxglove SDK (the `foxglove` crate), on
//! loopback by default ([`DEFAULT_ADDR`]). It advertises the channels the node
//! publishes over DDS for viewers, under the same topic names and ROS 2 types as the
//! recording ([`crate::record::topic_name`], [`crate::record::topic_type`]): each
//! channel's message encoding is `cdr` and its schema the `ros2msg` text rosbag2
//! writes ([`crate::msgs::schema::definition`]), so Foxglove decodes them natively, as
//! it does a recording or a ROS 2 bridge:
//!
//! - `<ns>/mesh/marker` (`visualization_msgs/msg/Marker`, the surface) and
//!   `<ns>/tools/markers` (`MarkerArray`: tool shapes, contact points, force arrows),
//!   `/tf` (`tf2_msgs/msg/TFMessage`), `<ns>/mesh/state`, `<ns>/contacts` and
//!   `<ns>/coupling` (`palpate_msgs/msg/CouplingState`, when a tool is coupled), at
//!   the mesh rate;
//! - `<ns>/tool/<name>/wrench` (`geometry_msgs/msg/WrenchStamped`) every tick;
//! - `<ns>/diagnostics` (`diagnostic_msgs/msg/DiagnosticArray`) at 1 Hz;
//! - `<ns>/mesh/topology` (`palpate_msgs/msg/MeshTopology`), sent again whenever a
//!   client subscribes to it (DDS keeps it transient-local; a WebSocket client that
//!   subscribes late gets it the same way).
//!
//! The loop never waits on the WebSocket. It asks [`LiveView::wants`] whether any
//! client is subscribed to a channel (an atomic flag, refreshed by the live view's
//! thread every [`REFRESH`]), builds only those messages, and hands them over with
//! [`LiveView::offer`], a `try_send` into a bounded queue ([`QUEUE`]): when the
//! queue is full the message is dropped and counted ([`LiveView::dropped`], in the
//! node's `diagnostics` as `foxglove_dropped`). The live view's thread encodes each
//! message to CDR and logs it on its channel ([`LiveView::logged`],
//! `foxglove_logged`); the SDK queues it per client, [`CLIENT_BACKLOG`] messages
//! deep, so neither a slow client nor a stalled socket reaches back into the loop.
//!
//! ## What the SDK drops, and what of it is counted
//! For a client that reads too slowly the SDK drops the oldest messages of its
//! queue to make room (its documented buffering). The `foxglove` crate (0.30) keeps
//! no count of them and gives no way to see a client's queue: its sink discards the
//! result of the lossy send, and the only trace is an `info` log, "outbox for client
//! ADDR full", at most once every 30 s for the whole process (one throttle shared by
//! every client and server). [`SdkDropReports`], a `tracing` layer that `palpate`
//! installs, counts those log lines ([`LiveView::outbox_full`],
//! `foxglove_outbox_full`). So: 0 means the SDK dropped nothing; `n > 0` means it
//! dropped messages in at least `n` distinct 30-s spans, of one client or several;
//! how many messages, and whose, is not known. Without the layer (the library used
//! without it) the count is `None`, not 0.
//!
//! The SDK's server runs on a tokio runtime of its own (one worker), separate from
//! the DDS node's.

use crate::msgs::schema::{definition, to_cdr, UnknownType};
use crate::msgs::{
    ContactState, CouplingState, DeformedMesh, DiagnosticArray, Marker, MarkerArray, MeshTopology,
    TfMessage, WrenchStamped,
};
use crate::record::{topic_name, topic_type, Topic};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;
use tracing_subscriber::layer::{Context as LayerContext, Filter, Layer};

/// Where `--foxglove` serves when given no address: loopback, Foxglove's usual port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Depth of the queue from the loop to the live view's thread (messages).
pub const QUEUE: usize = 256;

/// Depth of each client's queue in the SDK (messages; the SDK's default, stated
/// here so that the figure the docs give is the one in use): a client this far
/// behind loses its oldest messages.
pub const CLIENT_BACKLOG: usize = 1024;

/// How often the live view's thread refreshes which channels have subscribers, and
/// resends the topology to a new subscriber, when no message arrives meanwhile.
pub const REFRESH: Duration = Duration::from_millis(50);

/// How long stopping waits for the clients' connections to close.
pub const STOP_WAIT: Duration = Duration::from_secs(1);

/// Error of [`LiveView::start`] and [`parse_addr`].
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address given to `--foxglove` does not parse.
    #[error("--foxglove {0}: expected HOST:PORT (an IP address, e.g. 127.0.0.1:8765) or a port")]
    Addr(String),
    /// A channel's type has no schema.
    #[error(transparent)]
    Schema(#[from] UnknownType),
    /// The SDK refused a channel.
    #[error("Foxglove channel {topic}: {reason}")]
    Channel {
        /// The channel's topic.
        topic: String,
        /// The SDK's error.
        reason: String,
    },
    /// The server could not start (the address is taken, or not local).
    #[error("Foxglove WebSocket server on {addr}: {reason}")]
    Server {
        /// The address asked for.
        addr: SocketAddr,
        /// The SDK's error.
        reason: String,
    },
    /// The runtime or thread of the live view could not be made.
    #[error("Foxglove live view: {0}")]
    Io(#[from] std::io::Error),
}

/// The address of `--foxglove ADDR`: `HOST:PORT` with an IP address, or a bare port
/// on loopback.
pub fn parse_addr(s: &str) -> Result<SocketAddr, LiveError> {
    let s = s.trim();
    if let Ok(port) = s.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    s.parse::<SocketAddr>()
        .map_err(|_| LiveError::Addr(s.to_string()))
}

/// A channel of the live view, as the loop names it to [`LiveView::wants`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `mesh/state`.
    MeshState,
    /// `mesh/marker`.
    Marker,
    /// `contacts`.
    Contacts,
    /// `tools/markers`.
    ToolMarkers,
    /// `/tf`.
    Tf,
    /// `coupling`.
    Coupling,
    /// `diagnostics`.
    Diagnostics,
    /// Tool `k`'s `wrench`.
    Wrench(usize),
}

/// What the loop builds at the mesh rate for the channels that have subscribers
/// (`None` for the others).
#[derive(Debug, Default)]
pub struct Frame {
    /// `mesh/state`.
    pub state: Option<DeformedMesh>,
    /// `mesh/marker`.
    pub marker: Option<Marker>,
    /// `contacts`.
    pub contacts: Option<ContactState>,
    /// `tools/markers`.
    pub tools: Option<MarkerArray>,
    /// `/tf`.
    pub tf: Option<TfMessage>,
    /// `coupling`.
    pub coupling: Option<CouplingState>,
}

/// A message from the loop to the live view, with its log time (ns since the epoch).
#[derive(Debug)]
pub enum LiveMsg {
    /// Tool `k`'s wrench of a tick.
    Wrench(usize, WrenchStamped),
    /// The mesh-rate messages.
    Frame(Box<Frame>),
    /// The loop's diagnostics.
    Diagnostics(DiagnosticArray),
}

/// Index of each channel in the live view's tables: the fixed channels, then one
/// wrench per tool.
const MESH_STATE: usize = 0;
const MARKER: usize = 1;
const CONTACTS: usize = 2;
const TOOL_MARKERS: usize = 3;
const TF: usize = 4;
const DIAGNOSTICS: usize = 5;
const TOPOLOGY: usize = 6;
const COUPLING: usize = 7;
const FIXED: usize = 8;

fn index(c: Channel) -> usize {
    match c {
        Channel::MeshState => MESH_STATE,
        Channel::Marker => MARKER,
        Channel::Contacts => CONTACTS,
        Channel::ToolMarkers => TOOL_MARKERS,
        Channel::Tf => TF,
        Channel::Coupling => COUPLING,
        Channel::Diagnostics => DIAGNOSTICS,
        Channel::Wrench(k) => FIXED + k,
    }
}

/// Sets a flag when a client subscribes to the topology channel, so that the live
/// view's thread sends it again.
struct TopologyListener {
    topic: String,
    resend: Arc<AtomicBool>,
}

impl ServerListener for TopologyListener {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if channel.topic() == self.topic {
            self.resend.store(true, Ordering::SeqCst);
        }
    }
}

/// The SDK's "outbox for client ... full" reports seen so far in this process.
static OUTBOX_FULL: AtomicU64 = AtomicU64::new(0);
/// Whether an [`SdkDropReports`] layer is installed (else nothing is counted).
static WATCHING: AtomicBool = AtomicBool::new(false);

/// A `tracing` layer that counts the Foxglove SDK's reports of a client's full
/// queue (see the module docs for what they do and do not tell). Install it with
/// [`SdkDropReports::layer`] beside the program's own log layer: it has its own
/// filter (the SDK's `info` events), so it sees them whatever the log shows.
#[derive(Debug, Default, Clone, Copy)]
pub struct SdkDropReports;

impl SdkDropReports {
    /// The layer with its filter: `foxglove` events at `info` and above.
    pub fn layer<S>() -> impl Layer<S>
    where
        S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    {
        SdkDropReports.with_filter(SdkEvents)
    }

    /// Reports counted so far in this process; `None` without the layer.
    pub fn count() -> Option<u64> {
        WATCHING
            .load(Ordering::Relaxed)
            .then(|| OUTBOX_FULL.load(Ordering::Relaxed))
    }
}

/// The text of the SDK's report (foxglove 0.30, `websocket::connected_client::send_lossy`).
const OUTBOX_FULL_PREFIX: &str = "outbox for client ";

/// Finds the report in an event's message.
struct MessageIs(bool);

impl tracing::field::Visit for MessageIs {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let m = format!("{value:?}");
            self.0 |= m.starts_with(OUTBOX_FULL_PREFIX) && m.ends_with(" full");
        }
    }
    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            self.0 |= value.starts_with(OUTBOX_FULL_PREFIX) && value.ends_with(" full");
        }
    }
}

impl<S: tracing::Subscriber> Layer<S> for SdkDropReports {
    fn on_register_dispatch(&self, _subscriber: &tracing::Dispatch) {
        WATCHING.store(true, Ordering::Relaxed);
    }

    fn on_layer(&mut self, _subscriber: &mut S) {
        WATCHING.store(true, Ordering::Relaxed);
    }

    fn on_event(&self, event: &tracing::Event<'_>, _ctx: LayerContext<'_, S>) {
        let mut v = MessageIs(false);
        event.record(&mut v);
        if v.0 {
            OUTBOX_FULL.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The filter of [`SdkDropReports`]: the `foxglove` crate's events at `info` and up.
struct SdkEvents;

impl<S> Filter<S> for SdkEvents {
    fn enabled(&self, meta: &tracing::Metadata<'_>, _cx: &LayerContext<'_, S>) -> bool {
        is_sdk(meta)
    }

    fn callsite_enabled(
        &self,
        meta: &'static tracing::Metadata<'static>,
    ) -> tracing::subscriber::Interest {
        if is_sdk(meta) {
            tracing::subscriber::Interest::always()
        } else {
            tracing::subscriber::Interest::never()
        }
    }

    fn max_level_hint(&self) -> Option<tracing::level_filters::LevelFilter> {
        Some(tracing::level_filters::LevelFilter::INFO)
    }
}

fn is_sdk(meta: &tracing::Metadata<'_>) -> bool {
    let t = meta.target();
    meta.is_event()
        && *meta.level() <= tracing::Level::INFO
        && (t == "foxglove" || t.starts_with("foxglove::"))
}

/// The running live view: the loop's end of it.
pub struct LiveView {
    tx: Option<SyncSender<(u64, LiveMsg)>>,
    wanted: Arc<[AtomicBool]>,
    dropped: Arc<AtomicU64>,
    logged: Arc<AtomicU64>,
    /// The SDK's reports counted before this view started.
    reports_before: Option<u64>,
    addr: SocketAddr,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl LiveView {
    /// Starts the WebSocket server on `addr` (port 0: any free port, see
    /// [`LiveView::addr`]) with the channels of a node in namespace `ns` with tools
    /// `names`, and the thread that feeds it. `topology` is what `mesh/topology`
    /// sends to each subscriber.
    pub fn start(
        addr: SocketAddr,
        ns: &str,
        names: &[String],
        topology: MeshTopology,
    ) -> Result<LiveView, LiveError> {
        let ctx = Context::new();
        let mut topics = vec![
            Topic::MeshState,
            Topic::Marker,
            Topic::Contacts,
            Topic::ToolMarkers,
            Topic::Tf,
            Topic::Diagnostics,
            Topic::Topology,
            Topic::Coupling,
        ];
        topics.extend((0..names.len()).map(Topic::Wrench));
        let mut channels = Vec::with_capacity(topics.len());
        for &t in &topics {
            let topic = topic_name(ns, names, t);
            let ty = topic_type(t);
            let schema = Schema::new(ty, "ros2msg", definition(ty)?.into_bytes());
            let ch = ChannelBuilder::new(&topic)
                .context(&ctx)
                .message_encoding("cdr")
                .schema(schema)
                .build_raw()
                .map_err(|e| LiveError::Channel {
                    topic: topic.clone(),
                    reason: e.to_string(),
                })?;
            channels.push(ch);
        }
        let resend = Arc::new(AtomicBool::new(false));
        let listener = Arc::new(TopologyListener {
            topic: topic_name(ns, names, Topic::Topology),
            resend: resend.clone(),
        });
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("palpate-foxglove-ws")
            .enable_all()
            .build()?;
        let server = rt
            .block_on(
                WebSocketServer::new()
                    .name("palpate")
                    .context(&ctx)
                    .listener(listener)
                    .message_backlog_size(CLIENT_BACKLOG)
                    .bind(addr.ip().to_string(), addr.port())
                    .start(),
            )
            .map_err(|e| LiveError::Server {
                addr,
                reason: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let wanted: Arc<[AtomicBool]> = (0..channels.len())
            .map(|_| AtomicBool::new(false))
            .collect();
        let dropped = Arc::new(AtomicU64::new(0));
        let logged = Arc::new(AtomicU64::new(0));
        let (tx, rx) = sync_channel(QUEUE);
        let feeder = Feeder {
            _ctx: ctx,
            channels,
            logged: logged.clone(),
            wanted: wanted.clone(),
            resend,
            topology: to_cdr(&topology),
        };
        let thread = std::thread::Builder::new()
            .name("palpate-foxglove".into())
            .spawn(move || {
                feeder.run(rx);
                // Stop the server, closing the clients' sockets, before its runtime.
                // The SDK waits for each client's task to end, which a client that
                // stopped reading delays until it goes away: wait [`STOP_WAIT`] at
                // most, then drop the runtime (which cancels what is left).
                let stopping = server.stop();
                rt.block_on(async {
                    let _ = tokio::time::timeout(STOP_WAIT, stopping.wait()).await;
                });
                rt.shutdown_timeout(Duration::from_millis(200));
            })?;
        Ok(LiveView {
            tx: Some(tx),
            wanted,
            dropped,
            logged,
            reports_before: SdkDropReports::count(),
            addr: bound,
            thread: Some(thread),
        })
    }

    /// The address the server listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether some client is subscribed to `c` (as of the last refresh): the loop
    /// builds and offers only those messages.
    pub fn wants(&self, c: Channel) -> bool {
        self.wanted
            .get(index(c))
            .is_some_and(|w| w.load(Ordering::Relaxed))
    }

    /// Whether some client is subscribed to any of the mesh-rate channels.
    pub fn wants_frame(&self) -> bool {
        [
            Channel::MeshState,
            Channel::Marker,
            Channel::Contacts,
            Channel::ToolMarkers,
            Channel::Tf,
            Channel::Coupling,
        ]
        .into_iter()
        .any(|c| self.wants(c))
    }

    /// Hands `msg` (logged at `log_time`, ns since the epoch) to the live view's
    /// thread without waiting; when its queue is full the message is dropped and
    /// counted. Returns whether it was queued.
    pub fn offer(&self, log_time: u64, msg: LiveMsg) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send((log_time, msg)) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Messages dropped so far because the live view's queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Messages handed to the SDK so far: logged on a channel some client was
    /// subscribed to (each then queued once per subscribed client).
    pub fn logged(&self) -> u64 {
        self.logged.load(Ordering::Relaxed)
    }

    /// The SDK's reports of a client's full queue since this view started (see the
    /// module docs: 0 when the SDK dropped nothing, otherwise at least one per 30 s
    /// with drops; not a count of messages). `None` when no [`SdkDropReports`]
    /// layer is installed.
    pub fn outbox_full(&self) -> Option<u64> {
        SdkDropReports::count().map(|n| n - self.reports_before.unwrap_or(0))
    }

    /// Stops the server (its clients are disconnected) and the thread; returns
    /// [`LiveView::outbox_full`] as of then.
    pub fn finish(mut self) -> Option<u64> {
        self.shutdown();
        self.outbox_full()
    }

    fn shutdown(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The live view's thread: encodes what the loop offers and logs it on its channel.
struct Feeder {
    /// The SDK's context of the channels and the server (which holds it weakly: it
    /// must live as long as the server).
    _ctx: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    /// Messages logged on a channel with subscribers.
    logged: Arc<AtomicU64>,
    wanted: Arc<[AtomicBool]>,
    resend: Arc<AtomicBool>,
    topology: Vec<u8>,
}

impl Feeder {
    fn run(&self, rx: Receiver<(u64, LiveMsg)>) {
        loop {
            self.refresh();
            match rx.recv_timeout(REFRESH) {
                Ok((t, msg)) => self.log(t, msg),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
    }

    /// Which channels have subscribers; the topology to a new subscriber.
    fn refresh(&self) {
        for (w, ch) in self.wanted.iter().zip(&self.channels) {
            w.store(ch.has_sinks(), Ordering::Relaxed);
        }
        if self.resend.swap(false, Ordering::SeqCst) {
            self.channels[TOPOLOGY].log_with_meta(
                &self.topology,
                PartialMetadata::with_log_time(crate::record::wall_ns()),
            );
        }
    }

    fn put<T: serde::Serialize>(&self, k: usize, t: u64, msg: Option<&T>) {
        let (Some(msg), Some(ch)) = (msg, self.channels.get(k)) else {
            return;
        };
        if ch.has_sinks() {
            ch.log_with_meta(&to_cdr(msg), PartialMetadata::with_log_time(t));
            self.logged.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn log(&self, t: u64, msg: LiveMsg) {
        match msg {
            LiveMsg::Wrench(k, w) => self.put(FIXED + k, t, Some(&w)),
            LiveMsg::Diagnostics(d) => self.put(DIAGNOSTICS, t, Some(&d)),
            LiveMsg::Frame(f) => {
                self.put(MESH_STATE, t, f.state.as_ref());
                self.put(MARKER, t, f.marker.as_ref());
                self.put(CONTACTS, t, f.contacts.as_ref());
                self.put(TOOL_MARKERS, t, f.tools.as_ref());
                self.put(TF, t, f.tf.as_ref());
                self.put(COUPLING, t, f.coupling.as_ref());
            }
        }
    }
}
