//! Ctrl-C. The first SIGINT asks the running command to stop at its next
//! progress report: a simulation writes a checkpoint first, so that
//! `--resume` continues it exactly, as `vmsoft.simulate` does on a
//! `KeyboardInterrupt`. A second SIGINT ends the process at once.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    REQUESTED.store(true, Ordering::SeqCst);
    // Async-signal-safe (POSIX): the next Ctrl-C takes the default action.
    // SAFETY: `signal` with the default disposition has no preconditions.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_DFL);
    }
}

/// Catch SIGINT for the rest of the process ([`requested`]).
pub fn install() {
    let handler: extern "C" fn(libc::c_int) = on_sigint;
    // SAFETY: the handler only stores to an atomic and calls `signal`,
    // both async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
    }
}

/// Whether Ctrl-C was pressed since [`install`].
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// The exit status of a command stopped by Ctrl-C: 128 + SIGINT, as a
/// shell reports a process that SIGINT ended.
pub const EXIT_STATUS: i32 = 130;
