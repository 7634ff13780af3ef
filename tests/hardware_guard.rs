//! The Dynamixel rig in-process, against the emulator on a pseudo-terminal: a panic inside
//! the shared loop still stops the servos (the safety guard's drop), and the measured base
//! leaving the rail's soft limits ends the run as a fault with the belt stopped, and the
//! port vanishing (the emulator's pty closed) is a port fault at the next tick, with no
//! claim that the safe stop reached anything; on a clock of the test's own, the loop sleeps
//! to absolute deadlines and counts the overrun a stall causes. What the servos saw is read from the
//! emulator's log.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use gaze::config::load_rail_experiment;
use gaze::controller::GazeState;
use gaze::experiment::RailExperiment;
use gaze::experiment::run::run_simulated;
use gaze::experiment::sink::{BeltCommand, CameraImage, FrameRecord, RunSink};
use gaze::record::RecordError;
use gaze::record::messages::{EventKind, ServoStatus};
use gaze::rig::emulator::Emulator;
use gaze::rig::emulator::pty::PtyEmulator;
use gaze::rig::hardware::{Clock, DynamixelRig, RealClock, RunControl};
use nalgebra::Vector3;

fn experiment() -> RailExperiment {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/rail-hardware-short.toml");
    load_rail_experiment(&path).unwrap()
}

fn start(exp: &RailExperiment) -> (PtyEmulator, DynamixelRig) {
    let bus = exp.profile.servo_bus.as_ref().unwrap();
    let pty = PtyEmulator::start(Emulator::from_servo_bus(bus).unwrap(), None).unwrap();
    let rig = DynamixelRig::connect(
        bus,
        pty.path(),
        &exp.profile,
        exp.controller.initial_angles_rad,
        RunControl {
            clock: Box::new(RealClock::new()),
            stop: Arc::new(AtomicBool::new(false)),
            emergency: None,
        },
    )
    .unwrap();
    (pty, rig)
}

/// Calls `at_tick` at the n-th control tick; keeps the events.
struct Probe<'a> {
    ticks: u32,
    n: u32,
    at_tick: &'a dyn Fn(),
    events: Vec<(EventKind, String)>,
}

impl RunSink for Probe<'_> {
    fn frame(&mut self, _: &FrameRecord<'_>) -> Result<(), RecordError> {
        Ok(())
    }
    fn image(&mut self, _: u64, _: &CameraImage<'_>) -> Result<(), RecordError> {
        Ok(())
    }
    fn imu(
        &mut self,
        _: u64,
        _: u64,
        _: &Vector3<f64>,
        _: &Vector3<f64>,
    ) -> Result<(), RecordError> {
        Ok(())
    }
    fn control(
        &mut self,
        _: u64,
        _: &[ServoStatus; 3],
        _: &BeltCommand,
    ) -> Result<(), RecordError> {
        self.ticks += 1;
        if self.ticks == self.n {
            (self.at_tick)();
        }
        Ok(())
    }
    fn state(
        &mut self,
        _: u64,
        _: &GazeState,
        _: &[f64; 2],
        _: &Vector3<f64>,
    ) -> Result<(), RecordError> {
        Ok(())
    }
    fn event(&mut self, _: u64, kind: EventKind, message: String) -> Result<(), RecordError> {
        self.events.push((kind, message));
        Ok(())
    }
}

/// Torque on after start-up, and the last Torque Enable write of every servo is 0 and the
/// belt's last Goal Velocity is 0.
fn assert_stopped(pty: &PtyEmulator) {
    let core = pty.core();
    for id in [1, 2, 3] {
        let torque = core.register_writes(id, "torque_enable");
        assert!(torque.iter().any(|w| w.1 == 1), "servo {id}: {torque:?}");
        assert_eq!(
            torque.last().map(|w| w.1),
            Some(0),
            "servo {id}: {torque:?}"
        );
    }
    let velocity = core.register_writes(3, "goal_velocity");
    assert!(velocity.iter().any(|w| w.1 != 0), "the belt moved");
    assert_eq!(velocity.last().map(|w| w.1), Some(0));
}

