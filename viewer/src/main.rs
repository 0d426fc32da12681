//! `arm view` (the program arm-view): a running stack served live to Foxglove.

/// Serve a running stack live to Foxglove (its WebSocket protocol): the topics of run.mcap
/// and a statistics topic (`arm run --view` starts it beside a run).
#[derive(clap::Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    args: viewer::serve::Args,
}

fn main() -> std::process::ExitCode {
    runtime::cli::tool_main("arm view", |cli: &Cli| viewer::serve::run(&cli.args).map(|_| ()))
}
