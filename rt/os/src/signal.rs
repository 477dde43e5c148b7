//! SIGINT/SIGTERM -> an atomic stop flag the loops poll once per period. The handler only stores the signal
//! number (async-signal-safe); an interrupted `clock_nanosleep` returns EINTR and the loop sees the flag.

use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
use std::sync::atomic::{AtomicI32, Ordering};

static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_stop_signal(sig: nix::libc::c_int) {
    STOP_SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM.
pub fn install_stop_handler() -> Result<(), String> {
    let action = SigAction::new(SigHandler::Handler(on_stop_signal), SaFlags::empty(), SigSet::empty());
    for sig in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only performs an atomic store, which is async-signal-safe.
        #[allow(unsafe_code)]
        let r = unsafe { sigaction(sig, &action) };
        r.map_err(|e| format!("cannot install the {sig:?} handler ({e:?})"))?;
    }
    Ok(())
}

/// The signal that asked us to stop, if any.
pub fn stop_signal() -> Option<i32> {
    match STOP_SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// Whether SIGINT/SIGTERM (or [`request_stop`]) asked the loops to stop; one relaxed load, for the RT loops.
pub fn stop_requested() -> bool {
    STOP_SIGNAL.load(Ordering::Relaxed) != 0
}

/// Asks the loops to stop as if a signal had arrived (used by the shells for internal stops and by tests).
pub fn request_stop(sig: i32) {
    STOP_SIGNAL.store(sig, Ordering::SeqCst);
}

/// `SIGTERM`, `SIGINT`, ... for status files.
pub fn signal_name(sig: i32) -> String {
    match Signal::try_from(sig) {
        Ok(s) => s.as_str().to_string(),
        Err(_) => format!("signal {sig}"),
    }
}
