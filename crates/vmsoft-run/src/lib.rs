//! The `vmsoft simulate` pipeline as a library: scene file -> initial state
//! -> checkpointed run -> HDF5 trajectory. The CLI and the Python module are
//! thin shells over [`run_scene`].

mod init;
mod run;
pub mod scene;

pub use init::{initial_state, model_of, InitialState};
pub use run::{dynamics_of, run_scene, Progress, RunOptions, RunSummary};
pub use scene::{example, Init, Kind, Scene, MIN_CELLS};

/// The most worker threads a run may ask for (`--threads`, `threads=`):
/// far beyond any machine's cores (results are the same for any count),
/// and few enough that starting them is quick.
pub const MAX_THREADS: usize = 1024;

use thiserror::Error;

/// Why a run could not start or stopped.
#[derive(Debug, Error)]
pub enum RunError {
    /// The scene is malformed or out of range (the message names the key).
    #[error("scene: {0}")]
    Scene(String),
    /// The output cannot be a trajectory (a directory, a device, ...) or
    /// would destroy an input.
    #[error("{0}")]
    BadOutput(String),
    /// The output file exists and neither `--force` nor `--resume` was given.
    #[error("{0} exists: pass --force to overwrite it or --resume to continue it")]
    OutputExists(String),
    /// Reading an initial-state file failed.
    #[error("initial state {path}: {message}")]
    InitialState {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Resuming is impossible (no checkpoint, another scene...).
    #[error("cannot resume: {0}")]
    Resume(String),
    /// The dynamics failed (blow-up, bad parameter).
    #[error(transparent)]
    Dynamics(#[from] vmsoft_dynamics::DynamicsError),
    /// Reading or writing files failed.
    #[error(transparent)]
    Io(#[from] vmsoft_io::IoError),
    /// The run was interrupted by the caller (the checkpoint allows resuming).
    #[error("interrupted at step {0}; resume it to continue")]
    Interrupted(u64),
    /// The run was interrupted by the caller where resuming does not
    /// continue it step by step (before its first checkpoint, or during a
    /// minimisation, which a resume runs again from its start).
    #[error("{0}")]
    Stopped(String),
}

/// The checkpoint file that belongs to a trajectory: `RUN.h5` -> `RUN.h5.ckpt`.
pub fn checkpoint_path(output: &std::path::Path) -> std::path::PathBuf {
    let mut s = output.as_os_str().to_owned();
    s.push(".ckpt");
    s.into()
}
