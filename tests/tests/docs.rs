//! The pages' commands as written. Every shell command of a code block in README.md and
//! docs/ is in [`SHOWN`] with the test that runs it, and `every_command_a_page_shows_is_run_here`
//! holds the pages and the table equal: a command added to a page, or changed there,
//! fails the suite until a test runs it. A test runs the table's text, so the page's.
//!
//! The harness adds only its isolation and brevity: `--no-build`, its own `--domain` and
//! `--out` (a path a page names, `out/run1`, becomes a temporary one), a short
//! `--duration` where the page gives none, a placeholder (`HOST_A`, `DOMAIN`,
//! `<domain>`) filled in. Commands that write into the current directory run in a
//! temporary one inside the workspace.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tests::tmux::Tmux;
use tests::{pid_of, root, Outcome, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(90);

/// Which test runs each command a page shows: (page, command as the page writes it,
/// continuation lines joined and a trailing `# comment` dropped, the test).
const SHOWN: &[(&str, &str, &str)] = &[
    ("README.md", "./launch.sh", "the_main_job_and_its_view_run_as_written"),
    ("README.md", "./test.sh", "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("README.md", "./launch.sh --view", "the_main_job_and_its_view_run_as_written"),
    ("README.md", "./target/release/arm top", "arm_view_and_arm_top_run_as_written"),
    ("README.md", MOVES, "the_moves_scenario_settles_each_move_within_two_tc"),
    ("docs/motions.md", LIVE_RUN, "the_live_posts_of_docs_motions_run_as_written"),
    ("docs/motions.md", GOTO, "the_live_posts_of_docs_motions_run_as_written"),
    ("docs/motions.md", FOLLOW, "the_live_posts_of_docs_motions_run_as_written"),
    ("README.md", "./launch.sh --out out/run1", "the_records_and_the_four_replays_run_as_written"),
    ("README.md", REPLAY, "the_records_and_the_four_replays_run_as_written"),
    ("README.md", RESIM, "the_records_and_the_four_replays_run_as_written"),
    ("README.md", PROCESSES, "the_records_and_the_four_replays_run_as_written"),
    ("README.md", FORK, "the_records_and_the_four_replays_run_as_written"),
    ("docs/across-machines.md", SPLIT_PLANT, "the_split_and_the_mirror_run_as_written"),
    ("docs/across-machines.md", SPLIT_CONTROLLER, "the_split_and_the_mirror_run_as_written"),
    ("docs/across-machines.md", MIRROR_PUBLISH, "the_split_and_the_mirror_run_as_written"),
    ("docs/across-machines.md", MIRROR_OBSERVE, "the_split_and_the_mirror_run_as_written"),
    ("docs/bus.md", BUILD, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/bus.md", BUS_EMULATED, "the_emulated_chain_example_of_docs_bus_runs_as_written"),
    ("docs/driver-contract.md", BUILD, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/driver-contract.md", CONFORMANCE_OF_YOURS, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/drivers.md", BUILD, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/drivers.md", PYTHON_DRIVER, "the_python_driver_of_docs_drivers_runs_as_written"),
    ("docs/drivers.md", CONFORMANCE_OF_A_DRIVER, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/dynamixel.md", BUILD, "the_setup_commands_are_the_ones_ci_and_test_sh_run"),
    ("docs/dynamixel.md", DXL_EMULATED, "the_emulated_servo_example_of_docs_dynamixel_runs_as_written"),
    ("docs/dynamixel.md", DXL_DEVICE, "the_real_servo_command_without_a_servo_says_so"),
    ("docs/faults.md", "./launch.sh --restart controller", "the_restart_example_of_docs_faults_runs_as_written"),
    ("docs/live-view.md", "./launch.sh --view", "the_main_job_and_its_view_run_as_written"),
    ("docs/live-view.md", "./target/release/arm view DOMAIN", "arm_view_and_arm_top_run_as_written"),
    ("docs/live-view.md", "./target/release/arm top", "arm_view_and_arm_top_run_as_written"),
    ("docs/live-view.md", "./target/release/arm top --once", "arm_view_and_arm_top_run_as_written"),
    ("docs/records.md", REPORT, "the_report_the_sweep_and_the_reference_run_as_written"),
    ("docs/records.md", SWEEP, "the_report_the_sweep_and_the_reference_run_as_written"),
    ("docs/motions.md", MOVES_XM540, "the_moves_on_the_emulated_servo_run_as_written"),
    ("docs/motions.md", SETTLING, "the_settling_tables_of_docs_motions_are_what_the_binary_prints"),
    ("docs/replay.md", "./launch.sh --out out/run1", "the_records_and_the_four_replays_run_as_written"),
    ("docs/replay.md", REPLAY, "the_records_and_the_four_replays_run_as_written"),
    ("docs/replay.md", RESIM, "the_records_and_the_four_replays_run_as_written"),
    ("docs/replay.md", PROCESSES, "the_records_and_the_four_replays_run_as_written"),
    ("docs/replay.md", FORK, "the_records_and_the_four_replays_run_as_written"),
    ("docs/running.md", SIM, "the_report_the_sweep_and_the_reference_run_as_written"),
    ("docs/running.md", "cd out/<domain>", "iox2_reads_a_running_stack_as_docs_running_says"),
    ("docs/running.md", "iox2 service list", "iox2_reads_a_running_stack_as_docs_running_says"),
    ("docs/running.md", "iox2 service hz arm/gate/actuation", "iox2_reads_a_running_stack_as_docs_running_says"),
    ("docs/running.md", "iox2 node list", "iox2_reads_a_running_stack_as_docs_running_says"),
    ("docs/running.md", COUNT_SAMPLES, "the_python_reader_of_docs_running_counts_a_run"),
    ("docs/bench.md", BENCH, "the_bench_of_docs_bench_runs_as_written"),
    ("docs/bench.md", BENCH_CORNER, "the_bench_of_docs_bench_runs_as_written"),
    ("docs/bench.md", BENCH_CELL, "the_bench_of_docs_bench_runs_as_written"),
    ("docs/bench.md", REPLAY_CELL, "the_bench_of_docs_bench_runs_as_written"),
];

const BENCH: &str = "./target/release/arm bench";
const BENCH_CORNER: &str = "./target/release/arm bench --laws paper,pid --rules relative,dynamic --motions sine --plants sim --duration 3 --processes --out out/corner";
const BENCH_CELL: &str = "./target/release/arm bench --laws pid --rules dynamic --motions step --plants servo --records --out out/cell";
const REPLAY_CELL: &str = "./target/release/arm replay out/cell/cells/pid.dynamic.step.servo.s0";

const MOVES: &str = "./launch.sh --config config/moves.toml";
const BUILD: &str = "cargo build --release --workspace --bins";
const REPLAY: &str = "./target/release/arm replay out/run1";
const RESIM: &str = "./target/release/arm replay out/run1 --resim";
const PROCESSES: &str = "./target/release/arm replay out/run1 --processes";
const FORK: &str = "./target/release/arm replay out/run1 --fork-at 3 --set trigger.nu=0.3";
const SPLIT_PLANT: &str = "./launch.sh --side plant      --listen  tcp/0.0.0.0:7447 --arm arm1";
const SPLIT_CONTROLLER: &str = "./launch.sh --side controller --connect tcp/HOST_A:7447 --arm arm1";
const MIRROR_PUBLISH: &str = "./launch.sh --side publish --listen  tcp/0.0.0.0:7447 --arm arm1";
const MIRROR_OBSERVE: &str = "./launch.sh --side observe --connect tcp/HOST_A:7447 --arm arm1";
const BUS_EMULATED: &str = "./launch.sh --config config/chain-xm540.toml --duration 5 --plant-cmd \"target/release/dxl-emulator --run target/release/plant-dynamixel-bus --reply-timeout-ms 20 --retries 7\"";
const DXL_EMULATED: &str = "./launch.sh --config config/dynamixel-xm540.toml --duration 5 --plant-cmd \"target/release/dxl-emulator --run target/release/plant-dynamixel --reply-timeout-ms 20 --retries 7\"";
const DXL_DEVICE: &str =
    "./launch.sh --config config/dynamixel-xm540.toml --plant-cmd \"target/release/plant-dynamixel --port /dev/ttyUSB0\"";
const CONFORMANCE_OF_YOURS: &str = "ARM_PLANT_CMD=\"/path/to/your/driver --its-own-flags\" cargo nextest run --workspace --release -E 'test(conformance)'";
const CONFORMANCE_OF_A_DRIVER: &str =
    "ARM_PLANT_CMD=\"/path/to/driver\" cargo nextest run --workspace --release -E 'test(conformance)'";
const PYTHON_DRIVER: &str = "./launch.sh --plant-cmd \"target/py-venv/bin/python examples/python/plant_driver.py\"";
const REPORT: &str = "./target/release/arm report --out out/report";
const SWEEP: &str = "./target/release/arm sweep --param nu=0.05:0.5:10 --param r1=0.1:1.5:5";
const SIM: &str = "./target/release/arm sim --config config/paper-tc3.toml --csv trace.csv --json summary.json";
const MOVES_XM540: &str = "./launch.sh --config config/moves-xm540.toml --plant-cmd \"target/release/dxl-emulator --run target/release/plant-dynamixel --reply-timeout-ms 20 --retries 7\"";
const SETTLING: &str = "./target/release/settling";
const LIVE_RUN: &str = "./launch.sh --duration 60";
const GOTO: &str = "./target/release/arm goto 0.6 --in 2";
const FOLLOW: &str = "./target/release/arm follow config/live-path.csv";
const COUNT_SAMPLES: &str = "target/py-venv/bin/python examples/python/count_samples.py --domain <domain>";

/// The first words of a shell command in a code block (the rest is output, tables,
/// equations and scenario text).
const PROGRAMS: &[&str] = &["./", "target/", "cargo ", "iox2 ", "cd ", "python", "ARM_"];

/// The pages: README.md and every page of docs/.
fn pages() -> Vec<String> {
    let mut out = vec!["README.md".to_owned()];
    let docs = std::fs::read_dir(root().join("docs")).expect("docs/");
    let mut names: Vec<String> = docs
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    names.sort();
    out.extend(names);
    out
}

/// A code line's command: its trailing `# comment` dropped.
fn without_comment(line: &str) -> &str {
    match line.find(" #") {
        Some(i) => line[..i].trim_end(),
        None => line,
    }
}

/// Every shell command of a page's code blocks (indented by four spaces or fenced),
/// continuation lines joined.
fn commands(page: &str) -> Vec<String> {
    let text = std::fs::read_to_string(root().join(page)).unwrap_or_else(|e| panic!("{page}: {e}"));
    let (mut out, mut current, mut fenced) = (Vec::new(), None::<String>, false);
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        let Some(code) = line.strip_prefix("    ").or(fenced.then_some(line)) else { continue };
        let code = without_comment(code.trim());
        let (part, continues) = match code.strip_suffix('\\') {
            Some(part) => (part.trim(), true),
            None => (code, false),
        };
        match current.as_mut() {
            Some(cmd) => {
                cmd.push(' ');
                cmd.push_str(part);
            }
            None if PROGRAMS.iter().any(|p| part.starts_with(p)) => current = Some(part.to_owned()),
            None => continue,
        }
        if !continues {
            out.extend(current.take());
        }
    }
    out
}

#[test]
fn every_command_a_page_shows_is_run_here() {
    let on_pages: BTreeSet<(String, String)> =
        pages().iter().flat_map(|p| commands(p).into_iter().map(move |c| (p.clone(), c))).collect();
    let in_table: BTreeSet<(String, String)> = SHOWN.iter().map(|(p, c, _)| (p.to_string(), c.to_string())).collect();
    let unrun: Vec<_> = on_pages.difference(&in_table).collect();
    let gone: Vec<_> = in_table.difference(&on_pages).collect();
    assert!(unrun.is_empty(), "commands the pages show that no test runs (add them to SHOWN): {unrun:#?}");
    assert!(gone.is_empty(), "commands SHOWN runs that no page shows any more: {gone:#?}");
    // Each named test exists in this file.
    let source = std::fs::read_to_string(root().join("tests/tests/docs.rs")).expect("this file");
    for (_, _, test) in SHOWN {
        assert!(source.contains(&format!("fn {test}()")), "SHOWN names a test that is not here: {test}");
    }
}

/// A shown command, checked to be in [`SHOWN`] for `page` (so on the page).
fn shown(page: &str, cmd: &str) -> String {
    assert!(SHOWN.iter().any(|(p, c, _)| *p == page && *c == cmd), "{page} does not show {cmd:?}");
    cmd.to_owned()
}

/// `cmd` with each `(from, to)` of `subs` replaced.
fn filled(cmd: &str, subs: &[(&str, &str)]) -> String {
    subs.iter().fold(cmd.to_owned(), |c, (from, to)| c.replace(from, to))
}

/// A shell running `line` from the repository's root.
fn shell(line: &str) -> Command {
    let mut sh = Command::new("bash");
    sh.args(["-c", line]).current_dir(root());
    sh
}

/// A launch.sh line isolated in `stack`'s domain and records directory.
fn isolated(cmd: &str, stack: &Stack) -> String {
    format!("{cmd} --no-build --domain {} --out '{}'", stack.domain, stack.out.path().display())
}

/// Runs `line` to its end, at most [`BOUND`].
fn run(line: &str) -> Outcome {
    Spawned::spawn(shell(line)).unwrap().wait(BOUND).unwrap()
}

/// Runs `cmd` as a shell line from the repository's root, isolated in `stack`'s domain.
fn run_as_written(cmd: &str, stack: &Stack) -> Outcome {
    run(&isolated(cmd, stack))
}

fn both(out: &Outcome) -> String {
    format!("{}\n{}", out.stdout, out.stderr)
}

/// The report's lines the README shows for a run, in substance.
fn assert_a_report(out: &Outcome, what: &str) {
    for line in ["events  ", "inter-event", "settling", "traffic", "tick jitter", "deadlines"] {
        assert!(out.stdout.contains(line), "{what}: the report has no {line:?} line:\n{}", out.stdout);
    }
}

#[test]
fn the_main_job_and_its_view_run_as_written() {
    let stack = Stack::new("docmain").unwrap().builtin_plant();
    let out = run_as_written(&format!("{} --duration 2", shown("README.md", "./launch.sh")), &stack);
    out.expect_code(0, "the README's ./launch.sh");
    assert_a_report(&out, "./launch.sh");
    assert!(out.stdout.contains("clock        realtime"), "{}", out.stdout);
    stack.assert_clean();

    let view = shown("docs/live-view.md", "./launch.sh --view");
    assert_eq!(view, shown("README.md", "./launch.sh --view"));
    let stack = Stack::new("docview").unwrap().builtin_plant();
    let out = run_as_written(&format!("{view} --duration 2"), &stack);
    out.expect_code(0, "./launch.sh --view");
    assert!(out.stderr.contains("ws://127.0.0.1:8765"), "the viewer's address, as the pages say:\n{}", out.stderr);
    assert_a_report(&out, "./launch.sh --view");
    stack.assert_clean();
}

#[test]
fn the_records_and_the_four_replays_run_as_written() {
    let stack = Stack::new("docreplay").unwrap().builtin_plant();
    let dir = stack.out.path().display().to_string();
    let subs = [("out/run1", dir.as_str())];
    let launch = shown("docs/replay.md", "./launch.sh --out out/run1");
    assert_eq!(launch, shown("README.md", "./launch.sh --out out/run1"));
    let line = format!("{} --no-build --domain {} --duration 4", filled(&launch, &subs), stack.domain);
    let out = run(&line);
    out.expect_code(0, &line);
    assert!(Path::new(&dir).join("run.mcap").exists(), "no run.mcap in {dir}");
    stack.assert_clean();

    let expect = [
        (REPLAY, "arm replay: identical: 4000 commands"),
        (RESIM, "arm replay --resim: identical: 3999 intervals re-integrated"),
        (PROCESSES, "arm replay --processes: identical: 4000 commands"),
        (FORK, "arm replay: forked at t = 3 s (tick 3000) with trigger.nu=0.3"),
    ];
    for (cmd, said) in expect {
        let cmd = shown("docs/replay.md", &shown("README.md", cmd));
        let out = run(&filled(&cmd, &subs));
        out.expect_code(0, &cmd);
        assert!(both(&out).contains(said), "{cmd}: no {said:?}:\n{}", both(&out));
    }
    assert!(Path::new(&dir).join("fork-at-3/summary.json").exists(), "the fork's records, where the page says");
}

/// The first stderr line of `arm view` as the page shows it:
/// `arm view: domain arm-4e1c on ws://127.0.0.1:8765 (…)`.
#[test]
fn arm_view_and_arm_top_run_as_written() {
    let stack = Stack::new("docviewtop").unwrap().builtin_plant().args(["--duration", "30"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();

    let view = filled(&shown("docs/live-view.md", "./target/release/arm view DOMAIN"), &[("DOMAIN", &stack.domain)]);
    let mut viewer = Spawned::spawn(shell(&format!("exec {view}"))).unwrap();
    let line = viewer.wait_for_stderr("arm view: domain", BOUND).unwrap();
    let want = format!("arm view: domain {} on ws://127.0.0.1:8765", stack.domain);
    assert!(line.starts_with(&want), "{line:?}, the page shows {want:?}");
    viewer.signal(libc::SIGINT);
    let out = viewer.wait(BOUND).unwrap();
    assert!(matches!(out.code(), Some(0 | 130)), "arm view after Ctrl-C: {:?}\n{}", out.code(), out.stderr);

    let once = run(&shown("docs/live-view.md", "./target/release/arm top --once"));
    once.expect_code(0, "arm top --once");
    assert!(once.stdout.contains("DOMAIN") && once.stdout.contains(&stack.domain), "{}", once.stdout);

    let top = shown("docs/live-view.md", "./target/release/arm top");
    assert_eq!(top, shown("README.md", "./target/release/arm top"));
    let tmux = Tmux::start(&format!("{}-top", stack.domain), &format!("cd '{}' && {top}", root().display()), 200, 40);
    tmux.wait_for("the running stack in arm top", |s| s.contains("arm top:") && s.contains(&stack.domain));
    tmux.keys("q");
    let until = Instant::now() + BOUND;
    while tmux.alive() {
        assert!(Instant::now() < until, "q did not quit arm top:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    running.signal(libc::SIGINT);
    let out = running.wait(BOUND).unwrap();
    out.expect_code(130, "the stack arm view and arm top read, stopped with Ctrl-C");
    stack.assert_clean();
}

#[test]
fn the_restart_example_of_docs_faults_runs_as_written() {
    let stack = Stack::new("docrestart").unwrap().builtin_plant();
    let cmd = shown("docs/faults.md", "./launch.sh --restart controller");
    let mut running = Spawned::spawn(shell(&format!("{} --duration 6", isolated(&cmd, &stack)))).unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    // What the page's comment says to do: kill -9 the controller mid-run.
    let controller = pid_of(&stack.domain, "controller").expect("the controller's pid");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(controller, libc::SIGKILL) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(0, "the page's restart example with its controller killed");
    assert!(out.stderr.contains("starting a new one (restart 1 of 3)"), "{}", out.stderr);
    stack.assert_clean();
}

#[test]
fn the_split_and_the_mirror_run_as_written() {
    for (plant, controller, tag) in [(SPLIT_PLANT, SPLIT_CONTROLLER, "split"), (MIRROR_PUBLISH, MIRROR_OBSERVE, "mirror")] {
        let page = "docs/across-machines.md";
        let (a, b) = (Stack::new(&format!("doc{tag}a")).unwrap().builtin_plant(), Stack::new(&format!("doc{tag}b")).unwrap());
        let host_a = Spawned::spawn(shell(&format!("{} --duration 2", isolated(&shown(page, plant), &a)))).unwrap();
        let cmd_b = filled(&shown(page, controller), &[("HOST_A", "127.0.0.1")]);
        let host_b = Spawned::spawn(shell(&format!("{} --duration 2", isolated(&cmd_b, &b)))).unwrap();
        let (out_a, out_b) = (host_a.wait(BOUND).unwrap(), host_b.wait(BOUND).unwrap());
        out_a.expect_code(0, &format!("host A's {tag} command"));
        out_b.expect_code(0, &format!("host B's {tag} command"));
        assert_a_report(&out_b, &format!("host B's {tag} command"));
        a.assert_clean();
        b.assert_clean();
    }
}

/// The page's emulated-servo command, run as written: exit 0.
fn run_the_pages_example(page: &str, cmd: &str, tag: &str) -> Outcome {
    let stack = Stack::new(tag).unwrap();
    let out = run_as_written(&shown(page, cmd), &stack);
    out.expect_code(0, &format!("{page}'s command: {cmd}"));
    stack.assert_clean();
    out
}

#[test]
fn the_emulated_servo_example_of_docs_dynamixel_runs_as_written() {
    let out = run_the_pages_example("docs/dynamixel.md", DXL_EMULATED, "docdxl");
    assert!(out.stderr.contains("dxl-emulator: the driver exited"), "{}", out.stderr);
    assert!(!out.stderr.contains("WARNING"), "{}", out.stderr);
}

#[test]
fn the_emulated_chain_example_of_docs_bus_runs_as_written() {
    let out = run_the_pages_example("docs/bus.md", BUS_EMULATED, "docbus");
    // Each joint's report, in the chain's order, as the page shows.
    let (a, b) = (out.stdout.find("── shoulder (id 1)"), out.stdout.find("── elbow (id 2)"));
    assert!(matches!((a, b), (Some(a), Some(b)) if a < b), "the joints' reports:\n{}", out.stdout);
    for line in ["arm run: shoulder (id 1): complete", "arm run: elbow (id 2): complete", "arm run: the bus report:"] {
        assert!(out.stderr.contains(line), "no {line:?}, the page shows it:\n{}", out.stderr);
    }
}

/// Without a servo on /dev/ttyUSB0 (this machine has none), the real device's command
/// ends at once naming the port, and leaves nothing behind.
#[test]
fn the_real_servo_command_without_a_servo_says_so() {
    if Path::new("/dev/ttyUSB0").exists() {
        panic!("/dev/ttyUSB0 exists here: this test expects a machine without the servo");
    }
    let stack = Stack::new("docdevice").unwrap();
    let out = run_as_written(&shown("docs/dynamixel.md", DXL_DEVICE), &stack);
    assert!(matches!(out.code(), Some(c) if c != 0), "exit {:?} without a servo:\n{}", out.code(), out.stderr);
    assert!(out.stderr.contains("/dev/ttyUSB0"), "the error names the port:\n{}", out.stderr);
    stack.assert_clean();
}

#[test]
fn the_python_driver_of_docs_drivers_runs_as_written() {
    tests::python().unwrap();
    let stack = Stack::new("docpydriver").unwrap();
    let out = run_as_written(&format!("{} --duration 2", shown("docs/drivers.md", PYTHON_DRIVER)), &stack);
    out.expect_code(0, PYTHON_DRIVER);
    assert_a_report(&out, PYTHON_DRIVER);
    stack.assert_clean();
}

/// The set-up commands the pages give are what `.ci/run` and `./test.sh` run, word for
/// word, before this test: `./test.sh` (the README's), the release build (four pages),
/// and the conformance suite with `ARM_PLANT_CMD` (two pages' templates, run by CI for the
/// Python driver and the Dynamixel backend).
#[test]
fn the_setup_commands_are_the_ones_ci_and_test_sh_run() {
    let ci = std::fs::read_to_string(root().join(".ci/run")).expect(".ci/run");
    let test_sh = std::fs::read_to_string(root().join("test.sh")).expect("test.sh");
    let lines = |text: &str| text.lines().map(str::trim).map(str::to_owned).collect::<Vec<_>>();
    assert!(lines(&ci).contains(&shown("README.md", "./test.sh")), ".ci/run does not run the README's ./test.sh");
    for page in ["docs/bus.md", "docs/driver-contract.md", "docs/drivers.md", "docs/dynamixel.md"] {
        assert!(lines(&test_sh).contains(&shown(page, BUILD)), "test.sh does not run {page}'s {BUILD}");
    }
    for (page, cmd) in [("docs/driver-contract.md", CONFORMANCE_OF_YOURS), ("docs/drivers.md", CONFORMANCE_OF_A_DRIVER)] {
        let suite = shown(page, cmd);
        let suite = suite.split_once("\" ").map(|(_, rest)| rest).expect("ARM_PLANT_CMD=\"…\" then the suite");
        let runs = ci.lines().map(str::trim).filter(|l| *l == suite).count();
        assert_eq!(runs, 2, ".ci/run runs {page}'s `{suite}` for the Python driver and the Dynamixel backend");
    }
}

/// A temporary directory where `./target` is the workspace's (a link), so a page's
/// `./target/release/…` line runs there as written and its relative outputs land in it.
fn scratch() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("a scratch directory");
    std::os::unix::fs::symlink(root().join("target"), dir.path().join("target")).expect("linking target/");
    dir
}

fn run_in(dir: &Path, line: &str) -> Outcome {
    let mut sh = shell(line);
    sh.current_dir(dir);
    let out = Spawned::spawn(sh).unwrap().wait(BOUND).unwrap();
    out.expect_code(0, line);
    out
}

#[test]
fn the_report_the_sweep_and_the_reference_run_as_written() {
    let dir = scratch();
    let d = dir.path();
    run_in(d, &shown("docs/records.md", REPORT));
    let figures = std::fs::read_dir(d.join("out/report")).expect("out/report").count();
    assert!(d.join("out/report/REPORT.md").exists() && figures >= 10, "REPORT.md and the figures: {figures} files");

    run_in(d, &shown("docs/records.md", SWEEP));
    let rows = std::fs::read_to_string(d.join("out/sweep/sweep.csv")).expect("out/sweep/sweep.csv").lines().count();
    assert_eq!(rows, 1 + 51, "a header and the 50 points of the grid and the scenario's own point, as the page says");
    for f in ["sweep.png", "sweep.svg"] {
        assert!(d.join("out/sweep").join(f).exists(), "out/sweep/{f}");
    }

    run_in(d, &shown("docs/running.md", SIM));
    let trace = std::fs::read_to_string(d.join("trace.csv")).expect("trace.csv");
    assert_eq!(trace.lines().count(), 1 + 20_000, "a header and the 20 000 ticks of 20 s at 1 ms");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).expect("summary.json")).expect("JSON");
    assert_eq!(summary["ticks"], 20_000, "{summary}");
}

#[test]
fn the_python_reader_of_docs_running_counts_a_run() {
    tests::python().unwrap();
    let stack = Stack::new("docpy").unwrap().builtin_plant().args(["--duration", "2"]);
    let reader = filled(&shown("docs/running.md", COUNT_SAMPLES), &[("<domain>", &stack.domain)]);
    let mut reader = Spawned::spawn(shell(&format!("exec {reader}"))).unwrap();
    // The page: start it before the run (the services keep no history).
    reader.wait_for_stderr("count_samples: reading domain", BOUND).unwrap();
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "the run the reader counts");
    let out = reader.wait(BOUND).unwrap();
    out.expect_code(0, "count_samples.py");
    let counts: serde_json::Value = serde_json::from_str(out.stdout.trim()).expect("its counts, JSON");
    let s = run.summary.expect("summary.json");
    for (service, name) in [("arm/plant/state", "state"), ("arm/gate/actuation", "actuation")] {
        let c = &counts[service];
        assert_eq!(c["received"], c["sent"], "{service}: {counts}");
        let want = if name == "state" { s.ticks } else { s.events };
        assert_eq!(c["received"], want, "{service} against summary.json: {counts}");
    }
    stack.assert_clean();
}

/// The iox2 lines of docs/running.md from a running stack's records directory. iox2 is
/// an outside tool (`cargo install iceoryx2-cli --version 0.10.0`, a few minutes); `.ci/run`
/// installs it and runs this test, `./test.sh` does not need it.
#[test]
#[ignore = "needs the iox2 CLI: .ci/run installs it and runs this"]
fn iox2_reads_a_running_stack_as_docs_running_says() {
    let stack = Stack::new("dociox2").unwrap().builtin_plant().args(["--duration", "30"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    let page = "docs/running.md";
    let cd = filled(&shown(page, "cd out/<domain>"), &[("out/<domain>", &stack.out.path().display().to_string())]);
    let iox2 = |cmd: &str| run(&format!("{cd} && timeout 3 {}", shown(page, cmd)));
    let list = iox2("iox2 service list");
    for service in ["arm/plant/state", "arm/controller/command", "arm/gate/actuation"] {
        assert!(list.stdout.contains(service), "iox2 service list: no {service}:\n{}", both(&list));
    }
    let hz = iox2("iox2 service hz arm/gate/actuation");
    assert!(hz.stdout.to_lowercase().contains("hz"), "iox2 service hz: no rate:\n{}", both(&hz));
    let nodes = iox2("iox2 node list");
    let alive = nodes.stdout.lines().filter(|l| l.contains("Alive")).count();
    assert!(alive >= 4, "iox2 node list: plant, controller, gate, monitor Alive:\n{}", both(&nodes));
    running.signal(libc::SIGINT);
    running.wait(BOUND).unwrap().expect_code(130, "the stack iox2 read");
    stack.assert_clean();
}

/// `./launch.sh --config config/moves.toml`: the report gives each of the three moves its
/// settling from the move's start, and each settles within 2·Tc (into 1°), as the
/// paper's claim says for any initial error.
#[test]
fn the_moves_scenario_settles_each_move_within_two_tc() {
    let stack = Stack::new("docmoves").unwrap().builtin_plant();
    let out = run_as_written(&shown("README.md", MOVES), &stack);
    out.expect_code(0, MOVES);
    let s = stack.finish(out.clone()).summary.expect("summary.json");
    assert_eq!(s.moves.len(), 3, "{:?}", s.moves);
    for (i, m) in s.moves.iter().enumerate() {
        let settled = m.settling_s.deg1.unwrap_or_else(|| panic!("move {} never settled into 1°: {m:?}", i + 1));
        assert!(settled <= s.settling_bound_s, "move {}: {settled} s > 2·Tc = {} s", i + 1, s.settling_bound_s);
        assert!(m.events_moving > 0 && m.events_holding > 0, "{m:?}");
    }
    let lines = out.stdout.lines().filter(|l| l.contains(": to ") && l.contains("holding")).count();
    assert_eq!(lines, 3, "one report line per move:\n{}", out.stdout);
    stack.assert_clean();
}

/// The page's run (shortened to 12 s), its goto, then its follow once the goto's move is
/// over (a second writer waits for the first's trajectory to end): both accepted, the
/// report's line and the two moves as the page says.
#[test]
fn the_live_posts_of_docs_motions_run_as_written() {
    let stack = Stack::new("doclive").unwrap().builtin_plant();
    let launch = isolated(&filled(&shown("docs/motions.md", LIVE_RUN), &[("60", "12")]), &stack);
    let mut running = Spawned::spawn(shell(&format!("exec {launch}"))).unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    let domain = format!(" --domain {}", stack.domain);
    let goto = run(&(shown("docs/motions.md", GOTO) + &domain));
    goto.expect_code(0, GOTO);
    assert!(goto.stdout.starts_with("accepted at tick "), "{}", goto.stdout);
    let end_s: f64 = goto.stdout.trim().rsplit("to t = ").next().and_then(|t| t.trim_end_matches(" s").parse().ok()).unwrap();
    // The run's time passes the move's end: the monitor's live lines say it.
    loop {
        let line = running.wait_for_stderr("monitor: t", BOUND).unwrap();
        let t: f64 = line.split_whitespace().nth(2).and_then(|t| t.parse().ok()).unwrap_or(0.0);
        if t > end_s {
            break;
        }
    }
    let follow = run(&(shown("docs/motions.md", FOLLOW) + &domain));
    follow.expect_code(0, FOLLOW);
    assert!(follow.stdout.contains("y_d follows 3 point(s)"), "{}", follow.stdout);
    let out = running.wait(BOUND).unwrap();
    out.expect_code(0, LIVE_RUN);
    assert!(out.stdout.contains("live posts   2 accepted, 0 refused, 0 unread"), "{}", out.stdout);
    let s = stack.finish(out).summary.expect("summary.json");
    assert_eq!(s.moves.iter().map(|m| m.target_rad).collect::<Vec<_>>(), [0.6, 0.0], "{:?}", s.moves);
    stack.assert_clean();
}

/// The page's two tables are the binary's output, row for row, and what the page says
/// of them holds in that output.
#[test]
fn the_settling_tables_of_docs_motions_are_what_the_binary_prints() {
    let dir = scratch();
    let out = run_in(dir.path(), &shown("docs/motions.md", SETTLING));
    let page = std::fs::read_to_string(root().join("docs/motions.md")).expect("docs/motions.md");
    let rows: Vec<&str> = out.stdout.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(rows.len(), 2 + 16 + 2 + 10, "{}", out.stdout);
    for row in &rows {
        assert!(page.lines().any(|l| l == *row), "docs/motions.md lacks the row {row:?}");
    }
    let cells = |row: &str| row.split('|').map(str::trim).filter(|c| !c.is_empty()).map(str::to_owned).collect::<Vec<_>>();
    for r in rows.iter().map(|r| cells(r)).filter(|c| c.len() == 8 && c[0].parse::<f64>().is_ok()) {
        let bound: f64 = r[6].parse().unwrap();
        if r[0] == "3" {
            for c in &r[3..6] {
                let t: f64 = c.parse().unwrap_or_else(|_| panic!("Tc = 3 s settles into every band: {r:?}"));
                assert!(t <= bound, "within 2·Tc: {r:?}");
            }
        }
        if r[2] == "minimum-jerk" {
            assert_eq!(r[3], "0.000", "a shaped move never leaves 2°: {r:?}");
        }
    }
    let rbf: Vec<Vec<String>> = rows.iter().map(|r| cells(r)).filter(|c| c.len() == 6 && c[1].starts_with('±')).collect();
    for pair in rbf.chunks(2) {
        let (a, b): (f64, f64) = (pair[0][2].parse().unwrap(), pair[1][2].parse().unwrap());
        assert!((a - b).abs() < 0.02, "widening the centres changes max |z1| after 2·Tc by under 0.02°: {pair:?}");
    }
}

/// The three moves on the emulated XM540: each enters 2° within 2·Tc and the first, the one
/// transient from rest, 1° (the page's claims: the servo's resolution keeps |z1| near 0.4°
/// in the holds, and a reply the pty path delays pushes it past 1° for a while, as a
/// loaded CI machine showed and `--delay-rate` reproduces), and the torque limit is met.
#[test]
fn the_moves_on_the_emulated_servo_run_as_written() {
    let stack = Stack::new("docmovesdxl").unwrap();
    let out = run_as_written(&shown("docs/motions.md", MOVES_XM540), &stack);
    out.expect_code(0, MOVES_XM540);
    let report = out.stdout.clone();
    let s = stack.finish(out).summary.expect("summary.json");
    assert_eq!(s.moves.len(), 3, "{:?}", s.moves);
    for (i, m) in s.moves.iter().enumerate() {
        let within = |band: Option<f64>, name: &str| {
            let t = band.unwrap_or_else(|| panic!("move {} never settled into {name}: {m:?}\n{report}", i + 1));
            assert!(t <= s.settling_bound_s, "move {}: {t} s into {name} > 2·Tc\n{report}", i + 1);
        };
        within(m.settling_s.deg2, "2°");
        if i == 0 {
            within(m.settling_s.deg1, "1°");
        }
    }
    assert!(s.saturation.is_some_and(|x| x.saturated_ticks > 0), "the torque limit is met: {:?}", s.saturation);
    stack.assert_clean();
}

/// The rows of a bench.csv, as string records.
fn bench_rows(path: &Path) -> Vec<csv::StringRecord> {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    r.records().map(|row| row.expect("a bench.csv row")).collect()
}

/// The default matrix writes what docs/bench/ holds (the page's numbers are that file's),
/// its 2 × 2 corner through the processes equals its in-process cells figure for figure,
/// and a cell's records replay bit for bit.
#[test]
fn the_bench_of_docs_bench_runs_as_written() {
    let dir = scratch();
    let d = dir.path();
    run_in(d, &shown("docs/bench.md", BENCH));
    let out = d.join("out/bench");
    let rows = bench_rows(&out.join("bench.csv"));
    assert_eq!(rows.len(), 3 * 5 * 3 * 2, "3 laws × 5 rules × 3 motions × 2 plants × 1 seed");
    let ids: BTreeSet<&str> = rows.iter().map(|r| &r[0]).collect();
    assert_eq!(ids.len(), rows.len(), "every cell once");
    let papers = rows.iter().find(|r| &r[0] == "paper.relative.sine.sim.s0").expect("the paper's cell");
    assert_eq!((&papers[11], &papers[19]), ("1000", "986"), "our count of the paper's run beside its own");
    let md = std::fs::read_to_string(out.join("bench.md")).expect("bench.md");
    let committed = std::fs::read_to_string(root().join("docs/bench/bench.md")).expect("docs/bench/bench.md");
    assert!(md == committed, "docs/bench/bench.md is not what `arm bench` writes now: run it and commit its output");
    for motion in ["sine", "moves", "step"] {
        for plant in ["sim", "servo"] {
            for ext in ["png", "svg"] {
                assert!(out.join(format!("pareto-{motion}-{plant}.{ext}")).exists(), "pareto-{motion}-{plant}.{ext}");
            }
        }
    }

    run_in(d, &shown("docs/bench.md", BENCH_CORNER));
    let corner = bench_rows(&d.join("out/corner/bench.csv"));
    assert_eq!(corner.len(), 4);
    for r in &corner {
        assert_eq!(&r[20], "identical", "cell {} through the processes", &r[0]);
    }

    run_in(d, &shown("docs/bench.md", BENCH_CELL));
    let replayed = run_in(d, &shown("docs/bench.md", REPLAY_CELL));
    assert!(both(&replayed).contains("identical: "), "{}", both(&replayed));
}
