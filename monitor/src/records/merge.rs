//! The log-time merge of run.mcap's messages: they reach the recorder a service at a
//! time, and go out in the order of their log time across every channel.
//!
//! Each channel's messages come in nearly always in log-time order (a service's samples
//! are published tick after tick), so each channel keeps a queue in that order and the
//! merge takes the oldest of the queues' fronts: a look at each channel a message, over
//! memory read in order. A message older than its channel's newest is put in its place.
//! The order is that of (log time, channel, sequence), ties included.

use std::collections::VecDeque;

/// A message held for the merge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Held {
    pub log_time: u64,
    pub sequence: u32,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// The held messages of `N` channels.
#[derive(Debug)]
pub struct Merge<const N: usize> {
    queues: [VecDeque<Held>; N],
}

impl<const N: usize> Default for Merge<N> {
    fn default() -> Self {
        Self { queues: std::array::from_fn(|_| VecDeque::new()) }
    }
}

impl<const N: usize> Merge<N> {
    /// Holds `m` on `channel` (< N), after every message of that channel with a log time
    /// at or before its own.
    pub fn push(&mut self, channel: usize, m: Held) {
        let q = &mut self.queues[channel];
        if q.back().is_none_or(|b| b.log_time <= m.log_time) {
            q.push_back(m);
        } else {
            let at = q.partition_point(|h| h.log_time <= m.log_time);
            q.insert(at, m);
        }
    }

    /// The oldest held message if its log time is at or before `until` (any, for None),
    /// with its channel; of equal log times, the lowest channel's.
    pub fn pop(&mut self, until: Option<u64>) -> Option<(usize, Held)> {
        let mut oldest: Option<(usize, u64)> = None;
        for (i, q) in self.queues.iter().enumerate() {
            if let Some(front) = q.front() {
                if oldest.is_none_or(|(_, t)| front.log_time < t) {
                    oldest = Some((i, front.log_time));
                }
            }
        }
        let (i, t) = oldest?;
        if until.is_some_and(|u| t > u) {
            return None;
        }
        self.queues[i].pop_front().map(|m| (i, m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn held(log_time: u64, sequence: u32) -> Held {
        Held { log_time, sequence, publish_time: 0, data: vec![sequence as u8] }
    }

    fn drain(m: &mut Merge<3>, until: Option<u64>) -> Vec<(usize, u64, u32)> {
        std::iter::from_fn(|| m.pop(until)).map(|(c, h)| (c, h.log_time, h.sequence)).collect()
    }

    #[test]
    fn messages_go_out_in_log_time_then_channel_then_sequence_order() {
        // What a heap of (log time, channel, sequence) would give, from arrivals a
        // channel at a time, one of them late within its channel.
        let arrivals =
            [(1, 20, 0), (1, 30, 1), (1, 10, 2), (0, 10, 0), (0, 20, 1), (2, 20, 0), (0, 20, 2), (2, 5, 1), (1, 30, 3)];
        let mut m = Merge::<3>::default();
        for (c, t, s) in arrivals {
            m.push(c, held(t, s));
        }
        let mut expected = arrivals.to_vec();
        expected.sort_by_key(|&(c, t, s)| (t, c, s));
        assert_eq!(drain(&mut m, None), expected);
    }

    #[test]
    fn nothing_newer_than_the_bound_goes_out_until_it_moves() {
        let mut m = Merge::<3>::default();
        for (c, t) in [(0, 10), (1, 15), (0, 20), (2, 30)] {
            m.push(c, held(t, 0));
        }
        assert_eq!(drain(&mut m, Some(15)), [(0, 10, 0), (1, 15, 0)]);
        assert_eq!(drain(&mut m, Some(25)), [(0, 20, 0)]);
        assert_eq!(drain(&mut m, None), [(2, 30, 0)]);
        assert!(m.pop(None).is_none());
    }
}
