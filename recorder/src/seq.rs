//! Loss detection from sequence numbers. Each sender numbers its messages on a topic from 0;
//! a jump forward is a gap (messages lost between sender and recorder), a repeat is a duplicate
//! (the lockstep plant republishes a state nobody answered), a jump back is a restart of the
//! sender. Topics with several senders (events, loop statistics) are tracked per sender.
//!
//! Every observation is O(1) (amortised) in time whatever the input, and memory is bounded: a
//! crafted log or a flood of messages with made-up sources cannot slow the recorder down.

use std::collections::{HashMap, HashSet, VecDeque};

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

/// Senders tracked per topic. Our topics have at most a handful; a message from a sender beyond
/// this many counts as that sender's first and is not tracked further.
pub const MAX_SENDERS: usize = 256;

/// Sequence tracking of one topic, per sender.
#[derive(Debug, Clone, Default)]
pub struct TopicSeq {
    last: HashMap<u32, u64>,
    pub counts: SeqCounts,
}

impl TopicSeq {
    /// Records message `seq` from `source` (0 for single-sender topics).
    pub fn observe(&mut self, source: u32, seq: u64) -> SeqEvent {
        self.counts.count += 1;
        let full = self.last.len() >= MAX_SENDERS;
        let slot = match self.last.get_mut(&source) {
            Some(slot) => slot,
            None => {
                if !full {
                    self.last.insert(source, seq);
                }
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
            SeqEvent::Gap {
                first_missing: prev + 1,
                missing,
            }
        } else {
            self.counts.restarts += 1;
            SeqEvent::Restart { previous: prev }
        }
    }
}

/// Loss detection for a topic numbered by the sequence of another: a reference carries the
/// `seq` of the state it was computed for, and one follows every command, so the references
/// expected are the commands' `state_seq`s (the controller may skip states; that is no loss).
///
/// The recorder drains the two topics one after the other, so a reference may be taken before
/// its command: references not yet expected are remembered for a while.
#[derive(Debug, Clone, Default)]
pub struct AnswerTracker {
    /// State seqs of commands whose reference has not arrived, ascending.
    pending: VecDeque<u64>,
    /// Recent references that arrived before their command ...
    early: HashSet<u64>,
    /// ... in arrival order, to forget the oldest (may hold seqs no longer in `early`).
    early_order: VecDeque<u64>,
    last: Option<u64>,
    pub counts: SeqCounts,
}

/// Commands remembered while their references are awaited, and early references kept.
const PENDING_MAX: usize = 1 << 16;
const EARLY_MAX: usize = 1 << 12;

impl AnswerTracker {
    /// A command answering state `state_seq` was received: a reference for it is expected.
    pub fn expect(&mut self, state_seq: u64) {
        if self.early.remove(&state_seq) {
            return;
        }
        if self.pending.back().is_some_and(|&b| state_seq < b) {
            // The plant restarted: what was awaited before will not come.
            self.pending.clear();
        }
        if self.pending.len() == PENDING_MAX {
            self.pending.pop_front();
        }
        self.pending.push_back(state_seq);
    }

