//! The live view: a run's channels served over the Foxglove WebSocket protocol while it runs
//! (`gaze run --live`), by the `foxglove` crate's server (subprotocol `foxglove.sdk.v1`).
//!
//! The recorder hands every message it logs to the [`LiveView`] as well (it is the
//! recording's [`Tap`]): the same channel, schema, log time and payload bytes as in the
//! file. For a channel that no client has subscribed to that costs one atomic load. Otherwise the payload is copied into a bounded
//! queue (`LIVE_QUEUE_MESSAGES`) without waiting: when the queue is full the message is
//! dropped for the live view and counted. A thread (`gaze-live`) takes the queue and logs each
//! message to the server, which fans it out to the subscribed clients, each through its own
//! outbox of `CLIENT_BACKLOG_MESSAGES`: a client that reads slower than the run loses its
//! oldest messages there. (The foxglove crate drops those and does not report how many, so
//! the count we keep is of our queue; what a client got, it can tell itself.) Neither the
//! loop nor the recorder ever waits for the live view, and the file never loses anything
//! because of it.
//!
//! The address given is the relay's (`compat`), which hands each connection to the
//! server and lets the open-source viewers in (they offer the subprotocol under its older
//! name, `foxglove.websocket.v1`, which the crate's server refuses).
//!
//! Stamps: a message's log time is the run's clock (ns since its start), as in the file.
//! Addresses: the default is loopback; any other is bound only when given explicitly.

mod compat;

use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::thread::JoinHandle;

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use crate::record::messages::SchemaDef;
use crate::record::{Tap, TapSource};

/// The address `--live` without a value serves on.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages our queue holds between the loop and the server before it drops (a few frames'
/// worth of everything at the rates of docs/architecture.md §5).
pub(crate) const LIVE_QUEUE_MESSAGES: usize = 512;

/// The live stream keeps up to this multiple of real time; a faster run (an unpaced
/// simulation) sends each channel's messages at most this much faster than their log times
/// say, and counts the rest as thinned. Runs paced at 2× or slower are not thinned (beyond
/// a catch-up after a stall longer than `BURST_NS` / 2).
pub const MAX_SPEEDUP: u64 = 2;

/// Each client's outbox in the server, messages: with images subscribed, about 90 MB at
/// 752 × 480 — the memory a client that stopped reading can hold up.
pub(crate) const CLIENT_BACKLOG_MESSAGES: usize = 256;

/// How long the end of a run waits for the server to close its connections.
const SHUTDOWN_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view: cannot listen on {addr}: {reason}")]
    Bind { addr: SocketAddr, reason: String },
    #[error("live view: topic {topic}: cannot serve the channel: {reason}")]
    Channel { topic: String, reason: String },
    #[error("live view: cannot start its thread: {0}")]
    Thread(std::io::Error),
}

/// One message on its way to the server.
struct Item {
    channel: Arc<RawChannel>,
    log_time_ns: u64,
    data: Vec<u8>,
}

/// Counters shared by the loop's side, the live thread and the server's listener.
#[derive(Debug, Default)]
struct Stats {
    /// Messages handed to the server.
    sent: AtomicU64,
    /// Messages our queue had no room for.
    dropped: AtomicU64,
    /// Messages left out because the run went faster than [`MAX_SPEEDUP`] × real time.
    thinned: AtomicU64,
    clients: AtomicU64,
    subscriptions: AtomicU64,
}

/// What the live view did over its lifetime.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LiveReport {
    pub addr: String,
    /// Clients that connected.
    pub clients: u64,
    /// Subscriptions they made (one per client and channel).
    pub subscriptions: u64,
    /// Messages handed to the server for the subscribed clients.
    pub sent: u64,
    /// Messages the live view dropped because its queue was full.
    pub dropped: u64,
    /// Messages left out of the live stream because the run went faster than
    /// [`MAX_SPEEDUP`] × real time (an unpaced simulation).
    pub thinned: u64,
}

/// Counts clients and subscriptions (the server calls it from its own threads).
struct Listener(Arc<Stats>);

impl ServerListener for Listener {
    fn on_client_connect(&self) {
        self.0.clients.fetch_add(1, Ordering::Relaxed);
    }

    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.subscriptions.fetch_add(1, Ordering::Relaxed);
    }
}

