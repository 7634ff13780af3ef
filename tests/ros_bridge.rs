//! Integration tests of the ROS 1 bridge against real ROS nodes on this machine: a rospy
//! ROVIO-like stream (tests/ros/rovio_stream.py), the C++ topic_tools relay, a master that is
//! down or hung, a publisher and a master that restart, and a slow consumer.
//!
//! Each test starts its own master on a free port. The tests that measure rates take a lock
//! so that they do not share the 2 cores with each other; rate bounds are ≥ 90 % of nominal
//! over a window, and measured numbers are printed (`cargo test -- --nocapture`).
// The bridge is the `ros` feature (on by default).
#![cfg(feature = "ros")]

mod ros;

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use gaze::perception::ros::{Incoming, RosBridge, RosConfig, RosError, TopicKind};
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

fn per_kind(messages: &[Incoming]) -> BTreeMap<String, Vec<&Incoming>> {
    let mut map: BTreeMap<String, Vec<&Incoming>> = BTreeMap::new();
    for m in messages {
        map.entry(format!("{:?}", m.kind())).or_default().push(m);
    }
    map
}

fn rate_hz(messages: &[&Incoming]) -> f64 {
    match (messages.first(), messages.last()) {
        (Some(a), Some(b)) if messages.len() > 1 => {
            (messages.len() - 1) as f64 / ((b.received_ns() - a.received_ns()) as f64 * 1e-9)
        }
        _ => 0.0,
    }
}

