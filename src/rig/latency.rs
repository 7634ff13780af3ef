//! The USB-serial adapter's latency timer: FTDI chips (the U2D2, most USB-RS485 sticks)
//! hold received bytes back for up to `latency_timer` ms (16 by default) before passing
//! them on, so each servo reply can arrive that much late — a third of a 20 Hz period for
//! a sync read of three servos. Dynamixel users set it to 1. The start-up check reads it
//! from sysfs (`<sys>/bus/usb-serial/devices/<ttyUSBn>/latency_timer`, the device name
//! being where the port path leads after its symlinks, e.g. a udev `/dev/serial/by-id/…`
//! link) and words the warning with the command that fixes it. A port with no such file
//! (a pseudo-terminal such as the emulator's, a built-in UART) has no latency timer to set:
//! no warning. The sysfs root is passed in, so tests use a fake one.

use std::path::{Path, PathBuf};

/// The real sysfs root.
pub const SYS_ROOT: &str = "/sys";
/// A latency timer above this delays replies (ms).
pub(crate) const MAX_LATENCY_MS: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    #[error("{path}: cannot resolve the serial port's device")]
    Resolve {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot read the USB-serial latency timer")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: the USB-serial latency timer reads {text:?}, not a number of ms")]
    Parse { path: PathBuf, text: String },
}

/// A port's latency timer as read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LatencyTimer {
    /// The device the port leads to (`ttyUSB0`).
    pub device: String,
    /// The sysfs file it was read from.
    pub file: PathBuf,
    pub ms: u32,
}

impl LatencyTimer {
    /// The warning for a timer above `MAX_LATENCY_MS`, with the command that sets it to 1
    /// (until the adapter is plugged in again).
    pub fn warning(&self, port: &Path) -> Option<String> {
        (self.ms > MAX_LATENCY_MS).then(|| {
            format!(
                "serial port {} ({}): the USB-serial latency timer is {} ms, so each servo \
                 reply can wait that long in the adapter (Dynamixel buses want {MAX_LATENCY_MS} \
                 ms); set it with: echo 1 | sudo tee {}",
                port.display(),
                self.device,
                self.ms,
                self.file.display()
            )
        })
    }
}

/// The device name `port` leads to after its symlinks (`/dev/serial/by-id/usb-FTDI…` →
/// `ttyUSB0`).
pub(crate) fn device_name(port: &Path) -> Result<String, LatencyError> {
    let resolved = std::fs::canonicalize(port).map_err(|source| LatencyError::Resolve {
        path: port.to_path_buf(),
        source,
    })?;
    Ok(resolved
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default())
}

/// The sysfs file of `device`'s latency timer under `sys_root`.
pub(crate) fn latency_timer_file(sys_root: &Path, device: &str) -> PathBuf {
    sys_root
        .join("bus/usb-serial/devices")
        .join(device)
        .join("latency_timer")
}

/// The file's text as ms (the kernel writes a decimal number and a newline).
pub(crate) fn parse_latency_timer(file: &Path, text: &str) -> Result<u32, LatencyError> {
    text.trim().parse().map_err(|_| LatencyError::Parse {
        path: file.to_path_buf(),
        text: text.chars().take(40).collect(),
    })
}

/// `port`'s latency timer, or `None` when it has none (not a USB-serial adapter).
pub fn read(sys_root: &Path, port: &Path) -> Result<Option<LatencyTimer>, LatencyError> {
    let device = device_name(port)?;
    let file = latency_timer_file(sys_root, &device);
    let text = match std::fs::read_to_string(&file) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(LatencyError::Read { path: file, source }),
    };
    let ms = parse_latency_timer(&file, &text)?;
    Ok(Some(LatencyTimer { device, file, ms }))
}

/// The start-up check: a warning for a slow latency timer, else nothing.
pub fn check(sys_root: &Path, port: &Path) -> Result<Option<String>, LatencyError> {
    Ok(read(sys_root, port)?.and_then(|t| t.warning(port)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fake /dev with `ttyUSB0` and a udev-style link to it, and a fake sysfs root whose
    /// adapter has `latency` in its file (none when `None`).
    fn fake(latency: Option<&str>) -> (tempfile::TempDir, PathBuf, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let dev = dir.path().join("dev");
        std::fs::create_dir_all(dev.join("serial/by-id")).unwrap();
        std::fs::write(dev.join("ttyUSB0"), b"").unwrap();
        let link = dev.join("serial/by-id/usb-FTDI_USB__-__Serial_Converter-if00-port0");
        std::os::unix::fs::symlink("../../ttyUSB0", &link).unwrap();
        let sys = dir.path().join("sys");
        if let Some(text) = latency {
            let adapter = sys.join("bus/usb-serial/devices/ttyUSB0");
            std::fs::create_dir_all(&adapter).unwrap();
            std::fs::write(adapter.join("latency_timer"), text).unwrap();
        }
        (dir, link, sys)
    }

    #[test]
    fn the_port_link_resolves_to_its_device_and_the_default_16_ms_is_a_warning() {
        let (_dir, link, sys) = fake(Some("16\n"));
        assert_eq!(device_name(&link).unwrap(), "ttyUSB0");
        let timer = read(&sys, &link).unwrap().expect("an adapter");
        assert_eq!(timer.device, "ttyUSB0");
        assert_eq!(timer.ms, 16);
        assert_eq!(
            timer.file,
            sys.join("bus/usb-serial/devices/ttyUSB0/latency_timer")
        );
        let warning = check(&sys, &link).unwrap().expect("a warning");
        assert!(warning.contains("latency timer is 16 ms"), "{warning}");
        assert!(
            warning.ends_with(&format!(
                "echo 1 | sudo tee {}/bus/usb-serial/devices/ttyUSB0/latency_timer",
                sys.display()
            )),
            "{warning}"
        );
    }

    #[test]
    fn one_ms_is_quiet_and_a_port_without_the_file_says_nothing() {
        let (_dir, link, sys) = fake(Some("1\n"));
        assert_eq!(read(&sys, &link).unwrap().map(|t| t.ms), Some(1));
        assert_eq!(check(&sys, &link).unwrap(), None);
        // A pseudo-terminal (the emulator's): no usb-serial entry at all.
        let (_dir, link, sys) = fake(None);
        assert_eq!(read(&sys, &link).unwrap(), None);
        assert_eq!(check(&sys, &link).unwrap(), None);
    }

    #[test]
    fn unreadable_text_and_a_missing_port_are_errors_naming_the_file() {
        let (_dir, link, sys) = fake(Some("sixteen\n"));
        let e = read(&sys, &link).unwrap_err().to_string();
        assert!(e.contains("latency_timer") && e.contains("sixteen"), "{e}");
        let gone = sys.join("no-such-port");
        let e = read(&sys, &gone).unwrap_err().to_string();
        assert!(e.contains("no-such-port"), "{e}");
        assert_eq!(parse_latency_timer(Path::new("f"), " 2 \n").unwrap(), 2);
    }
}
