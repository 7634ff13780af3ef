//! The host side of a Dynamixel Protocol 2.0 bus, over the `dynamixel2` crate (0.9.1):
//! open a serial port, ping servos and check their model, read and write registers by name
//! from a [`ControlTable`], sync-read the status block of several servos into typed
//! fields, and sync-write goals. The rig layer (safety, control loop) builds on this.
//!
//! The port is opened with `serialport` (built without its libudev feature,
//! docs/architecture.md §7) as a native tty in exclusive mode (no second program on the
//! bus; cleared again on drop), and its file descriptor handed to `serial2`, which
//! `dynamixel2::Bus` owns. Known defects of dynamixel2 0.9.1 and how this module meets
//! them:
//! - `Bus::bulk_read` encodes wrongly for more than one servo: we use sync read only.
//! - `Bus::sync_read` drops the per-servo errors it collects and returns the replies that
//!   did arrive as success; `Bus::sync_read_cb` expects the replies strictly in order, so a
//!   lost reply makes it blame (and throw away) the next servo's reply. We send the sync
//!   read ourselves and match replies to servos by id (`DynamixelBus::sync_read_raw`).
//! - A status packet with LEN < 2 underflows (`body_len - 2`, a panic in debug builds);
//!   LEN 2 or 3 with a matching checksum slices `buffer[9..7]` (a panic in every build).
//!   Every bus call here runs under `catch_unwind` and such a panic becomes
//!   [`DynamixelError::Malformed`] naming the servo. The panic message still goes through
//!   the process's panic hook (stderr); the bus is usable afterwards, because the crate
//!   clears its read buffer before each instruction.
//! - There is no timeout parameter (a reply must arrive within its wire time + 34 ms, the
//!   official SDK's rule). We send instructions with `write_instruction` and read replies
//!   with `read_status_response_deadline`, so the deadline is ours: that rule by default,
//!   or a fixed [`DynamixelBus::set_reply_timeout`] (a loaded test machine, or a USB
//!   adapter with a long latency timer, needs more). Protocol 2.0 has no sequence
//!   numbers: a reply that comes later than the wait, while the next instruction to the
//!   same servo is waiting, is taken as that instruction's answer. The crate discards
//!   pending input before each instruction, which removes replies that came in between.
//!   Its status reads mis-unstuff `FF FF FF FD FD` and time out a reply that is waiting at
//!   the port: replies are read with our own decoder instead (`read_reply`).
//!
//! Units: positions in encoder ticks (4096 per turn, multi-turn, as the register holds
//! them), velocities in rad/s (from 0.229 rpm steps), voltage V, temperature °C, current
//! mA, load % of the maximum torque.

use std::f64::consts::TAU;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dynamixel2::instructions::{instruction_id, packet_id};
use dynamixel2::{Bus, WriteError};

use crate::profile::{Access, ControlTable, Register};

/// The status block read each cycle: Moving (122) through Present Temperature (146).
pub(crate) const STATUS_BLOCK_ADDRESS: u16 = 122;
pub(crate) const STATUS_BLOCK_LENGTH: u16 = 25;

/// What went wrong on the bus; every message names the servo or the port.
#[derive(Debug, thiserror::Error)]
pub enum DynamixelError {
    #[error("{path}: cannot open the serial port at {baud_rate} bps")]
    Open {
        path: PathBuf,
        baud_rate: u32,
        #[source]
        source: serialport::Error,
    },
    #[error("{path}: cannot set up the serial port for dynamixel")]
    Configure {
        path: PathBuf,
        #[source]
        source: dynamixel2::InitializeError,
    },
    #[error("servo {id}: no reply (timed out)")]
    Timeout { id: u8 },
    #[error(
        "servo {id}: reply has a bad crc (packet says {received:#06x}, computed {computed:#06x})"
    )]
    BadCrc {
        id: u8,
        received: u16,
        computed: u16,
    },
    #[error("servo {id}: replied with error {error:#04x} ({meaning})")]
    Status {
        id: u8,
        error: u8,
        meaning: &'static str,
    },
    #[error("servo {id}: malformed reply: {reason}")]
    Malformed { id: u8, reason: String },
    #[error("servo {id}: serial port i/o failed")]
    Io {
        id: u8,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "servo {id}: is model number {found}, but the profile says {expected_model} (model number {expected})"
    )]
    WrongModel {
        id: u8,
        found: u16,
        expected: u16,
        expected_model: String,
    },
    #[error("servo {id}: the {model} has no register {name:?}")]
    UnknownRegister { id: u8, model: String, name: String },
    #[error("servo {id}: register {name} is read-only")]
    ReadOnly { id: u8, name: String },
    #[error("servo {id}: {value} is outside register {name} ({min} … {max})")]
    OutOfRange {
        id: u8,
        name: String,
        value: i64,
        min: i64,
        max: i64,
    },
    #[error(
        "servo {id}: register {name} is at {address}/{size} bytes on the {model}, not at {expected_address}/{expected_size} as on the others"
    )]
    LayoutMismatch {
        id: u8,
        model: String,
        name: String,
        address: u16,
        size: u8,
        expected_address: u16,
        expected_size: u8,
    },
}

