//! The arguments every process of the stack takes, so one flag means the same everywhere,
//! and the exit convention the launcher reads.

use std::path::{Path, PathBuf};

use protocol::chain::Chain;
use protocol::config::{ConfigError, RawScenario, Scenario};

pub use crate::flags::Overrides;
use protocol::services::{exit_peer_lost, Clock, EXIT_FAILED, EXIT_FAULT, EXIT_FINISHED, EXIT_INTERRUPTED};

use crate::react::LoopEnd;

/// Which scenario, and what the command line changes in it: the arguments of every
/// command that runs one (the stack's processes, `arm run`, `arm check`, `arm sim`,
/// `arm sweep`'s base, `arm recover`).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct ScenarioArgs {
    /// Scenario file (TOML; see config/). A relative path is looked up in the current
    /// directory, then in the workspace the binary was built from
    #[arg(long, default_value = "config/paper-tc3.toml", value_name = "FILE")]
    pub config: PathBuf,
    #[command(flatten)]
    pub overrides: Overrides,
}

impl ScenarioArgs {
    /// The scenario file found ([`find`]) and read, with the overrides applied, not yet
    /// validated (a sweep changes it further).
    pub fn raw(&self) -> Result<RawScenario, ConfigError> {
        let mut raw = RawScenario::from_file(&find(&self.config)?)?;
        self.overrides.apply(&mut raw);
        Ok(raw)
    }

    /// The validated scenario.
    pub fn load(&self) -> Result<Scenario, ConfigError> {
        self.raw()?.validate()
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct StackArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// iceoryx2 domain (shared-memory prefix): stacks in different domains never see each other
    #[arg(long, default_value = "arm")]
    pub domain: String,
    /// stepped: reproducible lockstep, bit-identical to `sim`; realtime: wall-clock ticks
    #[arg(long, value_parser = one_of::<Clock>(&Clock::NAMES), default_value_t = Clock::Realtime)]
    pub clock: Clock,
}

impl StackArgs {
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        self.scenario.load()
    }

    /// The chain in `--config` (each joint's scenario with the overrides applied, as
    /// `arm run` reads it) and its joints' domains ([`JointsArgs`]), in the chain's order.
    pub fn chain(&self, joints: &JointsArgs) -> Result<(Chain, Vec<String>), ConfigError> {
        let path = find(&self.scenario.config)?;
        let overrides = &self.scenario.overrides;
        let Some(chain) = Chain::from_file(&path, &|raw| overrides.apply(raw))? else {
            return Err(ConfigError::Table {
                table: protocol::chain::JOINTS.into(),
                message: format!("{} lists none: this process serves the joints of a chain", path.display()),
            });
        };
        let domains: Vec<String> = if joints.domains.is_empty() {
            chain.joints.iter().map(|j| j.domain(&self.domain)).collect()
        } else if joints.domains.len() == chain.joints.len() {
            joints.domains.clone()
        } else {
            return Err(ConfigError::Invalid {
                key: "--domains",
                value: joints.domains.join(","),
                rule: format!("one domain per joint: the chain has {} joints", chain.joints.len()),
            });
        };
        Ok((chain, domains))
    }
}

/// The joints a process serves when it serves a chain: one process per role for every
/// joint, each joint on its own domain.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct JointsArgs {
    /// Serve every joint of the chain in --config, each on its own domain, in the chain's
    /// order, comma-separated (`arm run` of a chain passes `BASE-jID` for each joint)
    #[arg(long, value_delimiter = ',', value_name = "DOMAIN,…")]
    pub domains: Vec<String>,
}

impl JointsArgs {
    /// Whether the process serves a chain's joints rather than one stack.
    pub fn serves_a_chain(&self) -> bool {
        !self.domains.is_empty()
    }
}

