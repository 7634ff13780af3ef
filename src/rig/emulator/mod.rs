//! A Protocol 2.0 emulator of one Dynamixel bus: N servos (id, control table) that answer
//! ping, read, write, sync read, sync write and reboot as the ROBOTIS e-manual describes,
//! move with simple dynamics, and misbehave on request (fault injection). The core,
//! [`Emulator`], is pure: [`Emulator::handle`] takes the time and the bytes the host sent
//! and returns the replies, so it is tested without a port; [`pty`] serves it on a
//! pseudo-terminal for host programs (our `rig::dynamixel`, the ROBOTIS SDK).
//!
//! Memory: each servo holds its control table's bytes (little-endian), set to the initial
//! values at start and RAM (address ≥ 64) again at reboot. Writes are checked as a servo
//! checks them, with the e-manual's error numbers: read-only or undefined bytes, and EEPROM
//! (address < 64) while Torque Enable is on, give the Access Error (0x07); a write that
//! covers part of a register the Data Length Error (0x05); a value outside the register's
//! range the Data Range Error (0x04); a goal outside the position or velocity limit the
//! Data Limit Error (0x06). Status Return Level (68) decides which instructions get a reply.
//!
//! Dynamics, advanced to the time of every call (the caller's clock, ns): with torque off
//! nothing moves. Position modes (3, 4, 5) move toward Goal Position at the Profile Velocity
//! (or the Velocity Limit when the profile velocity is 0 or above it), without acceleration
//! ramps; velocity mode (1) integrates Goal Velocity (clamped to the Velocity Limit) into a
//! multi-turn Present Position. Present Velocity is in 0.229 rpm (15.63 ticks/s) units;
//! Moving is set while |Present Velocity| exceeds the Moving Threshold; load/current and PWM
//! read 0, the input voltage 12.0 V, the temperature 35 °C. Assumption (not from the
//! e-manual): when torque turns on, Goal Position is set to Present Position, so enabling
//! torque never jumps; power-on and reboot do the same.
//!
//! Every instruction a servo receives is logged with its time ([`Emulator::log`],
//! [`Emulator::register_writes`]) so tests can assert what the host did (e.g. that it wrote
//! Torque Enable = 0). The log keeps the latest `LOG_CAPACITY` events.

pub mod pty;

use std::collections::VecDeque;
use std::str::FromStr;

use super::protocol::{
    BROADCAST_ID, Decoded, Decoder, Instruction, ProtocolError, Status, instruction, status_error,
};
use crate::profile::{Access, ControlTable, EEPROM_END, Register, ServoBus};

/// Events kept in the log (the oldest go first).
pub(crate) const LOG_CAPACITY: usize = 100_000;
/// Hardware Error Status bit 5: Overload Error (e-manual).
pub(crate) const OVERLOAD_ERROR_BIT: u8 = 0x20;
/// The baud rates selected by Baud Rate register values 0 … 7 (X series, MX(2.0)).
pub(crate) const BAUD_RATES: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];
/// Where a servo's Present Position starts (the centre of the first turn).
pub(crate) const DEFAULT_START_TICKS: f64 = 2048.0;

/// Why the emulator refused a request.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("servo id {id} is given twice")]
    DuplicateId { id: u8 },
    #[error("servo id {id} is reserved (ids are 0 … 252)")]
    ReservedId { id: u8 },
    #[error("no servo with id {id} on the emulated bus")]
    UnknownServo { id: u8 },
    #[error("servo {id}: the {model} has no register {name:?}")]
    UnknownRegister { id: u8, model: String, name: String },
    #[error(
        "baud rate {baud_rate} is not one a dynamixel selects (9600, 57600, 115200, 1M, 2M, 3M, 4M, 4.5M)"
    )]
    BadBaudRate { baud_rate: u32 },
    #[error("fault {spec:?}: {reason}")]
    BadFault { spec: String, reason: String },
    #[error("cannot open a pseudo-terminal")]
    Pty {
        #[source]
        source: serialport::Error,
    },
    #[error("port link {path}: {reason}")]
    Link { path: String, reason: String },
    #[error("pseudo-terminal i/o failed")]
    Io {
        #[source]
        source: std::io::Error,
    },
}

/// What goes wrong with one servo's replies (all off by default).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Drop every n-th reply (1: all); the instruction is still executed.
    pub drop_every: Option<u32>,
    /// Drop every reply after the first n.
    pub drop_after: Option<u32>,
    /// Corrupt the CRC of every n-th reply.
    pub bad_crc_every: Option<u32>,
    /// Wait this long before each reply, ns.
    pub reply_delay_ns: u64,
    /// Stop answering and executing entirely after n instructions (0: from the start),
    /// as a servo whose cable came off.
    pub disconnect_after: Option<u32>,
    /// Send a malformed status packet of this LEN (0 … 3) right before each reply: the
    /// packets that make `dynamixel2` 0.9.1 panic (docs/architecture.md §7).
    pub short_status: Option<u8>,
    /// Raise a hardware error (the bits) once n instructions have reached the servo, as a
    /// servo that overheats or overloads mid-run.
    pub hardware_error_after: Option<(u32, u8)>,
}

