//! The bridge: a tokio runtime on its own thread ("gaze-ros") subscribes to the IMU, the two
//! cameras, ROVIO's odometry and feature cloud, converts every message into the plain structs
//! of [`super::messages`] (the feature cloud into [`super::cloud::FeatureCloud`]) and queues it
//! for gaze's synchronous control loop, which takes what has arrived with
//! [`RosBridge::drain`] (never blocks).
//!
//! Invariants:
//! * `received_ns` is the run's clock (passed in) read when the message came out of the
//!   transport; within one topic, drained messages are in arrival order, and `drain` sorts
//!   across topics by `received_ns`.
//! * Nothing is lost silently: a message that cannot be decoded is `rejected` (with the last
//!   reason kept), an overflow of roslibrust's receive queue is `lagged` (the sum of its
//!   `Lagged(n)`). The per-topic outbox is bounded; when the loop does not drain, the topic
//!   task stops reading, the receive queue overflows and that shows up as `lagged` too.
//! * Recovery: a topic silent for `resubscribe_after_s` is dropped and subscribed again
//!   (with backoff while it stays silent); with the ROS 1 backend the master's PID is
//!   polled, and a new PID (a restarted master, which has forgotten every registration)
//!   rebuilds the node and all subscriptions. [`RosBridge::stale`] is the watchdog the loop
//!   uses to hold the gaze while a stream is missing.
//! * `Drop` stops the topic tasks (their subscribers unregister), drops the node (it
//!   unregisters with the master) and waits at most `shutdown_timeout_s` for the thread.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use roslibrust::RosMessageType;
use roslibrust::ros1::NodeHandle;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::backend::{Delivery, TopicBackend};
use super::cloud::FeatureCloud;
use super::error::{MessageError, RosError};
use super::generated::{nav_msgs, sensor_msgs};
use super::master::{MasterAddress, ProbeError, master_pid};
use super::messages::{ImageMessage, ImuMessage, OdometryMessage};
use crate::profile::ros::RosConfig;

/// The run's clock, ns. Called from the bridge thread for every message.
pub type Clock = Arc<dyn Fn() -> u64 + Send + Sync>;

/// Pause between dropping a subscriber and subscribing again, so that roslibrust's
/// unregistration (a task it spawns on drop) runs first and the new subscription is a new
/// registration with the master, not a reuse of the old one.
const RESUBSCRIBE_PAUSE: Duration = Duration::from_millis(200);
/// Longest wait between resubscriptions of a topic that stays silent.
const RESUBSCRIBE_MAX_INTERVAL: Duration = Duration::from_secs(30);
/// Consecutive transport errors after which a subscription is taken as dead.
const TRANSPORT_ERRORS_BEFORE_RESUBSCRIBE: u32 = 50;
/// Time allowed for one subscribe call when resubscribing (connect uses its own budget).
const SUBSCRIBE_TIMEOUT: Duration = Duration::from_secs(3);
/// Longest a master probe may take during streaming.
const MASTER_PROBE_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TopicKind {
    Imu,
    Cam0,
    Cam1,
    Odometry,
    Cloud,
}

impl TopicKind {
    pub const ALL: [TopicKind; 5] = [
        TopicKind::Imu,
        TopicKind::Cam0,
        TopicKind::Cam1,
        TopicKind::Odometry,
        TopicKind::Cloud,
    ];
}

/// A decoded message, as `drain` hands it out.
#[derive(Clone, Debug, PartialEq)]
pub enum Incoming {
    Imu(ImuMessage),
    Image(ImageMessage),
    /// Boxed: two 6×6 covariances make it ten times the size of the other variants.
    Odometry(Box<OdometryMessage>),
    Features(FeatureCloud),
}

impl Incoming {
    pub fn received_ns(&self) -> u64 {
        match self {
            Incoming::Imu(m) => m.received_ns,
            Incoming::Image(m) => m.received_ns,
            Incoming::Odometry(m) => m.received_ns,
            Incoming::Features(m) => m.received_ns,
        }
    }

    pub fn ros_stamp_ns(&self) -> u64 {
        match self {
            Incoming::Imu(m) => m.ros_stamp_ns,
            Incoming::Image(m) => m.ros_stamp_ns,
            Incoming::Odometry(m) => m.ros_stamp_ns,
            Incoming::Features(m) => m.ros_stamp_ns,
        }
    }

    pub fn kind(&self) -> TopicKind {
        match self {
            Incoming::Imu(_) => TopicKind::Imu,
            Incoming::Image(m) if m.camera == 0 => TopicKind::Cam0,
            Incoming::Image(_) => TopicKind::Cam1,
            Incoming::Odometry(_) => TopicKind::Odometry,
            Incoming::Features(_) => TopicKind::Cloud,
        }
    }
}

