//! The Dynamixel rig: [`DynamixelRig`] implements [`Rig`] over a [`DynamixelBus`], so the
//! shared loop of `experiment::run` drives real (or emulated) servos, and a
//! `SafetyGuard` owning the bus stops them on every way out.
//!
//! Units: joint angle q = direction × (ticks − zero_offset) × 2π/4096 rad; the belt's
//! pulley rate goes out as Goal Velocity in 0.229 rpm steps (times its direction); the base
//! position is direction × (multi-turn ticks − the first reading) × π d_p / ticks_per_rev,
//! zero at the first status, as `analysis::ground_truth` computes it from the recording.
//!
//! Invariants:
//! - Start-up ([`DynamixelRig::connect`]) pings every servo and checks its model before it
//!   writes anything; a mismatch or a silent servo returns an error and nothing has moved
//!   (no Torque Enable 1 was written). Then, with torque off: operating mode (3 position
//!   for pan/tilt, 1 velocity for the belt), position limits from the joint limits,
//!   Profile Velocity, belt Goal Velocity 0; then torque on.
//! - Safe stop: belt Goal Velocity 0 and Torque Enable 0 to all servos by sync write, then
//!   by acknowledged single writes as a fallback. It runs as soon as a fault is detected
//!   (before the error returns), and again when the guard drops: normal exit, error, panic.
//! - Faults (each an error from [`Rig`], which the loop records as an `/events` fault):
//!   a servo missing `missed_replies` replies in a row, the alert bit with Hardware Error
//!   Status ≠ 0, the measured base outside the rail's soft limits, a stop request (the
//!   flag that Ctrl-C/SIGTERM set), a failing port ([`RigError::Port`]: an i/o error is
//!   not a lost reply, it ends the run at once; the safe stop is still tried, and
//!   [`Rig::stop_reached`] says whether anything of it went out).
//! - A servo that misses a reply (fewer than `missed_replies` in a row) reports its last
//!   reading again, stamped with the tick, and says so: a [`RigNote`] per miss, naming the
//!   servo and the misses in a row so far, which the loop records as an `/events` fault
//!   entry (the run goes on).
//! - A stop request during start-up ends it before the next step (the guard, once it
//!   exists, stops the servos); [`RunControl::emergency`] is given the safe stop as bytes
//!   on a second descriptor of the port ([`EmergencyStop`]) before the first write, so that
//!   a second signal can stop the servos while the loop is stuck in a reply wait.
//! - Time comes from a [`Clock`]: [`Rig::advance_to`] sleeps until the run's time, an
//!   absolute deadline (epoch + t, never "a period after the work"), so the rig keeps real
//!   time and a late tick does not delay the ones after it; the control ticks' actual times
//!   are kept for the jitter report, and a tick that starts a whole period or more after
//!   its deadline is an overrun (counted). After an overrun the loop catches up at once:
//!   the steps it is behind run without sleeping until it is back on its deadlines, so the
//!   run's clock stays the wall clock (the recording's stamps and the measured readings
//!   agree) and no tick is skipped.

use std::f64::consts::TAU;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::{Rig, RigError, RigNote, RigPose};
use crate::profile::{ControlTable, RigProfile, ServoBus, ServoRole, ServoSpec};
use crate::record::messages::ServoStatus;
use crate::rig::dynamixel::{DynamixelBus, DynamixelError, LoadReading, StatusBlock};

/// Position mode and velocity mode (Operating Mode register).
pub(crate) const POSITION_MODE: i64 = 3;
pub(crate) const VELOCITY_MODE: i64 = 1;
/// Extrapolating the measured pose by its measured velocity is trusted this long, ns.
const EXTRAPOLATION_LIMIT_NS: u64 = 100_000_000;

/// The time source of a hardware run (ns from an arbitrary origin).
pub trait Clock {
    fn now_ns(&self) -> u64;
    /// Returns at `t_ns` or later (at once if that has passed).
    fn sleep_until(&self, t_ns: u64);
}

/// The wall clock: CLOCK_MONOTONIC (what `Instant` reads on Linux), slept on to absolute
/// deadlines with `clock_nanosleep(TIMER_ABSTIME)`, so that a preemption between reading
/// the clock and going to sleep cannot lengthen the sleep (as `sleep(deadline − now)`
/// would).
pub struct RealClock {
    origin_ns: u64,
}

impl RealClock {
    pub fn new() -> RealClock {
        RealClock {
            origin_ns: crate::rig::emulator::pty::monotonic_ns(),
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        RealClock::new()
    }
}

impl Clock for RealClock {
    fn now_ns(&self) -> u64 {
        crate::rig::emulator::pty::monotonic_ns().saturating_sub(self.origin_ns)
    }

