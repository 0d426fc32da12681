//! Two "hosts" on one machine for the networked tests: two network namespaces joined by
//! a veth pair, so the link is a real network device a test can take down (a pulled
//! cable) and bring back. Where namespaces cannot be made (no root, no `ip`), loopback
//! stands in, and says so on stderr: then nothing can take the link down.

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use crate::Result;

/// The two ends: `a` (the plant's host) and `b` (the controller's).
pub struct Hosts {
    /// Namespace names, when namespaces could be made.
    ns: Option<(String, String)>,
    /// Host a's end of the veth pair.
    dev_a: String,
    pub addr_a: String,
    pub addr_b: String,
    /// The port the `a` side's bridge listens on.
    pub port: u16,
}

/// The addresses inside each test's pair of namespaces: they exist only there, on the
/// veth pair the test made itself (one /30, no route out of the pair).
const ADDR_A: &str = "10.77.0.1";
const ADDR_B: &str = "10.77.0.2";

fn ip(args: &[&str]) -> std::result::Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("running ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Hosts {
    /// Makes the pair for the test `tag`; falls back to loopback (with a note on stderr).
    pub fn new(tag: &str) -> Result<Self> {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let id = format!("{}{}", std::process::id() % 100_000, n);
        let (na, nb) = (format!("arm{tag}a{id}"), format!("arm{tag}b{id}"));
        let (va, vb) = (format!("va{id}"), format!("vb{id}"));
        let made = (|| {
            ip(&["netns", "add", &na])?;
            ip(&["netns", "add", &nb])?;
            ip(&["link", "add", &va, "netns", &na, "type", "veth", "peer", "name", &vb, "netns", &nb])?;
            for (ns, dev, addr) in [(&na, &va, ADDR_A), (&nb, &vb, ADDR_B)] {
                ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
                ip(&["-n", ns, "link", "set", dev, "up"])?;
                ip(&["-n", ns, "link", "set", "lo", "up"])?;
            }
            Ok::<(), String>(())
        })();
        match made {
            Ok(()) => {
                Ok(Self { ns: Some((na, nb)), dev_a: va, addr_a: ADDR_A.into(), addr_b: ADDR_B.into(), port: 7447 })
            }
            Err(why) => {
                let _ = ip(&["netns", "del", &na]);
                let _ = ip(&["netns", "del", &nb]);
                eprintln!("net: no network namespaces here ({why}): the two hosts share loopback");
                let port = 20_000 + (std::process::id() % 20_000) as u16 + n as u16 * 7;
                Ok(Self { ns: None, dev_a: va, addr_a: "127.0.0.1".into(), addr_b: "127.0.0.1".into(), port })
            }
        }
    }

    /// Both "hosts" on this machine's loopback, the far side listening on `port`.
    pub fn loopback(port: u16) -> Self {
        Self { ns: None, dev_a: String::new(), addr_a: "127.0.0.1".into(), addr_b: "127.0.0.1".into(), port }
    }

    /// Whether the hosts are namespaces joined by a veth pair (a link that can go down).
    pub fn has_link(&self) -> bool {
        self.ns.is_some()
    }

    /// The command prefix that runs a program on host `a` or `b`.
    pub fn on(&self, host: char) -> Vec<String> {
        match (&self.ns, host) {
            (Some((a, _)), 'a') => vec!["ip".into(), "netns".into(), "exec".into(), a.clone()],
            (Some((_, b)), _) => vec!["ip".into(), "netns".into(), "exec".into(), b.clone()],
            (None, _) => Vec::new(),
        }
    }

    /// The endpoint host `a`'s bridge listens on, and host `b`'s connects to.
    pub fn endpoint(&self) -> String {
        format!("tcp/{}:{}", self.addr_a, self.port)
    }

    /// Takes the link down (`up = false`, a pulled cable) or brings it back, on host a's end.
    pub fn set_link(&self, up: bool) -> Result<()> {
        let (a, _) = self.ns.as_ref().ok_or("no link to take down on loopback")?;
        ip(&["-n", a, "link", "set", &self.dev_a, if up { "up" } else { "down" }])
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        if let Some((a, b)) = &self.ns {
            // Deleting a namespace deletes its end of the veth pair, and so the pair.
            let _ = ip(&["netns", "del", a]);
            let _ = ip(&["netns", "del", b]);
        }
    }
}
