//! A terminal for the tests: a tmux server of one test (its own socket) runs a command in
//! a detached session; send-keys types, capture-pane reads the screen.

use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// How long [`Tmux::wait_for`] waits for a screen.
const BOUND: Duration = Duration::from_secs(60);

/// A tmux server of this test alone (its own socket), killed on drop.
pub struct Tmux {
    socket: String,
}

impl Tmux {
    pub fn cmd(&self, args: &[&str]) -> Output {
        Command::new("tmux")
            .args(["-L", &self.socket, "-f", "/dev/null"])
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("tmux {args:?}: {e} (this test needs tmux: apt-get install tmux)"))
    }

    /// Starts `command` in a detached session of `width` × `height` cells.
    pub fn start(socket: &str, command: &str, width: u16, height: u16) -> Self {
        let t = Tmux { socket: socket.to_owned() };
        let (w, h) = (width.to_string(), height.to_string());
        let out = t.cmd(&["new-session", "-d", "-s", "top", "-x", &w, "-y", &h, command]);
        assert!(out.status.success(), "tmux new-session: {}", String::from_utf8_lossy(&out.stderr));
        t
    }

    pub fn screen(&self) -> String {
        String::from_utf8_lossy(&self.cmd(&["capture-pane", "-p", "-t", "top"]).stdout).into_owned()
    }

    pub fn keys(&self, keys: &str) {
        self.cmd(&["send-keys", "-t", "top", keys]);
    }

    pub fn pane_pid(&self) -> u32 {
        let out = self.cmd(&["display-message", "-p", "-t", "top", "#{pane_pid}"]);
        String::from_utf8_lossy(&out.stdout).trim().parse().unwrap_or(0)
    }

    pub fn alive(&self) -> bool {
        self.cmd(&["has-session", "-t", "top"]).status.success()
    }

    /// The screen once `ready` holds for it (polled: a screen has no event to wait on).
    pub fn wait_for(&self, what: &str, ready: impl Fn(&str) -> bool) -> String {
        let until = Instant::now() + BOUND;
        loop {
            let s = self.screen();
            if ready(&s) {
                return s;
            }
            assert!(Instant::now() < until, "the terminal never showed {what} within {BOUND:?}; its screen:\n{s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.cmd(&["kill-server"]);
    }
}


impl Tmux {
    /// Closes the session's window as a user closing the terminal does: tmux hangs up
    /// the pane's terminal (its processes get SIGHUP) and exits.
    pub fn close(&self) {
        self.cmd(&["kill-server"]);
    }
}
