//! Opening files that a user names (graphs, logs, CSV, camera files, outputs), so that
//! no path can hang or exhaust memory:
//!
//! * a directory is an error (`is a directory`), before anything is read;
//! * a FIFO is opened without blocking and waited on for at most [`FIFO_WAIT`]: a
//!   FIFO that nobody writes to is an error instead of a process blocked forever in
//!   `open(2)` (Linux reports no hang-up on a FIFO that never had a writer, so the
//!   wait is on the first byte or the writer's close);
//! * [`read_bounded`] reads at most `limit` bytes: one byte more tells that the file
//!   is larger, which is an error naming the limit (`/dev/zero` ends there);
//! * [`create`] (outputs) refuses a directory and opens an existing FIFO only when a
//!   reader is there (`open(2)` would otherwise wait for one forever); [`create_seekable`]
//!   (logs, videos: formats that go back to write an index) refuses FIFOs.
//!
//! Everything else (regular files, character devices such as `/dev/stdin` on a
//! terminal) opens as `std::fs::File::open` does.

use std::fs::File;
use std::io::{Error, ErrorKind, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::os::unix::io::AsRawFd;
use std::path::Path;
use std::time::Duration;

/// Longest wait for a FIFO's writer to write its first byte or close.
pub const FIFO_WAIT: Duration = Duration::from_secs(5);

/// Opens `path` for reading: directories are refused, a FIFO is waited on for at most
/// [`FIFO_WAIT`] (see the module doc).
pub fn open(path: &Path) -> std::io::Result<File> {
    let meta = std::fs::metadata(path)?;
    if meta.is_dir() {
        return Err(Error::new(ErrorKind::IsADirectory, "is a directory"));
    }
    if !meta.file_type().is_fifo() {
        return File::open(path);
    }
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let fd = f.as_raw_fd();
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = FIFO_WAIT.as_millis() as libc::c_int;
    // SAFETY: one valid pollfd for the duration of the call.
    let n = loop {
        let n = unsafe { libc::poll(&mut p, 1, ms) };
        if n >= 0 || Error::last_os_error().kind() != ErrorKind::Interrupted {
            break n;
        }
    };
    if n < 0 {
        return Err(Error::last_os_error());
    }
    if n == 0 {
        return Err(Error::new(
            ErrorKind::TimedOut,
            format!(
                "a FIFO that nobody wrote to within {} s",
                FIFO_WAIT.as_secs()
            ),
        ));
    }
    // data (or the writer's close) is there: blocking reads from now on
    // SAFETY: fcntl on a descriptor we own.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) < 0 {
            return Err(Error::last_os_error());
        }
    }
    Ok(f)
}

/// Creates (or truncates) the output file `path`: see the module doc.
pub fn create(path: &Path) -> std::io::Result<File> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => Err(Error::new(ErrorKind::IsADirectory, "is a directory")),
        Ok(m) if m.file_type().is_fifo() => {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(path)
                .map_err(|e| match e.raw_os_error() {
                    Some(libc::ENXIO) => {
                        Error::new(ErrorKind::BrokenPipe, "a FIFO that nobody reads")
                    }
                    _ => e,
                })?;
            let fd = f.as_raw_fd();
            // SAFETY: fcntl on a descriptor we own.
            unsafe {
                let flags = libc::fcntl(fd, libc::F_GETFL);
                if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) < 0 {
                    return Err(Error::last_os_error());
                }
            }
            Ok(f)
        }
        _ => File::create(path),
    }
}

/// Whether `path` exists and is something an output that seeks (MCAP, AVI) cannot be
/// written to: an error saying what it is, or Ok.
pub fn check_seekable_output(path: &Path) -> std::io::Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => Err(Error::new(ErrorKind::IsADirectory, "is a directory")),
        Ok(m) if m.file_type().is_fifo() || m.file_type().is_socket() => Err(Error::new(
            ErrorKind::InvalidInput,
            "a FIFO or socket, not a file that can be written and re-read",
        )),
        _ => Ok(()),
    }
}

/// [`create`] for outputs whose format seeks back (logs, videos): FIFOs refused.
pub fn create_seekable(path: &Path) -> std::io::Result<File> {
    check_seekable_output(path)?;
    File::create(path)
}

/// `1 GiB`, `1 MiB` for whole gibi- or mebibytes, `65536 bytes` otherwise.
pub fn size_text(bytes: u64) -> String {
    if bytes >= 1 << 30 && bytes.is_multiple_of(1 << 30) {
        format!("{} GiB", bytes >> 30)
    } else if bytes >= 1 << 20 && bytes.is_multiple_of(1 << 20) {
        format!("{} MiB", bytes >> 20)
    } else {
        format!("{bytes} bytes")
    }
}

/// Reads all of `path` ([`open`]), at most `limit` bytes; a larger file is an error of
/// kind `FileTooLarge` saying `larger than LIMIT, the most WHAT may have`.
///
/// A regular file's size is checked before reading; anything else (a device, a FIFO)
/// is read until one byte past the limit, so memory stays below twice the limit.
pub fn read_bounded(path: &Path, limit: u64, what: &str) -> std::io::Result<Vec<u8>> {
    let too_large = || {
        Error::new(
            ErrorKind::FileTooLarge,
            format!("larger than {}, the most {what} may have", size_text(limit)),
        )
    };
    let f = open(path)?;
    let meta = f.metadata()?;
    let mut bytes = Vec::new();
    if meta.is_file() {
        if meta.len() > limit {
            return Err(too_large());
        }
        bytes.reserve_exact(meta.len() as usize);
    }
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large());
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endless_and_directory_inputs_are_errors() {
        let e = read_bounded(Path::new("/dev/zero"), 1000, "a test file").unwrap_err();
        assert_eq!(e.kind(), ErrorKind::FileTooLarge);
        assert_eq!(
            e.to_string(),
            "larger than 1000 bytes, the most a test file may have"
        );
        let e = read_bounded(Path::new("/"), 1000, "a test file").unwrap_err();
        assert_eq!(e.to_string(), "is a directory");
        let e = open(Path::new("/nonexistent/x")).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotFound);
        assert_eq!(size_text(8 << 20), "8 MiB");
        assert_eq!(size_text(2 << 30), "2 GiB");
        assert_eq!(size_text(65536), "65536 bytes");
    }

    #[test]
    fn outputs_refuse_directories_and_fifos_without_reader() {
        let dir = std::env::temp_dir().join(format!("dart-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(create(&dir).unwrap_err().to_string(), "is a directory");
        let fifo = dir.join("f");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert_eq!(
            create(&fifo).unwrap_err().to_string(),
            "a FIFO that nobody reads"
        );
        assert!(create_seekable(&fifo).is_err());
        // with a reader, the FIFO is written to
        let r = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&fifo)
            .unwrap();
        let mut w = create(&fifo).unwrap();
        std::io::Write::write_all(&mut w, b"x").unwrap();
        drop((r, w));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_fifo_with_a_writer_reads_like_a_file() {
        let dir = std::env::temp_dir().join(format!("dart-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("f");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let w = {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                // opening for writing blocks until the reader has opened
                std::fs::write(&fifo, b"a,b\n1,2\n").unwrap();
            })
        };
        let got = read_bounded(&fifo, 100, "a test file").unwrap();
        w.join().unwrap();
        assert_eq!(got, b"a,b\n1,2\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
