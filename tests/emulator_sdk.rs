//! Acceptance: the emulator speaks real Protocol 2.0. `gaze emulate` (the binary) serves
//! the servos of `profiles/rail-hardware.toml` on a pseudo-terminal linked into a temporary
//! directory, and the official ROBOTIS SDK (PyPI `dynamixel-sdk`, pinned in
//! `scripts/python-venv.sh`; `tests/dxl_sdk_check.py`, run with `GAZE_PYTHON`) pings,
//! reads, writes, sync-writes, sync-reads and reboots them. Both processes are stopped by
//! PID: the emulator with SIGTERM, so that it removes its link and prints its report.

mod common;

use std::process::{Command, Stdio};

use common::{Lines, READY, Running, python, root, stderr};

#[test]
fn the_robotis_sdk_pings_reads_and_writes_the_emulator() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyDXL");
    let profile = root().join("profiles/rail-hardware.toml");
    let mut cmd = Command::new(common::binary());
    cmd.args(["emulate", "--json", "--realtime", "--profile"])
        .arg(&profile)
        .arg("--port-link")
        .arg(&link)
        .current_dir(dir.path())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let what = common::command_line(&cmd);
    let mut child = common::spawn(&mut cmd);
    let mut lines = Lines::new(child.stderr.take().unwrap(), &what);
    let mut running = Running(Some(child));
    let ready = lines
        .next_within(READY)
        .unwrap_or_else(|| panic!("{what}: its output ended before a ready line"));
    assert!(
        ready.contains(
            "gaze: emulating pan 1 (XM430-W350), tilt 2 (XL430-W250), belt 3 (XM430-W350)"
        ),
        "{ready}"
    );
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );

    let o = common::output(
        Command::new(python())
            .arg(root().join("tests/dxl_sdk_check.py"))
            .arg(&link)
            .args(["1000000", "1", "2", "3"]),
    );
    assert!(o.status.success(), "the sdk script failed:\n{}", stderr(&o));
    let sdk: serde_json::Value = serde_json::from_slice(&o.stdout).expect("the script prints JSON");
    assert_eq!(sdk["errors"], serde_json::json!([]), "{sdk:#}");
    assert_eq!(sdk["sdk_version"], "4.1.0");
    // Model numbers: XM430-W350 1020, XL430-W250 1060.
    for (id, model, firmware) in [("1", 1020, 48), ("2", 1060, 46), ("3", 1020, 48)] {
        assert_eq!(sdk["ping"][id]["model_number"], model, "{sdk:#}");
        assert_eq!(sdk["ping"][id]["firmware_version"], firmware, "{sdk:#}");
    }
    // The servos start at the profile's zero offsets.
    assert_eq!(
        sdk["present_position"],
        serde_json::json!({"1": 2048, "2": 2048, "3": 0})
    );
    assert_eq!(sdk["goal_position_written"], 2548);
    assert_eq!(sdk["goal_position_read"], 2548);
    assert_eq!(sdk["present_position_after_move"], 2548);
    assert_eq!(
        sdk["eeprom_write_with_torque_on"]["comm"],
        "[TxRxResult] Communication success!"
    );
    assert_eq!(
        sdk["eeprom_write_with_torque_on"]["error"], 7,
        "access error"
    );
    assert_eq!(sdk["sync_read_positions"], sdk["sync_goals"], "{sdk:#}");
    assert_eq!(
        sdk["sync_goals"],
        serde_json::json!({"1": 1000, "2": 1300, "3": 1600})
    );
    assert_eq!(sdk["torque_after_reboot"], 0);
    assert_eq!(
        sdk["broadcast_ping"],
        serde_json::json!({"1": 1020, "2": 1060, "3": 1020})
    );

    // SIGTERM by PID: the emulator stops cleanly, removes its link, reports the traffic.
    let child = running.0.take().unwrap();
    let pid = child.id() as libc::pid_t;
    // SAFETY: signalling our own child by its PID.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let o = common::finish_within(child, &what, common::EMULATOR_STOP);
    assert!(
        o.status.success(),
        "{}: {:?}",
        o.status,
        lines.rest_within(common::EMULATOR_STOP)
    );
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("a JSON report");
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "the link is removed"
    );
    let servo = |id: u64| common::emulated_servo(&report, id);
    let pan = servo(1);
    // Torque on, goal, the refused EEPROM write, sync torque and goal.
    assert_eq!(pan["writes"], 5, "{report:#}");
    assert_eq!(pan["refused_writes"], 1, "{report:#}");
    assert_eq!(pan["reboots"], 1);
    assert_eq!(pan["pings"], 2, "one ping and the broadcast ping");
    let torque: Vec<i64> = pan["torque_enable_writes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w[1].as_i64().unwrap())
        .collect();
    assert_eq!(torque, [1, 1], "the write and the sync write: {report:#}");
    for id in [2, 3] {
        assert_eq!(servo(id)["writes"], 2, "{report:#}");
        assert_eq!(servo(id)["replies_dropped"], 0);
    }
}

#[test]
fn emulate_refuses_bad_input_with_exit_code_2() {
    let root = root();
    let hardware = root.join("profiles/rail-hardware.toml");
    let hardware = hardware.to_str().unwrap();
    let simulated = root.join("profiles/vi-sensor-rail.toml");
    for (args, message) in [
        (
            vec!["emulate", "--profile", simulated.to_str().unwrap()],
            "the profile names no servos",
        ),
        (
            vec!["emulate", "--profile", hardware, "--fault", "9:disconnect"],
            "--fault 9:disconnect: no servo with id 9 on the emulated bus",
        ),
        (
            vec!["emulate", "--profile", hardware, "--fault", "1:melt"],
            "unknown fault",
        ),
        (
            vec!["emulate", "--profile", hardware, "--baud", "12345"],
            "--baud 12345: baud rate 12345 is not one a dynamixel selects",
        ),
    ] {
        let o = common::gaze(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{args:?}: {}", stderr(&o));
    }
}