#[test]
fn rospy_stream_arrives_at_full_rate_with_correct_features() {
    if !ros::available() {
        return;
    }
    let _serial = serial();
    let master = ros::Master::start();
    let mut bridge = RosBridge::connect(config(&master), ros::wall_clock()).expect("connect");
    let _stream = master.rovio_stream(
        "rovio_stream",
        &[
            "--duration",
            "14",
            "--seq-in-stamp",
            "--wait-subscribers",
            "1",
        ],
        true,
    );
    // Skip the first second (connections settle), then a 10 s window.
    collect(&mut bridge, Duration::from_secs(1));
    let cpu0 = ros::thread_cpu_s(RosBridge::THREAD_NAME);
    let t0 = Instant::now();
    let messages = collect(&mut bridge, Duration::from_secs(10));
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = ros::thread_cpu_s(RosBridge::THREAD_NAME) - cpu0;
    let kinds = per_kind(&messages);
    let nominal = [
        ("Imu", 200.0),
        ("Cam0", 20.0),
        ("Cam1", 20.0),
        ("Odometry", 20.0),
        ("Cloud", 20.0),
    ];
    for (kind, hz) in nominal {
        let got = kinds.get(kind).map(Vec::as_slice).unwrap_or(&[]);
        let stamps: Vec<u64> = got.iter().map(|m| m.ros_stamp_ns()).collect();
        let rate = rate_hz(got);
        println!(
            "{kind:9} {:5} msgs in {wall_s:.1} s, {rate:6.1} Hz (nominal {hz}), lost by seq {}",
            got.len(),
            losses(&stamps)
        );
        assert!(rate >= 0.9 * hz, "{kind}: {rate:.1} Hz < 90 % of {hz}");
        assert!(
            got.len() as f64 >= 0.9 * hz * 10.0,
            "{kind}: {} msgs",
            got.len()
        );
        assert!(
            got.windows(2)
                .all(|w| w[0].received_ns() <= w[1].received_ns())
        );
    }
    // The clouds carry the stream's features, exactly (float32 precision).
    let mut latencies_ms = Vec::new();
    for m in &kinds["Cloud"] {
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
    let p99 = ros::quantile(&mut latencies_ms, 0.99);
    println!("cloud latency publish→received: p50 {p50:.2} ms, p99 {p99:.2} ms");
    println!(
        "bridge thread CPU: {cpu_s:.2} s in {wall_s:.1} s = {:.1} % of one core (debug build)",
        100.0 * cpu_s / wall_s
    );
    let stats = bridge.stats();
    for t in &stats.topics {
        println!(
            "{:18} received {} decoded {} rejected {} lagged {} subscriptions {}",
            t.topic, t.received, t.decoded, t.rejected, t.lagged, t.subscriptions
        );
        assert_eq!(t.received, t.decoded + t.rejected);
        assert_eq!(t.rejected, 0, "{:?}", t.last_rejection);
    }
    assert!(p99 < 200.0, "p99 latency {p99:.1} ms");
    assert!(stats.master_reachable);
}

#[test]
fn cpp_relay_is_received_at_full_rate() {
    if !ros::available() {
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
    let _stream = master.rovio_stream("rovio_stream", &["--duration", "14"], true);
    // The relay advertises its output only after its first input: allow it 4 s to connect.
    let t0 = Instant::now();
    while bridge
        .stale(ros::wall_ns(), 200_000_000)
        .contains(&TopicKind::Imu)
    {
        bridge.drain();
        assert!(
            t0.elapsed() < Duration::from_secs(8),
            "relayed imu never arrived"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    collect(&mut bridge, Duration::from_secs(1));
    let messages = collect(&mut bridge, Duration::from_secs(6));
    let kinds = per_kind(&messages);
    for (kind, hz) in [("Imu", 200.0), ("Cam0", 20.0)] {
        let got = kinds.get(kind).map(Vec::as_slice).unwrap_or(&[]);
        let rate = rate_hz(got);
        println!(
            "relayed {kind:5} {:5} msgs, {rate:6.1} Hz (nominal {hz})",
            got.len()
        );
        assert!(rate >= 0.9 * hz, "{kind}: {rate:.1} Hz");
        assert!(
            got.len() as f64 >= 0.9 * hz * 6.0,
            "{kind}: {} msgs",
            got.len()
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
    assert!(took < 3.5, "took {took:.2} s for a 2 s timeout");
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
    let _ = hold.join();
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
    if !ros::available() {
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
    let _second = master.rovio_stream("rovio_stream", &["--duration", "60", "--no-images"], false);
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
    // Every decoded message was drained.
    let decoded: u64 = after.topics.iter().map(|t| t.decoded).sum();
    assert_eq!(seen.len() as u64, decoded);
}

#[test]
fn master_restart_is_detected_and_the_node_rebuilt() {
    if !ros::available() {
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
    if !ros::available() {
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
    // The loop stalls for 3 s: nothing drains.
    std::thread::sleep(Duration::from_secs(3));
    let mut drained = bridge.drain();
    assert!(
        stream.wait_exit(Duration::from_secs(10)),
        "stream did not finish"
    );
    drained.extend(collect(&mut bridge, Duration::from_millis(500)));
    let published: u64 = stream
        .log_text()
        .lines()
        .find_map(|l| l.strip_prefix("published "))
        .and_then(|json| {
            let start = json.find("\"/imu0\": ")? + "\"/imu0\": ".len();
            json[start..].split([',', '}']).next()?.trim().parse().ok()
        })
        .expect("the stream prints what it published");
    let stats = bridge.stats();
    let imu = stats.topic(TopicKind::Imu).expect("imu");
    let drained_imu = drained
        .iter()
        .filter(|m| m.kind() == TopicKind::Imu)
        .count() as u64;
    println!(
        "slow consumer: published {published}, decoded {}, drained {drained_imu}, lagged {}",
        imu.decoded, imu.lagged
    );
    assert!(imu.lagged > 0, "{imu:?}");
    assert_eq!(drained_imu, imu.decoded);
    // Nothing vanished unaccounted: what was not decoded was counted as lag (the stream's
    // first messages may precede the connection, hence ≤).
    assert!(imu.decoded + imu.lagged <= published);
    assert!(
        imu.decoded + imu.lagged >= published * 9 / 10,
        "{} + {} vs {published}",
        imu.decoded,
        imu.lagged
    );
}
