//! Integration tests of the ROS 1 bridge against real ROS nodes on this machine: a rospy
//! ROVIO-like stream (tests/ros/rovio_stream.py), the C++ topic_tools relay, a master that is
//! down or hung, a publisher and a master that restart, and a slow consumer.
//!
//! Each test starts its own master on a free port. Delivery is checked by counting, not by
//! rates over a window: the stream prints how many messages it handed to rospy and puts each
//! topic's counter in its stamps (`--seq-in-stamp`), and the bridge must deliver exactly
//! those, in order — which holds however slowly a loaded machine runs the publisher. Rates
//! and latencies are measured and printed (`cargo test -- --nocapture`), not asserted. The
//! streaming tests still take a lock so that they do not share the 2 cores with each other.
//!
//! Without ROS 1 installed the tests that need it fail, unless `GAZE_SKIP_ROS=1` (see
//! `ros::require`).
// The bridge is the `ros` feature (on by default).
#![cfg(feature = "ros")]

mod ros;

use std::sync::Mutex;
use std::time::{Duration, Instant};

use gaze::profile::ros::RosConfig;
use gaze::ros::{Incoming, RosBridge, RosError, TopicKind};
use nalgebra::Vector3;

static RATE_LOCK: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    RATE_LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

fn config(master: &ros::Master) -> RosConfig {
    RosConfig {
        master_uri: master.uri.clone(),
        node_name: "/gaze_test".into(),
        connect_timeout_s: 5.0,
        ..RosConfig::default()
    }
}

/// Drains every 1 ms (as gaze's control loop does) for `duration`.
fn collect(bridge: &mut RosBridge, duration: Duration) -> Vec<Incoming> {
    let mut out = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < duration {
        bridge.drain_into(&mut out);
        std::thread::sleep(Duration::from_millis(1));
    }
    bridge.drain_into(&mut out);
    out
}

/// Messages lost between consecutive messages of one topic, from the counter the stream puts
/// in the stamp's ns mod 1000 (`--seq-in-stamp`).
fn losses(stamps: &[u64]) -> u64 {
    stamps
        .windows(2)
        .map(|w| ((w[1] % 1000 + 1000 - w[0] % 1000) % 1000).saturating_sub(1))
        .sum()
}

/// The stream's features for cloud frame k (the model in rovio_stream.py's docstring).
fn expected_features(k: u64, rate: f64, drift: f64) -> Vec<(u64, u32, Vector3<f64>, Vector3<f64>)> {
    let t = k as f64 / rate;
    let mut out = Vec::new();
    let mut j = 0u64;
    for s in 0..25u64 {
        if s % 5 == 4 {
            continue;
        }
        let az = -0.2 + drift * t + 0.02 * ((j % 4) as f64 - 1.5);
        let el = 0.02 * (((j / 4) % 4) as f64 - 1.5);
        let b = Vector3::new(az.tan(), el.tan(), 1.0).normalize();
        let d = 2.0 + 0.1 * (j % 5) as f64;
        let cam = if j < 16 { 0 } else { 1 };
        let offset = Vector3::new(if cam == 0 { 0.05 } else { -0.05 }, 0.0, 0.0);
        out.push((100 + s, cam, b * d, b * d + offset));
        j += 1;
    }
    out
}

/// The stream's name for the topic of `kind` (the keys of its `published` line).
fn stream_topic(kind: TopicKind) -> &'static str {
    match kind {
        TopicKind::Imu => "/imu0",
        TopicKind::Cam0 => "/cam0/image_raw",
        TopicKind::Cam1 => "/cam1/image_raw",
        TopicKind::Odometry => "/rovio/odometry",
        TopicKind::Cloud => "/rovio/pcl",
    }
}

/// What arrived of one message, without its payload (8 s of images would be 100 MB).
struct Arrival {
    kind: TopicKind,
    received_ns: u64,
    ros_stamp_ns: u64,
}