impl DynamixelError {
    /// Whether the servo did not answer in time (a lost packet or an absent servo).
    pub fn is_timeout(&self) -> bool {
        matches!(self, DynamixelError::Timeout { .. })
    }
}

/// The e-manual's name for a status error number.
pub(crate) fn status_error_meaning(error_number: u8) -> &'static str {
    match error_number {
        0x01 => "result fail",
        0x02 => "instruction error",
        0x03 => "crc error",
        0x04 => "data range error",
        0x05 => "data length error",
        0x06 => "data limit error",
        0x07 => "access error",
        _ => "unknown error",
    }
}

fn write_error(id: u8, e: WriteError) -> DynamixelError {
    match e {
        WriteError::DiscardBuffer(source) | WriteError::Write(source) => {
            DynamixelError::Io { id, source }
        }
        WriteError::BufferTooSmall(b) => DynamixelError::Malformed {
            id,
            reason: format!("instruction longer than the write buffer ({b})"),
        },
    }
}

fn expect_len(id: u8, data: &[u8], expected: usize) -> Result<(), DynamixelError> {
    if data.len() == expected {
        Ok(())
    } else {
        Err(DynamixelError::Malformed {
            id,
            reason: format!("{} parameter bytes, expected {expected}", data.len()),
        })
    }
}

/// One servo's share of a sync read: (alert bit, data), or why it has none.
pub(crate) type SyncReadResult = Result<(bool, Vec<u8>), DynamixelError>;

/// What a ping returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PingReply {
    pub id: u8,
    pub model_number: u16,
    pub firmware_version: u8,
    /// The servo flags a hardware error (read Hardware Error Status, 70).
    pub alert: bool,
}

/// Register 126: current on models with a current sensor (XM430), load on the others.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub enum LoadReading {
    CurrentMa(f64),
    LoadPercent(f64),
}

/// One servo's status block, decoded.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StatusBlock {
    pub id: u8,
    pub alert: bool,
    pub moving: bool,
    /// Bit 0 in position, bit 1 profile ongoing (e-manual, Moving Status).
    pub moving_status: u8,
    /// Present PWM, %.
    pub pwm_percent: f64,
    pub load: LoadReading,
    pub velocity_raw: i64,
    pub velocity_rad_s: f64,
    /// Multi-turn encoder ticks (4096 per turn).
    pub position_ticks: i64,
    pub input_voltage_v: f64,
    pub temperature_c: f64,
}

/// A Dynamixel bus on a serial port.
pub struct DynamixelBus {
    bus: Bus<Vec<u8>, Vec<u8>>,
    /// Bytes read from the port and not yet used ([`read_reply`]); emptied with the port's
    /// input buffer before each instruction.
    input: Vec<u8>,
    path: PathBuf,
    baud_rate: u32,
    /// `None`: the wire time of the reply + 34 ms.
    reply_timeout: Option<Duration>,
}

impl Drop for DynamixelBus {
    fn drop(&mut self) {
        use std::os::unix::io::AsRawFd;
        // TIOCEXCL (set by `serialport` when opening) is a flag of the tty, not of our
        // descriptor: on a pseudo-terminal whose other side stays open (the emulator) it
        // would outlive us and lock out the next non-root user. Clear it as we close.
        // SAFETY: an ioctl without arguments on a descriptor we own.
        unsafe {
            libc::ioctl(self.bus.serial_port().as_raw_fd(), libc::TIOCNXCL);
        }
    }
}

impl std::fmt::Debug for DynamixelBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelBus")
            .field("path", &self.path)
            .field("baud_rate", &self.baud_rate)
            .finish_non_exhaustive()
    }
}

