//! What listing a domain's nodes costs, the reason the peer watch lists them only until
//! it knows each peer's process: `cargo run --release -p runtime --example
//! node_list_cost -- DOMAIN` while a stack runs in DOMAIN (`./launch.sh --domain DOMAIN`).

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let domain = std::env::args().nth(1).unwrap_or_else(|| "arm".into());
    let stack = runtime::Stack::join(&domain, "probe", protocol::Clock::Realtime)?;
    let mut us = Vec::new();
    let mut nodes = 0;
    for _ in 0..200 {
        let t = Instant::now();
        nodes = runtime::peers::NodeTable::read(&stack)?.alive_names().len();
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    us.sort_by(f64::total_cmp);
    println!(
        "Node::list over {nodes} node names in domain {domain}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (200 calls)",
        us[100], us[197], us[199]
    );
    Ok(())
}
