//! `arm nodes DOMAIN`: the live iceoryx2 nodes of a domain, one `name pid` per line.

pub(super) fn nodes(domain: &str) -> anyhow::Result<()> {
    for (name, pid) in crate::domain::live_nodes(domain)? {
        println!("{name} {pid}");
    }
    Ok(())
}
