//! The tick grid: the instants a loop ticks at on CLOCK_MONOTONIC, every period from a
//! phase. One definition of a deadline, of the period an instant falls in and of a
//! phase's place in the period, used by the plant host (its deadlines), the bus host (the
//! period its joints' ticks share a Sync Read in), the launcher (the phase a new stack
//! takes beside the running ones) and the monitor (the ticks a silence should have held).

/// Ticks every `period_ns` of CLOCK_MONOTONIC from tick 0 at `origin_ns` on: the instants
/// whose remainder modulo the period is the grid's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickGrid {
    period_ns: u64,
    origin_ns: u64,
}

impl TickGrid {
    /// The grid of `period_ns` (at least 1 ns) at `phase_ns` modulo the period, its tick 0
    /// the first such instant.
    pub fn new(period_ns: u64, phase_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self { period_ns, origin_ns: phase_ns % period_ns }
    }

    /// The grid of a sample period of `h_s` seconds ([`crate::period_ns`], rounded).
    pub fn of_period_s(h_s: f64, phase_ns: u64) -> Self {
        Self::new(crate::period_ns(h_s), phase_ns)
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The ticks' remainder modulo the period, ns.
    pub fn phase_ns(&self) -> u64 {
        self.origin_ns % self.period_ns
    }

    /// How long `ticks` periods last, ns (saturating): the time a stream that keeps the
    /// grid takes to publish that many ticks.
    pub fn span_ns(&self, ticks: u64) -> u64 {
        ticks.saturating_mul(self.period_ns)
    }

    /// The deadline of tick `k`, CLOCK_MONOTONIC ns.
    pub fn deadline(&self, k: u64) -> u64 {
        self.origin_ns + k * self.period_ns
    }

    /// The first instant on the grid at least a period after `now_ns`: where a loop
    /// started at `now_ns` puts its first deadline.
    pub fn first_after(&self, now_ns: u64) -> u64 {
        let earliest = now_ns + self.period_ns;
        let base = earliest - earliest % self.period_ns + self.phase_ns();
        if base >= earliest {
            base
        } else {
            base + self.period_ns
        }
    }

    /// The grid of a loop started at `now_ns`, its tick 0 the first deadline: with a phase,
    /// the first instant at that phase a period on (so stacks started apart keep the phases
    /// they were given); without one, exactly a period on.
    pub fn starting(now_ns: u64, period_ns: u64, phase_ns: Option<u64>) -> Self {
        let period_ns = period_ns.max(1);
        let origin_ns = match phase_ns {
            Some(phase) => Self::new(period_ns, phase).first_after(now_ns),
            None => now_ns + period_ns,
        };
        Self { period_ns, origin_ns }
    }

    /// The period `t_ns` falls in, counted on CLOCK_MONOTONIC from the first instant at the
    /// grid's phase: two instants with the same slot lie between the same two ticks.
    pub fn slot(&self, t_ns: u64) -> u64 {
        t_ns.saturating_sub(self.phase_ns()) / self.period_ns
    }

    /// Which of `parts` equal parts of the period the grid's phase is nearest to (0 to
    /// `parts` − 1; the last part's upper half wraps to 0).
    pub fn nearest_part(&self, parts: u64) -> u64 {
        let parts = parts.max(1);
        (self.phase_ns() * parts + self.period_ns / 2) / self.period_ns % parts
    }

    /// The phase of the start of part `part` of `parts` of the period, ns.
    pub fn part_phase_ns(period_ns: u64, part: u64, parts: u64) -> u64 {
        part * period_ns.max(1) / parts.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: u64 = 1_000_000;

    #[test]
    fn a_phase_puts_the_first_deadline_on_its_grid_at_least_a_period_on() {
        let on = |phase| TickGrid::new(H, phase);
        assert_eq!(on(250_000).first_after(5_300_000), 7_250_000);
        assert_eq!(on(250_000).first_after(5_200_000), 6_250_000);
        assert_eq!(on(250_000).first_after(5_250_000), 6_250_000, "exactly on the grid");
        assert_eq!(on(1_250_000), on(250_000), "a phase is taken modulo the period");
        for now in (0..3 * H).step_by(37_123) {
            for phase in [0, 1, 499_999, 999_999] {
                let d = on(phase).first_after(now);
                assert_eq!(d % H, phase, "on the grid: now {now}, phase {phase}");
                assert!(d >= now + H && d < now + 2 * H, "within [now + h, now + 2h): now {now}, phase {phase}");
            }
        }
    }

    #[test]
    fn a_started_loops_tick_0_is_its_first_deadline_and_its_ticks_a_period_apart() {
        let g = TickGrid::starting(5_300_000, H, None);
        assert_eq!((g.deadline(0), g.deadline(3), g.phase_ns()), (6_300_000, 9_300_000, 300_000));
        let g = TickGrid::starting(5_300_000, H, Some(250_000));
        assert_eq!((g.deadline(0), g.deadline(1), g.phase_ns()), (7_250_000, 8_250_000, 250_000));
    }

    #[test]
    fn a_span_of_ticks_is_that_many_periods_and_saturates() {
        let g = TickGrid::new(H, 250_000);
        assert_eq!(g.span_ns(0), 0);
        assert_eq!(g.span_ns(3), g.deadline(3) - g.deadline(0));
        assert_eq!(g.span_ns(u64::MAX), u64::MAX);
    }

    #[test]
    fn instants_between_the_same_two_ticks_share_a_slot() {
        let g = TickGrid::new(H, 250_000);
        assert_eq!(g.slot(1_250_000), g.slot(2_249_999));
        assert_eq!(g.slot(2_250_000), g.slot(1_250_000) + 1);
        assert_eq!(g.slot(0), 0, "before the first tick");
    }

    #[test]
    fn a_phase_is_placed_in_the_nearest_part_of_the_period() {
        let part = |phase| TickGrid::new(H, phase).nearest_part(8);
        assert_eq!(part(0), 0);
        assert_eq!(part(125_000), 1);
        assert_eq!(part(130_000), 1);
        assert_eq!(part(990_000), 0, "the last part's upper half wraps");
        for p in 0..8 {
            assert_eq!(part(TickGrid::part_phase_ns(H, p, 8)), p);
        }
    }
}