/// A fault for one servo or the whole bus, as given on the command line:
/// `ID:KIND[=VALUE]` or `all:KIND[=VALUE]`, KIND one of `drop-every=N`, `drop-after=N`,
/// `bad-crc-every=N`, `slow=MS`, `disconnect`, `disconnect-after=N`, `hardware-error=BITS`
/// (decimal or 0x hex) and `short-status=LEN`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultSpec {
    /// `None`: every servo.
    pub target: Option<u8>,
    pub kind: FaultKind,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FaultKind {
    DropEvery(u32),
    DropAfter(u32),
    BadCrcEvery(u32),
    SlowMs(u64),
    DisconnectAfter(u32),
    HardwareError(u8),
    /// Overload Error (bit 5) after n more instructions.
    HardwareErrorAfter(u32),
    ShortStatus(u8),
}

impl FromStr for FaultSpec {
    type Err = EmulatorError;

    fn from_str(s: &str) -> Result<FaultSpec, EmulatorError> {
        let bad = |reason: &str| EmulatorError::BadFault {
            spec: s.to_string(),
            reason: reason.to_string(),
        };
        let (target, rest) = s
            .split_once(':')
            .ok_or_else(|| bad("expected ID:KIND[=VALUE] or all:KIND[=VALUE]"))?;
        let target = match target {
            "all" => None,
            id => Some(
                id.parse::<u8>()
                    .map_err(|_| bad("the id must be 0 … 252 or all"))?,
            ),
        };
        let (name, value) = match rest.split_once('=') {
            Some((n, v)) => (n, Some(v)),
            None => (rest, None),
        };
        let number = |min: u64, max: u64| -> Result<u64, EmulatorError> {
            let v = value.ok_or_else(|| bad("this fault needs =VALUE"))?;
            let n = match v.strip_prefix("0x") {
                Some(hex) => u64::from_str_radix(hex, 16),
                None => v.parse::<u64>(),
            }
            .map_err(|_| bad("the value must be a whole number"))?;
            if (min..=max).contains(&n) {
                Ok(n)
            } else {
                Err(bad(&format!("the value must be {min} … {max}")))
            }
        };
        let kind = match name {
            "drop-every" => FaultKind::DropEvery(number(1, u64::from(u32::MAX))? as u32),
            "drop-after" => FaultKind::DropAfter(number(0, u64::from(u32::MAX))? as u32),
            "bad-crc-every" => FaultKind::BadCrcEvery(number(1, u64::from(u32::MAX))? as u32),
            "slow" => FaultKind::SlowMs(number(0, 60_000)?),
            "disconnect" if value.is_none() => FaultKind::DisconnectAfter(0),
            "disconnect-after" => {
                FaultKind::DisconnectAfter(number(0, u64::from(u32::MAX))? as u32)
            }
            "hardware-error" => FaultKind::HardwareError(number(1, 255)? as u8),
            "hardware-error-after" => {
                FaultKind::HardwareErrorAfter(number(0, u64::from(u32::MAX))? as u32)
            }
            "short-status" => FaultKind::ShortStatus(number(0, 3)? as u8),
            _ => {
                return Err(bad(
                    "unknown fault; known: drop-every=N, drop-after=N, bad-crc-every=N, slow=MS, \
                     disconnect, disconnect-after=N, hardware-error=BITS, hardware-error-after=N, \
                     short-status=LEN",
                ));
            }
        };
        Ok(FaultSpec { target, kind })
    }
}

/// What the host did to a servo, or what the emulator did to its reply.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EventKind {
    Ping,
    /// A read or the servo's share of a sync read.
    Read {
        address: u16,
        length: u16,
        sync: bool,
    },
    /// A write or the servo's share of a sync write; `error` is the status error number
    /// (0: applied).
    Write {
        address: u16,
        data: Vec<u8>,
        sync: bool,
        error: u8,
    },
    Reboot,
    /// An instruction the emulator does not implement, answered with Instruction Error.
    Unsupported {
        instruction: u8,
    },
    /// A packet with a bad CRC or malformed parameters addressed to this servo.
    Malformed {
        reason: String,
    },
    ReplyDropped,
    ReplyCorrupted,
    /// An instruction that reached a disconnected servo (neither executed nor answered).
    Ignored,
    /// The servo raised a hardware error (Hardware Error Status := `bits`, torque off).
    HardwareError {
        bits: u8,
    },
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Event {
    pub stamp_ns: u64,
    pub id: u8,
    pub kind: EventKind,
}

