//! Shared-memory accounting: what a domain holds in `/dev/shm`, a tmpfs whose size Docker
//! limits to 64 MB unless `--shm-size` says otherwise. iceoryx2 0.10 sizes every data
//! segment at creation (`ftruncate`) but does not touch it: the file is sparse, and its
//! pages are allocated when samples are first written (measured: 3.05 MB reserved,
//! 0.02 MB allocated for a 7-frame segment). A `/dev/shm` too small for the reserved
//! size therefore fails in flight, with SIGBUS on the first write to a missing page:
//! compare [`ShmUsage::bytes`] with the free space ([`shm_free`]) before running.

use super::IpcError;
use super::files::DEV_SHM;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// Docker's default `/dev/shm` size.
pub const DOCKER_DEFAULT_SHM: u64 = 64 << 20;

/// The `/dev/shm` files of one domain.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ShmUsage {
    pub files: usize,
    /// Sum of the file sizes (what the segments reserve).
    pub bytes: u64,
    /// Sum of the pages actually allocated (`st_blocks * 512`).
    pub allocated: u64,
}

impl ShmUsage {
    /// The files of `/dev/shm` whose names start with `prefix`.
    pub fn of_prefix(prefix: &str) -> Self {
        let mut u = Self::default();
        let Ok(rd) = std::fs::read_dir(DEV_SHM) else {
            return u;
        };
        for e in rd.flatten() {
            if !e
                .file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(prefix))
            {
                continue;
            }
            if let Ok(m) = e.metadata() {
                u.files += 1;
                u.bytes += m.len();
                u.allocated += m.blocks() * 512;
            }
        }
        u
    }

    /// Whether the domain fits in `limit` bytes of `/dev/shm` (e.g. [`DOCKER_DEFAULT_SHM`]);
    /// the error says how much is needed.
    pub fn check(&self, limit: u64) -> Result<(), IpcError> {
        if self.bytes <= limit {
            return Ok(());
        }
        Err(IpcError::Invalid(format!(
            "the shared-memory segments need {:.1} MB of /dev/shm, more than {:.1} MB \
             (Docker's default is 64 MB: run the container with --shm-size)",
            self.bytes as f64 / 1e6,
            limit as f64 / 1e6
        )))
    }
}

impl std::fmt::Display for ShmUsage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} files, {:.2} MB reserved, {:.2} MB allocated in /dev/shm",
            self.files,
            self.bytes as f64 / 1e6,
            self.allocated as f64 / 1e6
        )
    }
}

/// Free bytes of the `/dev/shm` file system (`statvfs`).
pub fn shm_free() -> Result<u64, IpcError> {
    statvfs_free(Path::new(DEV_SHM))
}

fn statvfs_free(p: &Path) -> Result<u64, IpcError> {
    let io = |source| IpcError::Io {
        path: p.to_path_buf(),
        source,
    };
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes())
        .map_err(|_| io(std::io::ErrorKind::InvalidInput.into()))?;
    // SAFETY: statvfs writes into the zeroed struct; the path is NUL-terminated.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return Err(io(std::io::Error::last_os_error()));
    }
    Ok(s.f_bavail as u64 * s.f_frsize as u64)
}