impl Overrides {
    /// Reads the scenario file `path` (found by [`find`]), applies these overrides on
    /// top of the file's values, validates: [`ScenarioArgs::load`] of `path`.
    pub fn load(&self, path: &Path) -> Result<Scenario, ConfigError> {
        ScenarioArgs { config: path.to_owned(), overrides: self.clone() }.load()
    }
}

/// The live view's address to serve on (`--view ADDR:PORT`, `arm view --bind`), checked:
/// (host, port, reachable from the network).
pub fn parse_bind(bind: &str) -> Result<(String, u16, bool), String> {
    let (host, port) = bind.rsplit_once(':').ok_or_else(|| format!("--bind {bind}: ADDR:PORT, e.g. 127.0.0.1:8765"))?;
    let port: u16 = port.parse().map_err(|_| format!("--bind {bind}: the port must be 0-65535"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let ip: std::net::IpAddr = host.parse().map_err(|_| format!("--bind {bind}: ADDR must be an IP address"))?;
    Ok((host.to_owned(), port, !ip.is_loopback()))
}

/// The workspace these binaries were built from: relative scenario paths (the default
/// `config/paper-tc3.toml`) are found from there when they are not in the current
/// directory, so a binary run from elsewhere still finds the shipped scenarios.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// `path` as given if it exists or is absolute; else the same relative path in the
/// workspace; else an error that says where it looked.
pub fn find(path: &Path) -> Result<PathBuf, ConfigError> {
    if path.exists() || path.is_absolute() {
        return Ok(path.to_owned());
    }
    let in_workspace = workspace_root().join(path);
    if in_workspace.exists() {
        return Ok(in_workspace);
    }
    let here = std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_owned());
    Err(ConfigError::NotFound { path: path.to_owned(), looked: vec![here, in_workspace] })
}

/// A clap value parser for one of `protocol`'s named enums (a [`Clock`], a
/// [`TriggerRule`]): `--help` lists `names`, the value is the enum's `FromStr`.
pub fn one_of<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names.iter().copied()).try_map(|s: String| s.parse::<T>())
}

/// A child's exit status as the shell gives it: its code, or 128 + the signal that
/// killed it.
pub fn shell_status(status: std::process::ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt;
    status.code().unwrap_or_else(|| 128 + status.signal().unwrap_or(0))
}

/// Ends a process by the stack's convention: 0 when its run finished, 130 on
/// SIGINT/SIGTERM, 3–6 when a peer left without its end marker (the peer is named on
/// stderr and by the code), 7 when the plant stopped the run on a fault, 1 with the
/// error and its causes on stderr.
pub fn exit<E: std::fmt::Display>(process: &str, outcome: Result<LoopEnd, E>) -> ! {
    crate::hangup::detach_hung_up_streams();
    crate::say!("{process}: cpu {:.3} s", cpu_seconds());
    match outcome {
        Ok(LoopEnd::Finished) => std::process::exit(EXIT_FINISHED),
        Ok(LoopEnd::Interrupted) => std::process::exit(EXIT_INTERRUPTED),
        Ok(LoopEnd::Fault(_)) => std::process::exit(EXIT_FAULT),
        Ok(LoopEnd::PeerLost(lost)) => {
            crate::say!("{process}: stopping: {lost}");
            std::process::exit(exit_peer_lost(lost.peer))
        }
        Err(e) => std::process::exit(say_error(process, e)),
    }
}

/// Says a command's error once, `WHAT: error: …` (an anyhow error with its causes), and
/// returns the failure status, 1: how every process, tool and `arm` subcommand ends on one.
pub fn say_error(what: &str, e: impl std::fmt::Display) -> i32 {
    crate::say!("{what}: error: {e:#}");
    EXIT_FAILED
}

/// The directory this program runs from: where its sibling binaries (`arm`, the stack's
/// processes, the `arm-NAME` tools) are built beside it.
pub fn binaries_dir() -> std::io::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| std::io::Error::other(format!("the program {} has no directory", exe.display())))
}

