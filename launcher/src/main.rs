//! `arm`: the stack's one command ([`launcher::cli`]).

fn main() -> std::process::ExitCode {
    launcher::cli::main()
}