/// Runs a bus call, turning a panic inside `dynamixel2` into an error naming the servo.
/// A status packet as read: its id, its alert bit and its parameters.
type Reply = (u8, bool, Vec<u8>);

/// Reads the next status packet by `deadline` from the port, with this crate's own Protocol
/// 2.0 decoder (`rig::protocol`, the emulator's), into `input` (bytes read, not yet used);
/// `Ok(None)` when none came in time. Errors name `id`, the servo whose reply was due.
///
/// Not dynamixel2's `read_status_response_deadline`, for two faults of 0.9.1: its
/// unstuffing restarts its match on a third `FF` without looking at that byte again, so the
/// stuffed `FF FF FF FD FD` — a status block with a velocity of −1 tick (`FF FF FF FF`)
/// before a position whose low byte is `FD` — keeps its stuffing byte and reads as one
/// parameter byte too many ("26 data bytes, expected 25"), reply after reply while the
/// servo stays there; and it compares the deadline with the clock before reading, so a
/// reply that arrived while our thread was not running (a busy PC) timed out unread. Here
/// the bytes at the port are always read before the deadline is looked at.
fn read_reply(
    bus: &Bus<Vec<u8>, Vec<u8>>,
    input: &mut Vec<u8>,
    id: u8,
    deadline: Instant,
) -> Result<Option<Reply>, DynamixelError> {
    use crate::rig::protocol::{HEADER, ProtocolError, decode_status};
    let mut buf = [0u8; 512];
    loop {
        // Anything before a header is noise (or the tail of a reply given up on).
        match input.windows(HEADER.len()).position(|w| w == HEADER) {
            Some(at) => {
                input.drain(..at);
            }
            // The last bytes may be the start of a header.
            None => {
                input.drain(..input.len().saturating_sub(HEADER.len() - 1));
            }
        }
        if input.len() >= HEADER.len() {
            match decode_status(input) {
                Ok((status, used)) => {
                    input.drain(..used);
                    if status.error_number() != 0 {
                        return Err(DynamixelError::Status {
                            id,
                            error: status.error_number(),
                            meaning: status_error_meaning(status.error_number()),
                        });
                    }
                    return Ok(Some((status.id, status.alert(), status.params)));
                }
                Err(ProtocolError::Truncated { .. }) => {}
                Err(e) => {
                    // Past this header, so that the next read looks for the next packet.
                    input.drain(..HEADER.len());
                    return Err(match e {
                        ProtocolError::BadCrc {
                            received, computed, ..
                        } => DynamixelError::BadCrc {
                            id,
                            received,
                            computed,
                        },
                        other => DynamixelError::Malformed {
                            id,
                            reason: other.to_string(),
                        },
                    });
                }
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        // Past the deadline, only what is already at the port is still read (the ioctl
        // only then: the poll below returns at once for waiting bytes).
        if left.is_zero() && input_waiting(bus) == 0 {
            return Ok(None);
        }
        match read_port(bus, &mut buf, left) {
            Ok(n) => input.extend_from_slice(&buf[..n]),
            Err(source) => return Err(DynamixelError::Io { id, source }),
        }
    }
}

/// Reads what the port has, waiting up to `wait` (at least 1 ms) for the first byte: 0
/// bytes when none came. poll(2) and read(2) on the port's descriptor (the crate's port
/// handle keeps its timeout to itself).
fn read_port(
    bus: &Bus<Vec<u8>, Vec<u8>>,
    buf: &mut [u8],
    wait: Duration,
) -> std::io::Result<usize> {
    use std::os::unix::io::AsRawFd;
    let fd = bus.serial_port().as_raw_fd();
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let wait_ms = wait.as_millis().clamp(1, i32::MAX as u128) as libc::c_int;
    // SAFETY: one pollfd we own.
    let ready = unsafe { libc::poll(&mut poll, 1, wait_ms) };
    if ready < 0 {
        return Err(std::io::Error::last_os_error());
    }
    if ready == 0 {
        return Ok(0);
    }
    if poll.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0
        && poll.revents & libc::POLLIN == 0
    {
        return Err(std::io::Error::other(format!(
            "the port reports {}",
            if poll.revents & libc::POLLHUP != 0 {
                "a hang-up"
            } else {
                "an error"
            }
        )));
    }
    // SAFETY: writes at most buf.len() bytes into buf.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if n < 0 {
        let e = std::io::Error::last_os_error();
        return match e.kind() {
            std::io::ErrorKind::WouldBlock => Ok(0),
            _ => Err(e),
        };
    }
    Ok(n as usize)
}

/// Bytes in the port's input buffer, not yet read (0 if the port cannot say).
fn input_waiting(bus: &Bus<Vec<u8>, Vec<u8>>) -> usize {
    use std::os::unix::io::AsRawFd;
    let mut n: libc::c_int = 0;
    // SAFETY: FIONREAD writes one int we own; the descriptor is the bus's open port.
    let rc = unsafe { libc::ioctl(bus.serial_port().as_raw_fd(), libc::FIONREAD, &mut n) };
    if rc == 0 { n.max(0) as usize } else { 0 }
}

fn guarded<T>(id: u8, f: impl FnOnce() -> Result<T, DynamixelError>) -> Result<T, DynamixelError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result,
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(DynamixelError::Malformed {
                id,
                reason: format!(
                    "the dynamixel2 crate panicked on a malformed status packet: {what}"
                ),
            })
        }
    }
}

