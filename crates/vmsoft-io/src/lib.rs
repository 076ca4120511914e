//! Storage of vmsoft runs: HDF5 trajectories (frames and the exact T1 log)
//! and exact checkpoints. The layout is documented in `docs/format.md`.
//!
//! Nothing here runs in the time-step loop: the run driver hands finished
//! frames and event batches to a [`TrajectoryWriter`], which appends them to
//! chunked, compressed datasets and flushes, so a killed run leaves a file
//! that is readable up to its last flushed frame. [`available_memory`] tells
//! the analyses how much memory they may take before they start.

mod checkpoint;
mod headroom;
mod isoconf;
mod memory;
mod trajectory;

pub use checkpoint::{read_checkpoint, write_checkpoint, Checkpoint};
pub use isoconf::{read_isoconf, write_isoconf, Isoconf, ISOCONF_FORMAT};
pub use memory::{available_memory, in_units, AvailableMemory};
pub use trajectory::{
    refuse_if_open_elsewhere, CellTargets, Frame, Header, MinimizationOutcome, Record, T1Table,
    Trajectory, TrajectoryWriter,
};

use thiserror::Error;

/// Why `path` cannot be read or replaced as a file, if it exists and is
/// not a regular file once links are followed: a directory, or a device,
/// FIFO or socket (`/dev/zero` as an input is read forever; a device as an
/// output would be replaced). `None` for a regular file or a missing path
/// (which opening it reports).
pub fn not_a_regular_file(path: &std::path::Path) -> Option<String> {
    let meta = std::fs::metadata(path).ok()?;
    if meta.is_file() {
        None
    } else if meta.is_dir() {
        Some(format!("{} is a directory", path.display()))
    } else {
        Some(format!(
            "{} is not a regular file (a device, FIFO or socket)",
            path.display()
        ))
    }
}

/// A 64-bit digest of a sequence of values (a multiply-xorshift per 64-bit
/// word), stored beside what a file holds so that damaged bytes are refused
/// on reading. Not a cryptographic hash: it detects accidents, not forgeries.
pub(crate) struct Digest(u64);

impl Digest {
    pub(crate) fn new() -> Self {
        Self(0x243f_6a88_85a3_08d3)
    }

    pub(crate) fn word(&mut self, w: u64) {
        self.0 = (self.0 ^ w).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        self.0 ^= self.0 >> 29;
    }

    /// A length, then the words.
    pub(crate) fn words(&mut self, words: impl ExactSizeIterator<Item = u64>) {
        self.word(words.len() as u64);
        words.for_each(|w| self.word(w));
    }

    pub(crate) fn text(&mut self, text: &str) {
        self.words(text.bytes().map(u64::from));
    }

    pub(crate) fn value(&self) -> u64 {
        self.0
    }
}

/// Remove whatever a failed or killed writer left at the temporary name
/// `tmp` (a file, or a link someone put there, which writing would follow)
/// before a temporary file is created there.
pub(crate) fn clear_temporary(tmp: &std::path::Path) -> Result<(), IoError> {
    match std::fs::remove_file(tmp) {
        Err(cause) if cause.kind() != std::io::ErrorKind::NotFound => Err(IoError::File {
            path: tmp.display().to_string(),
            cause,
        }),
        _ => Ok(()),
    }
}

/// Push `path`'s written data to the disk: on some file systems a full
/// disk is reported only here.
pub(crate) fn sync_to_disk(path: &std::path::Path) -> Result<(), IoError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|cause| IoError::File {
            path: path.display().to_string(),
            cause,
        })
}

/// Whether `a` and `b` are one file: by device and inode on Unix, so that
/// hard links and symbolic links count, else by canonical path. False if
/// either does not exist.
pub fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        matches!(
            (std::fs::canonicalize(a), std::fs::canonicalize(b)),
            (Ok(x), Ok(y)) if x == y
        )
    }
}

/// Errors reading or writing run files; each names the file.
#[derive(Debug, Error)]
pub enum IoError {
    /// The HDF5 library reported an error.
    #[error("{path}: {message}")]
    Hdf5 {
        /// The file concerned.
        path: String,
        /// What failed, with HDF5's message.
        message: String,
    },
    /// The file is readable but not a valid vmsoft file of the expected kind.
    #[error("{path}: {message}")]
    Format {
        /// The file concerned.
        path: String,
        /// What is missing or inconsistent.
        message: String,
    },
    /// The file is open in another process (a run still writing it, or a
    /// reader), so it is not replaced.
    #[error(
        "{path}: the file is open in another program (a run still writing it, or a reader): \
         it was left as it is"
    )]
    Busy {
        /// The file concerned.
        path: String,
    },
    /// The disk has no room for the next write (it is full, a quota is used
    /// up, or the write would pass the file-size limit), found before
    /// writing: the file holds everything written before, whole, and a run
    /// resumes from its checkpoint once there is room.
    #[error(
        "{path}: no room on the disk for {what} ({bytes} bytes; {why}). Nothing of it was \
         written, and what the file held is whole: free space, then resume the run from its \
         last checkpoint (or start it again if it has none)"
    )]
    NoRoom {
        /// The file concerned.
        path: String,
        /// What was to be written.
        what: String,
        /// The bytes asked for.
        bytes: u64,
        /// Why they are not there.
        why: String,
    },
    /// A file-system operation failed.
    #[error("{path}: {cause}")]
    File {
        /// The file concerned.
        path: String,
        /// The operating-system error. Not the error's `source()`: the
        /// message already shows it, and a chain printer would show it twice.
        cause: std::io::Error,
    },
}

