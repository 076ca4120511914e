//! Disk space for a write, made sure of before the write, so that a full
//! disk, a quota or a file-size limit is met by a refusal
//! ([`IoError::NoRoom`]) instead of inside HDF5.
//!
//! HDF5 does not report every failed write when it happens. On a full
//! tmpfs, a 1024-cell run went on "writing" 325 frames after the disk
//! filled: their chunks' writes failed with `ENOSPC`, the file grew holes
//! that read back as zeros, and the error surfaced only at a later flush of
//! HDF5's metadata (docs/benchmarks.md, section 4, session 19). Had space
//! come back before that flush, the run would have ended with damaged
//! frames and no error.
//!
//! So before each append a trajectory writer compares the space its next
//! write can take with what the file system reports free
//! ([`ensure_room`]); another process can still take that space in between,
//! so this is a strong check against a disk that fills up, not a guarantee.
//! Allocating the space ahead instead (`fallocate` with
//! `FALLOC_FL_KEEP_SIZE`) is a guarantee, but a trajectory written into
//! space allocated ahead was left truncated by a kill in 3 of 30 trials of
//! `scripts/kill_stress.py` (HDF5 then refuses to open it, so it cannot be
//! resumed) against 0 without, so only checkpoints, whose temporary files
//! are read back before they count, are written into space allocated
//! ahead ([`Reservation`]).

use std::path::Path;

use crate::IoError;

/// Make sure that `bytes` more bytes can be written to the file at `path`
/// (existing or not), for `what` (as the error names it): within this
/// process's file-size limit, and no more than its file system has free.
pub(crate) fn ensure_room(path: &Path, bytes: u64, what: &str) -> Result<(), IoError> {
    let no_room = |why: String| IoError::NoRoom {
        path: path.display().to_string(),
        what: what.to_string(),
        bytes,
        why,
    };
    let end = std::fs::metadata(path).map_or(0, |m| m.len());
    if let Some(limit) = file_size_limit() {
        if end.saturating_add(bytes) > limit {
            return Err(no_room(format!(
                "the file-size limit (ulimit -f) is {limit} bytes"
            )));
        }
    }
    // The file itself where it exists: statvfs follows a symbolic link to
    // the file system the writes go to, which its directory may not be on.
    let directory = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let on_disk = if path.exists() { path } else { directory };
    match free_bytes(on_disk) {
        Some(free) if free < bytes => Err(no_room(format!("{free} bytes are free"))),
        _ => Ok(()),
    }
}

/// Disk space allocated past the end of a file, so that writes into it
/// cannot fail for want of room; given back to the file system when
/// dropped.
pub(crate) struct Reservation {
    file: std::fs::File,
}

impl Reservation {
    /// `bytes` bytes allocated past the current end of the file at `path`
    /// (which exists) for `what`, or [`IoError::NoRoom`]. Where the file
    /// system cannot allocate ahead, [`ensure_room`] decides instead.
    pub(crate) fn ahead_of(path: &Path, bytes: u64, what: &str) -> Result<Self, IoError> {
        let file_error = |cause| IoError::File {
            path: path.display().to_string(),
            cause,
        };
        ensure_room(path, bytes, what)?;
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(file_error)?;
        let end = file.metadata().map_err(file_error)?.len();
        let no_room = |why: &str| IoError::NoRoom {
            path: path.display().to_string(),
            what: what.to_string(),
            bytes,
            why: why.to_string(),
        };
        match allocate_ahead(&file, end, bytes) {
            Ok(()) => Ok(Self { file }),
            Err(cause) => match cause.raw_os_error() {
                Some(libc::ENOSPC) => Err(no_room("the disk is full")),
                Some(libc::EDQUOT) => Err(no_room("the disk quota is used up")),
                // Not supported here: the free space was enough.
                Some(libc::EOPNOTSUPP | libc::ENOSYS | libc::EINVAL) => Ok(Self { file }),
                _ => Err(file_error(cause)),
            },
        }
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        // Truncating to the same length frees the blocks allocated past the
        // end (ext4, XFS and tmpfs do); failing to only keeps them a while.
        if let Ok(meta) = self.file.metadata() {
            let _ = self.file.set_len(meta.len());
        }
    }
}

/// Allocate `bytes` bytes of `file` from `offset`, its end, without
/// changing its length.
#[cfg(target_os = "linux")]
fn allocate_ahead(file: &std::fs::File, offset: u64, bytes: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let (Ok(offset), Ok(len)) = (libc::off_t::try_from(offset), libc::off_t::try_from(bytes))
    else {
        return Err(std::io::Error::from_raw_os_error(libc::EFBIG));
    };
    loop {
        // SAFETY: a plain system call on a descriptor `file` owns.
        let status =
            unsafe { libc::fallocate(file.as_raw_fd(), libc::FALLOC_FL_KEEP_SIZE, offset, len) };
        if status == 0 {
            return Ok(());
        }
        let error = std::io::Error::last_os_error();
        if error.kind() != std::io::ErrorKind::Interrupted {
            return Err(error);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn allocate_ahead(_: &std::fs::File, _: u64, _: u64) -> std::io::Result<()> {
    Err(std::io::Error::from_raw_os_error(libc::ENOSYS))
}

/// The bytes an unprivileged process may still write on `path`'s file
/// system, if it says (not if it reports a size of zero).
#[cfg(unix)]
fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let name = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    // SAFETY: `stats` is written by the call, read only if it succeeded.
    let mut stats: libc::statvfs = unsafe { std::mem::zeroed() };
    // A file system that reports no size at all (some FUSE ones) says
    // nothing about its free space either.
    // SAFETY: `name` is a NUL-terminated path, `stats` a valid out-pointer.
    if unsafe { libc::statvfs(name.as_ptr(), &mut stats) } != 0 || stats.f_blocks == 0 {
        return None;
    }
    #[allow(clippy::unnecessary_cast)] // the field types differ by platform
    Some((stats.f_bavail as u64).saturating_mul(stats.f_frsize as u64))
}

#[cfg(not(unix))]
fn free_bytes(_: &Path) -> Option<u64> {
    None
}

/// This process's limit on the size of the files it writes, if it has one:
/// a write past it kills the process (`SIGXFSZ`).
#[cfg(unix)]
fn file_size_limit() -> Option<u64> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a valid out-pointer.
    if unsafe { libc::getrlimit(libc::RLIMIT_FSIZE, &mut limit) } != 0
        || limit.rlim_cur == libc::RLIM_INFINITY
    {
        return None;
    }
    #[allow(clippy::unnecessary_cast)] // the field type differs by platform
    Some(limit.rlim_cur as u64)
}

#[cfg(not(unix))]
fn file_size_limit() -> Option<u64> {
    None
}