/// How many of each event a servo has seen since the start (not limited by the log).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EventCounts {
    pub pings: u64,
    pub reads: u64,
    pub writes: u64,
    /// Writes refused with an error status.
    pub refused_writes: u64,
    pub reboots: u64,
    pub malformed: u64,
    pub replies_dropped: u64,
    pub replies_corrupted: u64,
    /// Instructions that reached it while disconnected.
    pub ignored: u64,
}

impl EventCounts {
    fn count(&mut self, kind: &EventKind) {
        match kind {
            EventKind::Ping => self.pings += 1,
            EventKind::Read { .. } => self.reads += 1,
            EventKind::Write { error, .. } => {
                self.writes += 1;
                if *error != 0 {
                    self.refused_writes += 1;
                }
            }
            EventKind::Reboot => self.reboots += 1,
            EventKind::Unsupported { .. } | EventKind::Malformed { .. } => self.malformed += 1,
            EventKind::ReplyDropped => self.replies_dropped += 1,
            EventKind::ReplyCorrupted => self.replies_corrupted += 1,
            EventKind::Ignored => self.ignored += 1,
            EventKind::HardwareError { .. } => {}
        }
    }
}

/// Bytes to send, after waiting `delay_ns` (from the previous reply or the request).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Reply {
    pub id: u8,
    pub delay_ns: u64,
    pub bytes: Vec<u8>,
}

/// A servo on the emulated bus.
#[derive(Clone, Debug)]
struct Servo {
    id: u8,
    table: &'static ControlTable,
    memory: Vec<u8>,
    /// Continuous multi-turn position, ticks.
    position_ticks: f64,
    velocity_ticks_s: f64,
    faults: Faults,
    /// Replies it would have sent (dropped ones included), for the every-n faults.
    replies: u32,
    /// Instructions addressed to it, for `disconnect_after`.
    instructions: u32,
}

impl Servo {
    fn new(id: u8, table: &'static ControlTable) -> Servo {
        let mut s = Servo {
            id,
            table,
            memory: vec![0; table.memory_len()],
            position_ticks: DEFAULT_START_TICKS,
            velocity_ticks_s: 0.0,
            faults: Faults::default(),
            replies: 0,
            instructions: 0,
        };
        for r in table.registers() {
            s.set(r, r.initial);
        }
        s.set_named("id", i64::from(id));
        s.hold_position();
        s
    }

    fn set(&mut self, r: &Register, raw: i64) {
        let bytes = r.encode(raw);
        self.memory[usize::from(r.address)..][..bytes.len()].copy_from_slice(&bytes);
    }

    fn get(&self, r: &Register) -> i64 {
        r.decode(&self.memory[usize::from(r.address)..])
    }

    fn set_named(&mut self, name: &str, raw: i64) {
        if let Some(r) = self.table.register(name) {
            self.set(r, raw);
        }
    }

    fn get_named(&self, name: &str) -> i64 {
        self.table.register(name).map_or(0, |r| self.get(r))
    }

    fn torque_on(&self) -> bool {
        self.get_named("torque_enable") != 0
    }

    fn hardware_error(&self) -> u8 {
        self.get_named("hardware_error_status") as u8
    }

    fn disconnected(&self) -> bool {
        self.faults
            .disconnect_after
            .is_some_and(|n| self.instructions >= n)
    }

    /// Goal Position := Present Position (power-on, reboot, torque on).
    fn hold_position(&mut self) {
        let present = self.position_ticks.round() as i64;
        self.set_named("goal_position", i64::from(present as i32));
        self.refresh_present(0);
    }

    fn velocity_limit_units(&self) -> f64 {
        let limit = self.get_named("velocity_limit") as f64;
        if limit > 0.0 {
            limit
        } else {
            // A limit of 0 would stop the servo for good; real servos treat the register as
            // the cap of the profile, so fall back to the model's no-load speed.
            self.table.no_load_speed_rpm / self.table.velocity_unit_rpm()
        }
    }

