//! How long a replay takes against the run it replays: a 20 s run of the paper's
//! scenario (20 000 ticks) recorded by `sim --out`, then read back, verified (controller
//! and gate, bit for bit), re-simulated (the arm over every recorded interval; a stepped
//! record has no mid-interval switch, a realtime one a few hundred, which cost one RK4
//! stretch more each) and forked at 0, each against the in-process reference run of the
//! same scenario, measured in the same process, medians of 7.
//!
//! `cargo bench -p replay --bench replay`

use std::time::{Duration, Instant};

use protocol::Scenario;

fn median(f: &mut dyn FnMut()) -> Duration {
    let mut t: Vec<Duration> = (0..7)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed()
        })
        .collect();
    t.sort();
    t[3]
}

fn main() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let config = runtime::cli::find(std::path::Path::new("config/paper-tc3.toml"))?;
    let mut raw = protocol::config::RawScenario::from_file(&config)?;
    raw.simulation.duration_s = 20.0;
    let scenario: Scenario = raw.validate()?;
    let manifest = monitor::manifest::Manifest::new(&scenario, &config, protocol::Clock::Stepped, &[]);
    manifest.write(dir.path())?;
    sim::run_recorded(&scenario, dir.path(), |_| {})?;
    let sim_t = median(&mut || {
        sim::run(&scenario, |_| {});
    });
    let mut rec = None;
    let read_t = median(&mut || rec = replay::Recorded::read(dir.path()).ok());
    let rec = rec.ok_or_else(|| anyhow::anyhow!("the records did not read"))?;
    let mut verdict = None;
    let verify_t = median(&mut || verdict = Some(replay::verify(&scenario, &rec)));
    let Some(replay::Verdict::Identical(n)) = verdict else {
        anyhow::bail!("the replay of the bench's own records was not identical: {verdict:?}");
    };
    let mut resimmed = None;
    let resim_t = median(&mut || resimmed = Some(replay::resim::resim(&scenario, &rec)));
    let Some(replay::resim::Resim::Identical(r)) = resimmed else {
        anyhow::bail!("the re-simulation of the bench's own records was not identical: {resimmed:?}");
    };
    let fork_dir = tempfile::tempdir()?;
    let fork_t = median(&mut || {
        let (start, prefix) = replay::fork::start_at(&rec, &scenario, 0).expect("a start at 0");
        replay::fork::run(&scenario, start, &prefix, fork_dir.path()).expect("the fork");
    });
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "replay of a 20 s run (20 000 ticks, {} commands, {} actuations), medians of 7:",
        n.commands, n.actuations
    );
    println!("  sim (in-process reference, no records)  {:8.1} ms   1.00 × sim", ms(sim_t));
    println!("  read run.mcap's samples' channels       {:8.1} ms {:6.2} × sim", ms(read_t), ms(read_t) / ms(sim_t));
    println!(
        "  verify (controller and gate)             {:8.1} ms {:6.2} × sim",
        ms(verify_t),
        ms(verify_t) / ms(sim_t)
    );
    println!(
        "  resim ({} intervals re-integrated)     {:8.1} ms {:6.2} × sim",
        r.intervals,
        ms(resim_t),
        ms(resim_t) / ms(sim_t)
    );
    println!("  fork at 0 (loop and its records)         {:8.1} ms {:6.2} × sim", ms(fork_t), ms(fork_t) / ms(sim_t));
    Ok(())
}
