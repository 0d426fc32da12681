//! Fork: a recorded run up to tick k, then the in-process reference loop from the
//! recorded state at k (the joint's state, θ̂, the held torque) to the end, with changed
//! parameters. Its records are a whole run: the recorded rows before k, the fork's after.

use std::path::Path;

use monitor::records::TickRecord;
use monitor::{RunStats, Summary};
use plant::ArmState;
use protocol::config::RawScenario;
use protocol::Scenario;
use sim::Start;

use crate::records::Recorded;

/// `scenario` (as TOML) with each `KEY=VALUE` of `sets` written over it: a dotted key
/// (`trigger.nu`), a TOML value (`0.2`, `"relative"`, `true`). The result is validated
/// as any scenario is.
pub fn with_sets(scenario_toml: &str, sets: &[String]) -> anyhow::Result<Scenario> {
    let mut table: toml::Table = scenario_toml.parse()?;
    for set in sets {
        let (key, value) = set
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--set {set}: expected KEY=VALUE, e.g. --set trigger.nu=0.2"))?;
        let value: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
            Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(value.into())),
            Err(_) => toml::Value::String(value.into()),
        };
        let mut path: Vec<&str> = key.trim().split('.').collect();
        let last = path.pop().unwrap_or_default();
        let mut at = &mut table;
        for part in path {
            at = at
                .entry(part)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| anyhow::anyhow!("--set {set}: {part} is not a table of the scenario"))?;
        }
        at.insert(last.to_owned(), value);
    }
    let raw = RawScenario::from_toml(&table.to_string()).map_err(|e| anyhow::anyhow!("--set: {e}"))?;
    Ok(raw.validate()?)
}

/// The tick a fork at `t_s` starts from: ⌈t/h⌉.
pub fn fork_tick(scenario: &Scenario, t_s: f64) -> anyhow::Result<u64> {
    if !(t_s.is_finite() && t_s >= 0.0) {
        anyhow::bail!("--fork-at {t_s}: must be a run time of 0 s or more");
    }
    let k = (t_s / scenario.h_s() - 1e-9).ceil().max(0.0) as u64;
    if k >= scenario.ticks() {
        anyhow::bail!("--fork-at {t_s}: the run ends at {} s", scenario.ticks() as f64 * scenario.h_s());
    }
    Ok(k)
}

/// Where the recorded run stood at tick `k`, for `scenario` (the changed one): the state
/// the plant published at k, the θ̂ the controller used at k (its command's), the torque
/// of the last event before k, and the statistics of the recorded rows before k.
pub fn start_at(rec: &Recorded, scenario: &Scenario, k: u64) -> anyhow::Result<(Start, Vec<TickRecord>)> {
    let state = rec
        .states
        .iter()
        .find(|s| s.sample.tick == k)
        .ok_or_else(|| anyhow::anyhow!("the records hold no state of tick {k}"))?;
    let command = rec
        .commands
        .iter()
        .rev()
        .find(|c| c.sample.tick == k)
        .ok_or_else(|| anyhow::anyhow!("the records hold no command of tick {k}"))?;
    let held_nm = rec.actuations.iter().rev().find(|a| a.sample.tick < k).map(|a| a.sample.u_nm);
    let rows = rec.rows_before(k)?;
    if rows.len() as u64 != k {
        anyhow::bail!("trace.csv holds {} rows before tick {k}", rows.len());
    }
    let mut stats = RunStats::new(scenario);
    let posts: Vec<_> = rec.notices.iter().map(|n| n.sample).collect();
    let mut before = posts.iter().filter(|n| n.tick < k).peekable();
    for (i, r) in rows.iter().enumerate() {
        while let Some(n) = before.next_if(|n| n.tick <= i as u64) {
            stats.follow(n);
        }
        stats.record_tick(r.t_s, r.z1_rad, &r.slots);
        stats.record_psi(r.psi_nm);
        if r.event == 1 {
            stats.record_event(i as u64, r.u_nm);
        }
    }
    let arm = ArmState { q_rad: state.sample.q_rad, q_dot_rad_s: state.sample.q_dot_rad_s };
    Ok((Start { tick: k, arm, law: Some(command.sample.slots), held_nm, stats, posts }, rows))
}

/// Runs the fork and writes its records into `out`: the rows before k as recorded, the
/// fork's from k on.
pub fn run(scenario: &Scenario, start: Start, prefix: &[TickRecord], out: &Path) -> anyhow::Result<Summary> {
    let mut rec = monitor::records::RunRecorder::create(out, scenario.h_s(), scenario.controller().law)?;
    let mut replay = sim::MessageReplay::simulated_from(start.tick);
    let mut failure = None;
    let mut write = |r: &TickRecord| {
        if failure.is_some() {
            return;
        }
        failure = sim::write_tick(&mut rec, &mut replay, r).err();
    };
    prefix.iter().for_each(&mut write);
    let summary = sim::run_from(
        scenario,
        start,
        0.0,
        |x| x,
        |u| u,
        |r| {
            write(r);
            true
        },
    );
    if let Some(e) = failure {
        return Err(e.into());
    }
    rec.finish(&summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_changes_one_key_and_is_validated() {
        let base = Scenario::paper().to_toml();
        let s = with_sets(&base, &["trigger.nu=0.2".into()]).unwrap();
        assert_eq!(s.trigger().nu, 0.2);
        assert_eq!(s.controller(), Scenario::paper().controller(), "nothing else changes");
        let e = with_sets(&base, &["simulation.sample_period_s=-1".into()]).unwrap_err().to_string();
        assert!(e.contains("sample_period_s"), "{e}");
        assert!(with_sets(&base, &["trigger.nu".into()]).is_err(), "KEY=VALUE");
        assert!(with_sets(&base, &["trigger.no_such_key=1".into()]).is_err(), "an unknown key is refused");
    }

    #[test]
    fn a_fork_starts_at_the_tick_of_its_time() {
        let s = Scenario::paper();
        assert_eq!(fork_tick(&s, 0.0).unwrap(), 0);
        assert_eq!(fork_tick(&s, 3.0).unwrap(), 3000);
        assert_eq!(fork_tick(&s, 3.0004).unwrap(), 3001);
        assert!(fork_tick(&s, -1.0).is_err() && fork_tick(&s, 1e9).is_err());
    }
}