    fn sleep_until(&self, t_ns: u64) {
        let deadline = self.origin_ns.saturating_add(t_ns);
        let ts = libc::timespec {
            tv_sec: (deadline / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: reads one timespec we own; no remainder is asked for (absolute).
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // A signal (the stop request) wakes it early; the deadline stays the same.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// Why a hardware rig could not start. [`HardwareError::is_configuration`] tells the
/// mismatches between the profile and the bus (exit code 2) from the rest.
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    #[error(
        "the profile describes no rail rig (no [belt] and [mount]): a hardware rig drives a belt"
    )]
    NotARailRig,
    #[error("the profile's bus has no {role} servo (a rail rig needs pan, tilt and belt)")]
    MissingRole { role: &'static str },
    #[error(transparent)]
    Bus(DynamixelError),
    #[error("servo {id} ({role}): does not answer a ping")]
    Absent {
        id: u8,
        role: &'static str,
        #[source]
        source: DynamixelError,
    },
    #[error("servo {id} ({role}): model number {found}, the profile says {model} ({expected})")]
    WrongModel {
        id: u8,
        role: &'static str,
        found: u16,
        model: String,
        expected: u16,
    },
    #[error(
        "servo {id} ({role}): hardware error status {bits:#04x} at start-up (reboot the servo)"
    )]
    AlertAtStart {
        id: u8,
        role: &'static str,
        bits: u8,
    },
    #[error("stop requested (SIGINT or SIGTERM) during start-up, before {step}")]
    StopRequested { step: String },
    #[error("{path}: cannot open a second descriptor of the port for the emergency stop")]
    EmergencyPort {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("servo {id} ({role}): start-up failed at {step}")]
    Setup {
        id: u8,
        role: &'static str,
        step: &'static str,
        #[source]
        source: DynamixelError,
    },
}

impl HardwareError {
    /// The profile does not describe the bus (wrong model, missing servo): bad input.
    pub fn is_configuration(&self) -> bool {
        matches!(
            self,
            HardwareError::NotARailRig
                | HardwareError::MissingRole { .. }
                | HardwareError::Absent { .. }
                | HardwareError::WrongModel { .. }
        )
    }
}

/// One servo as the rig sees it.
#[derive(Clone, Debug)]
struct Servo {
    id: u8,
    table: &'static ControlTable,
    role: ServoRole,
    direction: f64,
    zero_offset_ticks: i64,
    /// Position limits written at start-up (pan/tilt), ticks.
    limits_ticks: [i64; 2],
    /// The current at full load, mA (XM430: Current Limit), for the load fraction.
    max_current_ma: Option<f64>,
    /// The last goal sent: position (rad) or velocity (rad/s).
    goal: Option<f64>,
    last: Option<StatusBlock>,
    hardware_error: u8,
    missed: u32,
}

impl Servo {
    fn new(spec: &ServoSpec) -> Servo {
        Servo {
            id: spec.id,
            table: spec.model,
            role: spec.role,
            direction: f64::from(spec.direction),
            zero_offset_ticks: spec.zero_offset_ticks,
            limits_ticks: [0, 0],
            max_current_ma: None,
            goal: None,
            last: None,
            hardware_error: 0,
            missed: 0,
        }
    }

    fn name(&self) -> String {
        format!("{} ({})", self.id, self.role.name())
    }

    fn angle_rad(&self, ticks: i64) -> f64 {
        self.direction * (ticks - self.zero_offset_ticks) as f64 * TAU / self.table.ticks_per_rev()
    }

    fn ticks(&self, angle_rad: f64) -> i64 {
        self.zero_offset_ticks
            + (self.direction * angle_rad * self.table.ticks_per_rev() / TAU).round() as i64
    }

