//! A child process and its pidfd (`pidfd_open(2)`, Linux 5.3): the descriptor becomes
//! readable when the process ends, so a WaitSet sees a death at once (research/iceoryx2.md
//! §4 measured 0.21 ms after SIGKILL), without polling and without the pid-reuse race of
//! `kill(pid, 0)`. The pidfd is opened right after `fork`/`exec`; the pid cannot be reused
//! before it is reaped, and only this [`Child`] reaps it.

use super::IpcError;
use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};
use std::os::unix::process::ExitStatusExt;
use std::process::Command;
use std::time::{Duration, Instant};

/// How a process ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitReport {
    /// `exit(code)`.
    Exited(i32),
    /// Killed by a signal (`kill -9`: 9).
    Signaled(i32),
    /// A process that is not this one's child ([`Child::attach`]: a node started by
    /// hand or by systemd) has ended; only its parent learns how.
    Ended,
}

impl ExitReport {
    /// Exit status 0; for a process that is not a child, that it has ended (its `Done`
    /// says whether it finished its run).
    pub fn success(&self) -> bool {
        matches!(self, Self::Exited(0) | Self::Ended)
    }

    fn of(s: std::process::ExitStatus) -> Self {
        match (s.code(), s.signal()) {
            (Some(c), _) => Self::Exited(c),
            (None, Some(sig)) => Self::Signaled(sig),
            // neither: not possible on Linux for a reaped child; report it as a failure
            (None, None) => Self::Exited(-1),
        }
    }
}

impl std::fmt::Display for ExitReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Exited(c) => write!(f, "exited with status {c}"),
            Self::Ended => write!(
                f,
                "ended (not started by the launcher: its exit status is its parent's)"
            ),
            Self::Signaled(s) => {
                let name = match *s {
                    libc::SIGKILL => " (SIGKILL)",
                    libc::SIGTERM => " (SIGTERM)",
                    libc::SIGSEGV => " (SIGSEGV)",
                    libc::SIGABRT => " (SIGABRT)",
                    libc::SIGBUS => " (SIGBUS: /dev/shm full?)",
                    libc::SIGINT => " (SIGINT)",
                    _ => "",
                };
                write!(f, "was killed by signal {s}{name}")
            }
        }
    }
}

/// A pidfd, attachable to an iceoryx2 WaitSet (readable once the process has ended).
#[derive(Debug)]
pub struct PidFd(FileDescriptor);

impl PidFd {
    /// `pidfd_open(pid, 0)`.
    pub fn open(pid: u32) -> Result<Self, IpcError> {
        let io = |source| IpcError::Io {
            path: format!("pidfd_open({pid})").into(),
            source,
        };
        let pid = libc::pid_t::try_from(pid)
            .map_err(|_| io(std::io::Error::from(std::io::ErrorKind::InvalidInput)))?;
        // SAFETY: a plain system call with integer arguments; the result is checked.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        if fd < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        let fd = i32::try_from(fd).map_err(|_| io(std::io::ErrorKind::InvalidData.into()))?;
        FileDescriptor::new(fd)
            .map(Self)
            .ok_or_else(|| io(std::io::ErrorKind::InvalidData.into()))
    }
}

impl PidFd {
    /// Whether the process has ended (the pidfd is readable), without waiting.
    pub fn has_ended(&self) -> bool {
        let mut p = libc::pollfd {
            // SAFETY: the descriptor is only polled, never closed here.
            fd: unsafe { self.0.native_handle() },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, no wait.
        let n = unsafe { libc::poll(&mut p, 1, 0) };
        n > 0 && p.revents & libc::POLLIN != 0
    }
}

impl FileDescriptorBased for PidFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for PidFd {}

/// A spawned child process, supervised through its pidfd. Dropping a child that still
/// runs kills it (SIGKILL) and reaps it: no orphans, no zombies.
pub struct Child {
    /// `None`: a process this one did not start ([`Child::attach`]).
    child: Option<std::process::Child>,
    pid: u32,
    pidfd: PidFd,
    status: Option<ExitReport>,
}

impl Child {
    /// Spawns `cmd` and opens its pidfd.
    pub fn spawn(cmd: &mut Command) -> Result<Self, IpcError> {
        let child = cmd.spawn().map_err(|source| IpcError::Io {
            path: cmd.get_program().into(),
            source,
        })?;
        Self::supervise(child)
    }

