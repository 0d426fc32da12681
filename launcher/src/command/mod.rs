//! `arm`'s command line: the subcommands, and a dispatch to the module that runs each.
//!
//! | subcommand | module |
//! |---|---|
//! | `run` | [`crate::run`] (one stack), [`crate::chain`] (a chain and its bus host) |
//! | `check` | `check` (the rules: [`crate::validate`]) |
//! | `sim` | `sim::cli` |
//! | `report`, `sweep`, `bench`, `view`, `top` | programs of their own, run by [`crate::tools`] |
//! | `recover` | `monitor::recover` |
//! | `replay` | `replay::cli` |
//! | `goto`, `follow` | [`crate::post`] |
//! | `nodes` | `nodes` |
//! | `keep` (hidden) | [`crate::keeper`] |

use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};

use crate::tools::{self, ToolArgs};

mod check;
mod nodes;

/// A zero-copy multi-process control stack for a single-link arm: plant, controller,
/// trigger gate and monitor as separate processes over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(name = "arm", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Launch and supervise a stack (what ./launch.sh runs)
    #[command(args_override_self = true)]
    Run(Box<crate::options::RunArgs>),
    /// Check a scenario: validation, then the reference run stays finite
    Check(check::CheckArgs),
    /// The in-process reference run of a scenario (the stepped stack equals it bit for bit)
    Sim(sim::cli::Args),
    /// The paper's figures and the comparison report (the program arm-report)
    #[command(disable_help_flag = true)]
    Report(ToolArgs),
    /// A trade-off sweep of the law's parameters (the program arm-sweep)
    #[command(disable_help_flag = true)]
    Sweep(ToolArgs),
    /// The event-triggered control bench: laws × rules × motions × plants, each cell scored
    /// (IAE, events, inter-event times, ∫u², wear), with a Pareto figure per motion (the
    /// program arm-bench)
    #[command(disable_help_flag = true)]
    Bench(ToolArgs),
    /// Finish the records of a run whose monitor died
    Recover(monitor::recover::Args),
    /// Re-run a run's records through the controller and the gate, bit for bit; or fork it
    Replay(replay::cli::Args),
    /// Serve a running stack live to Foxglove (its WebSocket protocol): the topics of
    /// run.mcap and a statistics topic (`arm run --view` starts it beside a run; the
    /// program arm-view)
    #[command(disable_help_flag = true)]
    View(ToolArgs),
    /// A terminal view of every stack running on this host (q quits); `--once` prints
    /// the table (the program arm-top)
    #[command(disable_help_flag = true)]
    Top(ToolArgs),
    /// Post a move to a running stack: go to Q (rad) and hold it, reached S seconds after
    /// it takes effect; prints the controller's answer (exit 2 when refused)
    Goto(crate::post::GotoArgs),
    /// Post a trajectory from a CSV file of waypoints to a running stack; prints the
    /// controller's answer (exit 2 when refused)
    Follow(crate::post::FollowArgs),
    /// The live iceoryx2 nodes of a domain, one `name pid` per line
    Nodes {
        /// The domain
        domain: String,
    },
    /// Shell completions for bash, zsh, fish, elvish or powershell, on stdout
    Completions { shell: clap_complete::Shell },
    /// (started by `arm run`) Releases a killed launcher's domain, lock and idle hold
    /// once its stack has ended
    #[command(hide = true)]
    Keep(crate::keeper::KeepArgs),
}

/// Parses the command line and runs the subcommand; the process's exit status.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let code = match cli.command {
        Cmd::Run(args) => crate::run::run(*args),
        Cmd::Check(a) => report_err("arm check", check::check(&a)),
        Cmd::Sim(a) => report_err("arm sim", sim::cli::run(&a)),
        Cmd::Report(a) => tools::run("report", &a),
        Cmd::Sweep(a) => tools::run("sweep", &a),
        Cmd::Bench(a) => tools::run("bench", &a),
        Cmd::Recover(a) => report_err("arm recover", monitor::recover::run(&a).map(|_| ())),
        Cmd::Replay(a) => replay::cli::run(&a),
        Cmd::View(a) => tools::run("view", &a),
        Cmd::Top(a) => tools::run("top", &a),
        Cmd::Goto(a) => posted("arm goto", || crate::post::goto(&a)),
        Cmd::Follow(a) => posted("arm follow", || crate::post::follow(&a)),
        Cmd::Nodes { domain } => report_err("arm nodes", nodes::nodes(&domain)),
        Cmd::Keep(a) => crate::keeper::keep(&a),
        Cmd::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "arm", &mut std::io::stdout());
            0
        }
    };
    ExitCode::from(code as u8)
}

/// A post's status: the controller's answer's, or 1 with the error.
fn posted(what: &str, post: impl FnOnce() -> anyhow::Result<i32>) -> i32 {
    runtime::hangup::install();
    post().unwrap_or_else(|e| runtime::cli::say_error(what, e))
}

fn report_err(what: &str, r: anyhow::Result<()>) -> i32 {
    r.map_or_else(|e| runtime::cli::say_error(what, e), |()| 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The options of every `./launch.sh …` and `arm run …` command line written in the
    /// README and docs/ (up to the end of its code span or line).
    fn documented_options() -> Vec<(String, String)> {
        let root = runtime::cli::workspace_root();
        let mut files = vec![root.join("README.md")];
        if let Ok(entries) = std::fs::read_dir(root.join("docs")) {
            files.extend(entries.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "md")));
        }
        let mut found = Vec::new();
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap_or_default();
            for start in ["./launch.sh", "arm run"] {
                for (i, _) in text.match_indices(start) {
                    let rest = &text[i + start.len()..];
                    let line = rest.split(['`', '\n']).next().unwrap_or_default();
                    for word in line.split_whitespace().filter(|w| w.starts_with("--")) {
                        let opt = word.trim_start_matches('-').split(['=', ',', ')', '.']).next().unwrap_or_default();
                        found.push((opt.to_owned(), f.display().to_string()));
                    }
                }
            }
        }
        found
    }

    #[test]
    fn every_option_the_docs_give_a_launch_exists() {
        let cli = Cli::command();
        let run = cli.find_subcommand("run").expect("arm run");
        let mut known: Vec<String> = run.get_arguments().filter_map(|a| a.get_long().map(str::to_owned)).collect();
        // launch.sh's own, and clap's.
        known.extend(["no-build", "help", "version"].map(str::to_owned));
        let found = documented_options();
        assert!(found.len() >= 5, "the docs name launch options: {found:?}");
        for (opt, file) in &found {
            assert!(known.contains(opt), "{file} gives `--{opt}` to a launch, but `arm run --help` has no such option");
        }
    }

    #[test]
    fn the_command_line_is_well_formed() {
        Cli::command().debug_assert();
    }
}
