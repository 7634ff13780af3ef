//! Dynamixel Protocol 2.0 packets, bytes in and bytes out, no I/O: the CRC, byte stuffing,
//! instruction and status packets, and an incremental [`Decoder`] that finds packets in a
//! byte stream. The emulator ([`super::emulator`]) speaks through this module; the host
//! side uses the `dynamixel2` crate ([`super::dynamixel`]), and the tests below hold both
//! to the byte vectors of the ROBOTIS Protocol 2.0 e-manual.
//!
//! A packet on the wire is `FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS… | CRC_L CRC_H`.
//! LEN counts the bytes after itself: the instruction, the parameters *after* byte stuffing
//! and the two CRC bytes, so it is at least 3 (an instruction without parameters) and at
//! least 4 for a status packet (instruction 0x55 and its error byte). Stuffing inserts an
//! `FD` after every `FF FF FD` from the instruction byte to the last parameter, so the
//! header pattern `FF FF FD 00` never occurs inside a packet. The CRC-16 (polynomial 0x8005,
//! initial value 0, no reflection) covers everything from the first header byte through the
//! last stuffed parameter. Multi-byte values are little-endian.
//!
//! Invariants: [`Packet::payload`] is always unstuffed; nothing here panics on any input
//! (malformed lengths are errors, not subtractions).

/// The four header bytes that start every packet.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast ID: every servo executes, none replies (except to ping and sync read).
pub(crate) const BROADCAST_ID: u8 = 0xFE;
/// Header, ID and the two length bytes.
const PREFIX_LEN: usize = 7;
/// The largest LEN we accept. The protocol allows 65535, but no servo buffer comes close;
/// a bigger value is a false header in noise, and waiting for it would stall the stream.
pub(crate) const MAX_LENGTH: usize = 1024;

/// Instruction codes (e-manual, Protocol 2.0 §Instruction).
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REBOOT: u8 = 0x08;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const STATUS: u8 = 0x55;
}

/// The error numbers of a status packet's error byte (bits 0–6; bit 7 is the alert).
pub mod status_error {
    pub const RESULT_FAIL: u8 = 0x01;
    pub(crate) const INSTRUCTION: u8 = 0x02;
    pub const CRC: u8 = 0x03;
    pub(crate) const DATA_RANGE: u8 = 0x04;
    pub(crate) const DATA_LENGTH: u8 = 0x05;
    pub(crate) const DATA_LIMIT: u8 = 0x06;
    pub(crate) const ACCESS: u8 = 0x07;
    /// Bit 7: the servo has a hardware error (Hardware Error Status, address 70).
    pub(crate) const ALERT: u8 = 0x80;
}

/// Why bytes are not a valid packet.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    #[error("packet too short: {have} bytes, need at least {need}")]
    Truncated { have: usize, need: usize },
    #[error("no packet header: bytes start with {found:02X?}")]
    BadHeader { found: Vec<u8> },
    #[error("packet length {length} is out of range (at least {min}, at most {max})")]
    BadLength {
        length: usize,
        min: usize,
        max: usize,
    },
    #[error(
        "crc mismatch on packet for id {id}: packet says {received:#06x}, computed {computed:#06x}"
    )]
    BadCrc {
        id: u8,
        received: u16,
        computed: u16,
    },
    #[error(
        "status packet from id {id} has length {length}: a status needs at least 4 (instruction, error, crc)"
    )]
    ShortStatus { id: u8, length: usize },
    #[error("packet for id {id} has instruction {found:#04x}, expected {expected:#04x}")]
    UnexpectedInstruction { id: u8, found: u8, expected: u8 },
    #[error("instruction {instruction:#04x} for id {id}: {reason}")]
    BadParameters {
        id: u8,
        instruction: u8,
        reason: String,
    },
}

/// CRC-16 of Protocol 2.0: polynomial 0x8005, initial value 0, MSB first, no final XOR
/// (the ROBOTIS `update_crc`, computed bitwise: the table is an optimisation we do not need).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Byte stuffing: an `FD` after every `FF FF FD` in `body` (instruction through parameters).
pub(crate) fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + body.len() / 3);
    for &b in body {
        out.push(b);
        if out.ends_with(&[0xFF, 0xFF, 0xFD]) {
            out.push(0xFD);
        }
    }
    out
}

/// Removes byte stuffing: drops the `FD` that follows every `FF FF FD`.
pub fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut skip_next_fd = false;
    for &b in body {
        if skip_next_fd {
            skip_next_fd = false;
            if b == 0xFD {
                continue;
            }
        }
        out.push(b);
        skip_next_fd = out.ends_with(&[0xFF, 0xFF, 0xFD]);
    }
    out
}