/// Counters of one topic since `connect`. `received = decoded + rejected`.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicStats {
    pub kind: TopicKind,
    pub topic: String,
    /// Messages that came out of the transport (decoded or rejected).
    pub received: u64,
    /// Messages converted and queued for `drain`.
    pub decoded: u64,
    /// Messages that could not be deserialised or converted.
    pub rejected: u64,
    /// Messages lost because roslibrust's receive queue overflowed (sum of `Lagged(n)`).
    pub lagged: u64,
    /// Other transport errors (backends other than ROS 1 report some).
    pub transport_errors: u64,
    /// Times the topic was subscribed (1 + resubscriptions).
    pub subscriptions: u64,
    /// Feature-cloud slots with an id but unusable values (cloud only).
    pub invalid_slots: u64,
    pub last_received_ns: Option<u64>,
    pub last_ros_stamp_ns: Option<u64>,
    /// The last rejection, e.g. `/rovio/pcl: field "d" missing`.
    pub last_rejection: Option<RosError>,
}

impl TopicStats {
    fn new(kind: TopicKind, topic: &str) -> TopicStats {
        TopicStats {
            kind,
            topic: topic.to_string(),
            received: 0,
            decoded: 0,
            rejected: 0,
            lagged: 0,
            transport_errors: 0,
            subscriptions: 0,
            invalid_slots: 0,
            last_received_ns: None,
            last_ros_stamp_ns: None,
            last_rejection: None,
        }
    }
}

/// Everything `stats` reports.
#[derive(Clone, Debug, PartialEq)]
pub struct BridgeStats {
    /// Subscribed topics, in [`TopicKind::ALL`] order.
    pub topics: Vec<TopicStats>,
    /// The master's PID at the last successful probe (ROS 1 backend only).
    pub master_pid: Option<u32>,
    /// Whether the last probe of the master succeeded (true for other backends).
    pub master_reachable: bool,
    /// Master restarts seen (a new PID).
    pub master_restarts: u64,
    /// Times the node and all subscriptions were rebuilt after a master restart.
    pub node_rebuilds: u64,
}

impl BridgeStats {
    pub fn topic(&self, kind: TopicKind) -> Option<&TopicStats> {
        self.topics.iter().find(|t| t.kind == kind)
    }
}

struct MasterState {
    pid: Option<u32>,
    reachable: bool,
    restarts: u64,
    rebuilds: u64,
}

/// State shared by the bridge thread and the control loop; every lock is held for a few
/// field updates only.
struct Shared {
    topics: Vec<Mutex<TopicStats>>,
    master: Mutex<MasterState>,
}

/// A poisoned lock only means another thread panicked mid-update of plain counters: go on.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Shared {
    fn topic(&self, kind: TopicKind) -> Option<MutexGuard<'_, TopicStats>> {
        self.topics
            .iter()
            .map(lock)
            .find(|stats| stats.kind == kind)
    }

    fn update(&self, kind: TopicKind, f: impl FnOnce(&mut TopicStats)) {
        if let Some(mut stats) = self.topic(kind) {
            f(&mut stats);
        }
    }
}

/// What every topic task needs besides its subscription.
#[derive(Clone)]
struct TopicContext {
    shared: Arc<Shared>,
    clock: Clock,
    resubscribe_after: Option<Duration>,
}

/// Subscriptions made before streaming starts (connect reports their errors); None makes
/// the topic task subscribe by itself (after a rebuild).
struct Subscriptions<B: TopicBackend> {
    imu: Option<B::Subscription<sensor_msgs::Imu>>,
    cam0: Option<B::Subscription<sensor_msgs::Image>>,
    cam1: Option<B::Subscription<sensor_msgs::Image>>,
    odometry: Option<B::Subscription<nav_msgs::Odometry>>,
    cloud: Option<B::Subscription<sensor_msgs::PointCloud2>>,
}

impl<B: TopicBackend> Subscriptions<B> {
    fn none() -> Subscriptions<B> {
        Subscriptions {
            imu: None,
            cam0: None,
            cam1: None,
            odometry: None,
            cloud: None,
        }
    }
}

/// Topic name, receive-queue size and outbox size of each subscribed kind.
#[derive(Clone, Debug)]
struct TopicPlan {
    kind: TopicKind,
    topic: String,
    subscriber_queue: usize,
    outbox: usize,
}

fn plan(config: &RosConfig) -> Vec<TopicPlan> {
    let q = &config.queues;
    let t = &config.topics;
    let mut plans = vec![TopicPlan {
        kind: TopicKind::Imu,
        topic: t.imu.clone(),
        subscriber_queue: q.imu_subscriber,
        outbox: q.imu_outbox,
    }];
    if config.images {
        for (kind, topic) in [(TopicKind::Cam0, &t.cam0), (TopicKind::Cam1, &t.cam1)] {
            plans.push(TopicPlan {
                kind,
                topic: topic.clone(),
                subscriber_queue: q.image_subscriber,
                outbox: q.image_outbox,
            });
        }
    }
    if config.rovio {
        plans.push(TopicPlan {
            kind: TopicKind::Odometry,
            topic: t.odometry.clone(),
            subscriber_queue: q.odometry_subscriber,
            outbox: q.odometry_outbox,
        });
        plans.push(TopicPlan {
            kind: TopicKind::Cloud,
            topic: t.cloud.clone(),
            subscriber_queue: q.cloud_subscriber,
            outbox: q.cloud_outbox,
        });
    }
    plans
}