pub(crate) fn h5err(path: &std::path::Path, what: &str) -> impl Fn(hdf5::Error) -> IoError {
    let what = what.to_string();
    let path = path.display().to_string();
    move |e| IoError::Hdf5 {
        path: path.clone(),
        message: format!("{what}: {e}"),
    }
}

pub(crate) fn format_err(path: &std::path::Path, message: impl Into<String>) -> IoError {
    IoError::Format {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Version of this crate, stored in every file.
pub const VMSOFT_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Mark an open HDF5 file's descriptor close-on-exec.
///
/// HDF5 opens files without `O_CLOEXEC`, so a process spawned while a file is
/// open (by another thread, or by a Python user's `subprocess`) inherits the
/// descriptor and, with it, HDF5's `flock`: until that child exits, nobody
/// can open the file ("unable to lock file, errno = 11"). Seen as a rare
/// failure of the CLI tests, whose threads read checkpoints while others
/// spawn runs.
pub(crate) fn close_on_exec(file: &hdf5::File) {
    // Only the default (sec2) driver's handle is an `int` descriptor.
    let sec2 = matches!(
        file.access_plist().and_then(|p| p.get_driver()),
        Ok(hdf5::file::FileDriver::Sec2)
    );
    if !sec2 {
        return;
    }
    #[cfg(unix)]
    hdf5::sync::sync(|| {
        let mut handle: *mut std::ffi::c_void = std::ptr::null_mut();
        // SAFETY: `file` is an open file; for the default (sec2) driver the
        // handle points at its `int` descriptor, which stays open while
        // `file` lives.
        unsafe {
            if hdf5_sys::h5f::H5Fget_vfd_handle(file.id(), hdf5_sys::h5p::H5P_DEFAULT, &mut handle)
                >= 0
                && !handle.is_null()
            {
                let fd = *(handle as *const libc::c_int);
                let flags = libc::fcntl(fd, libc::F_GETFD);
                if flags >= 0 {
                    libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
                }
            }
        }
    });
}

/// Whether the chunk of `dataset` that starts at `offset` is in the file:
/// `Some(false)` if the chunk index has no entry for it (it would read as
/// the fill value), `None` if the index cannot be read (a damaged file).
/// One lookup in the index (`H5Dget_chunk_info_by_coord`), so checking every
/// frame of a long run stays cheap.
pub(crate) fn chunk_is_stored(dataset: &hdf5::Dataset, offset: &[u64]) -> Option<bool> {
    hdf5::sync::sync(|| {
        let (mut filter_mask, mut address, mut size) = (0, 0, 0);
        // SAFETY: `dataset` is open and `offset` has one entry per dimension
        // (the callers pass the dataset's rank).
        let status = unsafe {
            hdf5_sys::h5d::H5Dget_chunk_info_by_coord(
                dataset.id(),
                offset.as_ptr(),
                &mut filter_mask,
                &mut address,
                &mut size,
            )
        };
        (status >= 0).then_some(address != hdf5_sys::h5::HADDR_UNDEF)
    })
}

// Public HDF5 API since 1.10.2 that hdf5-sys does not declare.
unsafe extern "C" {
    fn H5Fincrement_filesize(
        file_id: hdf5_sys::h5i::hid_t,
        increment: hdf5_sys::h5::hsize_t,
    ) -> hdf5_sys::h5::herr_t;
}

/// Before writing to a file that a killed run left, move its end of
/// allocation (EOA, stored in the superblock) to the file's real end.
///
/// A writer killed between writing new chunks or index nodes past the EOA
/// and flushing the superblock leaves an EOA below data that the file's
/// index may already point to. The next writer allocates from that EOA and
/// overwrites it: frames that a checkpoint counts lose their chunks or no
/// longer inflate (seen in the kill-and-resume trials of docs/benchmarks.md,
/// section 4). `H5Fincrement_filesize(file, 0)` sets the EOA to
/// `max(EOA, EOF)`, so nothing a killed writer wrote is ever reused.
pub(crate) fn allocate_past_the_end(
    file: &hdf5::File,
    path: &std::path::Path,
) -> Result<(), IoError> {
    // SAFETY: `file` is an open file; the call only moves its EOA.
    let status = hdf5::sync::sync(|| unsafe { H5Fincrement_filesize(file.id(), 0) });
    if status < 0 {
        return Err(format_err(
            path,
            "cannot move the end of allocation past the end of the file",
        ));
    }
    Ok(())
}