/// One packet, unstuffed: an instruction for a servo, or a status from one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub instruction: u8,
    /// The parameters after the instruction byte, unstuffed. For a status packet the first
    /// byte is the error byte.
    pub payload: Vec<u8>,
}

impl Packet {
    /// The packet as it goes on the wire (stuffed, with LEN and CRC).
    pub fn encode(&self) -> Vec<u8> {
        encode_raw(self.id, self.instruction, &self.payload)
    }
}

/// Encodes a packet: header, id, LEN, stuffed instruction and payload, CRC.
pub fn encode_raw(id: u8, instruction: u8, payload: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(payload.len() + 1);
    body.push(instruction);
    body.extend_from_slice(payload);
    let stuffed = stuff(&body);
    let length = stuffed.len() + 2;
    let mut out = Vec::with_capacity(PREFIX_LEN + length);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&(length as u16).to_le_bytes());
    out.extend_from_slice(&stuffed);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Decodes one packet at the start of `bytes`; returns it and the bytes it used. Extra
/// bytes after the packet are left alone.
pub fn decode_packet(bytes: &[u8]) -> Result<(Packet, usize), ProtocolError> {
    if bytes.len() < PREFIX_LEN {
        if !HEADER.starts_with(&bytes[..bytes.len().min(4)]) {
            return Err(ProtocolError::BadHeader {
                found: bytes[..bytes.len().min(4)].to_vec(),
            });
        }
        return Err(ProtocolError::Truncated {
            have: bytes.len(),
            need: PREFIX_LEN,
        });
    }
    if bytes[..4] != HEADER {
        return Err(ProtocolError::BadHeader {
            found: bytes[..4].to_vec(),
        });
    }
    let id = bytes[4];
    let length = usize::from(u16::from_le_bytes([bytes[5], bytes[6]]));
    // A status packet shorter than 4 is the length that panics dynamixel2 0.9.1 (§7); here
    // any length below 3 cannot hold an instruction and a CRC.
    if !(3..=MAX_LENGTH).contains(&length) {
        return Err(ProtocolError::BadLength {
            length,
            min: 3,
            max: MAX_LENGTH,
        });
    }
    let total = PREFIX_LEN + length;
    if bytes.len() < total {
        return Err(ProtocolError::Truncated {
            have: bytes.len(),
            need: total,
        });
    }
    let crc_at = total - 2;
    let received = u16::from_le_bytes([bytes[crc_at], bytes[crc_at + 1]]);
    let computed = crc16(&bytes[..crc_at]);
    if received != computed {
        return Err(ProtocolError::BadCrc {
            id,
            received,
            computed,
        });
    }
    let body = unstuff(&bytes[PREFIX_LEN..crc_at]);
    // `length >= 3` leaves at least the instruction byte in the body.
    let packet = Packet {
        id,
        instruction: body[0],
        payload: body[1..].to_vec(),
    };
    Ok((packet, total))
}

/// A status packet from a servo.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Status {
    pub id: u8,
    /// The raw error byte: bits 0–6 the error number, bit 7 the alert.
    pub error: u8,
    pub params: Vec<u8>,
}

impl Status {
    /// The error number (0: the instruction succeeded).
    pub(crate) fn error_number(&self) -> u8 {
        self.error & !status_error::ALERT
    }

    /// Whether the servo flags a hardware error (read Hardware Error Status for which).
    pub fn alert(&self) -> bool {
        self.error & status_error::ALERT != 0
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut payload = Vec::with_capacity(self.params.len() + 1);
        payload.push(self.error);
        payload.extend_from_slice(&self.params);
        encode_raw(self.id, instruction::STATUS, &payload)
    }

    /// A status from a decoded packet (checks the instruction and the error byte).
    pub fn from_packet(packet: Packet) -> Result<Status, ProtocolError> {
        if packet.instruction != instruction::STATUS {
            return Err(ProtocolError::UnexpectedInstruction {
                id: packet.id,
                found: packet.instruction,
                expected: instruction::STATUS,
            });
        }
        let Some((&error, params)) = packet.payload.split_first() else {
            return Err(ProtocolError::ShortStatus {
                id: packet.id,
                length: 3,
            });
        };
        Ok(Status {
            id: packet.id,
            error,
            params: params.to_vec(),
        })
    }
}