fn seconds(s: f64) -> Option<Duration> {
    (s > 0.0).then(|| Duration::from_secs_f64(s))
}

async fn subscribe_within<B: TopicBackend, T: RosMessageType>(
    backend: &B,
    plan: &TopicPlan,
    deadline: Instant,
    budget_s: f64,
) -> Result<B::Subscription<T>, RosError> {
    match tokio::time::timeout_at(
        deadline,
        backend.subscribe::<T>(&plan.topic, plan.subscriber_queue),
    )
    .await
    {
        Err(_) => Err(RosError::Subscribe {
            topic: plan.topic.clone(),
            reason: format!("no answer from the master within {budget_s} s"),
        }),
        Ok(Err(reason)) => Err(RosError::Subscribe {
            topic: plan.topic.clone(),
            reason,
        }),
        Ok(Ok(subscription)) => Ok(subscription),
    }
}

async fn subscribe_all<B: TopicBackend>(
    backend: &B,
    plans: &[TopicPlan],
    deadline: Instant,
    budget_s: f64,
) -> Result<Subscriptions<B>, RosError> {
    let mut subs = Subscriptions::<B>::none();
    for plan in plans {
        match plan.kind {
            TopicKind::Imu => {
                subs.imu = Some(subscribe_within(backend, plan, deadline, budget_s).await?)
            }
            TopicKind::Cam0 => {
                subs.cam0 = Some(subscribe_within(backend, plan, deadline, budget_s).await?)
            }
            TopicKind::Cam1 => {
                subs.cam1 = Some(subscribe_within(backend, plan, deadline, budget_s).await?)
            }
            TopicKind::Odometry => {
                subs.odometry = Some(subscribe_within(backend, plan, deadline, budget_s).await?)
            }
            TopicKind::Cloud => {
                subs.cloud = Some(subscribe_within(backend, plan, deadline, budget_s).await?)
            }
        }
    }
    Ok(subs)
}

type Convert<T> = fn(T, u64) -> Result<Incoming, MessageError>;

fn convert_imu(m: sensor_msgs::Imu, now: u64) -> Result<Incoming, MessageError> {
    ImuMessage::from_ros(&m, now).map(Incoming::Imu)
}
fn convert_cam0(m: sensor_msgs::Image, now: u64) -> Result<Incoming, MessageError> {
    ImageMessage::from_ros(m, 0, now).map(Incoming::Image)
}
fn convert_cam1(m: sensor_msgs::Image, now: u64) -> Result<Incoming, MessageError> {
    ImageMessage::from_ros(m, 1, now).map(Incoming::Image)
}
fn convert_odometry(m: nav_msgs::Odometry, now: u64) -> Result<Incoming, MessageError> {
    OdometryMessage::from_ros(m, now).map(|odometry| Incoming::Odometry(Box::new(odometry)))
}
fn convert_cloud(m: sensor_msgs::PointCloud2, now: u64) -> Result<Incoming, MessageError> {
    FeatureCloud::from_ros(&m, now).map(Incoming::Features)
}

/// Spawns one task per planned topic; returns their handles.
fn spawn_topics<B: TopicBackend>(
    backend: &B,
    plans: &[TopicPlan],
    mut subs: Subscriptions<B>,
    outboxes: &[(TopicKind, mpsc::Sender<Incoming>)],
    context: &TopicContext,
    stop: &watch::Receiver<bool>,
) -> Vec<JoinHandle<()>> {
    let mut tasks = Vec::new();
    for plan in plans {
        let Some(outbox) = outboxes
            .iter()
            .find(|(kind, _)| *kind == plan.kind)
            .map(|(_, tx)| tx.clone())
        else {
            continue;
        };
        let (b, p, c, s) = (backend.clone(), plan.clone(), context.clone(), stop.clone());
        let task = match plan.kind {
            TopicKind::Imu => tokio::spawn(run_topic(
                b,
                p,
                subs.imu.take(),
                convert_imu as Convert<_>,
                outbox,
                c,
                s,
            )),
            TopicKind::Cam0 => tokio::spawn(run_topic(
                b,
                p,
                subs.cam0.take(),
                convert_cam0 as Convert<_>,
                outbox,
                c,
                s,
            )),
            TopicKind::Cam1 => tokio::spawn(run_topic(
                b,
                p,
                subs.cam1.take(),
                convert_cam1 as Convert<_>,
                outbox,
                c,
                s,
            )),
            TopicKind::Odometry => tokio::spawn(run_topic(
                b,
                p,
                subs.odometry.take(),
                convert_odometry as Convert<_>,
                outbox,
                c,
                s,
            )),
            TopicKind::Cloud => tokio::spawn(run_topic(
                b,
                p,
                subs.cloud.take(),
                convert_cloud as Convert<_>,
                outbox,
                c,
                s,
            )),
        };
        tasks.push(task);
    }
    tasks
}

