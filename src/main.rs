//! The `grindmc` binary: everything lives in the library's `cli` module.

fn main() -> std::process::ExitCode {
    restore_default_sigpipe();
    grindmc::cli::main()
}

/// `grindmc check --json | head` ends quietly, as `cat` would, instead of
/// panicking on the closed pipe: Rust starts programs with SIGPIPE ignored,
/// so every print to a closed pipe would be an error; the default action
/// ends the process at the first write. Results files are written to disk,
/// never to stdout, so nothing is lost by it.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread starts; SIG_DFL is a
    // valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