fn register<'t>(
    table: &'t ControlTable,
    id: u8,
    name: &str,
) -> Result<&'t Register, DynamixelError> {
    table
        .register(name)
        .ok_or_else(|| DynamixelError::UnknownRegister {
            id,
            model: table.model.clone(),
            name: name.to_string(),
        })
}

fn checked_bytes(id: u8, r: &Register, value: i64) -> Result<Vec<u8>, DynamixelError> {
    if r.access == Access::Read {
        return Err(DynamixelError::ReadOnly {
            id,
            name: r.name.clone(),
        });
    }
    let [min, max] = r.range.unwrap_or(r.representable());
    if !(min..=max).contains(&value) {
        return Err(DynamixelError::OutOfRange {
            id,
            name: r.name.clone(),
            value,
            min,
            max,
        });
    }
    Ok(r.encode(value))
}

/// The parameters of a sync write of register `name` (address, size, then id and value per
/// servo) and the first servo's id (for errors); `None` for no values.
fn sync_write_params(
    name: &str,
    values: &[(u8, &ControlTable, i64)],
) -> Result<Option<(u8, Vec<u8>)>, DynamixelError> {
    let Some(&(first_id, first_table, _)) = values.first() else {
        return Ok(None);
    };
    let first = register(first_table, first_id, name)?;
    let mut params = first.address.to_le_bytes().to_vec();
    params.extend_from_slice(&u16::from(first.size).to_le_bytes());
    for &(id, table, value) in values {
        let r = same_layout(id, table, name, (first.address, first.size))?;
        params.push(id);
        params.extend_from_slice(&checked_bytes(id, r, value)?);
    }
    Ok(Some((first_id, params)))
}

impl DynamixelBus {
    /// Opens `path` at `baud_rate` (8N1, raw, exclusive).
    pub fn open(path: &Path, baud_rate: u32) -> Result<DynamixelBus, DynamixelError> {
        use std::os::unix::io::{FromRawFd, IntoRawFd};
        let port = serialport::new(path.to_string_lossy(), baud_rate)
            .timeout(Duration::from_millis(100))
            .open_native()
            .map_err(|source| DynamixelError::Open {
                path: path.to_path_buf(),
                baud_rate,
                source,
            })?;
        // SAFETY: `into_raw_fd` gives up ownership of an open tty descriptor, which
        // `serial2::SerialPort` takes over (and closes on drop).
        let port = unsafe { dynamixel2::serial2::SerialPort::from_raw_fd(port.into_raw_fd()) };
        let bus = Bus::with_buffers(port, vec![0; 1024], vec![0; 1024]).map_err(|source| {
            DynamixelError::Configure {
                path: path.to_path_buf(),
                source,
            }
        })?;
        Ok(DynamixelBus {
            bus,
            input: Vec::new(),
            path: path.to_path_buf(),
            baud_rate,
            reply_timeout: None,
        })
    }

    /// How long to wait for each reply: `None` restores the default (the reply's wire
    /// time at the baud rate + 34 ms, as the official SDK and dynamixel2 wait).
    pub fn set_reply_timeout(&mut self, timeout: Option<Duration>) {
        self.reply_timeout = timeout;
    }

