//! The bounded, numbered event queue between the IPC thread (which must never block) and the
//! Zenoh side. The IPC thread pushes each event's CDR bytes and gets its bridge number (1, 2,
//! ...); when the queue is full the oldest is dropped and counted. The Zenoh side publishes the
//! ones it has not published yet, and a shore back from a partition asks for those numbered
//! above the last it saw (`asv/<i>/events/history?since=N`).

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// One queued event: its bridge number and CDR payload.
pub type Numbered = (u64, Vec<u8>);

#[derive(Debug)]
struct Ring {
    items: VecDeque<Numbered>,
    capacity: usize,
    last: u64,
    dropped: u64,
}

/// The counters of the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QueueCounts {
    /// Number of the newest event (0: none yet).
    pub last: u64,
    /// Events dropped because the queue was full.
    pub dropped: u64,
    /// Events kept.
    pub kept: usize,
}

/// The queue (shared by reference between threads).
#[derive(Debug)]
pub struct EventQueue {
    ring: Mutex<Ring>,
    pushed: Condvar,
}

impl EventQueue {
    /// A queue keeping at most `capacity` (at least 1) events.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            ring: Mutex::new(Ring {
                items: VecDeque::with_capacity(capacity),
                capacity,
                last: 0,
                dropped: 0,
            }),
            pushed: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Ring> {
        // A panicking holder leaves the ring consistent (every change is one push or pop).
        self.ring
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Queues `cdr`, dropping the oldest when full; returns its number.
    pub fn push(&self, cdr: Vec<u8>) -> u64 {
        let mut r = self.lock();
        if r.items.len() == r.capacity {
            r.items.pop_front();
            r.dropped += 1;
        }
        r.last += 1;
        let n = r.last;
        r.items.push_back((n, cdr));
        drop(r);
        self.pushed.notify_all();
        n
    }

    /// Appends to `out` the kept events numbered above `after`, oldest first, at most `max`.
    pub fn since(&self, after: u64, max: usize, out: &mut Vec<Numbered>) {
        let r = self.lock();
        // Numbers are consecutive in the ring: the first above `after` is at a known index.
        let first = r.items.front().map_or(0, |(n, _)| *n);
        let skip =
            usize::try_from(after.saturating_add(1).saturating_sub(first)).unwrap_or(usize::MAX);
        out.extend(r.items.iter().skip(skip).take(max).cloned());
    }

    /// Waits at most `timeout` for an event numbered above `after`; whether there is one.
    pub fn wait_newer(&self, after: u64, timeout: Duration) -> bool {
        let r = self.lock();
        let (r, _) = self
            .pushed
            .wait_timeout_while(r, timeout, |r| r.last <= after)
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        r.last > after
    }

    /// The counters.
    pub fn counts(&self) -> QueueCounts {
        let r = self.lock();
        QueueCounts {
            last: r.last,
            dropped: r.dropped,
            kept: r.items.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(q: &EventQueue, after: u64, max: usize) -> Vec<u64> {
        let mut out = Vec::new();
        q.since(after, max, &mut out);
        out.iter().map(|(n, _)| *n).collect()
    }

    #[test]
    fn oldest_dropped_and_counted_numbers_kept_in_order() {
        let q = EventQueue::new(3);
        for i in 0..5u8 {
            assert_eq!(q.push(vec![i]), u64::from(i) + 1);
        }
        assert_eq!(
            q.counts(),
            QueueCounts {
                last: 5,
                dropped: 2,
                kept: 3
            }
        );
        assert_eq!(numbers(&q, 0, 10), [3, 4, 5]);
        assert_eq!(numbers(&q, 3, 10), [4, 5]);
        assert_eq!(numbers(&q, 5, 10), Vec::<u64>::new());
        assert_eq!(numbers(&q, 99, 10), Vec::<u64>::new());
        assert_eq!(numbers(&q, 0, 2), [3, 4]);
        let mut out = Vec::new();
        q.since(4, 10, &mut out);
        assert_eq!(out, vec![(5, vec![4])], "payload travels with its number");
    }

    #[test]
    fn a_waiter_wakes_on_push_from_another_thread() {
        let q = std::sync::Arc::new(EventQueue::new(4));
        assert!(!q.wait_newer(0, Duration::from_millis(10)));
        let pusher = {
            let q = q.clone();
            std::thread::spawn(move || q.push(vec![1]))
        };
        assert!(q.wait_newer(0, Duration::from_secs(10)));
        assert_eq!(pusher.join().ok(), Some(1));
        assert!(!q.wait_newer(1, Duration::from_millis(10)));
    }
}