/// CPU time this process has used so far (all its threads, user and system), s: each
/// process says it at exit, so a benchmark can put the stack's cost beside the run's length.
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let u = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut u);
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    secs(u.ru_utime) + secs(u.ru_stime)
}

/// The command line of a process that takes only the stack's arguments, and the joints
/// of a chain it may serve.
#[derive(Debug, clap::Parser)]
#[command(version)]
struct ProcessArgs {
    #[command(flatten)]
    stack: StackArgs,
    #[command(flatten)]
    joints: JointsArgs,
}

/// What such a process runs: one stack, or every joint of a chain.
pub enum Serve<'a> {
    /// One stack: its scenario, in `--domain`.
    One(&'a Scenario),
    /// A chain's joints (`--domains`), each in its own domain.
    Chain(&'a Chain, &'a [String]),
}

/// The whole `main` of a process that takes only the stack's arguments (the gate):
/// parses them (`--help` says `about`), loads the scenario or the chain, runs `body` and
/// exits by the stack's convention.
pub fn main<E>(process: &'static str, about: &'static str, body: impl FnOnce(Serve, &StackArgs) -> Result<LoopEnd, E>) -> !
where
    E: std::fmt::Display + From<ConfigError>,
{
    crate::hangup::install();
    use clap::{CommandFactory, FromArgMatches};
    let matches = ProcessArgs::command().name(process).about(about).get_matches();
    let args = match ProcessArgs::from_arg_matches(&matches) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    let outcome = if args.joints.serves_a_chain() {
        args.stack.chain(&args.joints).map_err(E::from).and_then(|(c, d)| body(Serve::Chain(&c, &d), &args.stack))
    } else {
        args.stack.scenario().map_err(E::from).and_then(|scenario| body(Serve::One(&scenario), &args.stack))
    };
    exit(process, outcome)
}

/// The whole `main` of a tool that `arm NAME` runs (the program arm-NAME): parses its
/// arguments as `bin`'s, which is "arm NAME" (usage and errors name it so), installs the
/// hang-up handler, runs it and says its error once, `arm NAME: error: …` (status 1).
pub fn tool_main<A, E>(bin: &'static str, run: impl FnOnce(&A) -> Result<(), E>) -> std::process::ExitCode
where
    A: clap::Parser,
    E: std::fmt::Display,
{
    let matches = A::command().name(bin).bin_name(bin).get_matches();
    let args = match A::from_arg_matches(&matches) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    crate::hangup::install();
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => std::process::ExitCode::from(say_error(bin, e) as u8),
    }
}

#[cfg(test)]
mod tests {
    use protocol::config::TriggerRule;

    use super::*;

    #[test]
    fn overrides_win_over_the_file() {
        let mut raw = RawScenario::default();
        Overrides {
            tc: Some(6.0),
            rule: Some(TriggerRule::Periodic),
            duration: Some(1.0),
            q0: Some(-0.5),
            ..Default::default()
        }
        .apply(&mut raw);
        let s = raw.validate().unwrap();
        assert_eq!(s.controller().tc_s, 6.0);
        assert_eq!(s.trigger().rule, TriggerRule::Periodic);
        assert_eq!(s.ticks(), 1000);
        assert_eq!(s.initial().q_rad, -0.5);
    }

    #[test]
    fn named_values_parse_and_others_are_refused() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct A {
            #[command(flatten)]
            stack: StackArgs,
        }
        let a = A::try_parse_from(["p", "--clock", "stepped", "--rule", "fixed"]).unwrap();
        assert_eq!((a.stack.clock, a.stack.scenario.overrides.rule), (Clock::Stepped, Some(TriggerRule::Fixed)));
        assert_eq!(A::try_parse_from(["p"]).unwrap().stack.clock, Clock::Realtime);
        let e = A::try_parse_from(["p", "--clock", "wall"]).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("stepped") && e.contains("realtime"), "{e}");
    }
}
