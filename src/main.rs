//! The `recal` binary: parse the command line, hand over to [`recal::cli`].

fn main() -> std::process::ExitCode {
    recal::cli::main()
}