/// Decodes one status packet at the start of `bytes` (the packet must be complete).
pub fn decode_status(bytes: &[u8]) -> Result<(Status, usize), ProtocolError> {
    // Check the length before anything else, so a short status is named as such.
    if bytes.len() >= PREFIX_LEN && bytes[..4] == HEADER {
        let length = usize::from(u16::from_le_bytes([bytes[5], bytes[6]]));
        if length < 4 {
            return Err(ProtocolError::ShortStatus {
                id: bytes[4],
                length,
            });
        }
    }
    let (packet, used) = decode_packet(bytes)?;
    Ok((Status::from_packet(packet)?, used))
}

/// The instructions the emulator serves, with their parameters decoded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Instruction {
    Ping,
    Read {
        address: u16,
        length: u16,
    },
    Write {
        address: u16,
        data: Vec<u8>,
    },
    Reboot,
    /// Sent to the broadcast id; each listed servo replies in list order.
    SyncRead {
        address: u16,
        length: u16,
        ids: Vec<u8>,
    },
    /// Sent to the broadcast id; every entry holds `length` bytes for one servo.
    SyncWrite {
        address: u16,
        length: u16,
        entries: Vec<(u8, Vec<u8>)>,
    },
    /// Any other instruction (action, factory reset, bulk read…), kept raw.
    Other {
        instruction: u8,
        params: Vec<u8>,
    },
}

fn u16_at(p: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([p[i], p[i + 1]])
}

impl Instruction {
    /// The instruction code.
    pub fn code(&self) -> u8 {
        match self {
            Instruction::Ping => instruction::PING,
            Instruction::Read { .. } => instruction::READ,
            Instruction::Write { .. } => instruction::WRITE,
            Instruction::Reboot => instruction::REBOOT,
            Instruction::SyncRead { .. } => instruction::SYNC_READ,
            Instruction::SyncWrite { .. } => instruction::SYNC_WRITE,
            Instruction::Other { instruction, .. } => *instruction,
        }
    }

    /// The parameters, unstuffed.
    pub fn params(&self) -> Vec<u8> {
        let mut p = Vec::new();
        match self {
            Instruction::Ping | Instruction::Reboot => {}
            Instruction::Read { address, length } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
            }
            Instruction::Write { address, data } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(data);
            }
            Instruction::SyncRead {
                address,
                length,
                ids,
            } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
                p.extend_from_slice(ids);
            }
            Instruction::SyncWrite {
                address,
                length,
                entries,
            } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
                for (id, data) in entries {
                    p.push(*id);
                    p.extend_from_slice(data);
                }
            }
            Instruction::Other { params, .. } => p.extend_from_slice(params),
        }
        p
    }

    /// The packet that sends this instruction to `id`.
    pub fn encode(&self, id: u8) -> Vec<u8> {
        encode_raw(id, self.code(), &self.params())
    }

    /// Decodes the parameters of an instruction packet.
    pub fn from_packet(packet: &Packet) -> Result<Instruction, ProtocolError> {
        let p = &packet.payload;
        let bad = |reason: String| ProtocolError::BadParameters {
            id: packet.id,
            instruction: packet.instruction,
            reason,
        };
        let need = |n: usize| {
            if p.len() < n {
                Err(bad(format!(
                    "{} parameter bytes, need at least {n}",
                    p.len()
                )))
            } else {
                Ok(())
            }
        };
        Ok(match packet.instruction {
            instruction::PING => Instruction::Ping,
            instruction::REBOOT => Instruction::Reboot,
            instruction::READ => {
                need(4)?;
                Instruction::Read {
                    address: u16_at(p, 0),
                    length: u16_at(p, 2),
                }
            }
            instruction::WRITE => {
                need(3)?;
                Instruction::Write {
                    address: u16_at(p, 0),
                    data: p[2..].to_vec(),
                }
            }
            instruction::SYNC_READ => {
                need(5)?;
                Instruction::SyncRead {
                    address: u16_at(p, 0),
                    length: u16_at(p, 2),
                    ids: p[4..].to_vec(),
                }
            }
            instruction::SYNC_WRITE => {
                need(4)?;
                let address = u16_at(p, 0);
                let length = u16_at(p, 2);
                let stride = usize::from(length) + 1;
                let rest = &p[4..];
                if length == 0 || rest.is_empty() || !rest.len().is_multiple_of(stride) {
                    return Err(bad(format!(
                        "{} data bytes are not whole entries of an id and {length} bytes",
                        rest.len()
                    )));
                }
                Instruction::SyncWrite {
                    address,
                    length,
                    entries: rest
                        .chunks(stride)
                        .map(|c| (c[0], c[1..].to_vec()))
                        .collect(),
                }
            }
            other => Instruction::Other {
                instruction: other,
                params: p.clone(),
            },
        })
    }
}