    fn advance(&mut self, dt_s: f64) {
        if !self.torque_on() {
            self.velocity_ticks_s = 0.0;
            return;
        }
        if dt_s <= 0.0 {
            // No time passed: the servo keeps the velocity it had.
            return;
        }
        let limit = self.velocity_limit_units();
        match self.get_named("operating_mode") {
            1 => {
                let goal = (self.get_named("goal_velocity") as f64).clamp(-limit, limit);
                self.velocity_ticks_s = goal * self.table.ticks_per_s_per_velocity_unit();
                self.position_ticks += self.velocity_ticks_s * dt_s;
            }
            3..=5 => {
                let profile = self.get_named("profile_velocity") as f64;
                let speed_units = if profile > 0.0 {
                    profile.min(limit)
                } else {
                    limit
                };
                let speed = speed_units * self.table.ticks_per_s_per_velocity_unit();
                let goal = self.get_named("goal_position") as f64;
                let error = goal - self.position_ticks;
                let step = speed * dt_s;
                if error.abs() <= step {
                    self.position_ticks = goal;
                    self.velocity_ticks_s = 0.0;
                } else {
                    self.position_ticks += step * error.signum();
                    self.velocity_ticks_s = speed * error.signum();
                }
            }
            // Current and PWM modes: no torque model, the servo holds still.
            _ => self.velocity_ticks_s = 0.0,
        }
    }

    /// Writes the present-state registers from the dynamics.
    fn refresh_present(&mut self, now_ns: u64) {
        let present = self.position_ticks.round() as i64;
        // The register is 32 bits: a multi-turn position wraps as the servo's does.
        self.set_named("present_position", i64::from(present as i32));
        let velocity_units =
            (self.velocity_ticks_s / self.table.ticks_per_s_per_velocity_unit()).round() as i64;
        self.set_named("present_velocity", velocity_units);
        let moving = velocity_units.abs() > self.get_named("moving_threshold");
        self.set_named("moving", i64::from(moving));
        let in_position = match self.get_named("operating_mode") {
            3..=5 => (self.get_named("goal_position") - present).abs() <= 1,
            _ => false,
        };
        self.set_named(
            "moving_status",
            i64::from(in_position) | (i64::from(moving) << 1),
        );
        self.set_named("present_pwm", 0);
        self.set_named("present_current", 0);
        self.set_named("present_load", 0);
        self.set_named("present_input_voltage", 120);
        self.set_named("present_temperature", 35);
        self.set_named("realtime_tick", ((now_ns / 1_000_000) % 32_768) as i64);
        self.set_named("velocity_trajectory", velocity_units);
        self.set_named("position_trajectory", i64::from(present as i32));
    }

    fn reboot(&mut self) {
        for r in self.table.registers() {
            if r.address >= EEPROM_END {
                self.set(r, r.initial);
            }
        }
        // Reboot resets the multi-turn count to the first turn.
        self.position_ticks = self.position_ticks.rem_euclid(self.table.ticks_per_rev());
        self.velocity_ticks_s = 0.0;
        self.hold_position();
    }

    fn read(&self, address: u16, length: u16) -> Result<Vec<u8>, u8> {
        let end = usize::from(address) + usize::from(length);
        if length == 0 {
            return Err(status_error::DATA_LENGTH);
        }
        if end > self.memory.len() {
            return Err(status_error::ACCESS);
        }
        Ok(self.memory[usize::from(address)..end].to_vec())
    }

