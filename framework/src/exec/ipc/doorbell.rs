//! Wake-ups between the processes of a run that cannot be lost: one futex word per
//! worker in a shared-memory file of the domain (`/dev/shm/<prefix>dart_doorbells`,
//! removed with the domain's other files).
//!
//! # Why not iceoryx2's events
//!
//! iceoryx2 0.10's event (`iceoryx2-cal` `event/common.rs`: a counting bit set, a unix
//! datagram socket, and a `notification_state` word IDLE / PENDING / NOTIFIED) loses a
//! wake-up when a notifier is preempted between its socket send and its final
//! `PENDING -> NOTIFIED` compare-and-swap:
//!
//! ```text
//! listener L (woken)            notifier A                      notifier B (later)
//! store IDLE
//!                               IDLE -> PENDING, send datagram
//! empty the socket, drain bits  (preempted)
//! next wait: state is PENDING,
//!   not NOTIFIED: block on the
//!   socket (empty)
//!                               PENDING -> NOTIFIED
//!                                                               set bit; state NOTIFIED:
//!                                                               skip the send
//! ... L sleeps with B's bit set until its timeout
//! ```
//!
//! On a loaded machine a preemption at that point happens: the two-worker lockstep test
//! of `framework/tests/ipc.rs` once sat 30 s (its wait bound) with both workers asleep,
//! each waiting for the other's progress, and a `dart launch --lockstep` run lost half a
//! second (its nap) each time.
//!
//! # The doorbell
//!
//! An event count: a waiter reads its bell ([`Doorbells::seen`]) *before* it looks at
//! what it waits for (the others' progress, the coordinator's messages); when there is
//! nothing to do it calls [`Doorbells::wait`] with that value, which sleeps in
//! `FUTEX_WAIT` only while the bell still holds it (the kernel compares and sleeps
//! atomically). A notifier makes its news visible first (progress, message), then
//! [`Doorbells::ring`]s: an increment and a `FUTEX_WAKE`. A ring after the waiter's read
//! either changes the word before the kernel's comparison (the wait returns at once) or
//! wakes the sleeper: no wake-up is lost, whatever the scheduling.
//!
//! Beside each bell a second word counts its sleepers: a waiter increments it before
//! its last look at the bell and decrements it after the `FUTEX_WAIT`; a ringer makes the
//! `FUTEX_WAKE` system call only when it reads a sleeper after its increment. Both are
//! sequentially consistent, so either the ringer sees the waiter's count or the waiter
//! sees the ringer's increment (and does not sleep): skipping the call loses nothing,
//! and a ring of a bell nobody sleeps on is two atomic operations.

use super::IpcError;
use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// The doorbells of a domain: one per worker.
pub struct Doorbells {
    base: *mut AtomicU32,
    count: usize,
    map_len: usize,
    _file: File,
}

// SAFETY: the mapping holds only atomics, shared by design; the pointer stays valid
// until drop.
unsafe impl Send for Doorbells {}
// SAFETY: as above: every access is an atomic operation or a futex call.
unsafe impl Sync for Doorbells {}

fn path(prefix: &str) -> PathBuf {
    PathBuf::from(format!("{}/{prefix}dart_doorbells", super::files::DEV_SHM))
}