/// What the decoder found in the stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Decoded {
    /// A complete packet with a good CRC.
    Packet(Packet),
    /// A header whose packet was malformed (bad length or CRC); the decoder skipped its
    /// first byte and searches on, so a false header in noise costs one byte.
    Rejected(ProtocolError),
}

/// Finds packets in a byte stream that arrives in pieces: skips bytes before a header,
/// rejects and resyncs past bad packets, and keeps a partial packet until the rest comes.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buffer: Vec<u8>,
    skipped_bytes: u64,
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Bytes dropped so far because they were not part of a packet.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped_bytes
    }

    /// Bytes held waiting for the rest of a packet.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }

    /// The next packet or rejection, or `None` when the buffer holds no complete packet.
    pub fn next_packet(&mut self) -> Option<Decoded> {
        loop {
            let start = find_header(&self.buffer);
            if start > 0 {
                self.skipped_bytes += start as u64;
                self.buffer.drain(..start);
            }
            if self.buffer.is_empty() {
                return None;
            }
            match decode_packet(&self.buffer) {
                Ok((packet, used)) => {
                    self.buffer.drain(..used);
                    return Some(Decoded::Packet(packet));
                }
                Err(ProtocolError::Truncated { .. }) => return None,
                Err(ProtocolError::BadHeader { .. }) => {
                    // A partial header match at the very end was resolved as garbage.
                    self.skipped_bytes += 1;
                    self.buffer.drain(..1);
                }
                Err(e) => {
                    self.skipped_bytes += 1;
                    self.buffer.drain(..1);
                    return Some(Decoded::Rejected(e));
                }
            }
        }
    }

    /// Ends the stream: an error if a partial packet is left over.
    pub fn finish(&self) -> Result<(), ProtocolError> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        let need = match decode_packet(&self.buffer) {
            Err(ProtocolError::Truncated { need, .. }) => need,
            _ => self.buffer.len() + 1,
        };
        Err(ProtocolError::Truncated {
            have: self.buffer.len(),
            need,
        })
    }
}

