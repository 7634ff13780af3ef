//! Tests of the emulator core: instructions as bytes in, replies as bytes out, the clock
//! passed in. Replies are decoded with `rig::protocol`, itself tested against the e-manual.

use super::*;
use crate::rig::protocol::{Instruction, Status, decode_status};

/// One velocity step (0.229 rpm) in ticks per second.
const UNIT_TICKS_S: f64 = 0.229 / 60.0 * 4096.0;

const S: u64 = 1_000_000_000;

fn table(key: &str) -> &'static ControlTable {
    ControlTable::builtin(key).unwrap()
}

fn rail_bus() -> Emulator {
    Emulator::new(&[
        (1, table("xm430-w350")),
        (2, table("xl430-w250")),
        (3, table("mx-28")),
    ])
    .unwrap()
}

/// Sends one instruction and decodes every status in the replies.
fn send(e: &mut Emulator, now_ns: u64, id: u8, ins: Instruction) -> Vec<Status> {
    e.handle(now_ns, &ins.encode(id))
        .into_iter()
        .map(|r| decode_status(&r.bytes).unwrap().0)
        .collect()
}

fn one(e: &mut Emulator, now_ns: u64, id: u8, ins: Instruction) -> Status {
    let mut replies = send(e, now_ns, id, ins);
    assert_eq!(replies.len(), 1, "{replies:?}");
    replies.remove(0)
}

fn write(address: u16, data: &[u8]) -> Instruction {
    Instruction::Write {
        address,
        data: data.to_vec(),
    }
}

fn read(address: u16, length: u16) -> Instruction {
    Instruction::Read { address, length }
}

fn read_i32(e: &mut Emulator, now_ns: u64, id: u8, address: u16) -> i32 {
    let s = one(e, now_ns, id, read(address, 4));
    assert_eq!(s.error, 0);
    i32::from_le_bytes(s.params.try_into().unwrap())
}

#[test]
fn ping_answers_with_model_number_and_firmware() {
    let mut e = rail_bus();
    let s = one(&mut e, 0, 1, Instruction::Ping);
    assert_eq!(
        s,
        Status {
            id: 1,
            error: 0,
            params: vec![0xFC, 0x03, 48]
        }
    );
    // The reply on the wire, byte for byte, has the e-manual's layout.
    let bytes = &e.handle(0, &Instruction::Ping.encode(1))[0].bytes;
    assert_eq!(
        &bytes[..9],
        &[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00]
    );
    // Broadcast: everyone, in id order, whatever the bus order.
    let mut e = Emulator::new(&[(5, table("mx-28")), (2, table("xl430-w250"))]).unwrap();
    let all = send(&mut e, 0, BROADCAST_ID, Instruction::Ping);
    let models: Vec<_> = all
        .iter()
        .map(|s| (s.id, u16::from_le_bytes([s.params[0], s.params[1]])))
        .collect();
    assert_eq!(models, [(2, 1060), (5, 30)]);
    // Nobody answers for an absent id.
    assert!(send(&mut e, 0, 9, Instruction::Ping).is_empty());
}

#[test]
fn reads_return_the_control_table_little_endian() {
    let mut e = rail_bus();
    let s = one(&mut e, 0, 2, read(0, 3));
    assert_eq!(s.params, [0x24, 0x04, 0x00]); // model 1060, then byte 2
    assert_eq!(read_i32(&mut e, 0, 1, 132), 2048);
    let s = one(&mut e, 0, 1, read(144, 3));
    assert_eq!(s.params, [120, 0, 35]); // 12.0 V, 35 °C
    // Past the end of the table: Access Error.
    assert_eq!(one(&mut e, 0, 1, read(146, 4)).error, status_error::ACCESS);
}

