//! The `grindmc` binary: everything lives in the library's `cli` module.

fn main() -> std::process::ExitCode {
    grindmc::cli::main()
}
