//! Ctrl-C and SIGTERM: the first one asks the run to stop at the next safe
//! point (completed batches stay on disk and the run can be resumed). The
//! application layer hands [`flag`] to the engines in their
//! [`Control`](crate::engine::Control); they abandon the batch in flight.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Installs the handler for SIGINT and SIGTERM. Harmless to call twice.
pub(crate) fn install() {
    let _ = ctrlc::set_handler(|| {
        if REQUESTED.swap(true, Ordering::SeqCst) {
            // A second signal: the user insists; completed batches are durable.
            std::process::exit(130);
        }
        eprintln!("\ninterrupt: stopping after cleaning up; completed batches are kept (signal again to quit at once)");
    });
}

/// The flag the handler sets, for an engine's `Control`.
pub(crate) fn flag() -> &'static AtomicBool {
    &REQUESTED
}

/// True once an interrupt was requested.
#[inline]
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// A safe point of a command (assembly, compare, report): once an
/// interrupt was requested, the command's own `interrupted` error, so that
/// it stops there and writes nothing more.
pub(crate) fn stop_point<E>(interrupted: impl FnOnce() -> E) -> Result<(), E> {
    if requested() {
        return Err(interrupted());
    }
    Ok(())
}