#[test]
fn writes_are_checked_as_a_servo_checks_them() {
    let mut e = rail_bus();
    // EEPROM with torque off: fine.
    assert_eq!(one(&mut e, 0, 1, write(11, &[1])).error, 0);
    assert_eq!(one(&mut e, 0, 1, write(11, &[3])).error, 0);
    assert_eq!(one(&mut e, 0, 1, write(64, &[1])).error, 0);
    // EEPROM with torque on: Access Error, and the value stays.
    assert_eq!(
        one(&mut e, 0, 1, write(11, &[1])).error,
        status_error::ACCESS
    );
    assert_eq!(one(&mut e, 0, 1, read(11, 1)).params, [3]);
    // Read-only, undefined, partial, out of range, beyond the position limits.
    assert_eq!(
        one(&mut e, 0, 1, write(132, &[0, 0, 0, 0])).error,
        status_error::ACCESS
    );
    assert_eq!(
        one(&mut e, 0, 1, write(66, &[0])).error,
        status_error::ACCESS
    );
    assert_eq!(
        one(&mut e, 0, 1, write(116, &[0, 8])).error,
        status_error::DATA_LENGTH
    );
    assert_eq!(
        one(&mut e, 0, 1, write(65, &[2])).error,
        status_error::DATA_RANGE
    );
    assert_eq!(
        one(&mut e, 0, 1, write(116, &5000i32.to_le_bytes())).error,
        status_error::DATA_LIMIT
    );
    // Current-based modes only where there is a current sensor.
    assert_eq!(
        one(&mut e, 0, 2, write(11, &[0])).error,
        status_error::DATA_RANGE
    );
    assert_eq!(one(&mut e, 0, 1, write(64, &[0])).error, 0);
    assert_eq!(one(&mut e, 0, 1, write(11, &[5])).error, 0);
    // Several registers in one write: LED and Status Return Level with the gap between.
    assert_eq!(
        one(&mut e, 0, 1, write(65, &[1, 0, 0, 2])).error,
        status_error::ACCESS
    );
    assert_eq!(one(&mut e, 0, 1, write(64, &[0, 1])).error, 0);
    assert_eq!(one(&mut e, 0, 1, read(65, 1)).params, [1]);
}

#[test]
fn position_mode_moves_toward_the_goal_at_the_profile_velocity() {
    let mut e = rail_bus();
    one(&mut e, 0, 1, write(112, &100u32.to_le_bytes()));
    one(&mut e, 0, 1, write(64, &[1]));
    one(&mut e, 0, 1, write(116, &3072i32.to_le_bytes()));
    // 100 × 0.229 rpm = 1563.3 ticks/s: half a second covers 781.7 ticks.
    let p = read_i32(&mut e, S / 2, 1, 132);
    assert_eq!(p, 2048 + 782);
    assert_eq!(read_i32(&mut e, S / 2, 1, 128), 100);
    assert_eq!(one(&mut e, S / 2, 1, read(122, 2)).params, [1, 0b10]);
    // Arrived: still, in position.
    assert_eq!(read_i32(&mut e, S, 1, 132), 3072);
    assert_eq!(read_i32(&mut e, S, 1, 128), 0);
    assert_eq!(one(&mut e, S, 1, read(122, 2)).params, [0, 0b01]);
    // Without a profile velocity the Velocity Limit (200 on the XM430) sets the pace.
    one(&mut e, S, 1, write(112, &0u32.to_le_bytes()));
    one(&mut e, S, 1, write(116, &2048i32.to_le_bytes()));
    let p = read_i32(&mut e, S + S / 10, 1, 132);
    assert_eq!(p, 3072 - (200.0 * UNIT_TICKS_S * 0.1).round() as i32);
    // Torque off: it stops where it is.
    one(&mut e, S + S / 10, 1, write(64, &[0]));
    assert_eq!(read_i32(&mut e, 2 * S, 1, 132), p);
}