/// What the bridge delivered: every message as an [`Arrival`], the clouds whole.
#[derive(Default)]
struct Collected {
    arrivals: Vec<Arrival>,
    clouds: Vec<Incoming>,
    batch: Vec<Incoming>,
}

impl Collected {
    /// One drain; how many messages it brought.
    fn take(&mut self, bridge: &mut RosBridge) -> usize {
        bridge.drain_into(&mut self.batch);
        let n = self.batch.len();
        for m in self.batch.drain(..) {
            self.arrivals.push(Arrival {
                kind: m.kind(),
                received_ns: m.received_ns(),
                ros_stamp_ns: m.ros_stamp_ns(),
            });
            if m.kind() == TopicKind::Cloud {
                self.clouds.push(m);
            }
        }
        n
    }

    fn count(&self, kind: TopicKind) -> u64 {
        self.arrivals.iter().filter(|a| a.kind == kind).count() as u64
    }

    /// Drains every 1 ms (as gaze's control loop does) until `stream` has exited.
    fn until_exit(&mut self, bridge: &mut RosBridge, stream: &mut ros::Process) {
        let t0 = Instant::now();
        while !stream.exited() {
            self.take(bridge);
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "the stream did not finish:\n{}",
                stream.log_text()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Then drains until `done` holds, or 10 s pass with nothing new (what is still on its
    /// way after the publisher exited). The time bound only ends the wait: the assertions
    /// are on what arrived.
    fn until(&mut self, bridge: &mut RosBridge, done: &dyn Fn(&Collected) -> bool) {
        let mut last_new = Instant::now();
        while !done(self) && last_new.elapsed() < Duration::from_secs(10) {
            if self.take(bridge) > 0 {
                last_new = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// The counter `--seq-in-stamp` put in each of `arrivals` of `kind`, in arrival order.
fn seqs(arrivals: &[Arrival], kind: TopicKind) -> Vec<u64> {
    arrivals
        .iter()
        .filter(|a| a.kind == kind)
        .map(|a| a.ros_stamp_ns % 1000)
        .collect()
}

/// Every message the rospy stream published arrives, in order, exactly once, and the clouds
/// carry the stream's features exactly.
/// The stream's arguments: 8 s of its clock, sequence numbers in the stamps, once the
/// topics have subscribers.
const EIGHT_SECONDS_ONCE_SUBSCRIBED: [&str; 5] = [
    "--duration",
    "8",
    "--seq-in-stamp",
    "--wait-subscribers",
    "1",
];

#[test]
fn rospy_stream_arrives_whole_with_correct_features() {
    if !ros::require("rospy_stream_arrives_whole_with_correct_features") {
        return;
    }
    let _serial = serial();
    let master = ros::Master::start();
    let mut bridge = RosBridge::connect(config(&master), ros::wall_clock()).expect("connect");
    // It streams once the bridge has subscribed to all five topics, for 8 s of its clock.
    let mut stream = master.rovio_stream("rovio_stream", &EIGHT_SECONDS_ONCE_SUBSCRIBED, true);
    let cpu0 = ros::thread_cpu_s(RosBridge::THREAD_NAME);
    let t0 = Instant::now();
    let mut collected = Collected::default();
    collected.until_exit(&mut bridge, &mut stream);
    let published = stream.published();
    let expected: Vec<(TopicKind, u64)> = TopicKind::ALL
        .iter()
        .map(|k| (*k, published[stream_topic(*k)]))
        .collect();
    collected.until(&mut bridge, &|c| {
        expected.iter().all(|(k, n)| c.count(*k) >= *n)
    });
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = ros::thread_cpu_s(RosBridge::THREAD_NAME) - cpu0;
    let (arrivals, clouds) = (&collected.arrivals, &collected.clouds);
    for (kind, n) in &expected {
        let got = seqs(arrivals, *kind);
        let times: Vec<u64> = arrivals
            .iter()
            .filter(|a| a.kind == *kind)
            .map(|a| a.received_ns)
            .collect();
        let span_s = (times.last().unwrap_or(&0) - times.first().unwrap_or(&0)) as f64 * 1e-9;
        println!(
            "{kind:?}: published {n}, arrived {} ({:.1} Hz over {span_s:.1} s), lost by seq {}",
            got.len(),
            (got.len().max(1) - 1) as f64 / span_s.max(1e-9),
            losses(
                &arrivals
                    .iter()
                    .filter(|a| a.kind == *kind)
                    .map(|a| a.ros_stamp_ns)
                    .collect::<Vec<_>>()
            )
        );
        assert!(*n > 0, "{kind:?}: the stream published nothing");
        // The i-th arrival is the i-th message published: none lost, none repeated, in order.
        let wrong = got
            .iter()
            .enumerate()
            .find(|(i, s)| **s != *i as u64 % 1000);
        assert_eq!(wrong, None, "{kind:?}: (arrival, counter) out of sequence");
        assert_eq!(got.len() as u64, *n, "{kind:?}: arrived vs published");
        assert!(
            times.windows(2).all(|w| w[0] <= w[1]),
            "{kind:?}: arrival stamps go back"
        );
    }
    // The clouds carry the stream's features, exactly (float32 precision).
    let mut latencies_ms = Vec::new();
    for m in clouds {
        let Incoming::Features(cloud) = m else {
            unreachable!()
        };
        latencies_ms.push((cloud.received_ns as f64 - cloud.ros_stamp_ns as f64) * 1e-6);
        let k = cloud.ros_stamp_ns % 1000;
        let expected = expected_features(k, 20.0, 0.05);
        assert_eq!(
            (cloud.slots, cloud.empty_slots, cloud.invalid_slots),
            (25, 5, 0)
        );
        assert_eq!(cloud.features.len(), expected.len());
        for (f, (id, cam, in_camera, in_imu)) in cloud.features.iter().zip(&expected) {
            assert_eq!((f.id, f.camera), (*id, *cam));
            assert!(
                (f.feature_in_camera_m - in_camera).norm() < 1e-5,
                "frame {k} id {id}"
            );
            assert!(
                (f.feature_in_imu_m - in_imu).norm() < 1e-5,
                "frame {k} id {id}"
            );
        }
    }
    let p50 = ros::quantile(&mut latencies_ms.clone(), 0.5);
    let p99 = ros::quantile(&mut latencies_ms.clone(), 0.99);
    let min = ros::quantile(&mut latencies_ms, 0.0);
    println!("cloud latency publish→received: min {min:.3} ms, p50 {p50:.2} ms, p99 {p99:.2} ms");
    println!(
        "bridge thread CPU: {cpu_s:.2} s in {wall_s:.1} s = {:.1} % of one core (debug build)",
        100.0 * cpu_s / wall_s
    );
    // The bridge stamps arrivals with the clock it was given (the wall clock rospy stamps
    // with): never before the publisher's stamp (which is within 1 µs of its clock).
    assert!(
        min > -0.01,
        "a cloud arrived {min} ms before it was stamped"
    );
    let stats = bridge.stats();
    for t in &stats.topics {
        println!(
            "{:18} received {} decoded {} rejected {} lagged {} subscriptions {}",
            t.topic, t.received, t.decoded, t.rejected, t.lagged, t.subscriptions
        );
        assert_eq!(t.received, t.decoded + t.rejected);
        assert_eq!(t.rejected, 0, "{:?}", t.last_rejection);
        let n = expected.iter().find(|(k, _)| *k == t.kind).map(|(_, n)| *n);
        assert_eq!((Some(t.decoded), t.lagged), (n, 0), "{}", t.topic);
    }
    assert!(stats.master_reachable);
}

/// Through the C++ relay every message arrives from the one the relay first passed on to the
/// last one published. (The relay advertises its output only after its first input, so the
/// bridge connects to it a little later: what the relay sent before that is lost at the
/// relay, not by the bridge, and only at the start.)
#[test]
fn cpp_relay_passes_on_every_message_once_connected() {
    if !ros::require("cpp_relay_passes_on_every_message_once_connected") {
        return;
    }
    let _serial = serial();
    let master = ros::Master::start();
    let mut cfg = config(&master);
    cfg.topics.imu = "/imu0_relay".into();
    cfg.topics.cam0 = "/cam0_relay".into();
    let mut bridge = RosBridge::connect(cfg, ros::wall_clock()).expect("connect");
    let _imu_relay = master.relay("relay_imu", "/imu0", "/imu0_relay");
    let _cam_relay = master.relay("relay_cam0", "/cam0/image_raw", "/cam0_relay");
    // Streams once every topic has a subscriber: the relays (imu0, cam0) and the bridge.
    let mut stream = master.rovio_stream("rovio_stream", &EIGHT_SECONDS_ONCE_SUBSCRIBED, true);
    let mut collected = Collected::default();
    collected.until_exit(&mut bridge, &mut stream);
    let published = stream.published();
    // Done when the last message published has come through the relay.
    let last_arrived = |c: &Collected, kind: TopicKind| {
        let n = published[stream_topic(kind)];
        seqs(&c.arrivals, kind).last() == Some(&((n + 999) % 1000))
    };
    collected.until(&mut bridge, &|c| {
        last_arrived(c, TopicKind::Imu) && last_arrived(c, TopicKind::Cam0)
    });
    for kind in [TopicKind::Imu, TopicKind::Cam0] {
        let n = published[stream_topic(kind)];
        let got = seqs(&collected.arrivals, kind);
        let first = *got
            .first()
            .unwrap_or_else(|| panic!("relayed {kind:?}: nothing arrived of {n}"));
        println!(
            "relayed {kind:?}: published {n}, arrived {} (the first {} went out before the relay's output reached the bridge)",
            got.len(),
            n.saturating_sub(got.len() as u64)
        );
        // From the first relayed message on, consecutive counters: nothing lost on the way…
        let wrong = got
            .iter()
            .enumerate()
            .find(|(i, s)| **s != (first + *i as u64) % 1000);
        assert_eq!(
            wrong, None,
            "relayed {kind:?}: (arrival, counter) out of sequence"
        );
        // … up to the last one published; the ones missing are those before the first.
        assert!(
            last_arrived(&collected, kind),
            "relayed {kind:?}: the last message"
        );
        assert!(
            got.len() as u64 <= n,
            "relayed {kind:?}: more arrived than published"
        );
        assert_eq!(
            (n - got.len() as u64) % 1000,
            first,
            "relayed {kind:?}: missing only before the first arrival"
        );
    }
}

fn assert_fails_in_time(uri: String, expected_reason: &str) {
    let cfg = RosConfig {
        master_uri: uri.clone(),
        connect_timeout_s: 2.0,
        ..RosConfig::default()
    };
    let t0 = Instant::now();
    let error = RosBridge::connect(cfg, ros::wall_clock())
        .err()
        .expect("must fail");
    let took = t0.elapsed().as_secs_f64();
    println!("{uri}: failed after {took:.2} s: {error}");
    // The point is that it fails at all (roslibrust's own connect hangs forever on a master
    // that never answers): bounded by the timeout plus what a loaded machine may add to
    // starting and stopping the bridge's runtime thread, not by a tight real-time margin.
    assert!(took < 2.0 + 8.0, "took {took:.2} s for a 2 s timeout");
    assert_eq!(
        error,
        RosError::MasterUnreachable {
            uri,
            timeout_s: 2.0,
            reason: expected_reason.into()
        }
    );
}

#[test]
fn master_down_at_start_is_an_error_within_the_timeout() {
    // Refused: nothing listens.
    let port = ros::free_port();
    assert_fails_in_time(format!("http://127.0.0.1:{port}"), "connection refused");
    // Hung: a listener that accepts and never answers (what scripts/blackhole.py does).
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = listener.local_addr().expect("addr").port();
    let hold = std::thread::spawn(move || {
        let mut held = Vec::new();
        listener.set_nonblocking(true).expect("nonblocking");
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            if let Ok((stream, _)) = listener.accept() {
                held.push(stream);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    assert_fails_in_time(
        format!("http://127.0.0.1:{port}"),
        "it accepts connections but sends no xml-rpc reply",
    );
    hold.join().expect("the listener thread");
}

/// Waits until `kinds` are all fresh (received within 300 ms); returns the time it took.
fn wait_fresh(
    bridge: &mut RosBridge,
    kinds: &[TopicKind],
    timeout: Duration,
    seen: &mut Vec<Incoming>,
) -> Option<f64> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        bridge.drain_into(seen);
        let stale = bridge.stale(ros::wall_ns(), 300_000_000);
        if kinds.iter().all(|k| !stale.contains(k)) {
            return Some(t0.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

fn wait_stale(
    bridge: &mut RosBridge,
    kinds: &[TopicKind],
    timeout: Duration,
    seen: &mut Vec<Incoming>,
) -> Option<f64> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        bridge.drain_into(seen);
        let stale = bridge.stale(ros::wall_ns(), 300_000_000);
        if kinds.iter().all(|k| stale.contains(k)) {
            return Some(t0.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn publisher_killed_and_restarted_goes_stale_then_fresh() {
    if !ros::require("publisher_killed_and_restarted_goes_stale_then_fresh") {
        return;
    }
    let _serial = serial();
    let master = ros::Master::start();
    let mut bridge = RosBridge::connect(config(&master), ros::wall_clock()).expect("connect");
    let kinds = [TopicKind::Imu, TopicKind::Odometry, TopicKind::Cloud];
    let mut seen = Vec::new();
    let mut first = master.rovio_stream("rovio_stream", &["--duration", "60", "--no-images"], true);
    let up = wait_fresh(&mut bridge, &kinds, Duration::from_secs(10), &mut seen)
        .expect("first stream arrives");
    println!("first stream fresh after {up:.2} s");
    seen.extend(collect(&mut bridge, Duration::from_secs(1)));
    first.kill();
    let down = wait_stale(&mut bridge, &kinds, Duration::from_secs(5), &mut seen)
        .expect("stale after the kill");
    println!("stale {down:.2} s after the kill (300 ms watchdog)");
    let before = bridge.stats();
    // Same node name, as a restarted ROVIO would have.
    let mut second =
        master.rovio_stream("rovio_stream", &["--duration", "60", "--no-images"], false);
    let t0 = Instant::now();
    let back = wait_fresh(&mut bridge, &kinds, Duration::from_secs(20), &mut seen);
    println!(
        "restarted publisher: fresh again after {:?} s",
        back.map(|_| t0.elapsed().as_secs_f64())
    );
    assert!(
        back.is_some(),
        "no data after the publisher restarted: {:#?}",
        bridge.stats()
    );
    seen.extend(collect(&mut bridge, Duration::from_secs(1)));
    let after = bridge.stats();
    for (b, a) in before.topics.iter().zip(&after.topics) {
        println!(
            "{:18} subscriptions {} → {}, received {} → {}",
            a.topic, b.subscriptions, a.subscriptions, b.received, a.received
        );
        assert_eq!(a.received, a.decoded + a.rejected);
        assert_eq!(a.rejected, 0);
        assert!(a.received > b.received || a.kind == TopicKind::Cam0 || a.kind == TopicKind::Cam1);
    }
    // Every decoded message was drained: with the publisher stopped and the stream stale
    // (nothing more on the way), the last drain takes all the bridge decoded. Counted while
    // the stream still ran, one message could arrive between the drain and the count.
    second.kill();
    wait_stale(&mut bridge, &kinds, Duration::from_secs(5), &mut seen).expect("stale again");
    bridge.drain_into(&mut seen);
    let decoded: u64 = bridge.stats().topics.iter().map(|t| t.decoded).sum();
    assert_eq!(seen.len() as u64, decoded);
}

#[test]
fn master_restart_is_detected_and_the_node_rebuilt() {
    if !ros::require("master_restart_is_detected_and_the_node_rebuilt") {
        return;
    }
    let _serial = serial();
    let mut master = ros::Master::start();
    let mut bridge = RosBridge::connect(config(&master), ros::wall_clock()).expect("connect");
    let kinds = [TopicKind::Imu, TopicKind::Cloud];
    let mut seen = Vec::new();
    let mut first = master.rovio_stream("rovio_stream", &["--duration", "60", "--no-images"], true);
    wait_fresh(&mut bridge, &kinds, Duration::from_secs(10), &mut seen).expect("first stream");
    let pid_before = bridge.stats().master_pid;
    // A new master knows nothing of the old registrations; so does the new publisher.
    first.kill();
    master.restart();
    wait_stale(&mut bridge, &kinds, Duration::from_secs(5), &mut seen)
        .expect("stale after the kill");
    let _second = master.rovio_stream("rovio_stream", &["--duration", "60", "--no-images"], false);
    let t0 = Instant::now();
    let back = wait_fresh(&mut bridge, &kinds, Duration::from_secs(20), &mut seen);
    let stats = bridge.stats();
    println!(
        "master restart: pid {:?} → {:?}, restarts {}, rebuilds {}, fresh again after {:?} s",
        pid_before,
        stats.master_pid,
        stats.master_restarts,
        stats.node_rebuilds,
        back.map(|_| t0.elapsed().as_secs_f64())
    );
    assert!(
        stats.master_restarts >= 1 && stats.node_rebuilds >= 1,
        "{stats:#?}"
    );
    assert!(
        back.is_some(),
        "no data after the master restarted: {stats:#?}"
    );
}

#[test]
fn slow_consumer_shows_up_as_lag() {
    if !ros::require("slow_consumer_shows_up_as_lag") {
        return;
    }
    let _serial = serial();
    let master = ros::Master::start();
    let mut cfg = config(&master);
    cfg.images = false;
    cfg.queues.imu_subscriber = 10;
    cfg.queues.imu_outbox = 5;
    let mut bridge = RosBridge::connect(cfg, ros::wall_clock()).expect("connect");
    let mut stream = master.rovio_stream(
        "rovio_stream",
        &[
            "--duration",
            "4",
            "--no-images",
            "--seq-in-stamp",
            "--wait-subscribers",
            "1",
        ],
        true,
    );
    // The loop stalls for 3 s: nothing drains. (The stall is the test's input, not a bound:
    // 3 s of 200 Hz is far more than the 15 messages the queues hold, however slow rospy.)
    std::thread::sleep(Duration::from_secs(3));
    let mut collected = Collected::default();
    collected.take(&mut bridge);
    collected.until_exit(&mut bridge, &mut stream);
    let published = stream.published()["/imu0"];
    let accounted = |bridge: &RosBridge, c: &Collected| {
        let imu = bridge.stats().topic(TopicKind::Imu).cloned().expect("imu");
        c.count(TopicKind::Imu) + imu.lagged
    };
    let mut last_new = Instant::now();
    while accounted(&bridge, &collected) < published && last_new.elapsed() < Duration::from_secs(10)
    {
        if collected.take(&mut bridge) > 0 {
            last_new = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let stats = bridge.stats();
    let imu = stats.topic(TopicKind::Imu).expect("imu");
    let drained_imu = collected.count(TopicKind::Imu);
    println!(
        "slow consumer: published {published}, decoded {}, drained {drained_imu}, lagged {}",
        imu.decoded, imu.lagged
    );
    assert!(imu.lagged > 0, "{imu:?}");
    assert_eq!(drained_imu, imu.decoded);
    // Nothing vanished unaccounted: every message published (once the bridge had
    // subscribed: --wait-subscribers) was either delivered or counted as lag.
    assert_eq!(
        imu.decoded + imu.lagged,
        published,
        "{} decoded + {} lagged vs {published} published",
        imu.decoded,
        imu.lagged
    );
}