    /// The wait for a reply with `params` parameter bytes.
    pub fn reply_timeout(&self, params: u16) -> Duration {
        self.reply_timeout.unwrap_or_else(|| {
            // Header 7, instruction, error, parameters, CRC 2; 10 bits a byte.
            let bits = (11 + u64::from(params)) * 10;
            Duration::from_nanos(bits * 1_000_000_000 / u64::from(self.baud_rate.max(1)))
                + Duration::from_millis(34)
        })
    }

    /// Sends one instruction to one servo and waits for its status: (alert, parameters).
    /// Replies from other ids (late answers to an earlier instruction) are skipped.
    fn transfer(
        &mut self,
        id: u8,
        instruction: u8,
        params: &[u8],
        expected_params: u16,
    ) -> Result<(bool, Vec<u8>), DynamixelError> {
        let timeout = self.reply_timeout(expected_params);
        let (bus, input) = (&mut self.bus, &mut self.input);
        // The crate discards the port's input before it writes; so do we.
        input.clear();
        guarded(id, || {
            bus.write_instruction(id, instruction, params.len(), |b| b.copy_from_slice(params))
                .map_err(|e| write_error(id, e))?;
            let deadline = Instant::now() + timeout;
            loop {
                let Some((from, alert, params)) = read_reply(bus, input, id, deadline)? else {
                    return Err(DynamixelError::Timeout { id });
                };
                if from == id {
                    return Ok((alert, params));
                }
            }
        })
    }