#[test]
fn velocity_mode_integrates_into_a_multi_turn_position_that_reboot_folds_back() {
    let mut e = rail_bus();
    one(&mut e, 0, 3, write(11, &[1]));
    one(&mut e, 0, 3, write(64, &[1]));
    one(&mut e, 0, 3, write(104, &200i32.to_le_bytes()));
    let p = read_i32(&mut e, 10 * S, 3, 132);
    let expected = 2048.0 + 200.0 * UNIT_TICKS_S * 10.0;
    assert_eq!(p, expected.round() as i32);
    assert!(p > 4096 * 7);
    assert_eq!(read_i32(&mut e, 10 * S, 3, 128), 200);
    // Above the Velocity Limit (230 on the MX-28): Data Limit Error.
    assert_eq!(
        one(&mut e, 10 * S, 3, write(104, &231i32.to_le_bytes())).error,
        status_error::DATA_LIMIT
    );
    // Backwards past zero: negative positions.
    one(&mut e, 10 * S, 3, write(104, &(-230i32).to_le_bytes()));
    let back = read_i32(&mut e, 20 * S, 3, 132);
    assert_eq!(
        back,
        (expected - 230.0 * UNIT_TICKS_S * 10.0).round() as i32
    );
    assert!(back < 0);
    // Reboot: torque off, RAM back to initial values, the position folded into one turn.
    assert_eq!(one(&mut e, 20 * S, 3, Instruction::Reboot).error, 0);
    assert_eq!(one(&mut e, 20 * S, 3, read(64, 1)).params, [0]);
    assert_eq!(read_i32(&mut e, 20 * S, 3, 104), 0);
    assert_eq!(read_i32(&mut e, 20 * S, 3, 132), back.rem_euclid(4096));
    // EEPROM survives the reboot.
    assert_eq!(one(&mut e, 20 * S, 3, read(11, 1)).params, [1]);
}

#[test]
fn sync_write_and_sync_read_serve_several_servos() {
    let mut e = rail_bus();
    let torque = Instruction::SyncWrite {
        address: 64,
        length: 1,
        entries: vec![(1, vec![1]), (2, vec![1]), (3, vec![1])],
    };
    assert!(send(&mut e, 0, BROADCAST_ID, torque).is_empty());
    let goals = Instruction::SyncWrite {
        address: 116,
        length: 4,
        entries: vec![
            (1, 1000i32.to_le_bytes().to_vec()),
            (3, 3000i32.to_le_bytes().to_vec()),
        ],
    };
    assert!(send(&mut e, 0, BROADCAST_ID, goals).is_empty());
    let replies = send(
        &mut e,
        10 * S,
        BROADCAST_ID,
        Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![3, 2, 1, 9],
        },
    );
    let positions: Vec<_> = replies
        .iter()
        .map(|s| {
            (
                s.id,
                i32::from_le_bytes(s.params.clone().try_into().unwrap()),
            )
        })
        .collect();
    // In the order asked; the absent id 9 stays silent.
    assert_eq!(positions, [(3, 3000), (2, 2048), (1, 1000)]);
    assert_eq!(e.register_writes(1, "torque_enable"), [(0, 1)]);
    assert_eq!(e.register_writes(3, "goal_position"), [(0, 3000)]);
    assert!(e.register_writes(2, "goal_position").is_empty());
}

#[test]
fn the_log_records_torque_writes_with_their_time() {
    let mut e = rail_bus();
    one(&mut e, S, 2, write(64, &[1]));
    one(&mut e, 2 * S, 2, write(64, &[1, 1])); // torque and LED in one write
    let torque_off = Instruction::SyncWrite {
        address: 64,
        length: 1,
        entries: vec![(1, vec![0]), (2, vec![0])],
    };
    send(&mut e, 3 * S, BROADCAST_ID, torque_off);
    assert_eq!(
        e.register_writes(2, "torque_enable"),
        [(S, 1), (2 * S, 1), (3 * S, 0)]
    );
    assert_eq!(e.register_writes(2, "led"), [(2 * S, 1)]);
    assert_eq!(e.register_writes(1, "torque_enable"), [(3 * S, 0)]);
    let pings = e.log().filter(|ev| ev.kind == EventKind::Ping).count();
    assert_eq!(pings, 0);
    let c = e.counts(2);
    assert_eq!((c.writes, c.refused_writes, c.pings), (3, 0, 0));
    one(&mut e, 3 * S, 2, write(132, &[0, 0, 0, 0]));
    assert_eq!(e.counts(2).refused_writes, 1);
}

