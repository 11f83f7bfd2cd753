//! What the figures show: one series of samples per law, from a log or from `asv sim` runs.

use std::collections::HashMap;

use asv_recorder::Log;
use asv_shared::DaemonError;
use asv_shared::config::LawKind;
use plotters::style::RGBColor;

use crate::log::pairing::last_run;
use crate::sim::SimRun;

/// One time step of a series: the pose, and the reference and thrust where known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub eta: [f64; 3],
    pub eta_d: Option<[f64; 3]>,
    pub tau: Option<[f64; 3]>,
}

/// One vessel trajectory to draw (one law), with its legend name and colour.
#[derive(Debug, Clone)]
pub struct LawSeries {
    pub label: String,
    pub color: RGBColor,
    pub samples: Vec<Sample>,
}

/// What the figures show: one series per law, and what they are of (for the titles).
#[derive(Debug, Clone)]
pub struct PlotData {
    pub subject: String,
    pub series: Vec<LawSeries>,
    /// Instants marked on every time axis, in time order: the plant's mode changes
    /// (`(t, new mode)`) and the controller's operator settings changes (`(t, "law NAME")`).
    pub marks: Vec<(f64, String)>,
}

/// The legend name of a law, as the paper calls them.
pub fn law_label(law: LawKind) -> &'static str {
    match law {
        LawKind::MpStsmc => "MP-STSMC",
        LawKind::SmMpc => "SM-MPC",
        LawKind::Stsmc => "STSMC",
        LawKind::Lmpc => "MPC (lmpc)",
        LawKind::Cmpc => "constrained MPC (cmpc)",
        LawKind::MpStsmcQp => "MP-STSMC-QP",
    }
}

/// The colour of a law, the same in every figure.
pub fn law_color(law: LawKind) -> RGBColor {
    match law {
        LawKind::MpStsmc => RGBColor(214, 39, 40),
        LawKind::SmMpc => RGBColor(255, 127, 14),
        LawKind::Stsmc => RGBColor(31, 119, 180),
        LawKind::Lmpc => RGBColor(44, 160, 44),
        LawKind::Cmpc => RGBColor(148, 103, 189),
        LawKind::MpStsmcQp => RGBColor(140, 86, 75),
    }
}

const UNKNOWN_LAW_COLOR: RGBColor = RGBColor(148, 103, 189);

impl PlotData {
    /// The series of simulated runs (one per law, as `asv sim` made them).
    pub fn from_runs(subject: &str, runs: &[SimRun]) -> Self {
        let series = runs
            .iter()
            .map(|r| LawSeries {
                label: law_label(r.law).to_owned(),
                color: law_color(r.law),
                samples: r
                    .samples
                    .iter()
                    .map(|s| Sample {
                        t: s.t_s,
                        eta: s.eta,
                        eta_d: Some(s.eta_d),
                        tau: Some(s.tau),
                    })
                    .collect(),
            })
            .collect();
        Self {
            subject: subject.to_owned(),
            series,
            marks: Vec::new(),
        }
    }

    /// The series of a log: each state of the last plant run (the plant's sequence restarts
    /// with the plant) with the reference of the same sequence number and the command
    /// answering it. Fails if the log has no state.
    pub fn from_log(subject: &str, log: &Log) -> Result<Self, DaemonError> {
        if log.states.is_empty() {
            return Err(DaemonError::NoData {
                subject: subject.to_owned(),
                topic: asv_shared::messages::topic::STATE,
                action: "plot",
            });
        }
        let run = last_run(log);
        if run.earlier_runs > 0 {
            tracing::warn!("{subject}: the plant restarted during the log; plotting its last run");
        }
        let mut law_counts: HashMap<u32, usize> = HashMap::new();
        for c in run.commands {
            *law_counts.entry(c.controller_id).or_default() += 1;
        }
        let law = law_counts
            .into_iter()
            .max_by_key(|&(id, n)| (n, std::cmp::Reverse(id)))
            .and_then(|(id, _)| LawKind::from_id(id));
        let (label, color) = match law {
            Some(l) => (law_label(l).to_owned(), law_color(l)),
            None if run.commands.is_empty() => (
                "vessel (no commands in the log)".to_owned(),
                UNKNOWN_LAW_COLOR,
            ),
            None => ("unknown controller".to_owned(), UNKNOWN_LAW_COLOR),
        };
        let samples = run
            .states
            .iter()
            .map(|a| Sample {
                t: a.state.t,
                eta: a.state.eta,
                eta_d: a.reference.map(|r| r.eta_d),
                tau: a.command.map(|c| c.tau),
            })
            .collect();
        let states: Vec<_> = run.states.iter().map(|a| *a.state).collect();
        let mut marks: Vec<(f64, String)> = crate::log::stats::mode_changes(&states)
            .into_iter()
            .map(|m| (m.t_s, m.to.to_owned()))
            .chain(
                crate::log::stats::settings_changes(run.commands)
                    .into_iter()
                    .map(|c| (c.t_s, format!("law {}", c.law))),
            )
            .collect();
        marks.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Self {
            subject: subject.to_owned(),
            series: vec![LawSeries {
                label,
                color,
                samples,
            }],
            marks,
        })
    }
}

#[cfg(test)]
mod tests {
    use asv_shared::messages::{ThrustCommand, VesselState};

    use super::*;

    #[test]
    fn mode_and_law_changes_are_marked_in_time_order() {
        let mut log = Log::default();
        for k in 0..100u64 {
            let t = k as f64 / 100.0;
            log.states.push(VesselState {
                seq: k,
                t,
                mode: if (40..60).contains(&k) { 3 } else { 0 },
                ..VesselState::default()
            });
            log.commands.push(ThrustCommand {
                seq: k,
                state_seq: k,
                t,
                controller_id: if k < 70 {
                    LawKind::MpStsmc
                } else {
                    LawKind::Stsmc
                }
                .id(),
                settings_seq: u64::from(k >= 70),
                ..ThrustCommand::default()
            });
        }
        let data = PlotData::from_log("test", &log).expect("plot data");
        let marks: Vec<(f64, &str)> = data.marks.iter().map(|(t, l)| (*t, l.as_str())).collect();
        assert_eq!(
            marks,
            [(0.4, "estop"), (0.6, "running"), (0.7, "law stsmc")]
        );
    }
}
