//! Process helpers for the two-process run: a child guard that never leaves an
//! orphaned sim behind by accident, and one Ctrl-C / SIGTERM stop flag per process.
//!
//! The guard stops its child on drop (SIGTERM, then SIGKILL after a grace period).
//! A trainer that is SIGKILLed runs no destructors, so its sim keeps running, as the
//! fault model wants (robots keep driving with their last policy); a restarted
//! trainer finds it with [`crate::iox2::side_running`] and attaches instead of
//! spawning a second one.

use std::ffi::OsStr;
use std::io;
use std::path::Path;
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// How long [`ChildGuard`] waits after SIGTERM before it sends SIGKILL.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(5);

/// Owns a child process and stops it when dropped.
pub struct ChildGuard {
    child: Option<Child>,
    grace: Duration,
}

impl ChildGuard {
    /// Guards an already spawned child.
    pub fn new(child: Child) -> Self {
        ChildGuard {
            child: Some(child),
            grace: DEFAULT_GRACE,
        }
    }

    /// Sets how long `terminate` and drop wait for a clean exit before SIGKILL.
    pub fn with_grace(mut self, grace: Duration) -> Self {
        self.grace = grace;
        self
    }

    /// The child's process id (0 once it was reaped).
    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    /// The exit status if the child has exited (non-blocking).
    pub fn try_wait(&mut self) -> io::Result<Option<ExitStatus>> {
        match self.child.as_mut() {
            Some(c) => c.try_wait(),
            None => Ok(None),
        }
    }

    /// Waits for the child to exit on its own.
    pub fn wait(&mut self) -> io::Result<ExitStatus> {
        match self.child.take() {
            Some(mut c) => c.wait(),
            None => Err(io::Error::other("child already reaped")),
        }
    }

    /// Sends `signal` (e.g. `libc::SIGKILL`) to the child.
    pub fn signal(&self, signal: i32) -> io::Result<()> {
        let pid = self.id();
        if pid == 0 {
            return Ok(());
        }
        // SAFETY: kill(2) with a pid we spawned and have not reaped yet.
        if unsafe { libc::kill(pid as libc::pid_t, signal) } == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    /// Asks the child to stop (SIGTERM), waits up to the grace period, then SIGKILLs it.
    /// Returns its exit status.
    pub fn terminate(&mut self) -> io::Result<ExitStatus> {
        let Some(mut child) = self.child.take() else {
            return Err(io::Error::other("child already reaped"));
        };
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        // SAFETY: as in `signal`.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let start = Instant::now();
        while start.elapsed() < self.grace {
            if let Some(status) = child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        child.kill()?;
        child.wait()
    }

    /// Gives up ownership: the child keeps running after the guard is gone.
    pub fn detach(mut self) -> Option<Child> {
        self.child.take()
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.child.is_some() {
            let _ = self.terminate();
        }
    }
}

/// Spawns `bin args...` (e.g. the sim-host binary with `serve ...`) with inherited
/// stdio, guarded. The child is in our process group, so a terminal Ctrl-C
/// reaches both processes at once.
pub fn spawn_sim<S: AsRef<OsStr>>(bin: &Path, args: &[S]) -> io::Result<ChildGuard> {
    let child = Command::new(bin).args(args).spawn().map_err(|e| {
        io::Error::new(
            e.kind(),
            format!("could not start the sim process {}: {e}", bin.display()),
        )
    })?;
    Ok(ChildGuard::new(child))
}

/// Set once SIGINT (Ctrl-C), SIGTERM or SIGHUP arrived. Loops poll
/// [`StopFlag::is_set`] and wind down: checkpoint, metrics, exit.
#[derive(Clone)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    /// Sets the flag by hand (tests, or "stop" from elsewhere in the program).
    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst)
    }
}

/// The process-wide stop flag; the first call installs the signal handler.
/// A second signal while the flag is already set exits at once with status 130,
/// so a hung shutdown can still be interrupted.
pub fn stop_flag() -> Result<StopFlag, String> {
    static FLAG: OnceLock<Result<StopFlag, String>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = StopFlag(Arc::new(AtomicBool::new(false)));
        let f = flag.clone();
        ctrlc::set_handler(move || {
            if f.0.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        })
        .map_err(|e| format!("could not install the Ctrl-C/SIGTERM handler: {e}"))?;
        Ok(flag)
    })
    .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guard_kills_its_child_on_drop() {
        let guard = ChildGuard::new(Command::new("sleep").arg("30").spawn().unwrap())
            .with_grace(Duration::from_millis(500));
        let pid = guard.id() as libc::pid_t;
        // SAFETY: signal 0 only checks that the process exists.
        assert_eq!(unsafe { libc::kill(pid, 0) }, 0);
        let t = Instant::now();
        drop(guard);
        assert!(t.elapsed() < Duration::from_secs(3));
        // Reaped, so the pid no longer names our child.
        assert_ne!(unsafe { libc::kill(pid, 0) }, 0);
    }

    #[test]
    fn terminate_reports_the_exit_and_sigkill_is_available() {
        let mut g = ChildGuard::new(Command::new("sleep").arg("30").spawn().unwrap());
        let status = g.terminate().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGTERM));
        let g2 = ChildGuard::new(Command::new("sleep").arg("30").spawn().unwrap());
        g2.signal(libc::SIGKILL).unwrap();
        let mut g2 = g2;
        assert_eq!(g2.wait().unwrap().signal(), Some(libc::SIGKILL));
    }

    #[test]
    fn stop_flag_is_shared_and_settable() {
        let a = stop_flag().unwrap();
        let b = stop_flag().unwrap();
        assert!(!a.is_set());
        b.set();
        assert!(a.is_set());
    }
}
