//! `zenoh-router`: a Zenoh router for a fleet of bridges in client mode (one router, N
//! arms), with the bridge's settings: explicit endpoints, no scouting, the same lease.
//! Runs until SIGINT/SIGTERM.

use bridge::session::LinkArgs;
use clap::Parser;
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(version, about = "A Zenoh router for bridges in --mode client (e.g. one router for a lab of arms)")]
struct Args {
    #[command(flatten)]
    link: LinkArgs,
}

fn main() {
    let args = Args::parse();
    zenoh::init_log_from_env_or("error");
    // SIGINT/SIGTERM are blocked before Zenoh starts its threads (they inherit the mask),
    // so the main thread takes them in sigwait and closes the session.
    // SAFETY: a zeroed sigset_t is initialised by sigemptyset; the calls get valid pointers.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    };
    let mut config = match args.link.config() {
        Ok(c) => c,
        Err(e) => {
            runtime::say!("zenoh-router: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = config.insert_json5("mode", "\"router\"") {
        runtime::say!("zenoh-router: mode: {e}");
        std::process::exit(2);
    }
    let session = match zenoh::open(config).wait() {
        Ok(s) => s,
        Err(e) => {
            runtime::say!("zenoh-router: opening the session: {e}");
            std::process::exit(1);
        }
    };
    runtime::say!("zenoh-router: routing on {}", args.link.listen.join(", "));
    let mut sig = 0;
    // SAFETY: `set` holds the two blocked signals; `sig` is writable.
    unsafe { libc::sigwait(&set, &mut sig) };
    let _ = session.close().wait();
}
