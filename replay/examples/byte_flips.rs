//! Byte flips and truncations of any run's `run.mcap`, each read back as `arm replay`
//! reads it: how many were refused, and how many read as whole (a damage missed).
//!
//!     cargo run --release -p replay --example byte_flips -- RUN_DIR [FLIPS] [TRUNCATIONS]
//!
//! A panic or an abort of the reader ends this program: its last line then never comes.

use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use replay::damage::{trial, Damage, Read};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(args.next().ok_or_else(|| anyhow::anyhow!("usage: byte_flips RUN_DIR [FLIPS] [TRUNCATIONS]"))?);
    let flips: u32 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(1000);
    let truncations: u32 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(200);
    let original = replay::Recorded::read(&dir)?;
    let bytes = std::fs::read(dir.join(monitor::records::RUN_MCAP))?;
    let scratch = tempfile::tempdir()?;
    let mut runner = TestRunner::new_with_rng(Config::default(), TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let (mut refused, mut missed) = (0u32, Vec::new());
    let mut damages: Vec<Damage> = Vec::new();
    let flip = (0..bytes.len(), 1u8..=255).prop_map(|(at, mask)| Damage::Flip { at, mask });
    for _ in 0..flips {
        damages.push(flip.new_tree(&mut runner).map_err(|e| anyhow::anyhow!("{e}"))?.current());
    }
    let cut = (0..bytes.len()).prop_map(|len| Damage::Truncate { len });
    for _ in 0..truncations {
        damages.push(cut.new_tree(&mut runner).map_err(|e| anyhow::anyhow!("{e}"))?.current());
    }
    for d in &damages {
        match trial(&original, &bytes, *d, scratch.path())? {
            Read::Refused(_) => refused += 1,
            Read::Whole { same } => missed.push((*d, same)),
        }
    }
    println!(
        "{}: {} bytes; {flips} single-byte flips and {truncations} truncations: {refused} refused, {} read as whole",
        dir.display(),
        bytes.len(),
        missed.len()
    );
    for (d, same) in missed {
        println!("  missed: {d:?} (same samples: {same})");
    }
    Ok(())
}