    /// A message numbered `seq` was received; returns a gap if references expected before it
    /// are missing (they would have arrived first: one publisher's messages stay in order).
    pub fn observe(&mut self, seq: u64) -> SeqEvent {
        self.counts.count += 1;
        let prev = self.last.replace(seq);
        match prev {
            Some(p) if seq == p => {
                self.counts.duplicates += 1;
                return SeqEvent::Duplicate;
            }
            Some(p) if seq < p => {
                // Everything still awaited is above the previous reference, so above `seq`.
                self.counts.restarts += 1;
                self.early.clear();
                self.early_order.clear();
            }
            _ => {}
        }
        let mut missing = 0;
        let mut first_missing = None;
        let mut matched = false;
        while let Some(&f) = self.pending.front() {
            if f > seq {
                break;
            }
            self.pending.pop_front();
            if f == seq {
                matched = true;
                break;
            }
            first_missing.get_or_insert(f);
            missing += 1;
        }
        if !matched && self.early.insert(seq) {
            if self.early_order.len() == EARLY_MAX
                && let Some(oldest) = self.early_order.pop_front()
            {
                self.early.remove(&oldest);
            }
            self.early_order.push_back(seq);
        }
        match first_missing {
            Some(first_missing) => {
                self.counts.gaps += 1;
                self.counts.missing += missing;
                SeqEvent::Gap {
                    first_missing,
                    missing,
                }
            }
            None if prev.is_none() => SeqEvent::First,
            None => SeqEvent::Next,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_duplicates_restarts() {
        let mut t = TopicSeq::default();
        let events: Vec<_> = [5, 6, 6, 9, 10, 0, 1]
            .iter()
            .map(|&s| t.observe(0, s))
            .collect();
        assert_eq!(
            events,
            [
                SeqEvent::First,
                SeqEvent::Next,
                SeqEvent::Duplicate,
                SeqEvent::Gap {
                    first_missing: 7,
                    missing: 2
                },
                SeqEvent::Next,
                SeqEvent::Restart { previous: 10 },
                SeqEvent::Next
            ]
        );
        assert_eq!(
            t.counts,
            SeqCounts {
                count: 7,
                gaps: 1,
                missing: 2,
                duplicates: 1,
                restarts: 1
            }
        );
    }

    #[test]
    fn answers_follow_the_commands() {
        let mut t = AnswerTracker::default();
        // The controller skipped state 2: no loss. The reference of state 4 is lost.
        for s in [0, 1, 3] {
            t.expect(s);
            assert!(!matches!(t.observe(s), SeqEvent::Gap { .. }));
        }
        t.expect(4);
        t.expect(5);
        assert_eq!(
            t.observe(5),
            SeqEvent::Gap {
                first_missing: 4,
                missing: 1
            }
        );
        // A plant restart: awaited references of the old run are not counted.
        t.expect(6);
        t.expect(0);
        assert_eq!(t.observe(0), SeqEvent::Next);
        assert_eq!(
            t.counts,
            SeqCounts {
                count: 5,
                gaps: 1,
                missing: 1,
                duplicates: 0,
                restarts: 1
            }
        );
    }

    #[test]
    fn a_reference_taken_before_its_command_is_no_loss() {
        let mut t = AnswerTracker::default();
        t.expect(0);
        assert_eq!(t.observe(0), SeqEvent::First);
        // Reference 1 is drained before command 1, then command 1 and 2 and reference 2 come.
        assert_eq!(t.observe(1), SeqEvent::Next);
        t.expect(1);
        t.expect(2);
        assert_eq!(t.observe(2), SeqEvent::Next);
        assert_eq!(t.counts.missing, 0);
    }

    #[test]
    fn senders_are_tracked_apart() {
        let mut t = TopicSeq::default();
        for (src, seq) in [(1, 0), (2, 0), (1, 1), (2, 1), (2, 2), (1, 2)] {
            t.observe(src, seq);
        }
        assert_eq!(t.counts.gaps, 0);
        assert_eq!(
            t.observe(1, 4),
            SeqEvent::Gap {
                first_missing: 3,
                missing: 1
            }
        );
    }

    #[test]
    fn made_up_senders_are_bounded() {
        let mut t = TopicSeq::default();
        for src in 0..10_000u32 {
            assert_eq!(t.observe(src, 7), SeqEvent::First);
        }
        assert_eq!(t.last.len(), MAX_SENDERS);
        // The senders tracked first are still tracked.
        assert_eq!(t.observe(3, 8), SeqEvent::Next);
        assert_eq!(t.counts.count, 10_001);
    }

    #[test]
    fn early_references_are_bounded_and_forgotten_oldest_first() {
        let mut t = AnswerTracker::default();
        // References with no command yet: only the newest EARLY_MAX are remembered.
        let n = EARLY_MAX as u64 + 10;
        for s in 0..n {
            t.observe(s);
        }
        assert_eq!(t.early.len(), EARLY_MAX);
        assert!(t.early_order.len() <= EARLY_MAX);
        assert!(!t.early.contains(&0) && t.early.contains(&(n - 1)));
        // A remembered one is matched by its command and not awaited.
        t.expect(n - 1);
        assert!(t.pending.is_empty());
        assert!(!t.early.contains(&(n - 1)));
    }

    #[test]
    fn a_restart_keeps_what_is_still_awaited() {
        let mut t = AnswerTracker::default();
        for s in [5, 6, 7, 8] {
            t.expect(s);
        }
        assert_eq!(
            t.observe(7),
            SeqEvent::Gap {
                first_missing: 5,
                missing: 2
            }
        );
        // The reference number goes back: the sender restarted. What was early is forgotten;
        // the command still awaited stays awaited.
        assert_eq!(t.observe(3), SeqEvent::Next);
        assert_eq!(t.counts.restarts, 1);
        assert_eq!(t.pending, [8]);
        assert_eq!(t.early, HashSet::from([3]));
    }
}
