//! Serves an [`Emulator`] on a pseudo-terminal, so that host programs open it as they would
//! open a USB-serial adapter (`/dev/ttyUSB0`): by path, at any baud rate (a pty ignores it).
//!
//! One thread reads the master side, hands the bytes and the time since start to the core,
//! and writes the replies back, sleeping each reply's fault delay first; when stopped, it
//! handles what is still buffered (without replying) so the report holds it. The time is
//! CLOCK_MONOTONIC (ns since [`PtyEmulator::origin_monotonic_ns`], the only clock of the
//! emulator): on Linux that clock is one for the whole system, so another process (a test,
//! the host) can put its own readings of it on the emulator's time line. The thread also
//! holds the slave side open, so that the master does not see end-of-file while no host is
//! connected and a host may close and reopen the port. An optional symlink (`--port-link`)
//! gives the slave a stable path; it is removed when the emulator stops.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

use super::{Emulator, EmulatorError};

/// How long one read of the master waits before checking for a stop request.
const POLL: Duration = Duration::from_millis(5);

/// An emulator running on a pseudo-terminal. Dropping it stops the thread and removes
/// the link.
#[derive(Debug)]
pub struct PtyEmulator {
    core: Arc<Mutex<Emulator>>,
    device: PathBuf,
    link: Option<PathBuf>,
    /// CLOCK_MONOTONIC at the emulator's time 0, ns.
    origin_ns: u64,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), EmulatorError>>>,
}

impl PtyEmulator {
    /// Opens a pty pair, links `link` (if given) to the slave, and starts serving.
    /// An existing symlink at `link` is replaced; any other file there is an error.
    pub fn start(emulator: Emulator, link: Option<&Path>) -> Result<PtyEmulator, EmulatorError> {
        let (mut master, slave) =
            TTYPort::pair().map_err(|source| EmulatorError::Pty { source })?;
        master
            .set_timeout(POLL)
            .map_err(|source| EmulatorError::Pty { source })?;
        let device = PathBuf::from(slave.name().ok_or_else(|| EmulatorError::Link {
            path: String::new(),
            reason: "the pseudo-terminal has no name".to_string(),
        })?);
        let link = match link {
            Some(path) => {
                make_link(&device, path)?;
                Some(path.to_path_buf())
            }
            None => None,
        };
        let core = Arc::new(Mutex::new(emulator));
        let stop = Arc::new(AtomicBool::new(false));
        let origin_ns = monotonic_ns();
        let thread = {
            let core = Arc::clone(&core);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("dynamixel-emulator".to_string())
                .spawn(move || serve(&mut master, slave, &core, &stop, origin_ns))
                .map_err(|source| EmulatorError::Io { source })?
        };
        Ok(PtyEmulator {
            core,
            device,
            link,
            origin_ns,
            stop,
            thread: Some(thread),
        })
    }

    /// The path hosts should open: the link if there is one, else the pty device.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.device)
    }

    /// The pty slave device (`/dev/pts/N`).
    pub fn device(&self) -> &Path {
        &self.device
    }

    /// The emulator's clock: ns since it started.
    pub fn now_ns(&self) -> u64 {
        monotonic_ns().saturating_sub(self.origin_ns)
    }

    /// CLOCK_MONOTONIC at the emulator's time 0, ns: emulator times plus this are that
    /// clock's readings, comparable with any other process's on the same machine.
    pub fn origin_monotonic_ns(&self) -> u64 {
        self.origin_ns
    }

    /// Locks the core, for inspection (the log) or changes (faults) while it runs.
    pub fn core(&self) -> MutexGuard<'_, Emulator> {
        // A panic in the serving thread poisons the lock; the state is still readable.
        self.core.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Whether the serving thread is still running.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops serving, removes the link, and reports how the thread ended.
    pub fn stop(mut self) -> Result<(), EmulatorError> {
        self.shutdown()
    }

    /// As [`PtyEmulator::stop`], keeping the core to be read: its log then holds every
    /// instruction the host sent before the stop (the thread handles what was buffered).
    pub fn halt(&mut self) -> Result<(), EmulatorError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), EmulatorError> {
        self.stop.store(true, Ordering::SeqCst);
        let result = match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(EmulatorError::Io {
                    source: std::io::Error::other("the emulator thread panicked"),
                })
            }),
            None => Ok(()),
        };
        if let Some(link) = self.link.take() {
            // Only our own link: someone may have replaced it meanwhile.
            if std::fs::read_link(&link).is_ok_and(|target| target == self.device) {
                let _ = std::fs::remove_file(&link);
            }
        }
        result
    }
}

impl Drop for PtyEmulator {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

fn make_link(device: &Path, link: &Path) -> Result<(), EmulatorError> {
    let err = |reason: String| EmulatorError::Link {
        path: link.display().to_string(),
        reason,
    };
    match std::fs::symlink_metadata(link) {
        Ok(meta) if meta.file_type().is_symlink() => std::fs::remove_file(link)
            .map_err(|e| err(format!("cannot replace the old link: {e}")))?,
        Ok(_) => {
            return Err(err(
                "exists and is not a symlink; refusing to replace it".to_string()
            ));
        }
        Err(_) => {}
    }
    std::os::unix::fs::symlink(device, link).map_err(|e| err(format!("cannot create: {e}")))
}

fn serve(
    master: &mut TTYPort,
    _slave: TTYPort,
    core: &Mutex<Emulator>,
    stop: &AtomicBool,
    origin_ns: u64,
) -> Result<(), EmulatorError> {
    let mut buf = [0u8; 1024];
    while !stop.load(Ordering::SeqCst) {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(source) => return Err(EmulatorError::Io { source }),
        };
        if n == 0 {
            continue;
        }
        let now_ns = monotonic_ns().saturating_sub(origin_ns);
        let replies = core
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .handle(now_ns, &buf[..n]);
        for reply in replies {
            if reply.delay_ns > 0 {
                std::thread::sleep(Duration::from_nanos(reply.delay_ns));
            }
            master
                .write_all(&reply.bytes)
                .map_err(|source| EmulatorError::Io { source })?;
        }
    }
    // What the host sent before the stop is still handled, unanswered (the host is done):
    // a host that wrote its last instructions — a stop — while a slow reply was being
    // served, and exited, is reported with them.
    while let Ok(n @ 1..) = master.read(&mut buf) {
        let now_ns = monotonic_ns().saturating_sub(origin_ns);
        core.lock()
            .unwrap_or_else(|p| p.into_inner())
            .handle(now_ns, &buf[..n]);
    }
    Ok(())
}

/// CLOCK_MONOTONIC, ns (what `Instant` reads on Linux, but as a number another process can
/// compare with its own reading).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec, which we own.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    assert_eq!(rc, 0, "CLOCK_MONOTONIC is always there on Linux");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
