//! The host layer (`rig::dynamixel`, over the dynamixel2 crate) against the servo emulator
//! on a pseudo-terminal, in-process: ping and model check, register reads and writes, the
//! status block of three servos by sync read, sync writes of goals, and the faults — a
//! dropped reply is a timeout naming the servo, a corrupted CRC a crc error, an alert shows
//! in the status, and the malformed short status packets that panic dynamixel2 0.9.1 come
//! back as errors with the bus still usable.

use std::time::Duration;

use gaze::profile::ControlTable;
use gaze::rig::dynamixel::{DynamixelBus, DynamixelError, LoadReading};
use gaze::rig::emulator::pty::PtyEmulator;
use gaze::rig::emulator::{Emulator, FaultSpec};

fn xm() -> &'static ControlTable {
    ControlTable::builtin("xm430-w350").unwrap()
}

fn xl() -> &'static ControlTable {
    ControlTable::builtin("xl430-w250").unwrap()
}

/// How long the tests wait for a reply: the default (wire time + 34 ms) is too tight for
/// a loaded two-core test machine that schedules the emulator thread late.
const REPLY_TIMEOUT: Duration = Duration::from_millis(250);

/// The rail rig's bus: pan XM430 (1), tilt XL430 (2), belt XM430 (3).
fn start() -> (PtyEmulator, DynamixelBus) {
    let emulator = Emulator::new(&[(1, xm()), (2, xl()), (3, xm())]).unwrap();
    let pty = PtyEmulator::start(emulator, None).unwrap();
    let mut bus = DynamixelBus::open(pty.path(), 57_600).unwrap();
    bus.set_reply_timeout(Some(REPLY_TIMEOUT));
    (pty, bus)
}

fn fault(pty: &PtyEmulator, spec: &str) {
    pty.core()
        .apply_fault(&spec.parse::<FaultSpec>().unwrap())
        .unwrap();
}

#[test]
fn ping_checks_the_model() {
    let (_pty, mut bus) = start();
    let reply = bus.ping_model(1, xm()).unwrap();
    assert_eq!(
        (reply.model_number, reply.firmware_version, reply.alert),
        (1020, 48, false)
    );
    assert_eq!(bus.ping_model(2, xl()).unwrap().model_number, 1060);
    let err = bus.ping_model(2, xm()).unwrap_err().to_string();
    assert_eq!(
        err,
        "servo 2: is model number 1060, but the profile says XM430-W350 (model number 1020)"
    );
    let absent = bus.ping(9).unwrap_err();
    assert!(absent.is_timeout(), "{absent}");
    assert_eq!(absent.to_string(), "servo 9: no reply (timed out)");
}

#[test]
fn a_goal_written_by_name_is_reached_and_read_back() {
    let (pty, mut bus) = start();
    assert_eq!(
        bus.read_register(1, xm(), "present_position").unwrap(),
        2048
    );
    bus.write_register(1, xm(), "torque_enable", 1).unwrap();
    bus.write_register(1, xm(), "goal_position", 3000).unwrap();
    assert_eq!(bus.read_register(1, xm(), "goal_position").unwrap(), 3000);
    // 952 ticks at the XM430's Velocity Limit (200 × 0.229 rpm = 3127 ticks/s): ~0.3 s.
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(
        bus.read_register(1, xm(), "present_position").unwrap(),
        3000
    );
    assert_eq!(bus.read_register(1, xm(), "moving").unwrap(), 0);
    // Checked before anything is sent.
    let err = bus
        .write_register(1, xm(), "present_position", 5)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "servo 1: register present_position is read-only"
    );
    let err = bus.write_register(1, xm(), "led", 2).unwrap_err();
    assert_eq!(
        err.to_string(),
        "servo 1: 2 is outside register led (0 … 1)"
    );
    // The servo's own refusal: EEPROM with torque on.
    let err = bus
        .write_register(1, xm(), "operating_mode", 1)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "servo 1: replied with error 0x07 (access error)"
    );
    // The emulator saw the torque-on write.
    assert_eq!(
        pty.core()
            .register_writes(1, "torque_enable")
            .iter()
            .map(|(_, v)| *v)
            .collect::<Vec<_>>(),
        [1]
    );
}

