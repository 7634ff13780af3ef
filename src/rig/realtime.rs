//! Real-time mode for a thread that must keep a period on a busy PC: `SCHED_FIFO` (it runs
//! before every normal task the moment it is runnable) and every page of the process locked
//! in memory (`mlockall`: no page fault waits for the disk, as the code pages of a large
//! binary do when a build beside it fills the page cache). For a hardware run's loop
//! (`[bus] realtime`) and for `gaze emulate --realtime`, whose emulated servos must answer
//! within their reply time as real ones do.
//!
//! Both need privileges (root, `CAP_SYS_NICE` and `CAP_IPC_LOCK`, or an `rtprio` and
//! `memlock` limit): a refusal is an error that says how to get them. The policy applies to
//! the calling thread only; threads started after it inherit it, so a caller enters it
//! after starting the threads that should not run real-time.

/// The SCHED_FIFO priority: above every normal task and the kernel's default threaded
/// interrupts (50), below the watchdogs and migration (99).
pub const PRIORITY: libc::c_int = 50;

#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    #[error(
        "SCHED_FIFO priority {PRIORITY} refused ({source}): run gaze as root, give its user a \
         real-time priority limit (`USER - rtprio 50` in /etc/security/limits.conf, then log \
         in again) or the capabilities (sudo setcap cap_sys_nice,cap_ipc_lock+ep PATH-TO-GAZE)"
    )]
    Scheduler { source: std::io::Error },
    #[error(
        "mlockall refused ({source}): run gaze as root, raise its user's locked-memory limit \
         (`USER - memlock unlimited` in /etc/security/limits.conf) or grant CAP_IPC_LOCK"
    )]
    Lock { source: std::io::Error },
}

/// The calling thread to `policy` at `priority` (SCHED_OTHER and 0 to undo).
fn set_scheduler(policy: libc::c_int, priority: libc::c_int) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: reads one sched_param we own; pid 0 is this thread.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

fn lock_memory() -> Result<(), RealtimeError> {
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(RealtimeError::Lock {
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// Whether real-time mode would be granted: both tried, then undone (so that a refusal is
/// found before anything moves, and threads started later do not inherit it).
pub fn probe() -> Result<(), RealtimeError> {
    set_scheduler(libc::SCHED_FIFO, PRIORITY)
        .map_err(|source| RealtimeError::Scheduler { source })?;
    let _ = set_scheduler(libc::SCHED_OTHER, 0);
    lock_memory()?;
    // SAFETY: takes no arguments.
    unsafe { libc::munlockall() };
    Ok(())
}

/// The calling thread to SCHED_FIFO at [`PRIORITY`], all memory locked.
pub fn enter() -> Result<(), RealtimeError> {
    lock_memory()?;
    set_scheduler(libc::SCHED_FIFO, PRIORITY).map_err(|source| RealtimeError::Scheduler { source })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Granted or refused, the probe leaves the thread as it was: a normal task.
    #[test]
    fn the_probe_undoes_what_it_tried() {
        let outcome = probe();
        // SAFETY: pid 0 is this thread.
        let policy = unsafe { libc::sched_getscheduler(0) };
        assert_eq!(policy, libc::SCHED_OTHER, "{outcome:?}");
        if let Err(e) = outcome {
            let text = e.to_string();
            assert!(
                text.contains("refused") && text.contains("limits.conf"),
                "{text}"
            );
        }
    }
}
