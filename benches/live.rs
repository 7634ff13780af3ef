//! The live view's cost (a plain bench binary; one long run per measurement):
//! `experiments/rail.toml` with images on the simulated rig, unpaced, as a multiple of real
//! time, without the live view and with it serving one connected client that subscribed to
//! every channel and reads everything (a WebSocket client over `tungstenite`, subprotocol
//! `foxglove.sdk.v1`, on its own thread). Target: with the client the real-time factor is
//! within 10 % of the run without it. The run goes at about 50× real time, so the live view
//! thins each channel to at most `MAX_SPEEDUP` (2) × real time (`live_view`); what it
//! sent, thinned and dropped is printed with the numbers. The runs alternate (without,
//! with, …) five times each, and the medians are compared (single runs vary by ±10 % here). `scripts/bench-live.sh` runs the process on core 0 and the
//! client's thread moves itself to core 1, as a viewer on another machine or core would be.
//!
//! Without `--bench` (`cargo test --benches`, `--all-targets`) it runs one of each, in the
//! test profile: the checks hold (the client got every message of the channels it
//! subscribed to, or the live view counted what it dropped), and the numbers it prints are a
//! debug build's — it says so — not a measurement.

use std::net::TcpStream;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use gaze::experiment::session::{self, Recorded, RecordingSpec};
use gaze::live_view::LiveServer;
use gaze::record::header::Provenance;
use gaze::record::{Overflow, RecorderOptions};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// What a run with the live view recorded, and what the live view did with it.
struct Counts {
    recorded: u64,
    sent: u64,
    dropped: u64,
    thinned: u64,
    received: u64,
}

/// What the client received.
#[derive(Default)]
struct Received {
    subscribed: AtomicU64,
    messages: AtomicU64,
    bytes: AtomicU64,
}

/// Connects to `port`, subscribes to every channel advertised, and reads until the server
/// closes the connection.
fn client(port: u16, received: Arc<Received>, core: Option<usize>) {
    if let Some(core) = core {
        // SAFETY: a zeroed cpu_set_t is the empty set; the call affects only this thread.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(core, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
    }
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    let (mut ws, _) = tungstenite::client(request, stream).expect("the handshake");
    let mut next_subscription = 1u64;
    loop {
        match ws.read() {
            Ok(Message::Text(text)) => {
                let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
                if doc["op"] != "advertise" {
                    continue;
                }
                let subscriptions: Vec<serde_json::Value> = doc["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| {
                        next_subscription += 1;
                        serde_json::json!({ "id": next_subscription, "channelId": c["id"] })
                    })
                    .collect();
                let n = subscriptions.len() as u64;
                let subscribe =
                    serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
                ws.send(Message::text(subscribe.to_string())).unwrap();
                received.subscribed.fetch_add(n, Ordering::Relaxed);
            }
            Ok(Message::Binary(data)) => {
                // Opcode 1: a message of a subscription.
                if data.first() == Some(&1) {
                    received.messages.fetch_add(1, Ordering::Relaxed);
                    received
                        .bytes
                        .fetch_add(data.len() as u64, Ordering::Relaxed);
                }
            }
            Ok(_) => {}
            Err(_) => return,
        }
    }
}