#[test]
fn sync_read_decodes_the_status_block_of_three_servos() {
    let (pty, mut bus) = start();
    let servos = [(1, xm()), (2, xl()), (3, xm())];
    let values: Vec<_> = servos.iter().map(|&(id, t)| (id, t, 1)).collect();
    bus.sync_write_register("torque_enable", &values).unwrap();
    let goals = [(1, xm(), 2148), (2, xl(), 1948), (3, xm(), 2048)];
    bus.sync_write_register("goal_position", &goals).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let blocks = bus.sync_read_status(&servos).unwrap();
    let blocks: Vec<_> = blocks.into_iter().map(Result::unwrap).collect();
    let positions: Vec<_> = blocks.iter().map(|b| (b.id, b.position_ticks)).collect();
    assert_eq!(positions, [(1, 2148), (2, 1948), (3, 2048)]);
    for b in &blocks {
        assert!((b.input_voltage_v - 12.0).abs() < 1e-9, "{b:?}");
        assert_eq!(b.temperature_c, 35.0);
        assert!(!b.moving && !b.alert);
        assert_eq!(b.moving_status & 1, 1, "in position: {b:?}");
    }
    assert_eq!(blocks[0].load, LoadReading::CurrentMa(0.0));
    assert_eq!(blocks[1].load, LoadReading::LoadPercent(0.0));
    let core = pty.core();
    for id in [1, 2, 3] {
        assert_eq!(
            core.register_writes(id, "torque_enable").len(),
            1,
            "servo {id}"
        );
    }
    assert_eq!(core.register_writes(2, "goal_position")[0].1, 1948);
}

#[test]
fn a_moving_servo_reports_its_velocity() {
    let (_pty, mut bus) = start();
    bus.write_register(3, xm(), "operating_mode", 1).unwrap();
    bus.write_register(3, xm(), "torque_enable", 1).unwrap();
    bus.write_register(3, xm(), "goal_velocity", -100).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let block = bus
        .sync_read_status(&[(3, xm())])
        .unwrap()
        .remove(0)
        .unwrap();
    assert_eq!(block.velocity_raw, -100);
    let expected_rad_s = -100.0 * 0.229 * std::f64::consts::TAU / 60.0;
    assert!((block.velocity_rad_s - expected_rad_s).abs() < 1e-9);
    assert!(block.moving);
    assert!(block.position_ticks < 2048 - 200, "{block:?}");
}

#[test]
fn a_dropped_reply_is_a_timeout_naming_the_servo() {
    let (pty, mut bus) = start();
    fault(&pty, "2:drop-every=1");
    let err = bus.read_register(2, xl(), "present_position").unwrap_err();
    assert!(matches!(err, DynamixelError::Timeout { id: 2 }), "{err}");
    // In a sync read only that servo's entry fails.
    let results = bus
        .sync_read_status(&[(1, xm()), (2, xl()), (3, xm())])
        .unwrap();
    assert!(results[0].is_ok() && results[2].is_ok(), "{results:?}");
    assert_eq!(
        results[1].as_ref().unwrap_err().to_string(),
        "servo 2: no reply (timed out)"
    );
    // The write was still executed, as on a real bus where only the reply is lost; the
    // host cannot know that and reports the lost acknowledgement as a timeout.
    let err = bus.write_register(2, xl(), "led", 1).unwrap_err();
    assert!(matches!(err, DynamixelError::Timeout { id: 2 }), "{err}");
    assert_eq!(pty.core().register(pty.now_ns(), 2, "led").unwrap(), 1);
}

#[test]
fn a_bad_crc_is_a_crc_error_naming_the_servo() {
    let (pty, mut bus) = start();
    fault(&pty, "3:bad-crc-every=1");
    let err = bus.ping(3).unwrap_err();
    assert!(matches!(err, DynamixelError::BadCrc { id: 3, .. }), "{err}");
    assert!(
        err.to_string().starts_with("servo 3: reply has a bad crc"),
        "{err}"
    );
    assert!(bus.ping(1).is_ok());
}

