//! The one pairing of commands with the states they answer (and of states with their
//! references), for the statistics, the re-simulation, the loop analysis and the figures.
//!
//! Sequence numbers restart with their sender: a plant restart starts the states (and the
//! references, which carry the state's seq) at 0 again, and the controller's `state_seq` with
//! them. A log is therefore cut into *seq runs* where a sequence goes back, and the plant's runs
//! are paired with the controller's from the end, so that the latest runs always pair.

use std::collections::{HashMap, VecDeque};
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

/// The same pairing one message at a time, for a log too long to hold: two sequences whose
/// keys do not decrease (one seq run of each topic), merged as they come. Each left item is
/// given the first right item with its key, or `None` where there is none, in left order.
///
/// Memory is what one side runs ahead of the other: right items wait for the left ones that
/// may want them, left items for the right key to pass theirs. In a log the two are a few
/// messages apart; past `window` items waiting on one side the oldest is let go (a left item
/// as unmatched, a right item forgotten) and counted in [`SortedJoin::overflow`].
#[derive(Debug, Clone)]
pub struct SortedJoin<L, R> {
    waiting_left: VecDeque<(u64, L)>,
    /// The first right item of each key not below the last left key, while no left item waits.
    waiting_right: VecDeque<(u64, R)>,
    last_right: Option<u64>,
    right_done: bool,
    left_done: bool,
    window: usize,
    /// Items let go because the window was full.
    pub overflow: u64,
}

impl<L, R: Copy> SortedJoin<L, R> {
    /// An empty join letting at most `window` items wait on each side.
    pub fn new(window: usize) -> Self {
        Self {
            waiting_left: VecDeque::new(),
            waiting_right: VecDeque::new(),
            last_right: None,
            right_done: false,
            left_done: false,
            window,
            overflow: 0,
        }
    }

    /// The next left item, of key `key`; `out` gets the items resolved.
    pub fn left(&mut self, key: u64, item: L, out: &mut impl FnMut(L, Option<R>)) {
        if !self.waiting_left.is_empty() {
            self.wait_left(key, item, out);
            return;
        }
        while self.waiting_right.front().is_some_and(|r| r.0 < key) {
            self.waiting_right.pop_front();
        }
        match self.waiting_right.front() {
            Some(&(k, r)) if k == key => out(item, Some(r)),
            _ if self.right_done || self.last_right.is_some_and(|k| k >= key) => out(item, None),
            _ => self.wait_left(key, item, out),
        }
    }

    fn wait_left(&mut self, key: u64, item: L, out: &mut impl FnMut(L, Option<R>)) {
        self.waiting_left.push_back((key, item));
        if self.waiting_left.len() > self.window
            && let Some((_, l)) = self.waiting_left.pop_front()
        {
            self.overflow += 1;
            out(l, None);
        }
    }

    /// The next right item, of key `key` (a repeated key is ignored: the first one pairs).
    pub fn right(&mut self, key: u64, item: R, out: &mut impl FnMut(L, Option<R>)) {
        if self.last_right == Some(key) {
            return;
        }
        self.last_right = Some(key);
        while let Some((k, _)) = self.waiting_left.front() {
            let matched = match (*k).cmp(&key) {
                std::cmp::Ordering::Less => None,
                std::cmp::Ordering::Equal => Some(item),
                std::cmp::Ordering::Greater => break,
            };
            if let Some((_, l)) = self.waiting_left.pop_front() {
                out(l, matched);
            }
        }
        if self.waiting_left.is_empty() && !self.left_done {
            self.waiting_right.push_back((key, item));
            if self.waiting_right.len() > self.window {
                self.waiting_right.pop_front();
                self.overflow += 1;
            }
        }
    }

    /// No more right items: the left ones waiting have none.
    pub fn right_done(&mut self, out: &mut impl FnMut(L, Option<R>)) {
        self.right_done = true;
        while let Some((_, l)) = self.waiting_left.pop_front() {
            out(l, None);
        }
    }

    /// No more left items: the right ones waiting are of no use (the left ones waiting still
    /// get theirs).
    pub fn left_done(&mut self) {
        self.left_done = true;
        self.waiting_right.clear();
    }
}