/// The running server and its thread; [`LiveServer::stop`] ends both.
pub struct LiveServer {
    view: LiveView,
    handle: Option<foxglove::WebSocketServerHandle>,
    /// The live thread and the flag that tells it the server is closing.
    thread: Option<(JoinHandle<()>, Arc<AtomicBool>)>,
    /// The relay's accepting thread and its stop flag.
    acceptor: Option<(JoinHandle<()>, Arc<AtomicBool>)>,
    addr: SocketAddr,
}

/// The recorder's handle on the live view (cheap to clone).
#[derive(Clone)]
pub struct LiveView {
    context: Arc<Context>,
    tx: SyncSender<Item>,
    stats: Arc<Stats>,
    /// Monotonic wall time, ns (for [`MAX_SPEEDUP`]).
    clock: Arc<dyn Fn() -> u64 + Send + Sync>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LiveView")
    }
}

/// Whether `addr` is one only this machine can reach.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

impl LiveServer {
    /// Binds `addr` (port 0: any free port) and starts serving. Must not be called from
    /// inside an async runtime (the server brings its own).
    pub fn start(addr: SocketAddr, name: &str) -> Result<LiveServer, LiveError> {
        let bind_error = |reason: String| LiveError::Bind { addr, reason };
        // The address given is ours (compat: the relay); the crate's server listens on a
        // loopback port of its own behind it.
        let listener = TcpListener::bind(addr).map_err(|e| bind_error(e.to_string()))?;
        let addr = listener
            .local_addr()
            .map_err(|e| bind_error(e.to_string()))?;
        let context = Context::new();
        let stats = Arc::new(Stats::default());
        let handle = WebSocketServer::new()
            .name(name)
            .bind("127.0.0.1", 0)
            .context(&context)
            .message_backlog_size(CLIENT_BACKLOG_MESSAGES)
            .listener(Arc::new(Listener(Arc::clone(&stats))))
            .start_blocking()
            .map_err(|e| {
                bind_error(match e {
                    foxglove::FoxgloveError::Bind(io) => format!("the server behind it: {io}"),
                    other => other.to_string(),
                })
            })?;
        let server = SocketAddr::from(([127, 0, 0, 1], handle.port()));
        let stop = Arc::new(AtomicBool::new(false));
        let accept_stop = Arc::clone(&stop);
        let acceptor = std::thread::Builder::new()
            .name("gaze-live-accept".into())
            .spawn(move || compat::accept(listener, server, accept_stop, compat::MAX_CONNECTIONS))
            .map_err(LiveError::Thread)?;
        let (tx, rx) = mpsc::sync_channel::<Item>(LIVE_QUEUE_MESSAGES);
        let thread_stats = Arc::clone(&stats);
        let closing = Arc::new(AtomicBool::new(false));
        let thread_closing = Arc::clone(&closing);
        // Until every sender is gone, or the server closes and the queue has been empty for
        // a moment (a live view still held somewhere must not hold the end of the run).
        let items = std::iter::from_fn(move || {
            loop {
                match rx.recv_timeout(std::time::Duration::from_millis(100)) {
                    Ok(item) => return Some(item),
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        if thread_closing.load(Ordering::Acquire) {
                            return None;
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => return None,
                }
            }
        });
        let thread = std::thread::Builder::new()
            .name("gaze-live".into())
            .spawn(move || forward(items, &thread_stats))
            .map_err(LiveError::Thread)?;
        let start = std::time::Instant::now();
        let clock = Arc::new(move || start.elapsed().as_nanos() as u64);
        Ok(LiveServer {
            view: LiveView {
                context,
                tx,
                stats,
                clock,
            },
            handle: Some(handle),
            thread: Some((thread, closing)),
            acceptor: Some((acceptor, stop)),
            addr,
        })
    }

    /// The address served (with the port the system chose for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn view(&self) -> LiveView {
        self.view.clone()
    }

    /// Subscriptions the clients have made so far (one per client and channel).
    pub fn subscriptions(&self) -> u64 {
        self.view.stats.subscriptions.load(Ordering::Relaxed)
    }

    /// Stops the server, after what is queued has gone out, and says what it did.
    pub fn stop(mut self) -> LiveReport {
        self.shut_down();
        self.report()
    }

    fn report(&self) -> LiveReport {
        let stats = &self.view.stats;
        LiveReport {
            addr: self.addr.to_string(),
            clients: stats.clients.load(Ordering::Relaxed),
            subscriptions: stats.subscriptions.load(Ordering::Relaxed),
            sent: stats.sent.load(Ordering::Relaxed),
            dropped: stats.dropped.load(Ordering::Relaxed),
            thinned: stats.thinned.load(Ordering::Relaxed),
        }
    }

