//! Loss detection from sequence numbers. Each sender numbers its messages on a topic from 0;
//! a jump forward is a gap (messages lost between sender and recorder), a repeat is a duplicate
//! (the lockstep plant republishes a state nobody answered), a jump back is a restart of the
//! sender. Topics with several senders (events, loop statistics) are tracked per sender.

use serde::Serialize;

/// What one sequence number means after the previous one of its sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The sender's first message.
    First,
    /// The expected next number.
    Next,
    /// The same number again.
    Duplicate,
    /// `missing` messages were lost: `first_missing ..= first_missing + missing - 1`.
    Gap { first_missing: u64, missing: u64 },
    /// The number went back: the sender restarted (counted as a new start, not a loss).
    Restart { previous: u64 },
}

/// Counts over one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SeqCounts {
    /// Messages seen.
    pub count: u64,
    /// Sequence gaps (places where messages are missing).
    pub gaps: u64,
    /// Messages missing in those gaps.
    pub missing: u64,
    pub duplicates: u64,
    pub restarts: u64,
}

/// Sequence tracking of one topic, per sender.
#[derive(Debug, Clone, Default)]
pub struct TopicSeq {
    last: Vec<(u32, u64)>,
    pub counts: SeqCounts,
}

impl TopicSeq {
    /// Records message `seq` from `source` (0 for single-sender topics).
    pub fn observe(&mut self, source: u32, seq: u64) -> SeqEvent {
        self.counts.count += 1;
        let slot = match self.last.iter().position(|(s, _)| *s == source) {
            Some(i) => &mut self.last[i].1,
            None => {
                self.last.push((source, seq));
                return SeqEvent::First;
            }
        };
        let prev = *slot;
        *slot = seq;
        if seq == prev.wrapping_add(1) {
            SeqEvent::Next
        } else if seq == prev {
            self.counts.duplicates += 1;
            SeqEvent::Duplicate
        } else if seq > prev {
            let missing = seq - prev - 1;
            self.counts.gaps += 1;
            self.counts.missing += missing;
            SeqEvent::Gap { first_missing: prev + 1, missing }
        } else {
            self.counts.restarts += 1;
            SeqEvent::Restart { previous: prev }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_duplicates_restarts() {
        let mut t = TopicSeq::default();
        let events: Vec<_> = [5, 6, 6, 9, 10, 0, 1].iter().map(|&s| t.observe(0, s)).collect();
        assert_eq!(
            events,
            [
                SeqEvent::First,
                SeqEvent::Next,
                SeqEvent::Duplicate,
                SeqEvent::Gap { first_missing: 7, missing: 2 },
                SeqEvent::Next,
                SeqEvent::Restart { previous: 10 },
                SeqEvent::Next
            ]
        );
        assert_eq!(t.counts, SeqCounts { count: 7, gaps: 1, missing: 2, duplicates: 1, restarts: 1 });
    }

    #[test]
    fn senders_are_tracked_apart() {
        let mut t = TopicSeq::default();
        for (src, seq) in [(1, 0), (2, 0), (1, 1), (2, 1), (2, 2), (1, 2)] {
            t.observe(src, seq);
        }
        assert_eq!(t.counts.gaps, 0);
        assert_eq!(t.observe(1, 4), SeqEvent::Gap { first_missing: 3, missing: 1 });
    }
}