/// The first position where a header starts, or where a partial header runs to the end.
fn find_header(bytes: &[u8]) -> usize {
    (0..bytes.len())
        .find(|&i| {
            let n = HEADER.len().min(bytes.len() - i);
            bytes[i..i + n] == HEADER[..n]
        })
        .unwrap_or(bytes.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses "FF FF FD …" into bytes.
    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    // The vectors below are the examples of the ROBOTIS Protocol 2.0 e-manual
    // (emanual.robotis.com/docs/en/dxl/protocol2/, §Instruction Details), for an X-series
    // servo with id 1 (and id 2 for the sync instructions). The instruction packets of the
    // read, write, sync read and sync write examples are also used verbatim by independent
    // public test suites of Protocol 2.0 implementations, which we checked them against.

    #[test]
    fn crc_of_the_ping_example() {
        let ping = hex("FF FF FD 00 01 03 00 01");
        assert_eq!(crc16(&ping), 0x4E19);
    }

    #[test]
    fn ping_example_encodes_and_its_status_decodes() {
        assert_eq!(
            Instruction::Ping.encode(1),
            hex("FF FF FD 00 01 03 00 01 19 4E")
        );
        // Reply of an XM430-W210 (model 1030 = 0x0406, firmware 38 = 0x26).
        let reply = hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D");
        let (status, used) = decode_status(&reply).unwrap();
        assert_eq!(used, reply.len());
        assert_eq!(
            status,
            Status {
                id: 1,
                error: 0,
                params: vec![0x06, 0x04, 0x26]
            }
        );
        assert_eq!(status.encode(), reply);
    }

    #[test]
    fn broadcast_ping_example() {
        assert_eq!(
            Instruction::Ping.encode(BROADCAST_ID),
            hex("FF FF FD 00 FE 03 00 01 31 42")
        );
        let id2 = Status {
            id: 2,
            error: 0,
            params: vec![0x06, 0x04, 0x26],
        };
        assert_eq!(
            id2.encode(),
            hex("FF FF FD 00 02 07 00 55 00 06 04 26 6F 6D")
        );
    }

    #[test]
    fn read_example_present_position() {
        let read = Instruction::Read {
            address: 132,
            length: 4,
        };
        let bytes = hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15");
        assert_eq!(read.encode(1), bytes);
        let (packet, _) = decode_packet(&bytes).unwrap();
        assert_eq!(Instruction::from_packet(&packet).unwrap(), read);
        // Present Position 166 = 0xA6.
        let reply = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        let (status, _) = decode_status(&reply).unwrap();
        assert_eq!(status.params, 166u32.to_le_bytes());
    }

    #[test]
    fn write_example_goal_position_and_its_status() {
        let write = Instruction::Write {
            address: 116,
            data: 512u32.to_le_bytes().to_vec(),
        };
        let bytes = hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89");
        assert_eq!(write.encode(1), bytes);
        let (packet, _) = decode_packet(&bytes).unwrap();
        assert_eq!(Instruction::from_packet(&packet).unwrap(), write);
        let ok = Status {
            id: 1,
            error: 0,
            params: vec![],
        };
        assert_eq!(ok.encode(), hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
    }

    #[test]
    fn reboot_example() {
        let bytes = hex("FF FF FD 00 01 03 00 08 2F 4E");
        assert_eq!(Instruction::Reboot.encode(1), bytes);
        let (packet, _) = decode_packet(&bytes).unwrap();
        assert_eq!(
            Instruction::from_packet(&packet).unwrap(),
            Instruction::Reboot
        );
    }

    #[test]
    fn sync_read_example_and_its_two_replies() {
        let sync_read = Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![1, 2],
        };
        let bytes = hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA");
        assert_eq!(sync_read.encode(BROADCAST_ID), bytes);
        let (packet, _) = decode_packet(&bytes).unwrap();
        assert_eq!(Instruction::from_packet(&packet).unwrap(), sync_read);
        // Replies: id 1 at 166 (0xA6), id 2 at 2079 (0x081F), back to back in one stream.
        let mut stream = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        stream.extend(hex("FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE"));
        let (first, used) = decode_status(&stream).unwrap();
        let (second, _) = decode_status(&stream[used..]).unwrap();
        assert_eq!((first.id, first.params), (1, 166u32.to_le_bytes().to_vec()));
        assert_eq!(
            (second.id, second.params),
            (2, 2079u32.to_le_bytes().to_vec())
        );
    }

    #[test]
    fn sync_write_example() {
        let sync_write = Instruction::SyncWrite {
            address: 116,
            length: 4,
            entries: vec![
                (1, 150u32.to_le_bytes().to_vec()),
                (2, 170u32.to_le_bytes().to_vec()),
            ],
        };
        let bytes = hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87");
        assert_eq!(sync_write.encode(BROADCAST_ID), bytes);
        let (packet, _) = decode_packet(&bytes).unwrap();
        assert_eq!(Instruction::from_packet(&packet).unwrap(), sync_write);
    }

    #[test]
    fn stuffing_inserts_fd_and_length_counts_it() {
        assert_eq!(stuff(&hex("FF FF FD")), hex("FF FF FD FD"));
        assert_eq!(unstuff(&hex("FF FF FD FD")), hex("FF FF FD"));
        // Data that already holds FF FF FD FD keeps both FDs after a round trip.
        let tricky = hex("01 FF FF FD FD FF FF FD FF FF FF FD 02");
        assert_eq!(unstuff(&stuff(&tricky)), tricky);
        assert_eq!(
            stuff(&tricky),
            hex("01 FF FF FD FD FD FF FF FD FD FF FF FF FD FD 02")
        );
        // A write of FF FF FD 00 to address 0x0100 (derived, not an e-manual vector): the
        // body 03 00 01 FF FF FD 00 becomes 03 00 01 FF FF FD FD 00, eight bytes, so
        // LEN = 8 + 2 = 10; the CRC covers the stuffed bytes.
        let write = Instruction::Write {
            address: 0x0100,
            data: hex("FF FF FD 00"),
        };
        let bytes = write.encode(1);
        assert_eq!(
            &bytes[..15],
            &hex("FF FF FD 00 01 0A 00 03 00 01 FF FF FD FD 00")[..]
        );
        assert_eq!(
            u16::from_le_bytes([bytes[15], bytes[16]]),
            crc16(&bytes[..15])
        );
        let (packet, used) = decode_packet(&bytes).unwrap();
        assert_eq!(used, bytes.len());
        assert_eq!(Instruction::from_packet(&packet).unwrap(), write);
    }

    #[test]
    fn a_bad_crc_is_rejected() {
        let mut bytes = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        bytes[14] = 0xC1;
        assert_eq!(
            decode_status(&bytes).unwrap_err(),
            ProtocolError::BadCrc {
                id: 1,
                received: 0xC18C,
                computed: 0xC08C
            }
        );
    }

    #[test]
    fn short_status_packets_are_rejected_without_panicking() {
        for length in 0u8..4 {
            // Whatever follows the header: with a CRC that matches as dynamixel2 reads it,
            // and with nothing at all.
            let mut bytes = vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, length, 0x00];
            let crc = crc16(&bytes);
            bytes.extend_from_slice(&crc.to_le_bytes());
            bytes.extend_from_slice(&[0x55, 0x00, 0x00]);
            let err = decode_status(&bytes).unwrap_err();
            assert_eq!(
                err,
                ProtocolError::ShortStatus {
                    id: 1,
                    length: usize::from(length)
                }
            );
            assert!(matches!(
                decode_packet(&bytes[..7]),
                Err(ProtocolError::BadLength { .. }) | Err(ProtocolError::Truncated { .. })
            ));
        }
        // Length 3 with a correct CRC decodes as a packet but not as a status.
        let three = encode_raw(1, instruction::STATUS, &[]);
        assert_eq!(three[5], 3);
        assert_eq!(
            decode_status(&three).unwrap_err(),
            ProtocolError::ShortStatus { id: 1, length: 3 }
        );
        let (packet, _) = decode_packet(&three).unwrap();
        assert!(matches!(
            Status::from_packet(packet),
            Err(ProtocolError::ShortStatus { .. })
        ));
    }

    #[test]
    fn truncated_and_headerless_input_is_named() {
        let bytes = hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15");
        assert_eq!(
            decode_packet(&bytes[..10]).unwrap_err(),
            ProtocolError::Truncated { have: 10, need: 14 }
        );
        assert!(matches!(
            decode_packet(&hex("00 FF FD 00 01 03 00 01 19 4E")),
            Err(ProtocolError::BadHeader { .. })
        ));
        let p = Packet {
            id: 1,
            instruction: instruction::SYNC_WRITE,
            payload: hex("74 00 04 00 01 96 00"),
        };
        assert!(matches!(
            Instruction::from_packet(&p),
            Err(ProtocolError::BadParameters { .. })
        ));
    }

    #[test]
    fn the_decoder_skips_garbage_resyncs_on_bad_crc_and_waits_for_the_rest() {
        let ping = hex("FF FF FD 00 01 03 00 01 19 4E");
        let read = hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15");
        let mut corrupt = read.clone();
        corrupt[9] ^= 0x01;
        let mut stream = hex("00 13 FF FF 37");
        stream.extend(&ping);
        stream.extend(&corrupt);
        stream.extend(hex("FF"));
        stream.extend(&read);
        let mut d = Decoder::new();
        // Byte by byte: nothing is decided before its bytes arrive.
        let mut found = Vec::new();
        for b in &stream {
            d.push(&[*b]);
            while let Some(x) = d.next_packet() {
                found.push(x);
            }
        }
        assert_eq!(found.len(), 3, "{found:?}");
        assert!(matches!(&found[0], Decoded::Packet(p) if p.instruction == instruction::PING));
        assert!(matches!(
            &found[1],
            Decoded::Rejected(ProtocolError::BadCrc { id: 1, .. })
        ));
        assert!(matches!(&found[2], Decoded::Packet(p) if p.instruction == instruction::READ));
        assert!(d.finish().is_ok());
        d.push(&ping[..6]);
        assert!(d.next_packet().is_none());
        assert_eq!(
            d.finish().unwrap_err(),
            ProtocolError::Truncated { have: 6, need: 7 }
        );
    }

    #[test]
    fn random_packets_round_trip() {
        // A deterministic sweep of payloads rich in FF and FD.
        let mut x: u32 = 12345;
        for _ in 0..500 {
            let n = (x % 40) as usize;
            let payload: Vec<u8> = (0..n)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    [0xFF, 0xFD, 0x00, (x >> 16) as u8][(x >> 8) as usize % 4]
                })
                .collect();
            let packet = Packet {
                id: (x % 253) as u8,
                instruction: 0x03,
                payload,
            };
            let bytes = packet.encode();
            assert_eq!(bytes.windows(4).filter(|w| *w == HEADER).count(), 1);
            assert_eq!(decode_packet(&bytes).unwrap(), (packet, bytes.len()));
        }
    }
}