    fn shut_down(&mut self) {
        // No new connections: the flag, then a connection of our own to wake the accept.
        if let Some((acceptor, stop)) = self.acceptor.take() {
            stop.store(true, Ordering::Release);
            let wake = match self.addr.ip() {
                ip if ip.is_unspecified() && ip.is_ipv4() => {
                    SocketAddr::from(([127, 0, 0, 1], self.addr.port()))
                }
                ip if ip.is_unspecified() => {
                    SocketAddr::from((std::net::Ipv6Addr::LOCALHOST, self.addr.port()))
                }
                _ => self.addr,
            };
            if std::net::TcpStream::connect_timeout(&wake, SHUTDOWN_WAIT).is_ok() {
                let _ = acceptor.join();
            }
        }
        // The thread ends when the last sender is gone (ours here, the recorders' before),
        // or once the queue is empty after the flag.
        let (tx, _) = mpsc::sync_channel(0);
        drop(std::mem::replace(&mut self.view.tx, tx));
        if let Some((thread, closing)) = self.thread.take() {
            closing.store(true, Ordering::Release);
            let _ = thread.join();
        }
        if let Some(handle) = self.handle.take() {
            // The server closes each connection; a client that stopped reading never takes
            // its close frame, and its task would hold the run's exit for as long as it
            // hangs. Wait a little for the others, then leave it to end with the process.
            let shutdown = handle.stop();
            let (done, waited) = mpsc::channel();
            let waiter = std::thread::Builder::new()
                .name("gaze-live-stop".into())
                .spawn(move || {
                    shutdown.wait_blocking();
                    let _ = done.send(());
                });
            if let Ok(waiter) = waiter
                && waited.recv_timeout(SHUTDOWN_WAIT).is_ok()
            {
                let _ = waiter.join();
            }
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The live thread: each queued message to the server, in order.
fn forward(items: impl IntoIterator<Item = Item>, stats: &Stats) {
    for item in items {
        item.channel.log_with_meta(
            &item.data,
            PartialMetadata {
                log_time: Some(item.log_time_ns),
            },
        );
        stats.sent.fetch_add(1, Ordering::Relaxed);
    }
}

/// The live side of one recording's channels, in the recording's channel order.
pub struct LiveChannels {
    view: LiveView,
    channels: Vec<Arc<RawChannel>>,
    /// Per channel, the pace of its stream ([`Pace`]).
    paces: Vec<Option<Pace>>,
}

/// A channel's allowance of log time to send (a token bucket, ns of log time): it fills at
/// [`MAX_SPEEDUP`] × the wall time passing, up to [`BURST_NS`], and each message spends its
/// spacing in log time from the one offered before it. A paced run fills it as fast as it
/// spends it, even when its loop logs in bursts; a run faster than MAX_SPEEDUP × real time
/// runs it dry, and its messages go at that rate, the rest thinned.
#[derive(Clone, Copy, Debug)]
struct Pace {
    allowance_ns: u64,
    wall_ns: u64,
    log_ns: u64,
}

/// The most log time a channel can send at once beyond its rate (a loop that logs in bursts,
/// a run's first moments).
const BURST_NS: u64 = 500_000_000;

impl Pace {
    /// Whether the message at `log_ns`, offered at `wall_ns`, goes.
    fn admit(this: &mut Option<Pace>, wall_ns: u64, log_ns: u64) -> bool {
        let Some(pace) = this else {
            *this = Some(Pace {
                allowance_ns: BURST_NS,
                wall_ns,
                log_ns,
            });
            return true;
        };
        let earned = wall_ns
            .saturating_sub(pace.wall_ns)
            .saturating_mul(MAX_SPEEDUP);
        pace.allowance_ns = pace.allowance_ns.saturating_add(earned).min(BURST_NS);
        pace.wall_ns = wall_ns;
        let spacing_ns = log_ns.saturating_sub(pace.log_ns);
        pace.log_ns = log_ns;
        if pace.allowance_ns < spacing_ns {
            return false;
        }
        pace.allowance_ns -= spacing_ns;
        true
    }
}

impl LiveView {
    /// An empty set of channels for a recording about to start.
    pub fn channels(&self) -> LiveChannels {
        LiveChannels {
            view: self.clone(),
            channels: Vec::new(),
            paces: Vec::new(),
        }
    }
}

impl TapSource for LiveView {
    fn tap(&self) -> Box<dyn Tap> {
        Box::new(self.channels())
    }
}

impl Tap for LiveChannels {
    /// Serves the recording's next channel (they are added in the recording's order).
    fn add(
        &mut self,
        topic: &str,
        schema: &SchemaDef,
        message_encoding: &str,
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let channel = ChannelBuilder::new(topic)
            .context(&self.view.context)
            .message_encoding(message_encoding)
            .schema(Schema::new(
                schema.name.clone(),
                schema.encoding,
                schema.data.clone(),
            ))
            .metadata(metadata)
            .build_raw()
            .map_err(|e| {
                Box::new(LiveError::Channel {
                    topic: topic.to_string(),
                    reason: e.to_string(),
                })
            })?;
        self.channels.push(channel);
        self.paces.push(None);
        Ok(())
    }

    /// Offers the message the recording's channel `index` logs; never waits.
    fn offer(&mut self, index: usize, log_time_ns: u64, data: &[u8]) {
        let Some(channel) = self.channels.get(index) else {
            return;
        };
        if !channel.has_sinks() {
            return;
        }
        // No faster than MAX_SPEEDUP × real time, per channel: a viewer cannot take a run
        // going at 50× (an unpaced simulation: 700 MB/s of images), and streaming it all
        // would slow the run by a third (benches/live.rs).
        if !Pace::admit(&mut self.paces[index], (self.view.clock)(), log_time_ns) {
            self.view.stats.thinned.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let item = Item {
            channel: Arc::clone(channel),
            log_time_ns,
            data: data.to_vec(),
        };
        match self.view.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.view.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
            // The server stopped first (it never does before the recordings end).
            Err(TrySendError::Disconnected(_)) => {}
        }
    }
}

impl Drop for LiveChannels {
    /// The recording is over: its channels are withdrawn from the clients, so that the next
    /// recording of a `--repeat` set advertises its own.
    fn drop(&mut self) {
        for channel in &self.channels {
            channel.close();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;

    fn schema() -> SchemaDef {
        SchemaDef {
            name: "Test".into(),
            encoding: "jsonschema",
            data: br#"{"type":"object"}"#.to_vec(),
        }
    }

    #[test]
    fn a_channel_nobody_subscribed_to_costs_nothing_and_drops_nothing() {
        let server = LiveServer::start("127.0.0.1:0".parse().unwrap(), "test").unwrap();
        assert_ne!(server.addr().port(), 0);
        let mut channels = server.view().channels();
        channels
            .add("/t", &schema(), "json", Default::default())
            .unwrap();
        for i in 0..10_000 {
            channels.offer(0, i, b"{}");
        }
        // Out-of-range indexes (a channel added after the live view was) are ignored.
        channels.offer(7, 0, b"{}");
        drop(channels);
        let report = server.stop();
        assert_eq!((report.sent, report.dropped, report.clients), (0, 0, 0));
    }

    #[test]
    fn a_live_view_still_held_does_not_hold_up_the_stop() {
        let server = LiveServer::start("127.0.0.1:0".parse().unwrap(), "test").unwrap();
        let held = server.view().channels();
        let started = std::time::Instant::now();
        let report = server.stop();
        assert!(started.elapsed() < std::time::Duration::from_secs(5));
        assert_eq!(report.sent, 0);
        drop(held);
    }

    #[test]
    fn an_address_in_use_is_an_error_naming_it() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = taken.local_addr().unwrap();
        let Err(e) = LiveServer::start(addr, "test") else {
            panic!("bound {addr} twice");
        };
        let text = e.to_string();
        assert!(text.contains(&addr.to_string()), "{text}");
        assert!(matches!(e, LiveError::Bind { .. }), "{e:?}");
    }

    #[test]
    fn loopback_is_told_apart() {
        assert!(is_loopback(&"127.0.0.1:8765".parse().unwrap()));
        assert!(is_loopback(&"[::1]:8765".parse().unwrap()));
        assert!(!is_loopback(&"0.0.0.0:8765".parse().unwrap()));
        assert!(!is_loopback(&"192.168.1.2:8765".parse().unwrap()));
    }

    /// A view with a queue of `queue` messages nobody takes, a wall clock the test sets
    /// (ns), and one channel `/t` that a sink has subscribed to.
    struct Rig {
        channels: LiveChannels,
        rx: mpsc::Receiver<Item>,
        stats: Arc<Stats>,
        wall_ns: Arc<AtomicU64>,
        sink: Arc<CountingSink>,
    }

    fn rig(queue: usize) -> Rig {
        let (tx, rx) = mpsc::sync_channel(queue);
        let stats = Arc::new(Stats::default());
        let context = Context::new();
        let wall_ns = Arc::new(AtomicU64::new(0));
        let clock_ns = Arc::clone(&wall_ns);
        let view = LiveView {
            context: Arc::clone(&context),
            tx,
            stats: Arc::clone(&stats),
            clock: Arc::new(move || clock_ns.load(Ordering::Relaxed)),
        };
        let mut channels = view.channels();
        channels
            .add("/t", &schema(), "json", Default::default())
            .unwrap();
        // A sink that subscribes to everything makes the channel wanted.
        let sink = Arc::new(CountingSink::default());
        context.add_sink(sink.clone());
        Rig {
            channels,
            rx,
            stats,
            wall_ns,
            sink,
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let mut r = rig(2);
        for i in 0..5 {
            // In real time: nothing is thinned.
            r.wall_ns.store(i * 1_000_000, Ordering::Relaxed);
            r.channels.offer(0, i * 1_000_000, b"{}");
        }
        // Nobody takes the queue: two fit, three are dropped.
        assert_eq!(r.stats.dropped.load(Ordering::Relaxed), 3);
        assert_eq!(r.stats.thinned.load(Ordering::Relaxed), 0);
        forward(r.rx.try_iter(), &r.stats);
        assert_eq!(r.stats.sent.load(Ordering::Relaxed), 2);
        assert_eq!(
            *r.sink.log_times.lock().unwrap(),
            vec![0, 1_000_000],
            "the queued messages reach the sink in order with their log times"
        );
    }

    #[test]
    fn a_run_faster_than_the_limit_is_thinned_per_channel_and_a_paced_one_never() {
        // 10× real time: 1000 messages 10 ms apart in log time, 1 ms apart on the wall.
        let mut r = rig(4096);
        for i in 0..1000 {
            r.wall_ns.store(i * 1_000_000, Ordering::Relaxed);
            r.channels.offer(0, i * 10_000_000, b"{}");
        }
        let queued = r.rx.try_iter().count() as u64;
        let thinned = r.stats.thinned.load(Ordering::Relaxed);
        assert_eq!(queued + thinned, 1000);
        // At most MAX_SPEEDUP × real time after the burst allowance: 1 s of wall time earns
        // 2 s of log time, plus the 0.5 s it starts with; at 10 ms a message, 251 at most
        // (and not far fewer: the rest of the allowance is what is left of one spacing).
        let most = (BURST_NS + 1_000_000_000 * MAX_SPEEDUP) / 10_000_000 + 1;
        assert!(
            queued <= most && queued + 2 >= most,
            "{queued} sent, {most} at most"
        );

        // 2× real time, with ±20 % jitter on the wall: nothing thinned.
        let mut r = rig(4096);
        for i in 0..1000u64 {
            let jitter = if i % 2 == 0 { 1_200_000 } else { 800_000 };
            r.wall_ns.store(i * 5_000_000 + jitter, Ordering::Relaxed);
            r.channels.offer(0, i * 10_000_000, b"{}");
        }
        assert_eq!(r.stats.thinned.load(Ordering::Relaxed), 0);
        assert_eq!(r.rx.try_iter().count(), 1000);

        // Real time, logged in bursts (ten 1 ms steps at once every 10 ms, as the study's
        // pacer does): nothing thinned.
        let mut r = rig(4096);
        for i in 0..1000u64 {
            r.wall_ns.store(i / 10 * 10_000_000, Ordering::Relaxed);
            r.channels.offer(0, i * 1_000_000, b"{}");
        }
        assert_eq!(r.stats.thinned.load(Ordering::Relaxed), 0);
    }

    #[derive(Default)]
    struct CountingSink {
        id: std::sync::OnceLock<foxglove::SinkId>,
        log_times: Mutex<Vec<u64>>,
    }

    impl foxglove::Sink for CountingSink {
        fn id(&self) -> foxglove::SinkId {
            *self.id.get_or_init(foxglove::SinkId::next)
        }

        fn log(
            &self,
            _channel: &RawChannel,
            _msg: &[u8],
            metadata: &foxglove::Metadata,
        ) -> Result<(), foxglove::FoxgloveError> {
            self.log_times.lock().unwrap().push(metadata.log_time);
            Ok(())
        }
    }
}