    /// Supervises a child spawned elsewhere (its pipes stay usable).
    pub fn supervise(mut child: std::process::Child) -> Result<Self, IpcError> {
        match PidFd::open(child.id()) {
            Ok(pidfd) => Ok(Self {
                pid: child.id(),
                child: Some(child),
                pidfd,
                status: None,
            }),
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                Err(e)
            }
        }
    }

    /// Supervises process `pid`, which this one did not start (a node started by hand
    /// or by systemd that announced itself): its death is seen through its pidfd like a
    /// child's, its exit status is not known ([`ExitReport::Ended`]).
    pub fn attach(pid: u32) -> Result<Self, IpcError> {
        Ok(Self {
            child: None,
            pid,
            pidfd: PidFd::open(pid)?,
            status: None,
        })
    }

    pub fn pid(&self) -> u32 {
        self.pid
    }

    pub fn pidfd(&self) -> &PidFd {
        &self.pidfd
    }

    /// The standard library's handle (stdin / stdout pipes). Panics for an attached
    /// process (it has none).
    pub fn process(&mut self) -> &mut std::process::Child {
        self.child
            .as_mut()
            .expect("an attached process has no std::process::Child")
    }

    /// Whether the pidfd is readable: the process has ended.
    fn pidfd_ready(&self, ms: i32) -> bool {
        let mut p = libc::pollfd {
            // SAFETY: the descriptor is owned by `self.pidfd` and open.
            fd: unsafe { self.pidfd.0.native_handle() },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut p, 1, ms) > 0 && p.revents & libc::POLLIN != 0 }
    }

    /// How the child ended, if it has (reaps it; never blocks).
    pub fn try_status(&mut self) -> Result<Option<ExitReport>, IpcError> {
        if self.status.is_none() {
            let pid = self.pid;
            match self.child.as_mut() {
                Some(c) => {
                    let s = c.try_wait().map_err(|source| IpcError::Io {
                        path: format!("waitpid({pid})").into(),
                        source,
                    })?;
                    self.status = s.map(ExitReport::of);
                }
                None => {
                    if self.pidfd_ready(0) {
                        self.status = Some(ExitReport::Ended);
                    }
                }
            }
        }
        Ok(self.status)
    }

    /// Waits up to `timeout` for the child to end (sleeping on its pidfd); `None`: it
    /// still runs.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<Option<ExitReport>, IpcError> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_status()? {
                return Ok(Some(s));
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let ms = i32::try_from(left.as_millis().max(1)).unwrap_or(i32::MAX);
            // only a wake-up: the status is read at the top of the loop
            self.pidfd_ready(ms);
        }
    }

    /// Sends `signal` (e.g. `libc::SIGKILL`, `libc::SIGSTOP`) through the pidfd (never to
    /// a reused pid). A child that has already ended is not an error.
    pub fn signal(&mut self, signal: i32) -> Result<(), IpcError> {
        if self.try_status()?.is_some() {
            return Ok(());
        }
        // SAFETY: pidfd_send_signal with a valid pidfd, no siginfo, flags 0.
        let r = unsafe {
            libc::syscall(
                libc::SYS_pidfd_send_signal,
                self.pidfd.0.native_handle(),
                signal,
                std::ptr::null::<libc::siginfo_t>(),
                0,
            )
        };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::ESRCH) {
                return Err(IpcError::Io {
                    path: format!("pidfd_send_signal({}, {signal})", self.pid()).into(),
                    source: e,
                });
            }
        }
        Ok(())
    }

    /// SIGKILL and reap (an attached process: SIGKILL and wait for its pidfd).
    pub fn kill(&mut self) -> Result<ExitReport, IpcError> {
        self.signal(libc::SIGKILL)?;
        let pid = self.pid;
        let s = match self.child.as_mut() {
            Some(c) => ExitReport::of(c.wait().map_err(|source| IpcError::Io {
                path: format!("waitpid({pid})").into(),
                source,
            })?),
            None => {
                self.pidfd_ready(5000);
                ExitReport::Signaled(libc::SIGKILL)
            }
        };
        let s = *self.status.get_or_insert(s);
        Ok(s)
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.status.is_none() {
            let _ = self.kill();
        }
    }
}