    /// Checks and applies a write; the error number on refusal (nothing is written then).
    fn write(&mut self, address: u16, data: &[u8]) -> Result<(), u8> {
        let start = usize::from(address);
        let end = start + data.len();
        if data.is_empty() {
            return Err(status_error::DATA_LENGTH);
        }
        if end > self.memory.len() {
            return Err(status_error::ACCESS);
        }
        let mut covered = 0;
        let mut targets: Vec<(&'static Register, i64)> = Vec::new();
        for r in self.table.registers() {
            let (rs, re) = (usize::from(r.address), usize::from(r.span().end));
            if re <= start || rs >= end {
                continue;
            }
            if rs < start || re > end {
                return Err(status_error::DATA_LENGTH);
            }
            if r.access == Access::Read {
                return Err(status_error::ACCESS);
            }
            if r.address < EEPROM_END && self.torque_on() {
                return Err(status_error::ACCESS);
            }
            covered += usize::from(r.size);
            targets.push((r, r.decode(&data[rs - start..])));
        }
        if covered != data.len() {
            // Bytes that belong to no register.
            return Err(status_error::ACCESS);
        }
        for (r, value) in &targets {
            if let Some([min, max]) = r.range
                && !(min..=max).contains(value)
            {
                return Err(status_error::DATA_RANGE);
            }
            if r.name == "operating_mode" && !self.supports_mode(*value) {
                return Err(status_error::DATA_RANGE);
            }
            if let Some(error) = self.limit_error(r, *value) {
                return Err(error);
            }
        }
        let torque_was_on = self.torque_on();
        for (r, value) in targets {
            let value = if r.name == "torque_enable" && self.hardware_error() != 0 {
                // A servo in hardware error keeps its torque off until rebooted.
                0
            } else {
                value
            };
            self.set(r, value);
            if r.name == "id" {
                self.id = value as u8;
            }
        }
        if !torque_was_on && self.torque_on() {
            self.hold_position();
        }
        Ok(())
    }

    fn supports_mode(&self, mode: i64) -> bool {
        match mode {
            1 | 3 | 4 | 16 => true,
            0 | 5 => self.table.senses_current(),
            _ => false,
        }
    }

    /// The Data Limit Error for goals beyond the limits of the current mode.
    fn limit_error(&self, r: &Register, value: i64) -> Option<u8> {
        match r.name.as_str() {
            "goal_position" if self.get_named("operating_mode") == 3 => {
                let lo = self.get_named("min_position_limit");
                let hi = self.get_named("max_position_limit");
                (!(lo..=hi).contains(&value)).then_some(status_error::DATA_LIMIT)
            }
            "goal_velocity" => {
                let limit = self.get_named("velocity_limit");
                (value.abs() > limit).then_some(status_error::DATA_LIMIT)
            }
            _ => None,
        }
    }
}

/// The emulated bus.
#[derive(Clone, Debug)]
pub struct Emulator {
    servos: Vec<Servo>,
    decoder: Decoder,
    log: VecDeque<Event>,
    counts: Vec<(u8, EventCounts)>,
    last_ns: Option<u64>,
}

impl Emulator {
    /// A bus with these servos (id, model), each at rest at tick 2048, torque off.
    pub fn new(servos: &[(u8, &'static ControlTable)]) -> Result<Emulator, EmulatorError> {
        let mut list: Vec<Servo> = Vec::new();
        for &(id, table) in servos {
            if id > 252 {
                return Err(EmulatorError::ReservedId { id });
            }
            if list.iter().any(|s| s.id == id) {
                return Err(EmulatorError::DuplicateId { id });
            }
            list.push(Servo::new(id, table));
        }
        Ok(Emulator {
            servos: list,
            decoder: Decoder::new(),
            log: VecDeque::new(),
            counts: Vec::new(),
            last_ns: None,
        })
    }

    /// The servos a rig profile names, each at its joint zero (its zero offset) with the
    /// profile's baud rate in the Baud Rate register.
    pub fn from_servo_bus(bus: &ServoBus) -> Result<Emulator, EmulatorError> {
        let list: Vec<(u8, &'static ControlTable)> =
            bus.servos.iter().map(|s| (s.id, s.model)).collect();
        let mut e = Emulator::new(&list)?;
        for s in &bus.servos {
            e.set_position(s.id, s.zero_offset_ticks as f64)?;
        }
        e.set_baud_rate(bus.baud_rate)?;
        Ok(e)
    }

    /// The servos' ids, in bus order.
    pub fn ids(&self) -> Vec<u8> {
        self.servos.iter().map(|s| s.id).collect()
    }

    fn index(&self, id: u8) -> Result<usize, EmulatorError> {
        self.servos
            .iter()
            .position(|s| s.id == id)
            .ok_or(EmulatorError::UnknownServo { id })
    }

    /// Replaces one servo's faults.
    pub fn set_faults(&mut self, id: u8, faults: Faults) -> Result<(), EmulatorError> {
        let i = self.index(id)?;
        self.servos[i].faults = faults;
        Ok(())
    }

    pub fn faults(&self, id: u8) -> Result<&Faults, EmulatorError> {
        Ok(&self.servos[self.index(id)?].faults)
    }

    /// Adds a fault to one servo or all (counting starts from the servo's replies so far).
    pub fn apply_fault(&mut self, spec: &FaultSpec) -> Result<(), EmulatorError> {
        let indices: Vec<usize> = match spec.target {
            Some(id) => vec![self.index(id)?],
            None => (0..self.servos.len()).collect(),
        };
        for i in indices {
            let s = &mut self.servos[i];
            match spec.kind {
                FaultKind::DropEvery(n) => s.faults.drop_every = Some(n),
                FaultKind::DropAfter(n) => s.faults.drop_after = Some(s.replies + n),
                FaultKind::BadCrcEvery(n) => s.faults.bad_crc_every = Some(n),
                FaultKind::SlowMs(ms) => s.faults.reply_delay_ns = ms * 1_000_000,
                FaultKind::DisconnectAfter(n) => {
                    s.faults.disconnect_after = Some(s.instructions + n)
                }
                FaultKind::ShortStatus(len) => s.faults.short_status = Some(len),
                FaultKind::HardwareErrorAfter(n) => {
                    s.faults.hardware_error_after = Some((s.instructions + n, OVERLOAD_ERROR_BIT))
                }
                FaultKind::HardwareError(bits) => {
                    let id = s.id;
                    self.raise_hardware_error(id, bits)?;
                }
            }
        }
        Ok(())
    }

    /// Raises an alert: Hardware Error Status := `bits` and torque off, as a servo does on
    /// overload or overheating; every reply then has the alert bit set. A reboot clears it.
    pub(crate) fn raise_hardware_error(&mut self, id: u8, bits: u8) -> Result<(), EmulatorError> {
        let i = self.index(id)?;
        let now_ns = self.last_ns.unwrap_or(0);
        self.raise(now_ns, i, bits);
        Ok(())
    }

    fn raise(&mut self, now_ns: u64, i: usize, bits: u8) {
        let s = &mut self.servos[i];
        s.set_named("hardware_error_status", i64::from(bits));
        s.set_named("torque_enable", 0);
        s.velocity_ticks_s = 0.0;
        let id = s.id;
        self.record(now_ns, id, EventKind::HardwareError { bits });
    }

    /// When the emulator misbehaved for a servo: every dropped reply, instruction ignored
    /// while disconnected and raised hardware error, (time, what), oldest first.
    pub fn fault_events(&self, id: u8) -> Vec<(u64, &'static str)> {
        self.log
            .iter()
            .filter(|e| e.id == id)
            .filter_map(|e| {
                let what = match e.kind {
                    EventKind::ReplyDropped => "reply dropped",
                    EventKind::Ignored => "ignored (disconnected)",
                    EventKind::HardwareError { .. } => "hardware error",
                    _ => return None,
                };
                Some((e.stamp_ns, what))
            })
            .collect()
    }

    /// Puts a servo at a position (ticks, multi-turn) at rest, goal there too.
    pub fn set_position(&mut self, id: u8, position_ticks: f64) -> Result<(), EmulatorError> {
        let i = self.index(id)?;
        let s = &mut self.servos[i];
        s.position_ticks = position_ticks;
        s.velocity_ticks_s = 0.0;
        s.hold_position();
        Ok(())
    }

    /// A register's raw value as the host would read it now (after advancing to `now_ns`).
    pub fn register(&mut self, now_ns: u64, id: u8, name: &str) -> Result<i64, EmulatorError> {
        self.advance(now_ns);
        let i = self.index(id)?;
        let s = &self.servos[i];
        let r = s
            .table
            .register(name)
            .ok_or_else(|| EmulatorError::UnknownRegister {
                id,
                model: s.table.model.clone(),
                name: name.to_string(),
            })?;
        Ok(s.get(r))
    }

    /// The continuous position of a servo, ticks.
    pub fn position_ticks(&self, id: u8) -> Result<f64, EmulatorError> {
        Ok(self.servos[self.index(id)?].position_ticks)
    }

    /// Everything logged, oldest first.
    pub fn log(&self) -> impl Iterator<Item = &Event> {
        self.log.iter()
    }

    /// The applied writes to a register of a servo: (time, raw value), oldest first.
    /// Writes that covered the register as part of a longer block count too.
    pub fn register_writes(&self, id: u8, name: &str) -> Vec<(u64, i64)> {
        let Some(servo) = self.servos.iter().find(|s| s.id == id) else {
            return Vec::new();
        };
        let Some(r) = servo.table.register(name) else {
            return Vec::new();
        };
        self.log
            .iter()
            .filter(|e| e.id == id)
            .filter_map(|e| match &e.kind {
                EventKind::Write {
                    address,
                    data,
                    error: 0,
                    ..
                } if *address <= r.address
                    && usize::from(r.span().end) <= usize::from(*address) + data.len() =>
                {
                    Some((
                        e.stamp_ns,
                        r.decode(&data[usize::from(r.address - address)..]),
                    ))
                }
                _ => None,
            })
            .collect()
    }

    /// The event counts of a servo (by the id it had when the events happened).
    pub fn counts(&self, id: u8) -> EventCounts {
        self.counts
            .iter()
            .find(|(i, _)| *i == id)
            .map(|(_, c)| *c)
            .unwrap_or_default()
    }

    /// Sets every servo's Baud Rate register to the value that selects `baud_rate`
    /// (a pseudo-terminal has no baud rate; the register is what a host can read back).
    pub fn set_baud_rate(&mut self, baud_rate: u32) -> Result<(), EmulatorError> {
        let value = BAUD_RATES
            .iter()
            .position(|b| *b == baud_rate)
            .ok_or(EmulatorError::BadBaudRate { baud_rate })?;
        for s in &mut self.servos {
            s.set_named("baud_rate", value as i64);
        }
        Ok(())
    }

    fn record(&mut self, stamp_ns: u64, id: u8, kind: EventKind) {
        match self.counts.iter_mut().find(|(i, _)| *i == id) {
            Some((_, c)) => c.count(&kind),
            None => {
                let mut c = EventCounts::default();
                c.count(&kind);
                self.counts.push((id, c));
            }
        }
        if self.log.len() == LOG_CAPACITY {
            self.log.pop_front();
        }
        self.log.push_back(Event { stamp_ns, id, kind });
    }

    /// Advances every servo's dynamics to `now_ns` (an earlier time is ignored).
    pub fn advance(&mut self, now_ns: u64) {
        let dt_s = match self.last_ns {
            Some(last) if now_ns > last => (now_ns - last) as f64 * 1e-9,
            Some(_) => 0.0,
            None => 0.0,
        };
        if self.last_ns.is_none_or(|last| now_ns > last) {
            self.last_ns = Some(now_ns);
        }
        for s in &mut self.servos {
            s.advance(dt_s);
            s.refresh_present(now_ns);
        }
    }

    /// Takes bytes from the host at `now_ns`; returns the replies, in order.
    pub fn handle(&mut self, now_ns: u64, bytes: &[u8]) -> Vec<Reply> {
        self.advance(now_ns);
        self.decoder.push(bytes);
        let mut replies = Vec::new();
        while let Some(decoded) = self.decoder.next_packet() {
            match decoded {
                Decoded::Packet(packet) if packet.instruction == instruction::STATUS => {
                    // Another device's status on a shared bus: not for us.
                }
                Decoded::Packet(packet) => match Instruction::from_packet(&packet) {
                    Ok(ins) => self.execute(now_ns, packet.id, ins, &mut replies),
                    Err(e) => self.malformed(
                        now_ns,
                        packet.id,
                        &e,
                        status_error::DATA_LENGTH,
                        &mut replies,
                    ),
                },
                Decoded::Rejected(e @ ProtocolError::BadCrc { id, .. }) => {
                    self.malformed(now_ns, id, &e, status_error::CRC, &mut replies)
                }
                Decoded::Rejected(_) => {}
            }
        }
        replies
    }

    fn malformed(
        &mut self,
        now_ns: u64,
        id: u8,
        e: &ProtocolError,
        error: u8,
        replies: &mut Vec<Reply>,
    ) {
        let Ok(i) = self.index(id) else { return };
        if self.servos[i].disconnected() {
            return;
        }
        self.record(
            now_ns,
            id,
            EventKind::Malformed {
                reason: e.to_string(),
            },
        );
        self.reply(now_ns, i, error, Vec::new(), ReplyKind::Other, replies);
    }

    fn execute(&mut self, now_ns: u64, id: u8, ins: Instruction, replies: &mut Vec<Reply>) {
        let broadcast = id == BROADCAST_ID;
        let targets: Vec<usize> = match &ins {
            Instruction::SyncRead { ids, .. } if broadcast => {
                ids.iter().filter_map(|id| self.index(*id).ok()).collect()
            }
            Instruction::SyncWrite { entries, .. } if broadcast => entries
                .iter()
                .filter_map(|(id, _)| self.index(*id).ok())
                .collect(),
            // Sync instructions must be broadcast.
            Instruction::SyncRead { .. } | Instruction::SyncWrite { .. } => Vec::new(),
            _ if broadcast => (0..self.servos.len()).collect(),
            _ => self.index(id).ok().into_iter().collect(),
        };
        // Broadcast pings are answered in id order.
        let mut targets = targets;
        if broadcast && ins == Instruction::Ping {
            targets.sort_by_key(|&i| self.servos[i].id);
        }
        for i in targets {
            let sid = self.servos[i].id;
            if self.servos[i].disconnected() {
                self.record(now_ns, sid, EventKind::Ignored);
                continue;
            }
            self.servos[i].instructions += 1;
            // Raised before the instruction runs, so that its reply carries the alert.
            if let Some((n, bits)) = self.servos[i].faults.hardware_error_after
                && self.servos[i].instructions >= n
            {
                self.servos[i].faults.hardware_error_after = None;
                self.raise(now_ns, i, bits);
            }
            match &ins {
                Instruction::Ping => {
                    self.record(now_ns, sid, EventKind::Ping);
                    let t = self.servos[i].table;
                    let mut params = t.model_number.to_le_bytes().to_vec();
                    params.push(self.servos[i].get_named("firmware_version") as u8);
                    self.reply(now_ns, i, 0, params, ReplyKind::Ping, replies);
                }
                Instruction::Read { address, length } => {
                    if broadcast {
                        continue;
                    }
                    self.record(
                        now_ns,
                        sid,
                        EventKind::Read {
                            address: *address,
                            length: *length,
                            sync: false,
                        },
                    );
                    match self.servos[i].read(*address, *length) {
                        Ok(data) => self.reply(now_ns, i, 0, data, ReplyKind::Read, replies),
                        Err(e) => self.reply(now_ns, i, e, Vec::new(), ReplyKind::Read, replies),
                    }
                }
                Instruction::SyncRead {
                    address, length, ..
                } => {
                    self.record(
                        now_ns,
                        sid,
                        EventKind::Read {
                            address: *address,
                            length: *length,
                            sync: true,
                        },
                    );
                    // A servo that cannot serve the range stays silent in a sync read (its
                    // error reply would have the wrong length for the host's parser).
                    if let Ok(data) = self.servos[i].read(*address, *length) {
                        self.reply(now_ns, i, 0, data, ReplyKind::Read, replies);
                    }
                }
                Instruction::Write { address, data } => {
                    let error = self.servos[i].write(*address, data).err().unwrap_or(0);
                    self.record(
                        now_ns,
                        sid,
                        EventKind::Write {
                            address: *address,
                            data: data.clone(),
                            sync: false,
                            error,
                        },
                    );
                    self.servos[i].refresh_present(now_ns);
                    if !broadcast {
                        self.reply(now_ns, i, error, Vec::new(), ReplyKind::Other, replies);
                    }
                }
                Instruction::SyncWrite {
                    address, entries, ..
                } => {
                    let data = entries
                        .iter()
                        .find(|(eid, _)| *eid == sid)
                        .map(|(_, d)| d.clone())
                        .unwrap_or_default();
                    let error = self.servos[i].write(*address, &data).err().unwrap_or(0);
                    self.servos[i].refresh_present(now_ns);
                    self.record(
                        now_ns,
                        sid,
                        EventKind::Write {
                            address: *address,
                            data,
                            sync: true,
                            error,
                        },
                    );
                }
                Instruction::Reboot => {
                    self.record(now_ns, sid, EventKind::Reboot);
                    // The status goes out before the servo restarts.
                    if !broadcast {
                        self.reply(now_ns, i, 0, Vec::new(), ReplyKind::Other, replies);
                    }
                    self.servos[i].reboot();
                    self.servos[i].refresh_present(now_ns);
                }
                Instruction::Other { instruction, .. } => {
                    self.record(
                        now_ns,
                        sid,
                        EventKind::Unsupported {
                            instruction: *instruction,
                        },
                    );
                    if !broadcast {
                        self.reply(
                            now_ns,
                            i,
                            status_error::INSTRUCTION,
                            Vec::new(),
                            ReplyKind::Other,
                            replies,
                        );
                    }
                }
            }
        }
    }

    /// Sends (or, per the faults and Status Return Level, withholds) a status packet.
    fn reply(
        &mut self,
        now_ns: u64,
        i: usize,
        error: u8,
        params: Vec<u8>,
        kind: ReplyKind,
        replies: &mut Vec<Reply>,
    ) {
        let level = self.servos[i].get_named("status_return_level");
        let allowed = match kind {
            ReplyKind::Ping => true,
            ReplyKind::Read => level >= 1,
            ReplyKind::Other => level >= 2,
        };
        if !allowed {
            return;
        }
        let s = &mut self.servos[i];
        s.replies += 1;
        let k = s.replies;
        let id = s.id;
        let faults = s.faults.clone();
        let alert = if s.hardware_error() != 0 {
            status_error::ALERT
        } else {
            0
        };
        let dropped = faults.drop_every.is_some_and(|n| k.is_multiple_of(n))
            || faults.drop_after.is_some_and(|n| k > n);
        if dropped {
            self.record(now_ns, id, EventKind::ReplyDropped);
            return;
        }
        let mut bytes = Vec::new();
        if let Some(len) = faults.short_status {
            bytes.extend(short_status_packet(id, len));
        }
        let status = Status {
            id,
            error: error | alert,
            params,
        };
        let mut packet = status.encode();
        if faults.bad_crc_every.is_some_and(|n| k.is_multiple_of(n)) {
            let last = packet.len() - 1;
            packet[last] ^= 0xFF;
            self.record(now_ns, id, EventKind::ReplyCorrupted);
        }
        bytes.extend(packet);
        replies.push(Reply {
            id,
            delay_ns: faults.reply_delay_ns,
            bytes,
        });
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ReplyKind {
    Ping,
    Read,
    Other,
}

/// A status packet with LEN `len` < 4 whose CRC is right as `dynamixel2` 0.9.1 reads it
/// (over the bytes before the position LEN implies), so that the crate gets past its
/// checksum check into the code that cannot handle it.
pub(crate) fn short_status_packet(id: u8, len: u8) -> Vec<u8> {
    let mut bytes = vec![0xFF, 0xFF, 0xFD, 0x00, id, len, 0x00];
    match len {
        2 => {}
        3 => bytes.push(instruction::STATUS),
        // LEN 0 and 1 underflow before any checksum is looked at.
        _ => return bytes,
    }
    let crc = super::protocol::crc16(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

#[cfg(test)]
mod tests;