/// [`SortedJoin`]s of successive run pairs: pair `j` joins left run `j` with its right run,
/// each pair with a state `S` of its own that its results update. Runs end in order; a pair
/// is dropped once both its runs have ended, and at most `runs` pairs are open (past that the
/// oldest is finished early and counted in `overflow`).
#[derive(Debug, Clone)]
pub struct PairedJoins<L, R, S> {
    open: std::collections::BTreeMap<usize, (SortedJoin<L, R>, S)>,
    /// Pairs below these have had their left / right run end.
    left_ended: usize,
    right_ended: usize,
    window: usize,
    runs: usize,
    pub overflow: u64,
}

impl<L, R: Copy, S: Default> PairedJoins<L, R, S> {
    pub fn new(window: usize, runs: usize) -> Self {
        Self {
            open: std::collections::BTreeMap::new(),
            left_ended: 0,
            right_ended: 0,
            window,
            runs,
            overflow: 0,
        }
    }

    fn pair(
        &mut self,
        j: usize,
        out: &mut impl FnMut(&mut S, L, Option<R>),
    ) -> &mut (SortedJoin<L, R>, S) {
        if !self.open.contains_key(&j) {
            let mut join = SortedJoin::new(self.window);
            if j < self.right_ended {
                join.right_done(&mut |_, _| {});
            }
            if j < self.left_ended {
                join.left_done();
            }
            self.open.insert(j, (join, S::default()));
            if self.open.len() > self.runs
                && let Some((_, (mut old, mut state))) = self.open.pop_first()
            {
                old.right_done(&mut |l, r| out(&mut state, l, r));
                self.overflow += 1 + old.overflow;
            }
        }
        self.open
            .entry(j)
            .or_insert_with(|| (SortedJoin::new(0), S::default()))
    }

    /// The next item of left run `j`.
    pub fn left(
        &mut self,
        j: usize,
        key: u64,
        item: L,
        out: &mut impl FnMut(&mut S, L, Option<R>),
    ) {
        let (join, state) = self.pair(j, out);
        join.left(key, item, &mut |l, r| out(state, l, r));
    }

    /// The next item of the right run of pair `j`.
    pub fn right(
        &mut self,
        j: usize,
        key: u64,
        item: R,
        out: &mut impl FnMut(&mut S, L, Option<R>),
    ) {
        let (join, state) = self.pair(j, out);
        join.right(key, item, &mut |l, r| out(state, l, r));
    }

    /// The left runs up to pair `j` have ended.
    pub fn left_ended(&mut self, j: usize) {
        self.left_ended = self.left_ended.max(j + 1);
        for (_, (join, _)) in self.open.range_mut(..=j) {
            join.left_done();
        }
        self.close();
    }

    /// The right runs up to pair `j` have ended.
    pub fn right_ended(&mut self, j: usize, out: &mut impl FnMut(&mut S, L, Option<R>)) {
        self.right_ended = self.right_ended.max(j + 1);
        for (_, (join, state)) in self.open.range_mut(..=j) {
            join.right_done(&mut |l, r| out(state, l, r));
        }
        self.close();
    }

    fn close(&mut self) {
        let done = self.left_ended.min(self.right_ended);
        while let Some(entry) = self.open.first_entry() {
            if *entry.key() >= done {
                break;
            }
            let (join, _) = entry.remove();
            self.overflow += join.overflow;
        }
    }

    /// The end of the log: every pair finished.
    pub fn finish(&mut self, out: &mut impl FnMut(&mut S, L, Option<R>)) {
        for (_, (mut join, mut state)) in std::mem::take(&mut self.open) {
            join.right_done(&mut |l, r| out(&mut state, l, r));
            self.overflow += join.overflow;
        }
    }
}

/// Messages one topic of a pairing may run ahead of the other in a log file before the
/// oldest is let go (`asv log stats` notes it); a recorder's topics are a few messages apart.
pub const PAIRING_WINDOW: usize = 1 << 14;

/// Seq runs of one topic a pairing follows at once in a log file.
pub const PAIRING_RUNS: usize = 16;