    /// Velocity steps (Goal Velocity, Profile Velocity) for a rate, unrounded.
    fn velocity_units(&self, rate_rad_s: f64) -> f64 {
        rate_rad_s * 60.0 / TAU / self.table.velocity_unit_rpm()
    }
}

/// Owns the bus and stops the servos when dropped (belt Goal Velocity 0, torque off).
pub(crate) struct SafetyGuard {
    bus: DynamixelBus,
    servos: Vec<(u8, &'static ControlTable)>,
    belt: (u8, &'static ControlTable),
    /// Whether any write of the last safe stop went out (true before the first).
    last_stop_reached: bool,
}

impl SafetyGuard {
    pub fn new(
        bus: DynamixelBus,
        servos: Vec<(u8, &'static ControlTable)>,
        belt: (u8, &'static ControlTable),
    ) -> SafetyGuard {
        SafetyGuard {
            bus,
            servos,
            belt,
            last_stop_reached: true,
        }
    }

    pub fn bus(&mut self) -> &mut DynamixelBus {
        &mut self.bus
    }

    /// Whether any write of the last safe stop went out on the port (true before the
    /// first stop): false means the port had failed and the servos keep their last goals.
    pub(crate) fn last_stop_reached(&self) -> bool {
        self.last_stop_reached
    }

    /// Belt stopped and torque off everywhere: one sync write each first (they reach every
    /// servo at once), then single writes that each servo acknowledges, in case a sync
    /// write was lost. Errors are not returned: a stop does what it can on every servo
    /// (a silent servo must not keep the others from theirs); whether anything went out at
    /// all is kept ([`SafetyGuard::last_stop_reached`]).
    pub(crate) fn safe_stop(&mut self) -> bool {
        let (belt_id, belt_table) = self.belt;
        let mut sent = Vec::new();
        sent.push(
            self.bus
                .sync_write_register("goal_velocity", &[(belt_id, belt_table, 0)])
                .is_ok(),
        );
        let all: Vec<(u8, &ControlTable, i64)> =
            self.servos.iter().map(|&(id, t)| (id, t, 0)).collect();
        sent.push(self.bus.sync_write_register("torque_enable", &all).is_ok());
        sent.push(
            self.bus
                .write_register(belt_id, belt_table, "goal_velocity", 0)
                .is_ok(),
        );
        for &(id, table) in &self.servos {
            sent.push(
                self.bus
                    .write_register(id, table, "torque_enable", 0)
                    .is_ok(),
            );
        }
        self.last_stop_reached = sent.contains(&true);
        self.last_stop_reached
    }
}

impl Drop for SafetyGuard {
    fn drop(&mut self) {
        self.safe_stop();
    }
}

impl SafetyGuard {
    /// The safe stop's sync writes (belt Goal Velocity 0, Torque Enable 0 to all) as bytes
    /// on a second descriptor of the port: they need no reply, so another thread can send
    /// them while the loop's thread waits for one (a second Ctrl-C).
    pub(crate) fn emergency_stop(&self) -> Result<EmergencyStop, HardwareError> {
        let (belt_id, belt_table) = self.belt;
        let all: Vec<(u8, &ControlTable, i64)> =
            self.servos.iter().map(|&(id, t)| (id, t, 0)).collect();
        let packets = [
            DynamixelBus::sync_write_packet("goal_velocity", &[(belt_id, belt_table, 0)]),
            DynamixelBus::sync_write_packet("torque_enable", &all),
        ]
        .into_iter()
        .filter_map(Result::transpose)
        .collect::<Result<Vec<_>, _>>()
        .map_err(HardwareError::Bus)?;
        let port = self
            .bus
            .clone_port()
            .map_err(|source| HardwareError::EmergencyPort {
                path: self.bus.path().display().to_string(),
                source,
            })?;
        Ok(EmergencyStop { port, packets })
    }
}

/// The safe stop as ready bytes on its own descriptor of the port (`SafetyGuard::emergency_stop`).
/// Sent from another thread it may interleave with a packet the loop is writing at that
/// moment; a servo then drops both for their CRC, which is why [`EmergencyStop::send`]
/// sends everything twice.
pub struct EmergencyStop {
    port: std::fs::File,
    packets: Vec<Vec<u8>>,
}

impl EmergencyStop {
    /// Writes the stop; whether any of it went out.
    pub fn send(&self) -> bool {
        let mut sent = false;
        for _ in 0..2 {
            for packet in &self.packets {
                sent |= (&self.port).write_all(packet).is_ok();
            }
        }
        sent
    }
}

/// Where [`DynamixelRig::connect`] leaves the [`EmergencyStop`] for a signal handler.
pub type EmergencySlot = Arc<Mutex<Option<EmergencyStop>>>;

/// The control ticks' periods over a run, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LoopJitter {
    pub ticks: usize,
    pub nominal_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub min_ns: u64,
    /// Ticks that started a whole period or more after their deadline (module doc).
    pub overruns: u32,
}

/// The percentiles (nearest rank) of the periods between consecutive tick times.
pub(crate) fn loop_jitter(tick_times_ns: &[u64], nominal_ns: u64) -> LoopJitter {
    let mut periods: Vec<u64> = tick_times_ns.windows(2).map(|w| w[1] - w[0]).collect();
    periods.sort_unstable();
    let rank = |p: f64| -> u64 {
        if periods.is_empty() {
            return 0;
        }
        let k = ((p * periods.len() as f64).ceil() as usize).clamp(1, periods.len());
        periods[k - 1]
    };
    LoopJitter {
        ticks: tick_times_ns.len(),
        nominal_ns,
        p50_ns: rank(0.50),
        p99_ns: rank(0.99),
        max_ns: periods.last().copied().unwrap_or(0),
        min_ns: periods.first().copied().unwrap_or(0),
        overruns: 0,
    }
}

/// What a hardware run is given beyond the profile: the clock it keeps real time by, and
/// the flag a signal handler sets to stop it.
pub struct RunControl {
    pub clock: Box<dyn Clock>,
    /// Set (by a signal handler) to end the run early as a fault.
    pub stop: Arc<AtomicBool>,
    /// Given the [`EmergencyStop`] as soon as the servos may move (for a second signal).
    pub emergency: Option<EmergencySlot>,
}

/// The rail rig on a Dynamixel bus.
pub struct DynamixelRig {
    guard: SafetyGuard,
    /// Pan, tilt, belt.
    servos: [Servo; 3],
    /// For each joint of the profile's order, its index in `servos`.
    joint_servo: [usize; 2],
    clock: Box<dyn Clock>,
    stop: Arc<AtomicBool>,
    missed_limit: u32,
    rail_limits_m: [f64; 2],
    metres_per_tick: f64,
    base_zero_ticks: Option<i64>,
    /// Clock time of run time 0.
    epoch_ns: Option<u64>,
    t_ns: u64,
    /// The latest reading and the one before it. Between reads the pose blends from the
    /// previous reading's extrapolation to the latest's over one control period, so that it
    /// never jumps: a jump (the correction a read makes to the extrapolation, large after a
    /// tick the machine ran late) is, to the simulated IMU, motion between two frames that
    /// the VO's prediction misses.
    latest: Reading,
    previous: Reading,
    /// The run's time of the latest read, ns.
    read_t_ns: u64,
    /// The base as last read (the soft rail limits apply to it, not to the blend).
    base_m_measured: f64,
    tick_times_ns: Vec<u64>,
    /// Ticks a whole period or more late.
    overruns: u32,
    /// Missed replies the run survived, for the loop's `/events`.
    notes: Vec<RigNote>,
    frame_period_ns: u64,
}

/// Names a failed start-up step by its servo and what was being done.
fn startup_step<T>(
    s: &Servo,
    step: &'static str,
    r: Result<T, DynamixelError>,
) -> Result<T, HardwareError> {
    r.map_err(|source| HardwareError::Setup {
        id: s.id,
        role: s.role.name(),
        step,
        source,
    })
}

/// Answers a stop request (Ctrl-C) between start-up steps: a hang at start-up (a servo
/// slow to answer) is not a reason to carry on.
fn unless_stop_requested(stop: &AtomicBool, step: String) -> Result<(), HardwareError> {
    if stop.load(Ordering::SeqCst) {
        return Err(HardwareError::StopRequested { step });
    }
    Ok(())
}

/// Pings every servo and checks its model and alert bit before anything is written: a
/// mismatch moves nothing.
fn check_servos(
    bus: &mut DynamixelBus,
    servos: &[Servo; 3],
    stop: &AtomicBool,
) -> Result<(), HardwareError> {
    for s in servos {
        unless_stop_requested(stop, format!("pinging servo {}", s.name()))?;
        let reply = bus.ping(s.id).map_err(|source| HardwareError::Absent {
            id: s.id,
            role: s.role.name(),
            source,
        })?;
        if reply.model_number != s.table.model_number {
            return Err(HardwareError::WrongModel {
                id: s.id,
                role: s.role.name(),
                found: reply.model_number,
                model: s.table.key.clone(),
                expected: s.table.model_number,
            });
        }
        if reply.alert {
            let bits = startup_step(
                s,
                "reading hardware error status",
                bus.read_register(s.id, s.table, "hardware_error_status"),
            )?;
            return Err(HardwareError::AlertAtStart {
                id: s.id,
                role: s.role.name(),
                bits: bits as u8,
            });
        }
    }
    Ok(())
}

/// Sets up one servo with its torque off: operating mode (velocity for the belt, position
/// for pan and tilt), the current limit its load is a fraction of, then the belt's Goal
/// Velocity 0 or the joint's limits and speed ([`set_up_joint`]).
fn set_up_servo(
    bus: &mut DynamixelBus,
    s: &mut Servo,
    profile: &RigProfile,
) -> Result<(), HardwareError> {
    startup_step(
        s,
        "torque off",
        bus.write_register(s.id, s.table, "torque_enable", 0),
    )?;
    let mode = if s.role == ServoRole::Belt {
        VELOCITY_MODE
    } else {
        POSITION_MODE
    };
    startup_step(
        s,
        "operating mode",
        bus.write_register(s.id, s.table, "operating_mode", mode),
    )?;
    let velocity_limit = startup_step(
        s,
        "reading velocity limit",
        bus.read_register(s.id, s.table, "velocity_limit"),
    )?;
    if s.table.senses_current() {
        let raw = startup_step(
            s,
            "reading current limit",
            bus.read_register(s.id, s.table, "current_limit"),
        )?;
        s.max_current_ma = s
            .table
            .register("current_limit")
            .map(|r| r.to_unit(raw))
            .filter(|ma| *ma > 0.0);
    }
    if s.role == ServoRole::Belt {
        startup_step(
            s,
            "belt goal velocity 0",
            bus.write_register(s.id, s.table, "goal_velocity", 0),
        )?;
        return Ok(());
    }
    set_up_joint(bus, s, profile, velocity_limit)
}

/// A pan or tilt servo's position limits (the profile's joint limits, within the
/// register's range) and Profile Velocity (the profile's servo speed, within the servo's
/// `velocity_limit`).
fn set_up_joint(
    bus: &mut DynamixelBus,
    s: &mut Servo,
    profile: &RigProfile,
    velocity_limit: i64,
) -> Result<(), HardwareError> {
    let [lo, hi] = joint_limits_rad(profile, s.role);
    let (a, b) = (s.ticks(lo), s.ticks(hi));
    let r = s.table.register("min_position_limit");
    let [reg_min, reg_max] = r.map_or([0, 4095], |r| r.range.unwrap_or([0, 4095]));
    s.limits_ticks = [
        a.min(b).clamp(reg_min, reg_max),
        a.max(b).clamp(reg_min, reg_max),
    ];
    startup_step(
        s,
        "min position limit",
        bus.write_register(s.id, s.table, "min_position_limit", s.limits_ticks[0]),
    )?;
    startup_step(
        s,
        "max position limit",
        bus.write_register(s.id, s.table, "max_position_limit", s.limits_ticks[1]),
    )?;
    let pv = (s.velocity_units(profile.servo_max_speed_rad_s).round() as i64)
        .clamp(1, velocity_limit.max(1));
    startup_step(
        s,
        "profile velocity",
        bus.write_register(s.id, s.table, "profile_velocity", pv),
    )
}

/// The limits of the profile's joint that the pan or tilt servo drives, rad.
fn joint_limits_rad(profile: &RigProfile, role: ServoRole) -> [f64; 2] {
    let j = profile
        .pan_tilt
        .joints
        .iter()
        .find(|j| role.name() == j.role.name())
        .expect("a pan-tilt unit has a pan and a tilt joint");
    j.limits_rad
}

/// One read of the joints and the base, with their measured rates.
#[derive(Clone, Copy, Debug)]
struct Reading {
    /// The real time of the read on the run's clock, ns.
    measured_ns: u64,
    q_rad: [f64; 2],
    q_rate_rad_s: [f64; 2],
    base_m: f64,
    base_rate_m_s: f64,
}

impl Reading {
    fn at_rest(q_rad: [f64; 2]) -> Reading {
        Reading {
            measured_ns: 0,
            q_rad,
            q_rate_rad_s: [0.0; 2],
            base_m: 0.0,
            base_rate_m_s: 0.0,
        }
    }

    /// Carried on (or back, while a late loop catches up) at its measured rates to `t_ns`.
    fn extrapolated(&self, t_ns: u64) -> Reading {
        let limit = EXTRAPOLATION_LIMIT_NS as f64 * 1e-9;
        let dt_s = ((t_ns as f64 - self.measured_ns as f64) * 1e-9).clamp(-limit, limit);
        Reading {
            measured_ns: t_ns,
            q_rad: [
                self.q_rad[0] + self.q_rate_rad_s[0] * dt_s,
                self.q_rad[1] + self.q_rate_rad_s[1] * dt_s,
            ],
            base_m: self.base_m + self.base_rate_m_s * dt_s,
            ..*self
        }
    }
}

impl DynamixelRig {
    /// Opens `port` at the profile's baud rate and starts the servos (module doc).
    /// `initial_angles_rad` is where the loop's pose starts before the first read.
    pub fn connect(
        bus_spec: &ServoBus,
        port: &Path,
        profile: &RigProfile,
        initial_angles_rad: [f64; 2],
        control: RunControl,
    ) -> Result<DynamixelRig, HardwareError> {
        let rail = profile.rail.ok_or(HardwareError::NotARailRig)?;
        let find = |role: ServoRole| {
            bus_spec
                .by_role(role)
                .map(Servo::new)
                .ok_or(HardwareError::MissingRole { role: role.name() })
        };
        let mut servos = [
            find(ServoRole::Pan)?,
            find(ServoRole::Tilt)?,
            find(ServoRole::Belt)?,
        ];
        let mut bus = DynamixelBus::open(port, bus_spec.baud_rate).map_err(HardwareError::Bus)?;
        bus.set_reply_timeout(
            bus_spec
                .reply_timeout_ms
                .map(|ms| Duration::from_secs_f64(ms / 1e3)),
        );
        check_servos(&mut bus, &servos, &control.stop)?;
        let belt = (servos[2].id, servos[2].table);
        let all: Vec<(u8, &'static ControlTable)> =
            servos.iter().map(|s| (s.id, s.table)).collect();
        // From here on the guard stops the servos if start-up fails half-way.
        let mut guard = SafetyGuard::new(bus, all, belt);
        if let Some(slot) = &control.emergency {
            let stop = guard.emergency_stop()?;
            *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(stop);
        }
        for s in servos.iter_mut() {
            unless_stop_requested(&control.stop, format!("setting up servo {}", s.name()))?;
            set_up_servo(guard.bus(), s, profile)?;
        }
        for s in &servos {
            unless_stop_requested(&control.stop, format!("torque on for servo {}", s.name()))?;
            startup_step(
                s,
                "torque on",
                guard
                    .bus()
                    .write_register(s.id, s.table, "torque_enable", 1),
            )?;
        }
        let joint_servo = [0, 1].map(|k| match profile.pan_tilt.joints[k].role {
            crate::controller::JointRole::Pan => 0,
            crate::controller::JointRole::Tilt => 1,
        });
        Ok(DynamixelRig {
            guard,
            servos,
            joint_servo,
            clock: control.clock,
            stop: control.stop,
            missed_limit: bus_spec.missed_replies,
            rail_limits_m: rail.rail_limits_m,
            metres_per_tick: rail.belt.metres_per_tick(),
            base_zero_ticks: None,
            epoch_ns: None,
            t_ns: 0,
            latest: Reading::at_rest(initial_angles_rad),
            previous: Reading::at_rest(initial_angles_rad),
            read_t_ns: 0,
            base_m_measured: 0.0,
            tick_times_ns: Vec::new(),
            overruns: 0,
            notes: Vec::new(),
            frame_period_ns: (1e9 / rail.stereo.rate_hz).round() as u64,
        })
    }

    /// The clock times of the control ticks so far, ns.
    pub fn tick_times_ns(&self) -> &[u64] {
        &self.tick_times_ns
    }

    fn epoch(&mut self) -> u64 {
        *self.epoch_ns.get_or_insert_with(|| self.clock.now_ns())
    }

    /// Stops the servos, then returns the fault.
    fn fault(&mut self, error: RigError) -> RigError {
        self.guard.safe_stop();
        error
    }

    fn servo_fault(&mut self, k: usize, reason: String) -> RigError {
        let name = self.servos[k].name();
        self.fault(RigError::Servo { name, reason })
    }

    /// The port failed under `what` (no servo can be reached): a fault naming the port
    /// and the operating system's error, not a servo's missed reply.
    fn port_fault(&mut self, what: &str, source: &std::io::Error) -> RigError {
        let path = self.guard.bus().path().display().to_string();
        let reason = format!("{what} failed: {source} (the port is gone: an unplugged adapter?)");
        self.fault(RigError::Port { path, reason })
    }

    fn to_status(&self, k: usize) -> ServoStatus {
        let s = &self.servos[k];
        let b = s.last.as_ref().expect("a status before conversion");
        let present_rad = s.angle_rad(b.position_ticks);
        let velocity = s.direction * b.velocity_rad_s;
        let (goal_position_rad, goal_velocity_rad_s, error) = if s.role == ServoRole::Belt {
            let g = s.goal.unwrap_or(0.0);
            (None, Some(g), g - velocity)
        } else {
            let g = s.goal.unwrap_or(present_rad);
            (Some(g), None, g - present_rad)
        };
        let load = match (b.load, s.max_current_ma) {
            (LoadReading::CurrentMa(ma), Some(max)) => ma / max,
            (LoadReading::CurrentMa(_), None) => 0.0,
            (LoadReading::LoadPercent(p), _) => p / 100.0,
        };
        ServoStatus {
            stamp_ns: self.t_ns,
            name: s.role.name().to_string(),
            motor_id: s.id,
            temperature_c: b.temperature_c,
            goal_position_rad,
            goal_velocity_rad_s,
            present_position_rad: present_rad,
            present_position_ticks: b.position_ticks,
            error,
            velocity_rad_s: velocity,
            load: s.direction * load,
            moving: b.moving,
            hardware_error_status: s.hardware_error,
            input_voltage_v: b.input_voltage_v,
        }
    }
}

/// The operating system's error when the port itself failed (not a timeout, which is a
/// servo's lost reply, nor a signal interrupting the wait: the reply wait polls, which a
/// signal ends with EINTR whatever SA_RESTART says).
fn port_error(e: &DynamixelError) -> Option<&std::io::Error> {
    match e {
        DynamixelError::Io { source, .. } if source.kind() != std::io::ErrorKind::Interrupted => {
            Some(source)
        }
        _ => None,
    }
}

/// Whether `e` is a wait that a signal interrupted.
fn interrupted(e: &DynamixelError) -> bool {
    matches!(e, DynamixelError::Io { source, .. } if source.kind() == std::io::ErrorKind::Interrupted)
}

impl Rig for DynamixelRig {
    /// p50/p99/max of the control-tick period so far.
    fn loop_period(&self) -> Option<LoopJitter> {
        Some(LoopJitter {
            overruns: self.overruns,
            ..loop_jitter(&self.tick_times_ns, self.frame_period_ns)
        })
    }

    fn take_notes(&mut self) -> Vec<RigNote> {
        std::mem::take(&mut self.notes)
    }

    fn stop_reached(&self) -> bool {
        self.guard.last_stop_reached()
    }

    fn command(&mut self, goals_rad: &[f64; 2], pulley_rate_rad_s: f64) -> Result<(), RigError> {
        let mut positions = Vec::with_capacity(2);
        for (k, goal) in goals_rad.iter().enumerate() {
            let s = &mut self.servos[self.joint_servo[k]];
            let [lo, hi] = s.limits_ticks;
            let ticks = s.ticks(*goal).clamp(lo, hi);
            s.goal = Some(s.angle_rad(ticks));
            positions.push((s.id, s.table, ticks));
        }
        let belt = &mut self.servos[2];
        let limit = belt
            .table
            .register("goal_velocity")
            .and_then(|r| r.range)
            .map_or(i64::MAX, |[_, max]| max);
        let units = belt
            .velocity_units(belt.direction * pulley_rate_rad_s)
            .round() as i64;
        let units = units.clamp(-limit, limit);
        belt.goal =
            Some(belt.direction * units as f64 * belt.table.velocity_unit_rpm() * TAU / 60.0);
        let velocity = [(belt.id, belt.table, units)];
        let sent = self
            .guard
            .bus()
            .sync_write_register("goal_position", &positions)
            .and_then(|()| {
                self.guard
                    .bus()
                    .sync_write_register("goal_velocity", &velocity)
            });
        if let Err(e) = &sent
            && interrupted(e)
            && self.stop.load(Ordering::SeqCst)
        {
            return Err(self.fault(RigError::StopRequested));
        }
        sent.map_err(|e| match port_error(&e) {
            Some(source) => self.port_fault("the sync write of the goals", source),
            None => self.fault(RigError::Servo {
                name: "bus".to_string(),
                reason: format!("sync write of the goals failed: {e}"),
            }),
        })
    }

    fn advance_to(&mut self, t_ns: u64) -> Result<(), RigError> {
        if self.stop.load(Ordering::SeqCst) {
            return Err(self.fault(RigError::StopRequested));
        }
        let epoch = self.epoch();
        self.clock.sleep_until(epoch + t_ns);
        self.t_ns = t_ns;
        Ok(())
    }

    fn status(&mut self) -> Result<[ServoStatus; 3], RigError> {
        let epoch = self.epoch();
        let started_ns = self.clock.now_ns() - epoch;
        self.tick_times_ns.push(started_ns);
        if started_ns.saturating_sub(self.t_ns) >= self.frame_period_ns {
            self.overruns += 1;
        }

        let ids: Vec<(u8, &ControlTable)> = self.servos.iter().map(|s| (s.id, s.table)).collect();
        let results = match self.guard.bus().sync_read_status(&ids) {
            Ok(r) => r,
            Err(e) => {
                // Ctrl-C during the wait: the stop it asked for, not a failed read.
                if interrupted(&e) && self.stop.load(Ordering::SeqCst) {
                    return Err(self.fault(RigError::StopRequested));
                }
                if let Some(source) = port_error(&e) {
                    return Err(self.port_fault("the sync read", source));
                }
                return Err(self.fault(RigError::Servo {
                    name: "bus".to_string(),
                    reason: format!("sync read failed: {e}"),
                }));
            }
        };
        for (k, result) in results.into_iter().enumerate() {
            match result {
                Ok(block) => {
                    self.servos[k].missed = 0;
                    let alert = block.alert;
                    self.servos[k].last = Some(block);
                    if alert {
                        let (id, table) = (self.servos[k].id, self.servos[k].table);
                        let bits =
                            self.guard
                                .bus()
                                .read_register(id, table, "hardware_error_status");
                        let reason = match bits {
                            Ok(0) => None,
                            Ok(bits) => {
                                self.servos[k].hardware_error = bits as u8;
                                Some(format!("hardware error status {bits:#04x}"))
                            }
                            Err(e) => Some(format!(
                                "alert, and reading the hardware error status failed: {e}"
                            )),
                        };
                        if let Some(reason) = reason {
                            return Err(self.servo_fault(k, reason));
                        }
                    }
                }
                Err(e) => {
                    if interrupted(&e) && self.stop.load(Ordering::SeqCst) {
                        return Err(self.fault(RigError::StopRequested));
                    }
                    if let Some(source) = port_error(&e) {
                        return Err(self.port_fault("reading the sync read's replies", source));
                    }
                    self.servos[k].missed += 1;
                    if self.servos[k].missed >= self.missed_limit {
                        let reason = format!(
                            "{} replies in a row missed (last: {e})",
                            self.servos[k].missed
                        );
                        return Err(self.servo_fault(k, reason));
                    }
                    if self.servos[k].last.is_none() {
                        // Nothing to report yet: a start-up read of this servo.
                        let reason = format!("no status at the first tick ({e})");
                        return Err(self.servo_fault(k, reason));
                    }
                    let s = &self.servos[k];
                    let message = format!(
                        "servo {}: reply missed, {} in a row (the run stops at {}); its last \
                         reading is repeated ({e})",
                        s.name(),
                        s.missed,
                        self.missed_limit
                    );
                    self.notes.push(RigNote {
                        stamp_ns: self.t_ns,
                        message,
                    });
                }
            }
        }
        // The measured pose (hardware in the loop: the simulated camera looks through it).
        let mut reading = Reading::at_rest([0.0; 2]);
        for j in 0..2 {
            let s = &self.servos[self.joint_servo[j]];
            let b = s.last.as_ref().expect("every servo answered once");
            reading.q_rad[j] = s.angle_rad(b.position_ticks);
            reading.q_rate_rad_s[j] = s.direction * b.velocity_rad_s;
        }
        let belt = &self.servos[2];
        let b = belt.last.as_ref().expect("every servo answered once");
        let first_read = self.base_zero_ticks.is_none();
        let zero = *self.base_zero_ticks.get_or_insert(b.position_ticks);
        reading.base_m = belt.direction * (b.position_ticks - zero) as f64 * self.metres_per_tick;
        reading.base_rate_m_s =
            belt.direction * b.velocity_rad_s * self.metres_per_tick * belt.table.ticks_per_rev()
                / TAU;
        // Stamped with when it was read, not with the tick's nominal time: a tick that the
        // machine ran late would otherwise put the reading at the wrong place on the run's
        // clock.
        reading.measured_ns = self.clock.now_ns().saturating_sub(epoch);
        // The blend starts from where the pose is now (the first read has nothing to blend from).
        self.previous = if first_read { reading } else { self.latest };
        self.latest = reading;
        self.read_t_ns = self.t_ns;
        self.base_m_measured = reading.base_m;
        let [lo, hi] = self.rail_limits_m;
        if !(lo..=hi).contains(&self.base_m_measured) {
            let base_m = self.base_m_measured;
            return Err(self.fault(RigError::RailLimit { base_m, lo, hi }));
        }
        Ok([self.to_status(0), self.to_status(1), self.to_status(2)])
    }

    fn pose(&self) -> RigPose {
        let from = self.previous.extrapolated(self.t_ns);
        let to = self.latest.extrapolated(self.t_ns);
        let s = ((self.t_ns.saturating_sub(self.read_t_ns)) as f64 / self.frame_period_ns as f64)
            .clamp(0.0, 1.0);
        let lerp = |a: f64, b: f64| a + (b - a) * s;
        RigPose {
            q_rad: [
                lerp(from.q_rad[0], to.q_rad[0]),
                lerp(from.q_rad[1], to.q_rad[1]),
            ],
            base_m: lerp(from.base_m, to.base_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_taken_from_the_periods() {
        let times: Vec<u64> = [0, 50, 101, 150, 200, 260]
            .iter()
            .map(|ms| ms * 1_000_000)
            .collect();
        let j = loop_jitter(&times, 50_000_000);
        // Periods 50, 51, 49, 50, 60 ms.
        assert_eq!(j.ticks, 6);
        assert_eq!(j.p50_ns, 50_000_000);
        assert_eq!(j.p99_ns, 60_000_000);
        assert_eq!(j.max_ns, 60_000_000);
        assert_eq!(j.min_ns, 49_000_000);
    }

    #[test]
    fn the_real_clock_never_wakes_before_its_deadline() {
        let clock = RealClock::new();
        for wait_ns in [0, 1_000_000, 20_000_000] {
            let deadline = clock.now_ns() + wait_ns;
            clock.sleep_until(deadline);
            assert!(clock.now_ns() >= deadline, "woke early for {wait_ns} ns");
        }
        // A deadline passed long ago returns (it does not sleep the difference).
        clock.sleep_until(0);
    }

    #[test]
    fn angles_and_ticks_follow_direction_and_offset() {
        let spec = ServoSpec {
            id: 2,
            model: ControlTable::builtin("xl430-w250").unwrap(),
            role: ServoRole::Tilt,
            direction: -1,
            zero_offset_ticks: 2048,
        };
        let s = Servo::new(&spec);
        assert_eq!(s.ticks(0.0), 2048);
        // +90° on a reversed servo is a quarter turn of decreasing ticks.
        assert_eq!(s.ticks(std::f64::consts::PI / 2.0), 1024);
        assert!((s.angle_rad(1024) - std::f64::consts::PI / 2.0).abs() < 1e-12);
        assert!((s.angle_rad(s.ticks(0.3)) - 0.3).abs() <= TAU / 4096.0 / 2.0);
    }
}
