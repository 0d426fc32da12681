//! `arm-domain nodes DOMAIN`: the live iceoryx2 nodes of a domain, one `name pid` per
//! line (nothing when the domain is free). The launcher asks it before it starts a stack
//! (one stack per domain) and before it removes a domain's shared memory.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [cmd, domain] = args.as_slice() else {
        eprintln!("usage: arm-domain nodes DOMAIN");
        return ExitCode::from(2);
    };
    if cmd != "nodes" {
        eprintln!("arm-domain: unknown command {cmd:?} (usage: arm-domain nodes DOMAIN)");
        return ExitCode::from(2);
    }
    let listed = runtime::domain_config(domain).and_then(|config| runtime::peers::NodeTable::read_config(&config));
    match listed {
        Ok(nodes) => {
            for name in nodes.alive_names() {
                for pid in nodes.pids(&name) {
                    println!("{name} {pid}");
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("arm-domain: {e}");
            ExitCode::FAILURE
        }
    }
}