/// How far the streaming pairings may wait (see [`PAIRING_WINDOW`]).
#[derive(Debug, Clone, Copy)]
pub struct Window {
    pub messages: usize,
    pub runs: usize,
}

impl Window {
    /// For a log read from its files: [`PAIRING_WINDOW`] messages, [`PAIRING_RUNS`] runs.
    pub const FILES: Self = Self {
        messages: PAIRING_WINDOW,
        runs: PAIRING_RUNS,
    };
    /// For a log in memory (topic after topic): no limit, nothing let go.
    pub const UNBOUNDED: Self = Self {
        messages: usize::MAX,
        runs: usize::MAX,
    };
}

/// Counts seq runs of a topic as its messages come: a run starts where the number goes back.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunCounter {
    last: Option<u64>,
    /// Runs started so far; the current one is `runs - 1`.
    pub runs: usize,
}

impl RunCounter {
    /// The run of the next number `seq`, and whether it starts one after another.
    pub fn next(&mut self, seq: u64) -> (usize, bool) {
        let new_run = self.last.is_none_or(|last| seq < last);
        let after_another = new_run && self.last.is_some();
        if new_run {
            self.runs += 1;
        }
        self.last = Some(seq);
        (self.runs - 1, after_another)
    }
}

/// The last plant run's states joined with their reference, then with their command, as the
/// messages come (`asv log stats` and `asv log plot`). Each state comes out once, in seq order,
/// with its reference and command or none, through `out`. Feed it only the last runs' messages.
pub struct TrackingJoin {
    with_reference: SortedJoin<VesselState, ReferenceMsg>,
    with_command: SortedJoin<(VesselState, Option<ReferenceMsg>), ThrustCommand>,
}

impl TrackingJoin {
    /// Joins waiting at most `window` messages; a topic without runs has nothing to wait for.
    pub fn new(window: usize, runs: &Runs) -> Self {
        let mut join = Self {
            with_reference: SortedJoin::new(window),
            with_command: SortedJoin::new(window),
        };
        if runs.references == 0 {
            join.with_reference.right_done(&mut |_, _| {});
        }
        if runs.commands == 0 {
            join.with_command.right_done(&mut |_, _| {});
        }
        join
    }

