//! The one pairing of commands with the states they answer (and of states with their
//! references), for the statistics, the re-simulation, the loop analysis and the figures.
//!
//! Sequence numbers restart with their sender: a plant restart starts the states (and the
//! references, which carry the state's seq) at 0 again, and the controller's `state_seq` with
//! them. A log is therefore cut into *seq runs* where a sequence goes back, and the plant's runs
//! are paired with the controller's from the end, so that the latest runs always pair.

use std::collections::HashMap;
use std::ops::Range;

use asv_recorder::Log;
use asv_shared::messages::{ReferenceMsg, ThrustCommand, VesselState};

/// Splits a sequence of `len` numbers (`seq(i)` the i-th) where it goes back (a restarted
/// sender); returns the index ranges of the runs, in order.
pub fn seq_runs(len: usize, seq: impl Fn(usize) -> u64) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..len {
        if seq(i) < seq(i - 1) {
            out.push(start..i);
            start = i;
        }
    }
    if len > 0 {
        out.push(start..len);
    }
    out
}

/// The runs of the states (split where `seq` goes back).
pub fn state_runs(states: &[VesselState]) -> Vec<Range<usize>> {
    seq_runs(states.len(), |i| states[i].seq)
}

/// The runs of the commands (split where `state_seq` goes back).
pub fn command_runs(commands: &[ThrustCommand]) -> Vec<Range<usize>> {
    seq_runs(commands.len(), |i| commands[i].state_seq)
}

/// The runs of the references (split where `seq`, the state's, goes back).
pub fn reference_runs(references: &[ReferenceMsg]) -> Vec<Range<usize>> {
    seq_runs(references.len(), |i| references[i].seq)
}

/// Each command matched to the state it answers.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Answers {
    /// (state index, command index), in command order.
    pub pairs: Vec<(usize, usize)>,
    /// Commands of runs with no plant run to pair with.
    pub unpaired: u64,
    /// Commands of paired runs whose state is not among the states.
    pub unmatched: u64,
}

/// Pairs each command with the state it answers: the first state of the paired plant run
/// with the command's `state_seq`.
pub fn answers(states: &[VesselState], commands: &[ThrustCommand]) -> Answers {
    let s_runs = state_runs(states);
    let c_runs = command_runs(commands);
    let skip = c_runs.len().saturating_sub(s_runs.len());
    let mut a = Answers {
        pairs: Vec::with_capacity(commands.len()),
        unpaired: c_runs.iter().take(skip).map(|r| r.len() as u64).sum(),
        unmatched: 0,
    };
    let runs = s_runs
        .iter()
        .skip(s_runs.len().saturating_sub(c_runs.len()))
        .zip(c_runs.iter().skip(skip));
    for (sr, cr) in runs {
        let mut by_seq: HashMap<u64, usize> = HashMap::with_capacity(sr.len());
        for i in sr.clone() {
            by_seq.entry(states[i].seq).or_insert(i);
        }
        for j in cr.clone() {
            match by_seq.get(&commands[j].state_seq) {
                Some(&i) => a.pairs.push((i, j)),
                None => a.unmatched += 1,
            }
        }
    }
    a
}

/// One state of the last plant run with the reference computed for it and the command that
/// answered it, where the log has them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnsweredState<'a> {
    pub state: &'a VesselState,
    pub reference: Option<&'a ReferenceMsg>,
    pub command: Option<&'a ThrustCommand>,
}

/// The last plant run of a log: what the tracking metrics and the figures are of.
#[derive(Debug, Clone, PartialEq)]
pub struct LastRun<'a> {
    /// Each state once, in seq order, with its reference and command.
    pub states: Vec<AnsweredState<'a>>,
    /// The commands of the controller's last run.
    pub commands: &'a [ThrustCommand],
    /// Plant runs before this one (restarts).
    pub earlier_runs: usize,
}

/// The last plant run of `log`, its states paired with the last runs of the references and
/// the commands (the first of each per state seq).
pub fn last_run(log: &Log) -> LastRun<'_> {
    let last = |runs: Vec<Range<usize>>| runs.last().cloned().unwrap_or(0..0);
    let s_runs = state_runs(&log.states);
    let earlier_runs = s_runs.len().saturating_sub(1);
    let mut states: Vec<&VesselState> = log.states[last(s_runs)].iter().collect();
    states.sort_by_key(|s| s.seq);
    states.dedup_by_key(|s| s.seq);
    let references = &log.references[last(reference_runs(&log.references))];
    let mut ref_by_seq = HashMap::with_capacity(references.len());
    for r in references {
        ref_by_seq.entry(r.seq).or_insert(r);
    }
    let commands = &log.commands[last(command_runs(&log.commands))];
    let mut cmd_by_state = HashMap::with_capacity(commands.len());
    for c in commands {
        cmd_by_state.entry(c.state_seq).or_insert(c);
    }
    LastRun {
        states: states
            .into_iter()
            .map(|s| AnsweredState {
                state: s,
                reference: ref_by_seq.get(&s.seq).copied(),
                command: cmd_by_state.get(&s.seq).copied(),
            })
            .collect(),
        commands,
        earlier_runs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64) -> VesselState {
        VesselState {
            seq,
            ..Default::default()
        }
    }

    fn command(seq: u64, state_seq: u64) -> ThrustCommand {
        ThrustCommand {
            seq,
            state_seq,
            ..Default::default()
        }
    }

    #[test]
    fn runs_restart_after_a_decrease() {
        let runs = |s: &[u64]| seq_runs(s.len(), |i| s[i]);
        assert_eq!(runs(&[0, 1, 2, 3]), vec![0..4]);
        assert_eq!(runs(&[0, 1, 2, 0, 1]), vec![0..3, 3..5]);
        assert_eq!(runs(&[0, 1, 1, 2]), vec![0..4]);
        assert_eq!(runs(&[]), Vec::<Range<usize>>::new());
    }

    #[test]
    fn runs_pair_from_the_end() {
        // Plant: one run 0..5. Controller: an old run (restarted controller) then 2..5.
        let states: Vec<_> = (0..5).map(state).collect();
        let commands = [command(0, 7), command(1, 8), command(0, 2), command(1, 9)];
        let a = answers(&states, &commands);
        assert_eq!(a.pairs, vec![(2, 2)]);
        assert_eq!((a.unpaired, a.unmatched), (2, 1));
        // A skipped state is simply unanswered; duplicates answer the first state of a seq.
        let states = [state(0), state(1), state(1), state(3)];
        let commands = [command(0, 0), command(1, 1), command(2, 3)];
        assert_eq!(
            answers(&states, &commands).pairs,
            vec![(0, 0), (1, 1), (3, 2)]
        );
    }
}
