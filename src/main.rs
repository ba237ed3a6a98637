//! The `balloon` command: parse the command line and hand it to the library.

fn main() -> std::process::ExitCode {
    balloon::cli::main()
}
