//! Storage of vmsoft runs: HDF5 trajectories (frames and the exact T1 log)
//! and exact checkpoints. The layout is documented in `docs/format.md`.
//!
//! Nothing here runs in the time-step loop: the run driver hands finished
//! frames and event batches to a [`TrajectoryWriter`], which appends them to
//! chunked, compressed datasets and flushes, so a killed run leaves a file
//! that is readable up to its last flushed frame.

mod checkpoint;
mod isoconf;
mod trajectory;

pub use checkpoint::{read_checkpoint, write_checkpoint, Checkpoint};
pub use isoconf::{read_isoconf, write_isoconf, Isoconf, ISOCONF_FORMAT};
pub use trajectory::{Frame, Header, Record, T1Table, Trajectory, TrajectoryWriter};

use thiserror::Error;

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
    /// A file-system operation failed.
    #[error("{path}: {source}")]
    File {
        /// The file concerned.
        path: String,
        /// The operating-system error.
        source: std::io::Error,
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
