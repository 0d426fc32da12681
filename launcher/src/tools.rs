//! The tools `arm` runs as programs of their own (`arm X …` is `arm-X …`, as git and
//! cargo do): the live view, `arm top`, and the report, sweep and bench. They carry the
//! heavy dependencies (the Foxglove SDK and tokio, ratatui, plotters), which a run does
//! not need, so `./launch.sh` builds a run's `arm` in minutes and each tool is built when
//! its package is (`./test.sh` builds every one).

use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;

/// A tool's arguments, handed on untouched (its own `--help` answers).
#[derive(Debug, clap::Args)]
pub struct ToolArgs {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0.., value_name = "ARGS")]
    args: Vec<OsString>,
}

/// `arm NAME` runs the program `arm-NAME` of this package: the tool and the package that
/// builds it.
pub const TOOLS: [(&str, &str); 5] =
    [("view", "viewer"), ("top", "top"), ("report", "report"), ("sweep", "report"), ("bench", "report")];

/// Where `arm-NAME` is: beside this `arm`.
pub fn path(name: &str) -> PathBuf {
    runtime::cli::binaries_dir().unwrap_or_default().join(format!("arm-{name}"))
}

/// Why `arm-NAME` at `path` cannot run, if it is not built.
fn not_built(name: &str, path: &std::path::Path) -> Option<String> {
    let package = TOOLS.iter().find(|(n, _)| *n == name).map(|(_, p)| *p)?;
    (!path.is_file()).then(|| {
        format!(
            "{} is not built (./launch.sh builds only what a run starts): `cargo build --release -p {package}` builds it, \
             ./test.sh builds every tool",
            path.display(),
        )
    })
}

/// Why `arm-NAME` cannot run, if it is not built.
pub fn missing(name: &str) -> Option<String> {
    not_built(name, &path(name))
}

/// Replaces this process by `arm-NAME ARGS…`; returns only when that fails (status 1).
pub fn run(name: &str, args: &ToolArgs) -> i32 {
    let path = path(name);
    if let Some(why) = not_built(name, &path) {
        runtime::say!("arm {name}: {why}");
        return 1;
    }
    let err = std::process::Command::new(&path).args(&args.args).exec();
    runtime::say!("arm {name}: running {}: {err}", path.display());
    1
}
