//! Several stacks on one machine: the phase each one's ticks take, so that their wakes do
//! not queue behind each other on a CPU.
//!
//! The rule: a period holds [`SLOTS`] slots; a new realtime stack takes the least used
//! slot among the running stacks of the same period whose loops share a CPU with its own
//! (unpinned loops share every CPU), the first such in the order 0, 1/2, 1/4, 3/4, 1/8, …
//! of the period (base-2 van der Corput). Any first N stacks are so spread evenly over
//! the period: two are half a period apart, four a quarter.

use protocol::TickGrid;

/// Slots per period.
pub const SLOTS: u64 = 8;

/// The slots in the order they are taken (eighths of the period).
const ORDER: [u64; SLOTS as usize] = [0, 4, 2, 6, 1, 5, 3, 7];

/// A running stack's loop: its period and phase, ns, and its CPUs (empty: not pinned).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loop {
    pub period_ns: u64,
    pub phase_ns: u64,
    pub cpus: Vec<usize>,
}

fn shares_a_cpu(a: &[usize], b: &[usize]) -> bool {
    a.is_empty() || b.is_empty() || a.iter().any(|c| b.contains(c))
}

/// The phase for a new loop of `period_ns` on `cpus`, beside the `running` ones, ns.
pub fn choose(period_ns: u64, cpus: &[usize], running: &[Loop]) -> u64 {
    let period = period_ns.max(1);
    let mut used = [0u32; SLOTS as usize];
    for l in running.iter().filter(|l| l.period_ns == period && shares_a_cpu(cpus, &l.cpus)) {
        // The nearest slot to its phase.
        used[TickGrid::new(period, l.phase_ns).nearest_part(SLOTS) as usize] += 1;
    }
    let least = used.iter().copied().min().unwrap_or(0);
    let slot = ORDER.iter().copied().find(|&s| used[s as usize] == least).unwrap_or(0);
    TickGrid::part_phase_ns(period, slot, SLOTS)
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: u64 = 1_000_000;

    fn on(cpus: &[usize], phase_ns: u64) -> Loop {
        Loop { period_ns: H, phase_ns, cpus: cpus.to_vec() }
    }

    #[test]
    fn any_first_stacks_spread_evenly_over_the_period() {
        let mut running = Vec::new();
        let mut phases = Vec::new();
        for _ in 0..8 {
            let p = choose(H, &[1], &running);
            phases.push(p / 1000);
            running.push(on(&[1], p));
        }
        assert_eq!(phases, vec![0, 500, 250, 750, 125, 625, 375, 875]);
        // A ninth doubles up on the first slot, a tenth on the second.
        let p9 = choose(H, &[1], &running);
        running.push(on(&[1], p9));
        assert_eq!((p9, choose(H, &[1], &running)), (0, 500_000));
    }

    #[test]
    fn only_loops_that_share_a_cpu_and_the_period_count() {
        let running = vec![on(&[0], 0), Loop { period_ns: H / 2, phase_ns: 0, cpus: vec![1] }];
        assert_eq!(choose(H, &[1], &running), 0, "CPU 0's loop and a 2 kHz loop leave slot 0 free");
        assert_eq!(choose(H, &[], &running), 500_000, "an unpinned loop shares every CPU");
        assert_eq!(choose(H, &[0, 1], &running), 500_000);
        // A phase a little off a slot counts for the nearest one.
        assert_eq!(choose(H, &[1], &[on(&[1], 490_000), on(&[1], 3_000)]), 250_000);
    }
}