#[test]
fn a_panic_inside_the_loop_still_stops_the_servos() {
    let exp = experiment();
    let (pty, mut rig) = start(&exp);
    let torque_before = pty.core().register_writes(1, "torque_enable").len();
    let panicked = catch_unwind(AssertUnwindSafe(move || {
        let mut probe = Probe {
            ticks: 0,
            n: 30,
            at_tick: &|| panic!("a bug in the loop"),
            events: Vec::new(),
        };
        // The rig moves into the closure: unwinding drops it, and with it the guard. The
        // probe panics before the run can return; a run that returned anyway would make
        // `catch_unwind` return Ok, which the assertion below refuses.
        let _never = run_simulated(&exp, &mut rig, false, &mut probe, &mut |_| {});
    }));
    assert!(panicked.is_err());
    assert!(pty.core().register_writes(1, "torque_enable").len() > torque_before);
    assert_stopped(&pty);
}

#[test]
fn the_base_leaving_the_soft_limits_stops_the_belt() {
    let exp = experiment();
    let (pty, mut rig) = start(&exp);
    let rail = exp.profile.rail.unwrap();
    // Carry the cart past the far soft limit between two reads (as a slipped belt would
    // look to the encoder).
    let ticks_per_m =
        f64::from(rail.belt.ticks_per_rev) / (std::f64::consts::PI * rail.belt.pulley_diameter_m);
    let jump = || {
        let mut core = pty.core();
        let at = core.position_ticks(3).unwrap();
        core.set_position(3, at + (rail.rail_limits_m[1] + 0.1) * ticks_per_m)
            .unwrap();
    };
    let mut probe = Probe {
        ticks: 0,
        n: 30,
        at_tick: &jump,
        events: Vec::new(),
    };
    let summary = run_simulated(&exp, &mut rig, false, &mut probe, &mut |_| {}).unwrap();
    let fault = summary.fault.expect("a fault");
    assert!(fault.starts_with("rail: the base at 2."), "{fault}");
    assert!(
        fault.contains("left the soft limits [-0.05 m, 2.2 m]"),
        "{fault}"
    );
    assert!(summary.duration_s < 2.0, "{}", summary.duration_s);
    let faults: Vec<&String> = probe
        .events
        .iter()
        .filter(|(k, _)| *k == EventKind::Fault)
        .map(|(_, m)| m)
        .collect();
    assert_eq!(faults, [&fault]);
    // Stopped at the fault, before the rig is dropped, and the rig knows it reached them.
    assert_stopped(&pty);
    assert!(gaze::rig::Rig::stop_reached(&rig));
    drop(rig);
}

#[test]
fn the_port_vanishing_is_a_port_fault_and_the_stop_is_not_claimed() {
    use gaze::rig::Rig;
    let exp = experiment();
    let (pty, mut rig) = start(&exp);
    let path = pty.path().display().to_string();
    // Stopping the emulator closes the pseudo-terminal's master: the host's next write or
    // read is an i/o error, as with an unplugged adapter.
    let emulator = std::cell::RefCell::new(Some(pty));
    let vanish = || drop(emulator.borrow_mut().take());
    let mut probe = Probe {
        ticks: 0,
        n: 30,
        at_tick: &vanish,
        events: Vec::new(),
    };
    let summary = run_simulated(&exp, &mut rig, false, &mut probe, &mut |_| {}).unwrap();
    assert!(emulator.borrow().is_none(), "the port went at tick 30");
    let fault = summary.fault.expect("a fault");
    assert!(
        fault.starts_with(&format!("serial port {path}: ")),
        "{fault}"
    );
    assert!(fault.contains("Input/output error"), "{fault}");
    // At the next tick, not after `missed_replies` ticks of timeouts.
    assert!(
        (1.45..1.6).contains(&summary.duration_s),
        "{}",
        summary.duration_s
    );
    let faults: Vec<&String> = probe
        .events
        .iter()
        .filter(|(k, _)| *k == EventKind::Fault)
        .map(|(_, m)| m)
        .collect();
    assert_eq!(faults, [&fault]);
    // Nothing of the safe stop could go out, and the rig does not claim otherwise.
    assert!(!rig.stop_reached());
}

