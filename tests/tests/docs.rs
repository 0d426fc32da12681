//! The pages' commands as written: a `./launch.sh` line of README.md or docs/ is taken
//! from the page itself (its continuation lines joined), so the page cannot drift from
//! the code. The harness adds only its isolation (`--no-build`, its own `--domain` and
//! `--out`), which leave what the command does unchanged.

use std::process::Command;
use std::time::Duration;

use tests::{root, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(90);

/// Every `./launch.sh` command of a page's code blocks (indented by four spaces or
/// fenced), continuation lines joined.
fn launch_commands(page: &str) -> Vec<String> {
    let text = std::fs::read_to_string(root().join(page)).unwrap_or_else(|e| panic!("{page}: {e}"));
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        let code = line.strip_prefix("    ").unwrap_or(line).trim();
        if let Some(cmd) = current.as_mut() {
            cmd.push(' ');
            cmd.push_str(code.trim_end_matches('\\').trim());
            if !code.ends_with('\\') {
                out.extend(current.take());
            }
            continue;
        }
        if code.starts_with("./launch.sh") {
            let first = code.trim_end_matches('\\').trim().to_owned();
            if code.ends_with('\\') {
                current = Some(first);
            } else {
                out.push(first);
            }
        }
    }
    out
}

/// The page's one command that names `needle`.
fn the_command(page: &str, needle: &str) -> String {
    let found: Vec<String> = launch_commands(page).into_iter().filter(|c| c.contains(needle)).collect();
    assert_eq!(found.len(), 1, "{page}: one ./launch.sh command with {needle:?}, found {found:?}");
    found[0].clone()
}

/// Runs `cmd` as a shell line from the repository's root, isolated in `stack`'s domain.
fn run_as_written(cmd: &str, stack: &Stack) -> tests::Outcome {
    let line = format!("{cmd} --no-build --domain {} --out '{}'", stack.domain, stack.out.path().display());
    let mut sh = Command::new("bash");
    sh.args(["-c", &line]).current_dir(root());
    Spawned::spawn(sh).unwrap().wait(BOUND).unwrap()
}

/// The page's emulated-servo command, run as written: exit 0.
fn run_the_pages_example(page: &str, tag: &str) -> tests::Outcome {
    let cmd = the_command(page, "dxl-emulator");
    let stack = Stack::new(tag).unwrap();
    let out = run_as_written(&cmd, &stack);
    out.expect_code(0, &format!("{page}'s command: {cmd}"));
    stack.assert_clean();
    out
}

#[test]
fn the_emulated_servo_example_of_docs_dynamixel_runs_as_written() {
    let out = run_the_pages_example("docs/dynamixel.md", "docdxl");
    assert!(out.stderr.contains("dxl-emulator: the driver exited"), "{}", out.stderr);
    assert!(!out.stderr.contains("WARNING"), "{}", out.stderr);
}

#[test]
fn the_emulated_chain_example_of_docs_bus_runs_as_written() {
    let out = run_the_pages_example("docs/bus.md", "docbus");
    // Each joint's report, in the chain's order, as the page shows.
    let (a, b) = (out.stdout.find("── shoulder (id 1)"), out.stdout.find("── elbow (id 2)"));
    assert!(matches!((a, b), (Some(a), Some(b)) if a < b), "the joints' reports:\n{}", out.stdout);
}
