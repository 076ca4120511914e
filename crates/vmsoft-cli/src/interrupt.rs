//! Ctrl-C and SIGTERM. The first SIGINT or SIGTERM asks the running command
//! to stop at its next progress report: a simulation writes a checkpoint
//! first, so that `--resume` continues it exactly, as `vmsoft.simulate`
//! does on a `KeyboardInterrupt`. Batch schedulers (Slurm, PBS, Kubernetes)
//! stop a job with SIGTERM and a grace period, which this checkpoint fits
//! in. A second signal of the same kind ends the process at once.

use std::sync::atomic::{AtomicI32, Ordering};

/// The first stopping signal received, or 0.
static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    let _ = RECEIVED.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
    // Async-signal-safe (POSIX): the next such signal takes the default action.
    // SAFETY: `signal` with the default disposition has no preconditions.
    unsafe {
        libc::signal(signal, libc::SIG_DFL);
    }
}

/// Catch SIGINT and SIGTERM for the rest of the process ([`requested`]).
pub fn install() {
    let handler: extern "C" fn(libc::c_int) = on_signal;
    // SAFETY: the handler only stores to an atomic and calls `signal`,
    // both async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as libc::sighandler_t);
    }
}

/// Whether Ctrl-C was pressed (or SIGTERM received) since [`install`].
pub fn requested() -> bool {
    RECEIVED.load(Ordering::Relaxed) != 0
}

/// The exit status of a command so stopped: 128 + the signal's number, as a
/// shell reports a process that the signal ended (130 for Ctrl-C, 143 for
/// SIGTERM).
pub fn exit_status() -> i32 {
    match RECEIVED.load(Ordering::Relaxed) {
        0 => 128 + libc::SIGINT,
        signal => 128 + signal,
    }
}