    /// Broadcasts an instruction that gets no reply of its own (sync read and write).
    fn broadcast(&mut self, id: u8, instruction: u8, params: &[u8]) -> Result<(), DynamixelError> {
        let bus = &mut self.bus;
        self.input.clear();
        guarded(id, || {
            bus.write_instruction(packet_id::BROADCAST, instruction, params.len(), |b| {
                b.copy_from_slice(params)
            })
            .map_err(|e| write_error(id, e))
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn baud_rate(&self) -> u32 {
        self.baud_rate
    }

    pub fn ping(&mut self, id: u8) -> Result<PingReply, DynamixelError> {
        let (alert, p) = self.transfer(id, instruction_id::PING, &[], 3)?;
        expect_len(id, &p, 3)?;
        Ok(PingReply {
            id,
            model_number: u16::from_le_bytes([p[0], p[1]]),
            firmware_version: p[2],
            alert,
        })
    }

    /// Pings and checks that the servo is the model the profile names.
    pub fn ping_model(
        &mut self,
        id: u8,
        table: &ControlTable,
    ) -> Result<PingReply, DynamixelError> {
        let reply = self.ping(id)?;
        if reply.model_number != table.model_number {
            return Err(DynamixelError::WrongModel {
                id,
                found: reply.model_number,
                expected: table.model_number,
                expected_model: table.model.clone(),
            });
        }
        Ok(reply)
    }

    /// Reads `length` bytes from `address`.
    pub(crate) fn read_raw(
        &mut self,
        id: u8,
        address: u16,
        length: u16,
    ) -> Result<Vec<u8>, DynamixelError> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(&length.to_le_bytes());
        let (_, data) = self.transfer(id, instruction_id::READ, &params, length)?;
        expect_len(id, &data, usize::from(length))?;
        Ok(data)
    }

    /// Writes bytes at `address` and waits for the servo's acknowledgement.
    pub(crate) fn write_raw(
        &mut self,
        id: u8,
        address: u16,
        data: &[u8],
    ) -> Result<(), DynamixelError> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(data);
        let (_, reply) = self.transfer(id, instruction_id::WRITE, &params, 0)?;
        expect_len(id, &reply, 0)
    }

    /// Reads a register by name; the raw value, sign-extended when the register is signed.
    pub fn read_register(
        &mut self,
        id: u8,
        table: &ControlTable,
        name: &str,
    ) -> Result<i64, DynamixelError> {
        let r = register(table, id, name)?;
        let data = self.read_raw(id, r.address, u16::from(r.size))?;
        Ok(r.decode(&data))
    }

    /// Writes a register by name (checked against its access and range first).
    pub fn write_register(
        &mut self,
        id: u8,
        table: &ControlTable,
        name: &str,
        value: i64,
    ) -> Result<(), DynamixelError> {
        let r = register(table, id, name)?;
        let bytes = checked_bytes(id, r, value)?;
        self.write_raw(id, r.address, &bytes)
    }

    /// Reboots a servo (torque off, RAM reset, hardware error cleared).
    pub fn reboot(&mut self, id: u8) -> Result<(), DynamixelError> {
        let (_, reply) = self.transfer(id, instruction_id::REBOOT, &[], 0)?;
        expect_len(id, &reply, 0)
    }

    /// Writes one register on several servos in one sync write (no replies). Each value is
    /// checked against its servo's table; the register must sit at the same address with
    /// the same size on every model.
    pub fn sync_write_register(
        &mut self,
        name: &str,
        values: &[(u8, &ControlTable, i64)],
    ) -> Result<(), DynamixelError> {
        let Some((first_id, params)) = sync_write_params(name, values)? else {
            return Ok(());
        };
        self.broadcast(first_id, instruction_id::SYNC_WRITE, &params)
    }

    /// The sync write of [`DynamixelBus::sync_write_register`] as the bytes on the wire,
    /// for a writer that cannot go through the bus (the emergency stop of a second signal,
    /// while the bus may be busy waiting for a reply). `None` for no values.
    pub(crate) fn sync_write_packet(
        name: &str,
        values: &[(u8, &ControlTable, i64)],
    ) -> Result<Option<Vec<u8>>, DynamixelError> {
        Ok(sync_write_params(name, values)?.map(|(_, params)| {
            crate::rig::protocol::encode_raw(
                packet_id::BROADCAST,
                instruction_id::SYNC_WRITE,
                &params,
            )
        }))
    }

    /// A second descriptor of the port (dup), which writes to the same tty as the bus.
    pub(crate) fn clone_port(&self) -> std::io::Result<std::fs::File> {
        use std::os::unix::io::{AsRawFd, FromRawFd};
        // SAFETY: dup of a descriptor the bus owns and keeps open; the new descriptor is
        // ours and the File closes it.
        let fd = unsafe { libc::dup(self.bus.serial_port().as_raw_fd()) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor nothing else owns.
        Ok(unsafe { std::fs::File::from_raw_fd(fd) })
    }

    /// Sync-reads the status block (122 … 146) of several servos; one result per servo, in
    /// order. The outer error is for the instruction itself (the port failed, or a table
    /// lays the block out differently).
    pub fn sync_read_status(
        &mut self,
        servos: &[(u8, &ControlTable)],
    ) -> Result<Vec<Result<StatusBlock, DynamixelError>>, DynamixelError> {
        for &(id, table) in servos {
            check_status_layout(id, table)?;
        }
        let ids: Vec<u8> = servos.iter().map(|(id, _)| *id).collect();
        let raw = self.sync_read_raw(&ids, STATUS_BLOCK_ADDRESS, STATUS_BLOCK_LENGTH)?;
        let mut raw = raw.into_iter();
        Ok(servos
            .iter()
            .map(|&(id, table)| match raw.next() {
                Some(Ok((alert, data))) => Ok(decode_status_block(id, table, alert, &data)),
                Some(Err(e)) => Err(e),
                None => unreachable!("sync_read_raw returns one result per id"),
            })
            .collect())
    }

    /// Sync-reads `length` bytes at `address` from several servos: one result per id, in
    /// order, each (alert, data).
    ///
    /// Instead of `Bus::sync_read_cb`, which expects the replies strictly in order and so
    /// blames the next servo's reply on a servo whose reply was lost (and loses that reply
    /// too), replies are matched to servos by their id. An error that names no id (a bad
    /// CRC, an error status, a malformed packet) goes to the first servo still unanswered,
    /// which is the one whose reply was due. Servos still unanswered when a read times
    /// out get [`DynamixelError::Timeout`].
    pub(crate) fn sync_read_raw(
        &mut self,
        ids: &[u8],
        address: u16,
        length: u16,
    ) -> Result<Vec<SyncReadResult>, DynamixelError> {
        let Some(&first_id) = ids.first() else {
            return Ok(Vec::new());
        };
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(&length.to_le_bytes());
        params.extend_from_slice(ids);
        self.broadcast(first_id, instruction_id::SYNC_READ, &params)?;
        let timeout = self.reply_timeout(length);
        let (bus, input) = (&self.bus, &mut self.input);
        let mut results: Vec<Option<SyncReadResult>> = (0..ids.len()).map(|_| None).collect();
        while let Some(due) = results.iter().position(Option::is_none) {
            let due_id = ids[due];
            let deadline = Instant::now() + timeout;
            let outcome = read_reply(bus, input, due_id, deadline);
            match outcome {
                Ok(Some((id, alert, data))) => {
                    let Some(k) = ids
                        .iter()
                        .enumerate()
                        .position(|(k, &i)| i == id && results[k].is_none())
                    else {
                        // A stray or repeated reply: not for this read.
                        continue;
                    };
                    results[k] = Some(if data.len() == usize::from(length) {
                        Ok((alert, data))
                    } else {
                        Err(DynamixelError::Malformed {
                            id,
                            reason: format!("{} data bytes, expected {length}", data.len()),
                        })
                    });
                }
                Ok(None) => {
                    for (k, r) in results.iter_mut().enumerate() {
                        if r.is_none() {
                            *r = Some(Err(DynamixelError::Timeout { id: ids[k] }));
                        }
                    }
                }
                Err(e) => results[due] = Some(Err(e)),
            }
        }
        Ok(results
            .into_iter()
            .map(|r| r.expect("every id answered"))
            .collect())
    }
}

fn same_layout<'t>(
    id: u8,
    table: &'t ControlTable,
    name: &str,
    (expected_address, expected_size): (u16, u8),
) -> Result<&'t Register, DynamixelError> {
    let r = register(table, id, name)?;
    if (r.address, r.size) != (expected_address, expected_size) {
        return Err(DynamixelError::LayoutMismatch {
            id,
            model: table.model.clone(),
            name: name.to_string(),
            address: r.address,
            size: r.size,
            expected_address,
            expected_size,
        });
    }
    Ok(r)
}

