//! `arm top` (the program arm-top): every stack running on this host in one terminal view.

/// A terminal view of every stack running on this host (q quits); `--once` prints the table.
#[derive(clap::Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    args: top::Args,
}

fn main() -> std::process::ExitCode {
    runtime::cli::tool_main("arm top", |cli: &Cli| top::run(&cli.args))
}