/// A clock of its own time: it moves only when the rig sleeps (to the deadline asked for)
/// or when the test stalls it (the machine busy elsewhere), and it keeps every deadline.
struct StallClock {
    now_ns: Arc<AtomicU64>,
    deadlines: Arc<Mutex<Vec<u64>>>,
}

impl Clock for StallClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }
    fn sleep_until(&self, t_ns: u64) {
        self.deadlines.lock().unwrap().push(t_ns);
        self.now_ns.fetch_max(t_ns, Ordering::SeqCst);
    }
}

/// The loop sleeps to absolute deadlines (epoch + t, on the 1 ms grid of the steps) and a
/// stall does not shift them: after a 130.4 ms stall at the 30th control tick the deadlines
/// are still on the grid, every step's deadline is asked for once, and the one tick that
/// began a whole period late is the run's one overrun (the next is 30.4 ms late: on
/// time enough). Time here is the clock's own, so nothing depends on the machine.
#[test]
fn the_loop_sleeps_to_absolute_deadlines_and_counts_the_overrun_a_stall_causes() {
    use gaze::rig::Rig;
    let mut exp = experiment();
    // On this clock the loop never really sleeps: its ticks go back to back against the
    // emulator's thread, which a build beside the tests starves (a run failed with "servo
    // 3 (belt): 3 replies in a row missed"). The replies are not what this test is about,
    // so it allows 10 misses of 200 ms; tests/hardware.rs keeps the shipped limits.
    let bus = exp.profile.servo_bus.as_mut().unwrap();
    bus.missed_replies = 10;
    bus.reply_timeout_ms = Some(200.0);
    let bus = exp.profile.servo_bus.as_ref().unwrap();
    let pty = PtyEmulator::start(Emulator::from_servo_bus(bus).unwrap(), None).unwrap();
    let now_ns = Arc::new(AtomicU64::new(1_000_000_000));
    let deadlines = Arc::new(Mutex::new(Vec::new()));
    let clock = StallClock {
        now_ns: Arc::clone(&now_ns),
        deadlines: Arc::clone(&deadlines),
    };
    let mut rig = DynamixelRig::connect(
        bus,
        pty.path(),
        &exp.profile,
        exp.controller.initial_angles_rad,
        RunControl {
            clock: Box::new(clock),
            stop: Arc::new(AtomicBool::new(false)),
            emergency: None,
        },
    )
    .unwrap();
    let stall = || {
        now_ns.fetch_add(130_400_000, Ordering::SeqCst);
    };
    let mut probe = Probe {
        ticks: 0,
        n: 30,
        at_tick: &stall,
        events: Vec::new(),
    };
    let summary = run_simulated(&exp, &mut rig, false, &mut probe, &mut |_| {}).unwrap();
    assert!(summary.fault.is_none(), "{:?}", summary.fault);
    let deadlines = deadlines.lock().unwrap().clone();
    let epoch = deadlines[0];
    assert!(deadlines.len() > 1000, "{}", deadlines.len());
    for (k, d) in deadlines.iter().enumerate() {
        assert_eq!(
            d - epoch,
            k as u64 * 1_000_000,
            "deadline {k}: off the grid of epoch + k ms"
        );
    }
    let jitter = rig.loop_period().unwrap();
    assert_eq!(jitter.overruns, 1, "{jitter:?}");
    // The stalled tick's period and the catch-up after it.
    assert!(jitter.max_ns >= 130_000_000, "{jitter:?}");
}