#[test]
fn status_return_level_decides_who_hears_back() {
    let mut e = rail_bus();
    // The new level already governs the reply to the write that sets it.
    assert!(send(&mut e, 0, 1, write(68, &[1])).is_empty());
    assert!(send(&mut e, 0, 1, write(65, &[1])).is_empty());
    assert_eq!(one(&mut e, 0, 1, read(65, 1)).params, [1]);
    assert!(send(&mut e, 0, 1, write(68, &[0])).is_empty()); // unanswered at level 1, applied
    assert!(send(&mut e, 0, 1, read(65, 1)).is_empty());
    assert_eq!(one(&mut e, 0, 1, Instruction::Ping).id, 1);
}

#[test]
fn bad_instructions_get_the_e_manual_errors() {
    let mut e = rail_bus();
    let mut bytes = Instruction::Ping.encode(1);
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    let replies = e.handle(0, &bytes);
    assert_eq!(
        decode_status(&replies[0].bytes).unwrap().0.error,
        status_error::CRC
    );
    let action = Instruction::Other {
        instruction: 0x05,
        params: vec![],
    };
    assert_eq!(one(&mut e, 0, 1, action).error, status_error::INSTRUCTION);
    // A packet split across reads is answered once it is complete.
    let ping = Instruction::Ping.encode(2);
    assert!(e.handle(0, &ping[..5]).is_empty());
    assert_eq!(e.handle(0, &ping[5..]).len(), 1);
}

#[test]
fn dropped_and_corrupted_replies() {
    let mut e = rail_bus();
    e.apply_fault(&"1:drop-every=2".parse().unwrap()).unwrap();
    let answered: Vec<bool> = (0..4)
        .map(|_| !e.handle(0, &Instruction::Ping.encode(1)).is_empty())
        .collect();
    assert_eq!(answered, [true, false, true, false]);
    // Dropped replies still execute.
    e.handle(0, &write(65, &[1]).encode(1));
    assert_eq!(e.register(0, 1, "led").unwrap(), 1);

    e.apply_fault(&"2:bad-crc-every=1".parse().unwrap())
        .unwrap();
    let r = e.handle(0, &Instruction::Ping.encode(2));
    assert!(matches!(
        decode_status(&r[0].bytes),
        Err(ProtocolError::BadCrc { id: 2, .. })
    ));
    assert!(
        e.log()
            .any(|ev| ev.id == 2 && ev.kind == EventKind::ReplyCorrupted)
    );

    e.apply_fault(&"3:drop-after=1".parse().unwrap()).unwrap();
    assert_eq!(e.handle(0, &Instruction::Ping.encode(3)).len(), 1);
    assert!(e.handle(0, &Instruction::Ping.encode(3)).is_empty());
    assert!(e.handle(0, &Instruction::Ping.encode(3)).is_empty());
}

#[test]
fn an_alert_sets_the_error_bit_and_register_70_until_reboot() {
    let mut e = rail_bus();
    one(&mut e, 0, 1, write(64, &[1]));
    e.apply_fault(&"1:hardware-error=0x20".parse().unwrap())
        .unwrap();
    let s = one(&mut e, 0, 1, read(70, 1));
    assert!(s.alert());
    assert_eq!(s.error_number(), 0);
    assert_eq!(s.params, [0x20]);
    // Torque went off and stays off.
    assert_eq!(one(&mut e, 0, 1, read(64, 1)).params, [0]);
    one(&mut e, 0, 1, write(64, &[1]));
    assert_eq!(one(&mut e, 0, 1, read(64, 1)).params, [0]);
    // Other servos are fine.
    assert!(!one(&mut e, 0, 2, Instruction::Ping).alert());
    let reboot_reply = one(&mut e, 0, 1, Instruction::Reboot);
    assert!(
        reboot_reply.alert(),
        "the status goes out before the restart"
    );
    let s = one(&mut e, 0, 1, read(70, 1));
    assert!(!s.alert());
    assert_eq!(s.params, [0]);
}

