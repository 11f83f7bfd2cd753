//! A log read message by message, as often as a tool asks: from its files (memory that does
//! not grow with the log) or from a [`Log`] already in memory. `asv log stats` and
//! `asv log resim` go over a log in passes this way, keeping nothing that grows with it.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::path::PathBuf;

use asv_recorder::reader::{Payload, scan_file};
use asv_recorder::{Log, LogError};

/// What a pass reads besides the messages: the run's metadata.
#[derive(Debug, Clone, Default)]
pub struct Meta {
    pub config_toml: Option<String>,
    pub version: Option<String>,
    /// Messages per channel topic, every channel included.
    pub topic_counts: BTreeMap<String, u64>,
}

/// Where a tool reads a log from: every message in log order, as often as asked.
pub trait Messages {
    type Error;
    /// Passes every message to `f`, in log order; then the metadata.
    fn each(&mut self, f: &mut dyn FnMut(&Payload)) -> Result<Meta, Self::Error>;
}

/// A log in memory: topic after topic (the pairings then wait for whole topics: memory that
/// is already spent).
pub struct InMemory<'a>(pub &'a Log);

impl Messages for InMemory<'_> {
    type Error = Infallible;
    fn each(&mut self, f: &mut dyn FnMut(&Payload)) -> Result<Meta, Infallible> {
        let log = self.0;
        log.states.iter().for_each(|&m| f(&Payload::State(m)));
        log.commands.iter().for_each(|&m| f(&Payload::Command(m)));
        log.references
            .iter()
            .for_each(|&m| f(&Payload::Reference(m)));
        log.events.iter().for_each(|&m| f(&Payload::Event(m)));
        log.loop_stats
            .iter()
            .for_each(|&m| f(&Payload::LoopStats(m)));
        log.operator.iter().for_each(|&m| f(&Payload::Operator(m)));
        Ok(Meta {
            config_toml: log.config_toml.clone(),
            version: log.version.clone(),
            topic_counts: log.topic_counts.clone(),
        })
    }
}

/// The files of one run, in order, read message by message.
pub struct Files<'a>(pub &'a [PathBuf]);

impl Messages for Files<'_> {
    type Error = LogError;
    fn each(&mut self, f: &mut dyn FnMut(&Payload)) -> Result<Meta, LogError> {
        let mut meta = Meta::default();
        for path in self.0 {
            let summary = scan_file(path, |m| {
                f(&m.payload);
                Ok(())
            })?;
            // As the files of a run joined into one log: the first file's run info stays.
            meta.config_toml = meta.config_toml.take().or_else(|| summary.config_toml());
            meta.version = meta.version.take().or_else(|| summary.version());
            for (topic, n) in summary.topic_counts {
                *meta.topic_counts.entry(topic).or_default() += n;
            }
        }
        Ok(meta)
    }
}

/// A source whose first pass is also shown to `also`, message by message: a caller folds the
/// messages its own way without reading the log once more.
pub struct AlsoFirst<'f, M> {
    pub source: M,
    pub also: Option<&'f mut dyn FnMut(&Payload)>,
}

impl<M: Messages> Messages for AlsoFirst<'_, M> {
    type Error = M::Error;
    fn each(&mut self, f: &mut dyn FnMut(&Payload)) -> Result<Meta, M::Error> {
        match self.also.take() {
            Some(also) => self.source.each(&mut |m| {
                also(m);
                f(m);
            }),
            None => self.source.each(f),
        }
    }
}