/// True once `stop` says so (or its sender is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    // wait_for returns Err when the sender is dropped: that is a stop too.
    let _ = stop.wait_for(|stop| *stop).await;
}

/// One topic: subscribe (again) when needed, receive, convert, count, queue.
async fn run_topic<B: TopicBackend, T: RosMessageType>(
    backend: B,
    plan: TopicPlan,
    mut first: Option<B::Subscription<T>>,
    convert: Convert<T>,
    outbox: mpsc::Sender<Incoming>,
    context: TopicContext,
    mut stop: watch::Receiver<bool>,
) {
    let shared = &context.shared;
    // Grows while the topic stays silent across resubscriptions, back to the configured
    // value on the first message.
    let mut silence_limit = context.resubscribe_after;
    loop {
        let mut subscription = match first.take() {
            Some(subscription) => subscription,
            None => loop {
                let attempt = tokio::time::timeout(
                    SUBSCRIBE_TIMEOUT,
                    backend.subscribe::<T>(&plan.topic, plan.subscriber_queue),
                );
                tokio::select! {
                    _ = stopped(&mut stop) => return,
                    result = attempt => match result {
                        Ok(Ok(subscription)) => break subscription,
                        Ok(Err(_)) | Err(_) => {
                            shared.update(plan.kind, |s| s.transport_errors += 1);
                            tokio::select! {
                                _ = stopped(&mut stop) => return,
                                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                            }
                        }
                    },
                }
            },
        };
        shared.update(plan.kind, |s| s.subscriptions += 1);
        let mut transport_errors_in_a_row = 0u32;
        loop {
            let next = B::next::<T>(&mut subscription);
            let delivery = tokio::select! {
                _ = stopped(&mut stop) => return,
                delivery = async {
                    match silence_limit {
                        Some(limit) => tokio::time::timeout(limit, next).await.ok(),
                        None => Some(next.await),
                    }
                } => delivery,
            };
            match delivery {
                None => break, // silent too long: resubscribe
                Some(Delivery::Message(message)) => {
                    let received_ns = (context.clock)();
                    transport_errors_in_a_row = 0;
                    silence_limit = context.resubscribe_after;
                    match convert(message, received_ns) {
                        Ok(incoming) => {
                            let ros_stamp_ns = incoming.ros_stamp_ns();
                            let invalid_slots = match &incoming {
                                Incoming::Features(cloud) => cloud.invalid_slots as u64,
                                _ => 0,
                            };
                            shared.update(plan.kind, |s| {
                                s.received += 1;
                                s.decoded += 1;
                                s.invalid_slots += invalid_slots;
                                s.last_received_ns = Some(received_ns);
                                s.last_ros_stamp_ns = Some(ros_stamp_ns);
                            });
                            // Waits while the outbox is full: the control loop is behind, and the
                            // receive queue (then `lagged`) absorbs it.
                            tokio::select! {
                                _ = stopped(&mut stop) => return,
                                sent = outbox.send(incoming) => if sent.is_err() { return },
                            }
                        }
                        Err(source) => shared.update(plan.kind, |s| {
                            s.received += 1;
                            s.rejected += 1;
                            s.last_received_ns = Some(received_ns);
                            s.last_rejection = Some(RosError::BadMessage {
                                topic: plan.topic.clone(),
                                source,
                            });
                        }),
                    }
                }
                Some(Delivery::Lagged(n)) => shared.update(plan.kind, |s| s.lagged += n),
                Some(Delivery::Undecodable(reason)) => {
                    let received_ns = (context.clock)();
                    shared.update(plan.kind, |s| {
                        s.received += 1;
                        s.rejected += 1;
                        s.last_received_ns = Some(received_ns);
                        s.last_rejection = Some(RosError::BadMessage {
                            topic: plan.topic.clone(),
                            source: MessageError::Layout {
                                reason: format!("cannot deserialise ({reason})"),
                            },
                        });
                    });
                }
                Some(Delivery::Transport(_)) => {
                    shared.update(plan.kind, |s| s.transport_errors += 1);
                    transport_errors_in_a_row += 1;
                    if transport_errors_in_a_row >= TRANSPORT_ERRORS_BEFORE_RESUBSCRIBE {
                        break;
                    }
                    // Do not spin on a backend that fails at once.
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
                Some(Delivery::Closed) => break,
            }
        }
        drop(subscription);
        if let Some(limit) = silence_limit {
            silence_limit = Some((limit * 2).min(RESUBSCRIBE_MAX_INTERVAL));
        }
        tokio::select! {
            _ = stopped(&mut stop) => return,
            _ = tokio::time::sleep(RESUBSCRIBE_PAUSE) => {}
        }
    }
}

/// What the runtime thread is given.
struct ThreadContext {
    config: RosConfig,
    plans: Vec<TopicPlan>,
    topic_context: TopicContext,
    outboxes: Vec<(TopicKind, mpsc::Sender<Incoming>)>,
    stop: watch::Receiver<bool>,
    ready: std::sync::mpsc::Sender<Result<(), RosError>>,
}

impl ThreadContext {
    fn ready(&self, result: Result<(), RosError>) {
        // The receiver is gone only if connect gave up waiting; nothing to tell then.
        let _ = self.ready.send(result);
    }
}

/// Stops a generation of topic tasks and waits (bounded) for them to drop their subscribers.
async fn stop_tasks(stop: &watch::Sender<bool>, tasks: Vec<JoinHandle<()>>) {
    let _ = stop.send(true);
    for task in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(1), task).await;
    }
}