#[test]
fn an_alert_shows_in_ping_status_and_register_70() {
    let (pty, mut bus) = start();
    bus.write_register(1, xm(), "torque_enable", 1).unwrap();
    fault(&pty, "1:hardware-error=0x20");
    assert!(bus.ping(1).unwrap().alert);
    assert_eq!(
        bus.read_register(1, xm(), "hardware_error_status").unwrap(),
        0x20
    );
    assert_eq!(bus.read_register(1, xm(), "torque_enable").unwrap(), 0);
    let block = bus
        .sync_read_status(&[(1, xm())])
        .unwrap()
        .remove(0)
        .unwrap();
    assert!(block.alert);
    bus.reboot(1).unwrap();
    assert_eq!(
        bus.read_register(1, xm(), "hardware_error_status").unwrap(),
        0
    );
    assert!(!bus.ping(1).unwrap().alert);
}

#[test]
fn short_status_packets_are_errors_not_panics_and_the_bus_recovers() {
    let (pty, mut bus) = start();
    for len in 0..4u8 {
        fault(&pty, &format!("2:short-status={len}"));
        let err = bus.ping(2).expect_err("a malformed reply is not a success");
        assert!(!err.is_timeout(), "LEN {len}: {err}");
        assert!(err.to_string().starts_with("servo 2: "), "LEN {len}: {err}");
        // These panicked inside dynamixel2's status read (LEN 2 and 3 an out-of-bounds
        // slice in every build, LEN 0 and 1 a subtraction overflow with overflow checks);
        // replies are read with our own decoder now, which names the length.
        assert!(
            matches!(&err, DynamixelError::Malformed { reason, .. }
                if reason.contains(&format!("has length {len}"))),
            "LEN {len}: {err}"
        );
        pty.core().set_faults(2, Default::default()).unwrap();
        assert_eq!(bus.ping(2).unwrap().model_number, 1060, "LEN {len}");
    }
    // Inside a sync read: the servo before it is read, the malformed one fails.
    fault(&pty, "2:short-status=2");
    let results = bus.sync_read_status(&[(1, xm()), (2, xl())]).unwrap();
    assert!(results[0].is_ok(), "{results:?}");
    assert!(
        matches!(results[1], Err(DynamixelError::Malformed { id: 2, .. })),
        "{results:?}"
    );
}

#[test]
fn a_slow_servo_times_out_and_a_disconnected_one_is_silent() {
    let (pty, mut bus) = start();
    // The default wait is the wire time + 34 ms (a ping reply, 14 bytes at 57600 bps: 2.4 ms).
    bus.set_reply_timeout(None);
    assert_eq!(
        bus.reply_timeout(3),
        Duration::from_nanos(2_430_555) + Duration::from_millis(34)
    );
    // Delays far beyond the waits, so that a test thread scheduled late cannot see the
    // reply in time after all.
    fault(&pty, "1:slow=300");
    assert!(bus.ping(1).unwrap_err().is_timeout());
    // Let the late reply pass: Protocol 2.0 has no sequence numbers, so a late reply that
    // arrives while the next instruction to the same servo waits is taken as its answer.
    std::thread::sleep(Duration::from_millis(400));
    bus.set_reply_timeout(Some(REPLY_TIMEOUT));
    fault(&pty, "1:slow=1000");
    assert!(bus.ping(1).unwrap_err().is_timeout());
    fault(&pty, "1:slow=0");
    std::thread::sleep(Duration::from_millis(1000)); // let the late reply pass
    assert!(bus.ping(1).is_ok());
    // A slow reply within the wait is fine.
    fault(&pty, "1:slow=50");
    assert!(bus.ping(1).is_ok());
    fault(&pty, "3:disconnect");
    assert!(bus.ping(3).unwrap_err().is_timeout());
    // A write to a disconnected servo times out (no acknowledgement) and changes nothing.
    let err = bus.write_register(3, xm(), "led", 1).unwrap_err();
    assert!(matches!(err, DynamixelError::Timeout { id: 3 }), "{err}");
    assert_eq!(pty.core().register(pty.now_ns(), 3, "led").unwrap(), 0);
}