/// The status block fields, where every supported model keeps them.
const STATUS_FIELDS: [(&str, u16, u8); 8] = [
    ("moving", 122, 1),
    ("moving_status", 123, 1),
    ("present_pwm", 124, 2),
    ("present_velocity", 128, 4),
    ("present_position", 132, 4),
    ("present_input_voltage", 144, 2),
    ("present_temperature", 146, 1),
    ("present_current", 126, 2),
];

fn check_status_layout(id: u8, table: &ControlTable) -> Result<(), DynamixelError> {
    for (name, address, size) in STATUS_FIELDS {
        let name = if name == "present_current" && !table.senses_current() {
            "present_load"
        } else {
            name
        };
        same_layout(id, table, name, (address, size))?;
    }
    Ok(())
}

/// Decodes a status block read from 122 (layout checked by `check_status_layout`).
fn decode_status_block(id: u8, table: &ControlTable, alert: bool, data: &[u8]) -> StatusBlock {
    let field = |name: &str| -> (i64, f64) {
        let r = table.register(name).expect("layout checked");
        let raw = r.decode(&data[usize::from(r.address - STATUS_BLOCK_ADDRESS)..]);
        (raw, r.to_unit(raw))
    };
    let load = if table.senses_current() {
        LoadReading::CurrentMa(field("present_current").1)
    } else {
        LoadReading::LoadPercent(field("present_load").1)
    };
    let (velocity_raw, velocity_rpm) = field("present_velocity");
    StatusBlock {
        id,
        alert,
        moving: field("moving").0 != 0,
        moving_status: field("moving_status").0 as u8,
        pwm_percent: field("present_pwm").1,
        load,
        velocity_raw,
        velocity_rad_s: velocity_rpm * TAU / 60.0,
        position_ticks: field("present_position").0,
        input_voltage_v: field("present_input_voltage").1,
        temperature_c: field("present_temperature").1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynamixel2::ReadError;
    use serialport::SerialPort as _;
    use std::io::Write as _;

    /// A bus on one side of a pseudo-terminal, the other side to play the servos.
    fn bus() -> (serialport::TTYPort, serialport::TTYPort, DynamixelBus) {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let path = PathBuf::from(slave.name().unwrap());
        let bus = DynamixelBus::open(&path, 57_600).unwrap();
        (master, slave, bus)
    }

    fn arrive(master: &mut serialport::TTYPort, bus: &DynamixelBus, bytes: &[u8]) {
        master.write_all(bytes).unwrap();
        let waited = Instant::now();
        while input_waiting(&bus.bus) < bytes.len() {
            assert!(waited.elapsed() < Duration::from_secs(5), "never arrived");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// A reply at the port when the deadline has passed (the host thread was not running
    /// when it came) is read: dynamixel2 alone times out on it; with nothing at the port
    /// the deadline holds.
    #[test]
    fn a_reply_waiting_at_the_port_after_the_deadline_is_read_not_missed() {
        let (mut master, _slave, mut bus) = bus();
        // Servo 1's ping reply: error 0, model 1030 (XM430-W350), firmware 38.
        let reply = crate::rig::protocol::encode_raw(1, 0x55, &[0x00, 0x06, 0x04, 0x26]);
        arrive(&mut master, &bus, &reply);
        let passed = Instant::now();
        let crate_alone = bus.bus.read_status_response_deadline(passed).map(|_| ());
        assert!(
            matches!(&crate_alone, Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut),
            "{crate_alone:?}"
        );
        let mut input = Vec::new();
        let read = read_reply(&bus.bus, &mut input, 1, passed).unwrap();
        assert_eq!(read, Some((1, false, vec![0x06, 0x04, 0x26])));
        let started = Instant::now();
        let nothing = read_reply(&bus.bus, &mut input, 1, started + Duration::from_millis(20));
        assert!(matches!(nothing, Ok(None)), "{nothing:?}");
        // It waited (the wait is poll's, in whole ms).
        let waited = started.elapsed();
        assert!(waited >= Duration::from_millis(19), "{waited:?}");
    }

    /// A status block holding `FF FF FF FF FD` (Present Velocity −1 tick, then a Present
    /// Position whose low byte is 0xFD) goes on the wire stuffed as `FF FF FF FF FD FD`:
    /// read back whole here, while dynamixel2 0.9.1 keeps the stuffing byte.
    #[test]
    fn a_stuffed_status_block_reads_back_whole() {
        let (mut master, _slave, mut bus) = bus();
        let mut block = vec![0u8; 25];
        block[6..10].copy_from_slice(&(-1i32).to_le_bytes()); // Present Velocity, 128
        block[10..14].copy_from_slice(&0x0000_07FDi32.to_le_bytes()); // Present Position, 132
        let mut payload = vec![0x00];
        payload.extend_from_slice(&block);
        let reply = crate::rig::protocol::encode_raw(3, 0x55, &payload);
        assert!(
            reply
                .windows(6)
                .any(|w| w == [0xFF, 0xFF, 0xFF, 0xFF, 0xFD, 0xFD])
        );
        arrive(&mut master, &bus, &reply);
        let by_crate = bus
            .bus
            .read_status_response_deadline(Instant::now() + Duration::from_secs(1))
            .map(|s| s.parameters().len());
        assert_eq!(
            by_crate.unwrap(),
            26,
            "the crate's unstuffing (if fixed, drop this)"
        );
        arrive(&mut master, &bus, &reply);
        let mut input = Vec::new();
        let read = read_reply(
            &bus.bus,
            &mut input,
            3,
            Instant::now() + Duration::from_secs(1),
        );
        assert_eq!(read.unwrap(), Some((3, false, block)));
    }

    /// Noise before a reply is skipped, a corrupted reply is a CRC error naming the servo
    /// that was due and the next one still reads, and an error number is the servo's error.
    #[test]
    fn noise_bad_crcs_and_error_numbers() {
        let (mut master, _slave, bus) = bus();
        let good = crate::rig::protocol::encode_raw(2, 0x55, &[0x00, 0x2A]);
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        let refused = crate::rig::protocol::encode_raw(2, 0x55, &[0x07]);
        let mut bytes = vec![0x00, 0xFF, 0x13];
        bytes.extend_from_slice(&bad);
        bytes.extend_from_slice(&good);
        bytes.extend_from_slice(&refused);
        arrive(&mut master, &bus, &bytes);
        let mut input = Vec::new();
        let soon = || Instant::now() + Duration::from_secs(1);
        let e = read_reply(&bus.bus, &mut input, 2, soon()).unwrap_err();
        assert!(matches!(e, DynamixelError::BadCrc { id: 2, .. }), "{e:?}");
        let read = read_reply(&bus.bus, &mut input, 2, soon()).unwrap();
        assert_eq!(read, Some((2, false, vec![0x2A])));
        let e = read_reply(&bus.bus, &mut input, 2, soon()).unwrap_err();
        assert!(
            matches!(
                e,
                DynamixelError::Status {
                    id: 2,
                    error: 7,
                    ..
                }
            ),
            "{e:?}"
        );
    }
}