/// One unpaced rail run with images; with `live`, served to one client. Wall seconds, and
/// (with live) the client's and the live view's counts.
fn run_once(
    exp: &gaze::experiment::RailExperiment,
    dir: &Path,
    name: &str,
    live: bool,
    client_core: Option<usize>,
) -> (f64, Option<Counts>) {
    let out = dir.join(format!("{name}.mcap"));
    let server = live.then(|| LiveServer::start("127.0.0.1:0".parse().unwrap(), "bench").unwrap());
    let received = Arc::new(Received::default());
    let options = RecorderOptions {
        overflow: Overflow::Wait,
        tap: server
            .as_ref()
            .map(|s| -> std::sync::Arc<dyn gaze::record::TapSource> {
                std::sync::Arc::new(s.view())
            }),
        ..RecorderOptions::default()
    };
    let spec = RecordingSpec {
        path: &out,
        options,
        images: true,
        info: &Provenance::default(),
        realtime: false,
    };
    let mut subscribed = Subscribed {
        server: server.as_ref(),
        received: Arc::clone(&received),
        client_core,
        thread: None,
        start: Instant::now(),
    };
    let rig = || session::simulated_rig(exp);
    let Recorded { report, .. } =
        session::record(exp, || Ok(None), rig, spec, &mut subscribed).expect("the run completes");
    let Subscribed { thread, start, .. } = subscribed;
    let wall_s = start.elapsed().as_secs_f64();
    let counts = server.map(|server| {
        let live = server.stop();
        thread.unwrap().join().unwrap();
        let messages: u64 = report.messages.values().sum();
        Counts {
            recorded: messages,
            sent: live.sent,
            dropped: live.dropped,
            thinned: live.thinned,
            received: received.messages.load(Ordering::Relaxed),
        }
    });
    std::fs::remove_file(&out).unwrap();
    (wall_s, counts)
}

/// Starts the client once the recording (and so every channel) exists, and the clock once
/// the client has subscribed to every channel.
struct Subscribed<'a> {
    server: Option<&'a LiveServer>,
    received: Arc<Received>,
    client_core: Option<usize>,
    thread: Option<std::thread::JoinHandle<()>>,
    start: Instant,
}

impl session::Hooks for Subscribed<'_> {
    fn recording_started(&mut self, _path: &Path, channels: usize) {
        if let Some(server) = self.server {
            let port = server.addr().port();
            let received = Arc::clone(&self.received);
            let core = self.client_core;
            self.thread = Some(std::thread::spawn(move || client(port, received, core)));
            let deadline = Instant::now() + Duration::from_secs(30);
            while server.subscriptions() < channels as u64 {
                assert!(Instant::now() < deadline, "the client did not subscribe");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.start = Instant::now();
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail.toml");
    let exp = gaze::config::load_rail_experiment(&path).expect("the rail experiment loads");
    let duration_s = exp.motion.run_s();
    if !full {
        println!(
            "live: test mode — one run of each, in the test profile (not a measurement; run \
             scripts/bench-live.sh to measure)"
        );
    }
    // The client's core: the second, when the process may use it.
    let client_core = std::env::var("GAZE_BENCH_CLIENT_CORE")
        .ok()
        .and_then(|c| c.parse().ok());
    let dir = tempfile::tempdir().expect("a temporary directory");
    let rounds = if full { 5 } else { 1 };
    let (mut without, mut with) = (Vec::new(), Vec::new());
    for round in 0..rounds {
        let (wall_s, _) = run_once(&exp, dir.path(), "plain", false, None);
        without.push(duration_s / wall_s);
        let (wall_s, counts) = run_once(&exp, dir.path(), "live", true, client_core);
        with.push(duration_s / wall_s);
        let Counts {
            recorded,
            sent,
            dropped,
            thinned,
            received,
        } = counts.unwrap();
        // Every message the run logged went to the client, or was counted as dropped or
        // thinned; the client got at most what was sent (its outbox drops the oldest).
        assert_eq!(
            sent + dropped + thinned,
            recorded,
            "sent {sent} + dropped {dropped} + thinned {thinned}"
        );
        assert!(
            received > 0 && received <= sent,
            "received {received} of {sent}"
        );
        println!(
            "round {round}: without {:.1}x, with live + 1 client {:.1}x real time; {recorded} messages, {sent} sent, {thinned} thinned, {dropped} dropped by the live queue, {received} received",
            without[round], with[round]
        );
    }
    let (without, with) = (median(without), median(with));
    println!(
        "live: rail with images, median of {rounds}: {without:.1}x real time without the live view, {with:.1}x with one client ({:+.1} %){}",
        (with / without - 1.0) * 100.0,
        if full {
            ""
        } else {
            " [test profile: not a measurement]"
        }
    );
}