/// The ROS 1 bridge body: initial connection done, stream, watch the master, rebuild on a
/// master restart, stop when told.
async fn supervise_ros1(
    mut thread: ThreadContext,
    master: MasterAddress,
    node_name: String,
    node: NodeHandle,
    subs: Subscriptions<NodeHandle>,
) {
    let shared = thread.topic_context.shared.clone();
    let (mut generation_stop, generation_rx) = watch::channel(false);
    let mut tasks = spawn_topics(
        &node,
        &thread.plans,
        subs,
        &thread.outboxes,
        &thread.topic_context,
        &generation_rx,
    );
    let mut node = Some(node);
    let poll = seconds(thread.config.master_poll_interval_s);
    let mut rebuild_pending = false;
    loop {
        let tick = async {
            match poll {
                Some(poll) => tokio::time::sleep(poll).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            _ = stopped(&mut thread.stop) => break,
            _ = tick => {}
        }
        let probe = master_pid(&master, &node_name, MASTER_PROBE_TIMEOUT).await;
        let restarted = {
            let mut state = lock(&shared.master);
            match probe {
                Ok(pid) => {
                    state.reachable = true;
                    let restarted = state.pid.is_some_and(|old| old != pid);
                    if restarted {
                        state.restarts += 1;
                    }
                    state.pid = Some(pid);
                    restarted
                }
                Err(_) => {
                    state.reachable = false;
                    false
                }
            }
        };
        if !(restarted || rebuild_pending) {
            continue;
        }
        // A restarted master knows nothing of this node: tear everything down and register anew.
        stop_tasks(&generation_stop, std::mem::take(&mut tasks)).await;
        node = None;
        tokio::time::sleep(RESUBSCRIBE_PAUSE).await;
        let timeout = Duration::from_secs_f64(thread.config.connect_timeout_s);
        match tokio::time::timeout(timeout, NodeHandle::new(&master.uri, &node_name)).await {
            Ok(Ok(new_node)) => {
                let (stop_tx, stop_rx) = watch::channel(false);
                generation_stop = stop_tx;
                tasks = spawn_topics(
                    &new_node,
                    &thread.plans,
                    Subscriptions::none(),
                    &thread.outboxes,
                    &thread.topic_context,
                    &stop_rx,
                );
                node = Some(new_node);
                rebuild_pending = false;
                lock(&shared.master).rebuilds += 1;
            }
            // Try again at the next poll.
            Ok(Err(_)) | Err(_) => rebuild_pending = true,
        }
    }
    stop_tasks(&generation_stop, tasks).await;
    // Let the unregistration tasks the dropped subscribers spawned reach the master.
    tokio::time::sleep(Duration::from_millis(100)).await;
    drop(node);
    tokio::time::sleep(Duration::from_millis(100)).await;
}

/// The body for any other backend: stream until told to stop.
async fn supervise_backend<B: TopicBackend>(
    mut thread: ThreadContext,
    backend: B,
    subs: Subscriptions<B>,
) {
    let (generation_stop, generation_rx) = watch::channel(false);
    let tasks = spawn_topics(
        &backend,
        &thread.plans,
        subs,
        &thread.outboxes,
        &thread.topic_context,
        &generation_rx,
    );
    stopped(&mut thread.stop).await;
    stop_tasks(&generation_stop, tasks).await;
}

/// The bridge. Create with [`RosBridge::connect`] (ROS 1) or [`RosBridge::with_backend`].
pub struct RosBridge {
    outboxes: Vec<(TopicKind, mpsc::Receiver<Incoming>)>,
    shared: Arc<Shared>,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
    finished: std::sync::mpsc::Receiver<()>,
    shutdown_timeout: Duration,
    master_uri: String,
}

impl RosBridge {
    /// Connects to the ROS 1 master of `config`, registers the node, subscribes to every
    /// topic, and starts streaming. Fails within `connect_timeout_s` when the master refuses,
    /// hangs, or answers nonsense.
    pub fn connect(config: RosConfig, clock: Clock) -> Result<RosBridge, RosError> {
        config.validate()?;
        let master = MasterAddress::parse(&config.master_uri)?;
        let node_name = format!("/{}", config.node_name.trim_start_matches('/'));
        RosBridge::start(config, clock, move |thread: ThreadContext| async move {
            let budget_s = thread.config.connect_timeout_s;
            let deadline = Instant::now() + Duration::from_secs_f64(budget_s);
            let uri = master.uri.clone();
            let unreachable = |reason: String| RosError::MasterUnreachable {
                uri: uri.clone(),
                timeout_s: budget_s,
                reason,
            };
            let remaining = deadline.saturating_duration_since(Instant::now());
            let pid = match master_pid(&master, &node_name, remaining).await {
                Ok(pid) => pid,
                Err(ProbeError::Reply(reason)) => {
                    return thread.ready(Err(RosError::MasterReply { uri, reason }));
                }
                Err(e) => return thread.ready(Err(unreachable(e.reason()))),
            };
            let node =
                match tokio::time::timeout_at(deadline, NodeHandle::new(&uri, &node_name)).await {
                    Err(_) => {
                        return thread
                            .ready(Err(unreachable("node registration got no answer".into())));
                    }
                    Ok(Err(e)) => {
                        return thread.ready(Err(RosError::Node {
                            node: node_name.clone(),
                            uri,
                            reason: e.to_string(),
                        }));
                    }
                    Ok(Ok(node)) => node,
                };
            let subs = match subscribe_all(&node, &thread.plans, deadline, budget_s).await {
                Ok(subs) => subs,
                Err(e) => return thread.ready(Err(e)),
            };
            {
                let mut state = lock(&thread.topic_context.shared.master);
                state.pid = Some(pid);
                state.reachable = true;
            }
            thread.ready(Ok(()));
            supervise_ros1(thread, master, node_name, node, subs).await;
        })
    }

    /// Streams from any [`TopicBackend`] (roslibrust's mock in tests, or another transport).
    /// No master is probed or watched.
    pub fn with_backend<B: TopicBackend>(
        backend: B,
        config: RosConfig,
        clock: Clock,
    ) -> Result<RosBridge, RosError> {
        config.validate()?;
        RosBridge::start(config, clock, move |thread: ThreadContext| async move {
            let budget_s = thread.config.connect_timeout_s;
            let deadline = Instant::now() + Duration::from_secs_f64(budget_s);
            match subscribe_all(&backend, &thread.plans, deadline, budget_s).await {
                Err(e) => thread.ready(Err(e)),
                Ok(subs) => {
                    lock(&thread.topic_context.shared.master).reachable = true;
                    thread.ready(Ok(()));
                    supervise_backend(thread, backend, subs).await;
                }
            }
        })
    }

    fn start<F, Fut>(config: RosConfig, clock: Clock, body: F) -> Result<RosBridge, RosError>
    where
        F: FnOnce(ThreadContext) -> Fut + Send + 'static,
        Fut: std::future::Future<Output = ()>,
    {
        let plans = plan(&config);
        let shared = Arc::new(Shared {
            topics: plans
                .iter()
                .map(|p| Mutex::new(TopicStats::new(p.kind, &p.topic)))
                .collect(),
            master: Mutex::new(MasterState {
                pid: None,
                reachable: false,
                restarts: 0,
                rebuilds: 0,
            }),
        });
        let mut senders = Vec::new();
        let mut receivers = Vec::new();
        for p in &plans {
            let (tx, rx) = mpsc::channel(p.outbox);
            senders.push((p.kind, tx));
            receivers.push((p.kind, rx));
        }
        let (stop_tx, stop_rx) = watch::channel(false);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (finished_tx, finished_rx) = std::sync::mpsc::channel();
        let connect_timeout = Duration::from_secs_f64(config.connect_timeout_s);
        let shutdown_timeout = Duration::from_secs_f64(config.shutdown_timeout_s);
        let master_uri = config.master_uri.clone();
        let thread = ThreadContext {
            topic_context: TopicContext {
                shared: shared.clone(),
                clock,
                resubscribe_after: seconds(config.resubscribe_after_s),
            },
            config,
            plans,
            outboxes: senders,
            stop: stop_rx,
            ready: ready_tx,
        };
        let handle = std::thread::Builder::new()
            .name("gaze-ros".into())
            .spawn(move || {
                let runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .thread_name("gaze-ros-blocking")
                    .build();
                match runtime {
                    Err(e) => thread.ready(Err(RosError::Runtime {
                        reason: format!("cannot start tokio ({e})"),
                    })),
                    Ok(runtime) => {
                        runtime.block_on(body(thread));
                        runtime.shutdown_timeout(Duration::from_millis(500));
                    }
                }
                let _ = finished_tx.send(());
            })
            .map_err(|e| RosError::Runtime {
                reason: format!("cannot start the bridge thread ({e})"),
            })?;
        let bridge = RosBridge {
            outboxes: receivers,
            shared,
            stop: stop_tx,
            thread: Some(handle),
            finished: finished_rx,
            shutdown_timeout,
            master_uri,
        };
        // The body answers within connect_timeout; the margin covers a loaded machine.
        match ready_rx.recv_timeout(connect_timeout + Duration::from_secs(2)) {
            Ok(Ok(())) => Ok(bridge),
            Ok(Err(e)) => Err(e), // dropping `bridge` joins the (finishing) thread
            Err(_) => Err(RosError::MasterUnreachable {
                uri: bridge.master_uri.clone(),
                timeout_s: connect_timeout.as_secs_f64(),
                reason: "the bridge thread did not answer".into(),
            }),
        }
    }

    /// Everything that arrived since the last call, sorted by `received_ns` (stable, so each
    /// topic keeps its arrival order). Never blocks.
    pub fn drain(&mut self) -> Vec<Incoming> {
        let mut out = Vec::new();
        self.drain_into(&mut out);
        out
    }

    /// As [`RosBridge::drain`], appending to `out` (no allocation once `out` has grown).
    pub fn drain_into(&mut self, out: &mut Vec<Incoming>) {
        let start = out.len();
        for (_, rx) in &mut self.outboxes {
            while let Ok(incoming) = rx.try_recv() {
                out.push(incoming);
            }
        }
        out[start..].sort_by_key(Incoming::received_ns);
    }

    pub fn stats(&self) -> BridgeStats {
        let master = lock(&self.shared.master);
        BridgeStats {
            topics: self.shared.topics.iter().map(|t| lock(t).clone()).collect(),
            master_pid: master.pid,
            master_reachable: master.reachable,
            master_restarts: master.restarts,
            node_rebuilds: master.rebuilds,
        }
    }

    /// Subscribed topics with nothing received in the last `timeout_ns` before `now_ns`
    /// (run's clock), or nothing received at all.
    pub fn stale(&self, now_ns: u64, timeout_ns: u64) -> Vec<TopicKind> {
        self.shared
            .topics
            .iter()
            .map(lock)
            .filter(|s| {
                s.last_received_ns
                    .is_none_or(|last| now_ns.saturating_sub(last) > timeout_ns)
            })
            .map(|s| s.kind)
            .collect()
    }

    /// Name of the bridge's thread (its blocking helpers are "gaze-ros-blocking"), for CPU
    /// accounting through /proc/self/task/*/comm.
    pub const THREAD_NAME: &'static str = "gaze-ros";
}

impl Drop for RosBridge {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        match self.finished.recv_timeout(self.shutdown_timeout) {
            // Finished (or the thread is gone): join returns at once.
            Ok(()) | Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                if let Some(thread) = self.thread.take() {
                    let _ = thread.join();
                }
            }
            // Still unregistering with a hung master: leave the thread to finish on its own.
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::backend::ProviderBackend;
    use crate::ros::cloud::encode;
    use crate::ros::messages::ros_time;
    use roslibrust::mock::MockRos;
    use roslibrust::{Publish, TopicProvider};
    use std::sync::atomic::{AtomicU64, Ordering};

    fn counting_clock() -> (Clock, Arc<AtomicU64>) {
        let now = Arc::new(AtomicU64::new(1_000));
        let c = now.clone();
        (Arc::new(move || c.fetch_add(1, Ordering::SeqCst)), now)
    }

    fn wait_for(bridge: &mut RosBridge, n: usize, out: &mut Vec<Incoming>) {
        let t0 = std::time::Instant::now();
        while out.len() < n && t0.elapsed() < Duration::from_secs(5) {
            bridge.drain_into(out);
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn imu(stamp_ns: u64, gz: f64) -> sensor_msgs::Imu {
        let mut m = sensor_msgs::Imu::default();
        m.header.stamp = ros_time(stamp_ns);
        m.angular_velocity.z = gz;
        m
    }

    #[test]
    fn mock_backend_delivers_decoded_messages_and_counts_rejections() {
        let ros = MockRos::new();
        let (clock, _) = counting_clock();
        let config = RosConfig {
            images: false,
            ..RosConfig::default()
        };
        let mut bridge =
            RosBridge::with_backend(ProviderBackend(ros.clone()), config, clock).expect("bridge");
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        runtime.block_on(async {
            let imu_pub = ros
                .advertise::<sensor_msgs::Imu>("/imu0")
                .await
                .expect("advertise");
            let cloud_pub = ros
                .advertise::<sensor_msgs::PointCloud2>("/rovio/pcl")
                .await
                .expect("advertise");
            for k in 0..5u64 {
                imu_pub
                    .publish(&imu(1_000_000_000 + k, k as f64))
                    .await
                    .expect("publish");
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            let slots = vec![
                Some(encode::SlotValues {
                    id: 42,
                    camera: 0,
                    status: 4,
                    feature_in_imu_m: [1.0, 2.0, 3.0],
                    bearing_in_camera: [0.0, 0.6, 0.8],
                    distance_m: 2.0,
                    covariance: [0.0; 7],
                }),
                None,
            ];
            let mut good = encode::cloud(&slots, &encode::Packing::rovio());
            good.header.stamp = ros_time(7);
            cloud_pub.publish(&good).await.expect("publish");
            let mut bad = good.clone();
            bad.fields.retain(|f| f.name != "d");
            cloud_pub.publish(&bad).await.expect("publish");
        });
        let mut got = Vec::new();
        wait_for(&mut bridge, 6, &mut got);
        assert_eq!(got.len(), 6, "{got:?}");
        let gyro: Vec<f64> = got
            .iter()
            .filter_map(|m| match m {
                Incoming::Imu(imu) => Some(imu.angular_velocity_rad_s.z),
                _ => None,
            })
            .collect();
        assert_eq!(gyro, vec![0.0, 1.0, 2.0, 3.0, 4.0], "in order");
        assert!(
            got.windows(2)
                .all(|w| w[0].received_ns() <= w[1].received_ns())
        );
        let cloud = got
            .iter()
            .find_map(|m| match m {
                Incoming::Features(c) => Some(c),
                _ => None,
            })
            .expect("cloud");
        assert_eq!(cloud.features.len(), 1);
        assert_eq!(cloud.features[0].id, 42);
        assert!(
            (cloud.features[0].feature_in_camera_m - nalgebra::Vector3::new(0.0, 1.2, 1.6)).norm()
                < 1e-6
        );
        // The rejection is counted, named, and not fatal.
        let t0 = std::time::Instant::now();
        while bridge.stats().topic(TopicKind::Cloud).map(|s| s.rejected) != Some(1)
            && t0.elapsed() < Duration::from_secs(5)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        let stats = bridge.stats();
        let cloud_stats = stats.topic(TopicKind::Cloud).expect("cloud stats");
        assert_eq!(
            (
                cloud_stats.received,
                cloud_stats.decoded,
                cloud_stats.rejected
            ),
            (2, 1, 1)
        );
        assert_eq!(
            cloud_stats
                .last_rejection
                .as_ref()
                .map(|e| e.to_string())
                .as_deref(),
            Some("/rovio/pcl: field \"d\" missing")
        );
        let imu_stats = stats.topic(TopicKind::Imu).expect("imu stats");
        assert_eq!(
            (
                imu_stats.received,
                imu_stats.decoded,
                imu_stats.subscriptions
            ),
            (5, 5, 1)
        );
        assert!(stats.topic(TopicKind::Cam0).is_none(), "images disabled");
        // Watchdog: IMU fresh at its last stamp, odometry never seen.
        let last = imu_stats.last_received_ns.expect("received");
        let stale = bridge.stale(last, 1_000_000);
        assert!(stale.contains(&TopicKind::Odometry));
        assert!(!stale.contains(&TopicKind::Imu));
        assert!(
            bridge
                .stale(last + 2_000_000, 1_000_000)
                .contains(&TopicKind::Imu)
        );
    }

    #[test]
    fn silent_topic_is_resubscribed() {
        let ros = MockRos::new();
        let (clock, _) = counting_clock();
        let config = RosConfig {
            images: false,
            resubscribe_after_s: 0.1,
            ..RosConfig::default()
        };
        let bridge = RosBridge::with_backend(ProviderBackend(ros), config, clock).expect("bridge");
        std::thread::sleep(Duration::from_millis(900));
        let stats = bridge.stats();
        let imu = stats.topic(TopicKind::Imu).expect("imu");
        // 0.1 s, then 0.2, 0.4 (backoff) plus pauses: at least 3 subscriptions in 0.9 s.
        assert!(imu.subscriptions >= 3, "{imu:?}");
        assert!(imu.subscriptions <= 5, "backoff: {imu:?}");
    }

    #[test]
    fn slow_consumer_is_reported_not_silent() {
        // Outbox of 2 and a consumer that never drains: the mock's queue of 10 overflows.
        let ros = MockRos::new();
        let (clock, _) = counting_clock();
        let mut config = RosConfig {
            images: false,
            ..RosConfig::default()
        };
        config.queues.imu_outbox = 2;
        let mut bridge =
            RosBridge::with_backend(ProviderBackend(ros.clone()), config, clock).expect("bridge");
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        runtime.block_on(async {
            let imu_pub = ros
                .advertise::<sensor_msgs::Imu>("/imu0")
                .await
                .expect("advertise");
            for k in 0..100u64 {
                imu_pub.publish(&imu(k, 0.0)).await.expect("publish");
            }
            tokio::time::sleep(Duration::from_millis(300)).await;
        });
        let stats = bridge.stats();
        let imu = stats.topic(TopicKind::Imu).expect("imu");
        // The mock reports an overflow as `Disconnected` (a transport error); ROS 1 as Lagged.
        assert!(imu.lagged + imu.transport_errors > 0, "{imu:?}");
        let drained = bridge.drain();
        assert!(
            !drained.is_empty() && drained.len() < 100,
            "{}",
            drained.len()
        );
    }

    #[test]
    fn connect_to_nothing_fails_within_the_timeout() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let port = listener.local_addr().expect("addr").port();
        drop(listener);
        let (clock, _) = counting_clock();
        let config = RosConfig {
            master_uri: format!("http://127.0.0.1:{port}"),
            connect_timeout_s: 1.0,
            ..RosConfig::default()
        };
        let t0 = std::time::Instant::now();
        let error = RosBridge::connect(config, clock).err().expect("no master");
        assert!(t0.elapsed() < Duration::from_secs(2));
        assert_eq!(
            error.to_string(),
            format!(
                "ros master http://127.0.0.1:{port}: not reachable within 1 s (connection refused)"
            )
        );
    }
}
