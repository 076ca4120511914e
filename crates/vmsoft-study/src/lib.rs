//! The softness study of vmsoft runs (the paper's whole analysis, physics.md
//! sec. 4-8), from trajectory files to a model and a report:
//!
//! * [`runs`]: load a trajectory's frames, image counters and T1 log, with
//!   the checks the analysis needs;
//! * [`train`]: label (cell, frame) pairs, draw a balanced training set,
//!   compute its 34 features, choose `C` by cross-validation and fit the
//!   softness model (`vmsoft train`);
//! * [`isoconf`]: the isoconfigurational ensemble, `M` replicas from chosen
//!   frames with independent noise (`vmsoft isoconf`);
//! * [`report`]: everything the paper measures, with the data behind each of
//!   its figures, as one JSON document of documented schema (`vmsoft analyze`).
//!
//! The numerical work lives in `vmsoft-analysis`; this crate reads files and
//! orchestrates. Results depend only on the inputs and seeds, never on the
//! number of threads.

pub mod isoconf;
pub mod report;
pub mod runs;
pub mod train;

use vmsoft_analysis::AnalysisError;
use vmsoft_io::IoError;
use vmsoft_run::RunError;

/// Why a study step failed. Messages name the file or the argument.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A trajectory, ensemble or model file could not be read or written.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The analysis refused its input (too few samples, feature mismatch...).
    #[error(transparent)]
    Analysis(#[from] AnalysisError),
    /// Replaying a run's dynamics failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A file lacks what the analysis needs, or an argument is out of range.
    #[error("{0}")]
    Input(String),
    /// The caller asked to stop (the partial output allows resuming).
    #[error("interrupted: {0}")]
    Interrupted(String),
}

/// Refuse, before any work, an output that cannot be written or that is
/// one of the `inputs` (with `--force` it would be destroyed in place):
/// its directory must exist, it must be a regular file if it exists (not a
/// directory, device or FIFO), and it must not be the same file as an
/// input.
pub fn check_output_path(
    output: &std::path::Path,
    inputs: &[&std::path::Path],
) -> Result<(), StudyError> {
    let parent = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !parent.is_dir() {
        return Err(StudyError::Input(format!(
            "cannot write {}: the directory {} does not exist",
            output.display(),
            parent.display()
        )));
    }
    if let Some(problem) = vmsoft_io::not_a_regular_file(output) {
        return Err(StudyError::Input(format!(
            "cannot write {}: {problem}",
            output.display()
        )));
    }
    for input in inputs {
        // By inode: a hard or symbolic link to an input is that input.
        if vmsoft_io::same_file(input, output) {
            return Err(StudyError::Input(format!(
                "{} is also an input: writing it would destroy what is read; choose \
                 another output",
                output.display()
            )));
        }
    }
    Ok(())
}

/// A progress report: `done` of `total` units of the named stage.
#[derive(Debug, Clone, Copy)]
pub struct Progress<'a> {
    /// What is being done ("features", "cross-validation", "replicas"...).
    pub stage: &'a str,
    /// Units finished.
    pub done: usize,
    /// Units in the stage.
    pub total: usize,
}

/// A progress callback; it may be called from worker threads. Returning
/// `false` asks long stages to stop at the next safe point.
pub type ProgressFn<'a> = &'a (dyn Fn(&Progress) -> bool + Sync);

/// Report `done` of `total` in `stage`; an error if the caller asks to stop.
pub(crate) fn go_on(
    progress: Option<ProgressFn>,
    stage: &str,
    done: usize,
    total: usize,
) -> Result<(), StudyError> {
    let asked = progress.is_some_and(|cb| !cb(&Progress { stage, done, total }));
    if asked {
        return Err(StudyError::Interrupted(format!(
            "{stage} stopped at {done}/{total}; nothing was written"
        )));
    }
    Ok(())
}
