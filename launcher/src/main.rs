//! `arm`: the stack's one command ([`launcher::command`]).

fn main() -> std::process::ExitCode {
    launcher::command::main()
}