impl Doorbells {
    /// Creates the doorbells of `count` workers in domain `prefix` (the coordinator).
    pub fn create(prefix: &str, count: usize) -> Result<Self, IpcError> {
        use std::os::unix::fs::OpenOptionsExt;
        let p = path(prefix);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&p)
            .map_err(|source| IpcError::Io {
                path: p.clone(),
                source,
            })?;
        file.set_len((count.max(1) * 8) as u64)
            .map_err(|source| IpcError::Io {
                path: p.clone(),
                source,
            })?;
        Self::map(file, p, count)
    }

    /// Opens the doorbells the coordinator of domain `prefix` created for `count`
    /// workers.
    pub fn open(prefix: &str, count: usize) -> Result<Self, IpcError> {
        let p = path(prefix);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&p)
            .map_err(|source| IpcError::Io {
                path: p.clone(),
                source,
            })?;
        let len = file
            .metadata()
            .map_err(|source| IpcError::Io {
                path: p.clone(),
                source,
            })?
            .len();
        if len < (count * 8) as u64 {
            return Err(IpcError::Invalid(format!(
                "{}: {len} bytes, too small for {count} workers: not this run's coordinator",
                p.display()
            )));
        }
        Self::map(file, p, count)
    }

    fn map(file: File, p: PathBuf, count: usize) -> Result<Self, IpcError> {
        // the bells, then their sleeper counts
        let map_len = count.max(1) * 8;
        // SAFETY: a shared mapping of a file of at least `map_len` bytes; checked below.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                map_len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if base == libc::MAP_FAILED {
            return Err(IpcError::Io {
                path: p,
                source: std::io::Error::last_os_error(),
            });
        }
        Ok(Self {
            base: base.cast(),
            count,
            map_len,
            _file: file,
        })
    }

    fn bell(&self, i: usize) -> &AtomicU32 {
        assert!(i < self.count, "doorbell {i} of {}", self.count);
        // SAFETY: in bounds of the mapping (checked), 4-byte aligned (page-aligned base),
        // and only ever accessed atomically.
        unsafe { &*self.base.add(i) }
    }

    /// How many sleep on worker `i`'s bell.
    fn sleepers(&self, i: usize) -> &AtomicU32 {
        assert!(i < self.count, "doorbell {i} of {}", self.count);
        // SAFETY: as in `bell`: the second half of the mapping holds the counts.
        unsafe { &*self.base.add(self.count + i) }
    }

    /// Worker `i`'s bell now: read it before looking at what to wait for.
    pub fn seen(&self, i: usize) -> u32 {
        self.bell(i).load(Ordering::SeqCst)
    }

    /// Wakes worker `i` (after making the news visible).
    pub fn ring(&self, i: usize) {
        let b = self.bell(i);
        b.fetch_add(1, Ordering::SeqCst);
        if self.sleepers(i).load(Ordering::SeqCst) == 0 {
            return; // nobody sleeps: a later waiter sees the increment
        }
        // SAFETY: FUTEX_WAKE on a valid, aligned word of a shared mapping.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                b.as_ptr(),
                libc::FUTEX_WAKE,
                i32::MAX,
                std::ptr::null::<libc::timespec>(),
            );
        }
    }

    /// Sleeps while worker `i`'s bell still reads `seen`, at most `timeout`. Returns at
    /// once when it has moved; may return early (a signal): callers look again.
    pub fn wait(&self, i: usize, seen: u32, timeout: Duration) {
        let b = self.bell(i);
        if b.load(Ordering::SeqCst) != seen || timeout.is_zero() {
            return;
        }
        let sleepers = self.sleepers(i);
        sleepers.fetch_add(1, Ordering::SeqCst);
        // a ring before the count was visible moved the bell: the kernel sees it and
        // returns at once; a ring after it makes the wake call
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a valid, aligned word of a shared mapping, with a valid
        // relative timeout; EAGAIN (moved), EINTR and ETIMEDOUT all mean "look again".
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                b.as_ptr(),
                libc::FUTEX_WAIT,
                seen,
                &ts as *const libc::timespec,
            );
        }
        sleepers.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The file whose existence says that the coordinator of domain `prefix` has created
/// every service of the run (nodes started by hand wait for it before they open
/// anything: a node of the domain created earlier would make the coordinator refuse
/// the domain as in use).
fn open_marker(prefix: &str) -> PathBuf {
    PathBuf::from(format!("{}/{prefix}dart_open", super::files::DEV_SHM))
}

/// The coordinator: every service of the run exists, nodes may open them. The marker
/// holds the coordinator's pid: a hand-started node watches it ([`coordinator_pid`]).
pub fn mark_open(prefix: &str) -> Result<(), IpcError> {
    let p = open_marker(prefix);
    std::fs::write(&p, std::process::id().to_string())
        .map_err(|source| IpcError::Io { path: p, source })
}

/// The pid of the coordinator that opened domain `prefix` ([`mark_open`]).
pub fn coordinator_pid(prefix: &str) -> Option<u32> {
    std::fs::read_to_string(open_marker(prefix))
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Whether the coordinator of domain `prefix` has created the run's services.
pub fn is_open(prefix: &str) -> bool {
    open_marker(prefix).exists()
}

impl Drop for Doorbells {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), self.map_len);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn prefix(tag: &str) -> String {
        format!("dart-bell-{}-{tag}_", std::process::id())
    }

    #[test]
    fn a_ring_between_the_read_and_the_wait_is_not_lost() {
        let p = prefix("a");
        let b = Doorbells::create(&p, 2).unwrap();
        let other = Doorbells::open(&p, 2).unwrap();
        let seen = b.seen(1);
        // the news and the ring come after the waiter's read, before its wait
        other.ring(1);
        let t = Instant::now();
        b.wait(1, seen, Duration::from_secs(30));
        assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
        assert_eq!(b.seen(1), seen.wrapping_add(1));
        // the other bell did not move: waiting on it times out
        let t = Instant::now();
        b.wait(0, b.seen(0), Duration::from_millis(50));
        assert!(
            t.elapsed() >= Duration::from_millis(45),
            "{:?}",
            t.elapsed()
        );
        std::fs::remove_file(path(&p)).unwrap();
    }

    #[test]
    fn a_sleeper_is_woken_by_a_ring_from_another_thread() {
        let p = prefix("b");
        let b = std::sync::Arc::new(Doorbells::create(&p, 1).unwrap());
        let rounds = 2000u32;
        let b2 = b.clone();
        // ping-pong on one bell: the waiter waits for each ring in turn; a lost ring
        // would stall a round for the whole 30 s timeout
        let ringer = std::thread::spawn(move || {
            for _ in 0..rounds {
                b2.ring(0);
                std::thread::yield_now();
            }
        });
        let t = Instant::now();
        let mut seen = 0;
        while seen != rounds {
            let now = b.seen(0);
            if now == seen {
                b.wait(0, seen, Duration::from_secs(30));
            }
            seen = b.seen(0);
        }
        ringer.join().unwrap();
        assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());
        assert!(
            Doorbells::open(&p, 2).is_err(),
            "a too small file is refused"
        );
        std::fs::remove_file(path(&p)).unwrap();
    }
}