#[test]
fn slow_disconnected_and_short_status_servos() {
    let mut e = rail_bus();
    e.apply_fault(&"all:slow=40".parse().unwrap()).unwrap();
    let r = e.handle(0, &Instruction::Ping.encode(1));
    assert_eq!(r[0].delay_ns, 40_000_000);

    e.apply_fault(&"2:disconnect-after=1".parse().unwrap())
        .unwrap();
    assert_eq!(e.handle(0, &Instruction::Ping.encode(2)).len(), 1);
    assert!(e.handle(0, &write(65, &[1]).encode(2)).is_empty());
    // Gone: the write was not executed either.
    assert_eq!(e.register(0, 2, "led").unwrap(), 0);
    let pinged = send(&mut e, 0, BROADCAST_ID, Instruction::Ping);
    assert_eq!(pinged.iter().map(|s| s.id).collect::<Vec<_>>(), [1, 3]);

    e.apply_fault(&"3:short-status=2".parse().unwrap()).unwrap();
    let r = e.handle(0, &Instruction::Ping.encode(3));
    let bytes = &r[0].bytes;
    assert_eq!(&bytes[..7], &[0xFF, 0xFF, 0xFD, 0x00, 3, 2, 0]);
    assert!(matches!(
        decode_status(bytes),
        Err(ProtocolError::ShortStatus { id: 3, length: 2 })
    ));
    // The real reply follows it.
    let (status, _) = decode_status(&bytes[9..]).unwrap();
    assert_eq!(status.id, 3);
}

#[test]
fn fault_specs_parse_and_bad_ones_say_why() {
    assert_eq!(
        "2:drop-every=3".parse::<FaultSpec>().unwrap(),
        FaultSpec {
            target: Some(2),
            kind: FaultKind::DropEvery(3)
        }
    );
    assert_eq!(
        "all:disconnect".parse::<FaultSpec>().unwrap().kind,
        FaultKind::DisconnectAfter(0)
    );
    assert_eq!(
        "1:hardware-error=0x24".parse::<FaultSpec>().unwrap().kind,
        FaultKind::HardwareError(0x24)
    );
    for (bad, reason) in [
        ("drop-every=3", "expected ID:KIND"),
        ("x:drop-every=3", "the id must be"),
        ("1:drop-every=0", "the value must be 1 … "),
        ("1:explode", "unknown fault"),
        ("1:slow", "needs =VALUE"),
        ("1:short-status=4", "the value must be 0 … 3"),
    ] {
        let err = bad.parse::<FaultSpec>().unwrap_err().to_string();
        assert!(err.contains(reason) && err.contains(bad), "{bad}: {err}");
    }
    let mut e = rail_bus();
    let err = e
        .apply_fault(&"7:disconnect".parse().unwrap())
        .unwrap_err()
        .to_string();
    assert_eq!(err, "no servo with id 7 on the emulated bus");
    assert!(matches!(
        Emulator::new(&[(1, table("mx-28")), (1, table("mx-28"))]),
        Err(EmulatorError::DuplicateId { id: 1 })
    ));
}

#[test]
fn the_baud_rate_register_follows_the_served_rate() {
    let mut e = rail_bus();
    e.set_baud_rate(1_000_000).unwrap();
    assert_eq!(one(&mut e, 0, 3, read(8, 1)).params, [3]);
    assert!(matches!(
        e.set_baud_rate(12_345),
        Err(EmulatorError::BadBaudRate { baud_rate: 12_345 })
    ));
}

#[test]
fn changing_the_id_moves_the_servo() {
    let mut e = rail_bus();
    assert_eq!(one(&mut e, 0, 2, write(7, &[12])).error, 0);
    // The reply to the write already comes from the new id.
    assert!(send(&mut e, 0, 2, Instruction::Ping).is_empty());
    assert_eq!(
        one(&mut e, 0, 12, Instruction::Ping).params[..2],
        [0x24, 0x04]
    );
    assert_eq!(e.ids(), [1, 12, 3]);
}