    /// A state of the last plant run (each seq once).
    pub fn state(&mut self, s: &VesselState, out: &mut impl FnMut(Tracked<'_>)) {
        let with_command = &mut self.with_command;
        self.with_reference.left(s.seq, *s, &mut |s, r| {
            Self::to_commands(with_command, s, r, out);
        });
    }

    /// A reference of the last reference run.
    pub fn reference(&mut self, r: &ReferenceMsg, out: &mut impl FnMut(Tracked<'_>)) {
        let with_command = &mut self.with_command;
        self.with_reference.right(r.seq, *r, &mut |s, r| {
            Self::to_commands(with_command, s, r, out);
        });
    }

    /// A command of the last controller run.
    pub fn command(&mut self, c: &ThrustCommand, out: &mut impl FnMut(Tracked<'_>)) {
        self.with_command.right(c.state_seq, *c, &mut |(s, r), c| {
            out((&s, r.as_ref(), c.as_ref()));
        });
    }

    /// The end of the log: every state still waiting comes out. Returns the messages let go.
    pub fn finish(&mut self, out: &mut impl FnMut(Tracked<'_>)) -> u64 {
        let with_command = &mut self.with_command;
        self.with_reference.right_done(&mut |s, r| {
            Self::to_commands(with_command, s, r, out);
        });
        self.with_command.right_done(&mut |(s, r), c| {
            out((&s, r.as_ref(), c.as_ref()));
        });
        self.with_reference.overflow + self.with_command.overflow
    }

    fn to_commands(
        with_command: &mut SortedJoin<(VesselState, Option<ReferenceMsg>), ThrustCommand>,
        s: VesselState,
        r: Option<ReferenceMsg>,
        out: &mut impl FnMut(Tracked<'_>),
    ) {
        with_command.left(s.seq, (s, r), &mut |(s, r), c| {
            out((&s, r.as_ref(), c.as_ref()));
        });
    }
}

/// A state with its reference and command, as [`TrackingJoin`] gives them.
pub type Tracked<'a> = (
    &'a VesselState,
    Option<&'a ReferenceMsg>,
    Option<&'a ThrustCommand>,
);

/// The runs of each topic, from a first pass: which are paired, which are the last.
#[derive(Debug, Clone, Copy, Default)]
pub struct Runs {
    pub states: usize,
    pub commands: usize,
    pub references: usize,
}

impl Runs {
    /// The controller run paired with plant run `i` (runs pair from the end).
    pub fn commands_of_states(&self, i: usize) -> Option<usize> {
        (i + self.commands).checked_sub(self.states)
    }
    /// The controller run paired with reference run `i`.
    pub fn commands_of_references(&self, i: usize) -> Option<usize> {
        (i + self.commands).checked_sub(self.references)
    }
    /// Whether controller run `j` has a plant run / a reference run to pair with.
    pub fn commands_paired(&self, j: usize) -> (bool, bool) {
        (
            j + self.states >= self.commands,
            j + self.references >= self.commands,
        )
    }
}

/// [`answers`] one message at a time, for a log too long to hold: each command of a paired
/// controller run gets the first state of the paired plant run with its `state_seq` (or
/// `None`), in command order. The runs of the log ([`Runs`], from a first pass) say which
/// runs pair. What travels with a command (`C`) and a state (`S`) is the caller's: a stamp for
/// the latency, the whole message for the re-simulation.
#[derive(Debug, Clone)]
pub struct AnswerJoin<C, S> {
    runs: Runs,
    state_runs: RunCounter,
    command_runs: RunCounter,
    joins: PairedJoins<C, S, ()>,
    /// Commands of runs with no plant run to pair with (not passed on).
    pub unpaired: u64,
}

impl<C, S: Copy> AnswerJoin<C, S> {
    /// No message yet, of a log with the runs `runs`.
    pub fn new(runs: Runs, window: Window) -> Self {
        Self {
            runs,
            state_runs: RunCounter::default(),
            command_runs: RunCounter::default(),
            joins: PairedJoins::new(window.messages, window.runs),
            unpaired: 0,
        }
    }

    /// The next state, of seq `seq`; `out` gets the commands resolved. Returns the state's
    /// plant run and whether it starts one after another.
    pub fn state(
        &mut self,
        seq: u64,
        item: S,
        out: &mut impl FnMut(C, Option<S>),
    ) -> (usize, bool) {
        let (i, new_run) = self.state_runs.next(seq);
        let mut out = |(): &mut (), c, s| out(c, s);
        if new_run && let Some(j) = self.runs.commands_of_states(i - 1) {
            self.joins.right_ended(j, &mut out);
        }
        if let Some(j) = self.runs.commands_of_states(i) {
            self.joins.right(j, seq, item, &mut out);
        }
        (i, new_run)
    }

    /// The next command, answering state `state_seq`; `out` gets the commands resolved.
    /// Returns the command's controller run and whether it starts one after another.
    pub fn command(
        &mut self,
        state_seq: u64,
        item: C,
        out: &mut impl FnMut(C, Option<S>),
    ) -> (usize, bool) {
        let (j, new_run) = self.command_runs.next(state_seq);
        if new_run {
            self.joins.left_ended(j - 1);
        }
        if self.runs.commands_paired(j).0 {
            let mut out = |(): &mut (), c, s| out(c, s);
            self.joins.left(j, state_seq, item, &mut out);
        } else {
            self.unpaired += 1;
        }
        (j, new_run)
    }

    /// The end of the log: the commands still waiting resolved.
    pub fn finish(&mut self, out: &mut impl FnMut(C, Option<S>)) {
        self.joins.finish(&mut |(), c, s| out(c, s));
    }

    /// Messages let go because a window was full ([`Window`]).
    pub fn overflow(&self) -> u64 {
        self.joins.overflow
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
    #[test]
    fn the_streaming_answers_are_the_slices_answers() {
        // Plant: two runs (a restart), a state repeated. Controller: an old run with no plant
        // run left to pair with, then one per plant run, a command answering no state.
        let states: Vec<_> = [0, 1, 2, 3, 4, 0, 1, 1, 2, 3].map(state).to_vec();
        let commands = [
            (0, 7),
            (1, 8),
            (2, 0),
            (3, 1),
            (4, 3),
            (5, 4),
            (6, 9),
            (7, 0),
        ]
        .into_iter()
        .chain([(8, 1), (9, 3)])
        .map(|(seq, state_seq)| command(seq, state_seq))
        .collect::<Vec<_>>();
        let expected = answers(&states, &commands);
        assert_eq!((expected.unpaired, expected.unmatched), (2, 1));
        let runs = Runs {
            states: state_runs(&states).len(),
            commands: command_runs(&commands).len(),
            references: 0,
        };
        // Topic after topic (a log in memory), and as a recorder logs them: each state, then
        // the commands answering it; the old run's commands first.
        let whole: Vec<(bool, usize)> = (0..states.len())
            .map(|i| (true, i))
            .chain((0..commands.len()).map(|j| (false, j)))
            .collect();
        let logged = [
            (false, 0),
            (false, 1),
            (true, 0),
            (false, 2),
            (true, 1),
            (false, 3),
        ]
        .into_iter()
        .chain([
            (true, 2),
            (true, 3),
            (false, 4),
            (true, 4),
            (false, 5),
            (false, 6),
        ])
        .chain([
            (true, 5),
            (false, 7),
            (true, 6),
            (true, 7),
            (false, 8),
            (true, 8),
        ])
        .chain([(true, 9), (false, 9)])
        .collect::<Vec<_>>();
        for (order, window) in [(whole, Window::UNBOUNDED), (logged, Window::FILES)] {
            let mut join = AnswerJoin::<usize, usize>::new(runs, window);
            let (mut pairs, mut unmatched) = (Vec::new(), 0);
            let mut out = |j: usize, i: Option<usize>| match i {
                Some(i) => pairs.push((i, j)),
                None => unmatched += 1,
            };
            for &(is_state, k) in &order {
                if is_state {
                    join.state(states[k].seq, k, &mut out);
                } else {
                    join.command(commands[k].state_seq, k, &mut out);
                }
            }
            join.finish(&mut out);
            assert_eq!(pairs, expected.pairs, "{order:?}");
            assert_eq!((join.unpaired, unmatched), (2, 1));
            assert_eq!(join.overflow(), 0);
        }
    }

    #[test]
    fn the_streaming_join_pairs_like_the_slices_whatever_the_interleaving() {
        // Left keys with repeats and holes, right keys likewise; each left gets the first
        // right of its key (the right items number their position).
        let left = [0u64, 1, 1, 3, 4, 4, 7, 9, 12];
        let right = [0u64, 0, 1, 2, 4, 5, 7, 7, 8, 12, 13];
        let expected: Vec<(u64, Option<usize>)> = left
            .iter()
            .map(|&k| (k, right.iter().position(|&r| r == k)))
            .collect();
        // Every interleaving pattern of the two: left first, right first, alternating, ...
        for pattern in 0u32..512 {
            let mut join = SortedJoin::new(usize::MAX);
            let mut got = Vec::new();
            let mut out = |l: u64, r: Option<usize>| got.push((l, r));
            let (mut i, mut j) = (0, 0);
            let mut bit = 0;
            while i < left.len() || j < right.len() {
                let take_left =
                    j == right.len() || (i < left.len() && pattern >> (bit % 9) & 1 == 1);
                bit += 1;
                if take_left {
                    join.left(left[i], left[i], &mut out);
                    i += 1;
                } else {
                    join.right(right[j], j, &mut out);
                    j += 1;
                }
            }
            join.right_done(&mut out);
            assert_eq!(got, expected, "pattern {pattern:b}");
            assert_eq!(join.overflow, 0);
        }
        // A window of 2: the left side three ahead lets its oldest go unmatched.
        let mut join = SortedJoin::new(2);
        let mut got = Vec::new();
        let mut out = |l: u64, r: Option<u64>| got.push((l, r));
        for k in 0..3 {
            join.left(k, k, &mut out);
        }
        for k in 0..3 {
            join.right(k, k, &mut out);
        }
        assert_eq!(got, vec![(0, None), (1, Some(1)), (2, Some(2))]);
        assert_eq!(join.overflow, 1);
    }
}
