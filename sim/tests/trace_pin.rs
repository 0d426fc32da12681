//! The reference's trace, pinned: the SHA-256 of `sim --csv` for the paper's Tc = 3 s and
//! Tc = 6 s scenarios, as it was before any speed work on the in-process run. A faster
//! `sim` must produce the same bytes; a change to the law, the plant or the CSV format
//! must change these digests on purpose (and say why in its commit).

use monitor::records::TraceWriter;
use protocol::Scenario;
use sha2::{Digest, Sha256};

fn trace_digest(file: &str) -> String {
    let path = runtime::cli::find(std::path::Path::new(file)).expect("the scenario file");
    let scenario = Scenario::load(&path).expect("a valid scenario");
    let mut bytes = Vec::new();
    {
        let mut w = TraceWriter::new(&mut bytes, scenario.h_s(), scenario.controller().law);
        sim::run(&scenario, |r| w.write(r).expect("writing into memory"));
        w.flush().expect("flushing into memory");
    }
    assert_eq!(
        bytes.iter().filter(|&&b| b == b'\n').count() as u64,
        scenario.ticks() + 1,
        "a header and a row per tick"
    );
    Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn the_tc3_trace_is_bit_for_bit_the_pinned_one() {
    assert_eq!(
        trace_digest("config/paper-tc3.toml"),
        "6c1ae643114b4d28f7df3a26886cccff2f93ba5192b091cdee01a473cd04ef74"
    );
}

#[test]
fn the_tc6_trace_is_bit_for_bit_the_pinned_one() {
    assert_eq!(
        trace_digest("config/paper-tc6.toml"),
        "914cd623a71be25f1f670fb9c243ef7112864d5e18e3fd670b9a805e4f9b4033"
    );
}
