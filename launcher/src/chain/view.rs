//! `--view` for a chain: one `arm view` per joint, each serving its joint's domain as a
//! one-joint run (its own topics and statistics, as Foxglove shows one stack), the first
//! joint on --view's port and each next one a port above; port 0: each on any free port,
//! which it prints.

use std::process::Child;

use crate::run::children::Children;

/// Each joint's ADDR:PORT for `--view bind`, or why the chain cannot have them.
pub(super) fn binds(bind: &str, joints: usize) -> Result<Vec<String>, String> {
    let (host, port, _) = runtime::cli::parse_bind(bind).map_err(|e| e.replace("--bind", "--view"))?;
    let host = if host.contains(':') { format!("[{host}]") } else { host };
    if port == 0 {
        return Ok(vec![format!("{host}:0"); joints]);
    }
    let last = u32::from(port) + joints as u32 - 1;
    if last > u32::from(u16::MAX) {
        return Err(format!(
            "--view {bind}: a chain of {joints} joints serves one joint a port, {port} to {last}, past 65535"
        ));
    }
    Ok((0..joints as u16).map(|i| format!("{host}:{}", port + i)).collect())
}

/// Starts each joint's viewer: `joints` are each joint's domain and scenario file.
pub(super) fn start(children: &Children, joints: &[(String, String)], binds: &[String]) -> Vec<Child> {
    let clock = children.plan.args.clock.to_string();
    joints
        .iter()
        .zip(binds)
        .filter_map(|((domain, scenario), bind)| {
            let args = ["--config", scenario, "--clock", &clock, "--domain", domain].map(str::to_owned);
            crate::run::view(children, &args, bind)
        })
        .collect()
}

/// Stops every joint's viewer (each ends by itself after its joint's end markers).
pub(super) fn stop(viewers: Vec<Child>) {
    for v in viewers {
        crate::run::stop_viewer(v);
    }
}

#[cfg(test)]
mod tests {
    use super::binds;

    #[test]
    fn each_joint_has_its_port_and_the_last_must_exist() {
        assert_eq!(binds("127.0.0.1:8765", 3).unwrap(), ["127.0.0.1:8765", "127.0.0.1:8766", "127.0.0.1:8767"]);
        assert_eq!(binds("127.0.0.1:0", 2).unwrap(), ["127.0.0.1:0", "127.0.0.1:0"]);
        assert_eq!(binds("[::1]:9000", 2).unwrap(), ["[::1]:9000", "[::1]:9001"]);
        let e = binds("127.0.0.1:65535", 2).unwrap_err();
        assert!(e.contains("65535 to 65536") && e.starts_with("--view 127.0.0.1:65535"), "{e}");
        assert!(binds("localhost:8765", 2).unwrap_err().starts_with("--view localhost:8765"));
    }
}
