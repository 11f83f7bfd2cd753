//! `asv log ...`: the command line of the tools that read, repair, replay, re-simulate and
//! plot MCAP logs, and the printing of their results.

use std::path::PathBuf;

use asv_recorder::recover;
use asv_shared::DaemonError;

use super::inputs::run_files;
use super::replay::{ReplayOptions, replay};
use super::resim::{ResimLog, ResimPurpose};
use super::stats::LogStats;

/// `asv log` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum LogCommand {
    /// Per-topic counts, gaps, timing percentiles and tracking metrics of a log, or of the
    /// files of one run taken together (several files, or a directory of them)
    Stats {
        /// The log(s): files of one recorder run, or a directory standing for its .mcap files
        #[arg(required = true, num_args = 1.., value_name = "FILE")]
        files: Vec<PathBuf>,
        /// Print one JSON object instead of tables
        #[arg(long)]
        json: bool,
    },
    /// Rewrite a damaged log (e.g. from a killed recorder) as a valid, indexed MCAP
    Recover {
        /// The damaged log
        input: PathBuf,
        /// Where to write the repaired log (must not exist)
        output: PathBuf,
        /// Print the report as JSON
        #[arg(long)]
        json: bool,
    },
    /// Run a control law offline over a log's states: reproduce the recorded commands, or see
    /// what another law would have commanded
    Resim {
        file: PathBuf,
        /// Control law (default: the recorded one)
        #[arg(long, value_name = "NAME")]
        controller: Option<asv_shared::LawKind>,
        /// Configuration to use instead of the one stored in the log
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Print the report as JSON
        #[arg(long)]
        json: bool,
    },
    /// Republish a log's topics onto iceoryx2 on their original schedule
    Replay {
        file: PathBuf,
        /// Speed factor (2 = twice as fast as recorded)
        #[arg(long, default_value_t = 1.0, value_name = "X")]
        rate: f64,
        /// Topics to publish (default: /asv/state /asv/command /asv/reference /asv/events /asv/loop_stats)
        #[arg(long, num_args = 1.., value_delimiter = ',', value_name = "TOPIC")]
        topics: Vec<String>,
        /// Start again at the end, until stopped
        #[arg(long = "loop")]
        looped: bool,
        /// IPC instance to publish on (default: the recorded one)
        #[arg(long, value_name = "NAME")]
        instance: Option<String>,
        /// Lossless topics, for subscribers running in lockstep mode
        #[arg(long)]
        lockstep: bool,
        /// Skip messages before this many seconds into the log
        #[arg(long, value_name = "S")]
        from: Option<f64>,
        /// Stop after this many seconds into the log
        #[arg(long, value_name = "S")]
        to: Option<f64>,
        /// Publish states or commands even into an instance where a plant or controller is live
        #[arg(long)]
        force: bool,
    },
    /// The paper's figures (path, tracking errors, control inputs, zoomed inputs) as PNG and SVG
    Plot {
        /// The MCAP log, or the files of one run (several files, or a directory of them)
        #[arg(required = true, num_args = 1.., value_name = "FILE")]
        files: Vec<PathBuf>,
        /// Directory for the figures (default: `<first log's stem>-plots/` beside it)
        #[arg(short = 'o', long = "out", value_name = "DIR")]
        out: Option<PathBuf>,
    },
}

fn json<T: serde::Serialize>(v: &T) -> Result<String, DaemonError> {
    Ok(serde_json::to_string_pretty(v)?)
}

/// Runs one `asv log` subcommand.
pub fn run(cmd: &LogCommand) -> Result<(), DaemonError> {
    match cmd {
        LogCommand::Stats {
            files,
            json: as_json,
        } => {
            let order = run_files(files)?;
            let stats = LogStats::of_files(&order)?;
            if *as_json {
                println!("{}", json(&stats)?);
            } else {
                for f in &order {
                    println!("{}", f.display());
                }
                if order.len() > 1 {
                    println!("({} files of one run, taken together)", order.len());
                }
                print!("{}", stats.to_text());
            }
            Ok(())
        }
        LogCommand::Recover {
            input,
            output,
            json: as_json,
        } => {
            let r = recover(input, output)?;
            if *as_json {
                println!("{}", json(&r)?);
            } else {
                println!(
                    "{}: kept {} messages, {} could not be recovered{}",
                    output.display(),
                    r.kept,
                    r.lost,
                    if r.input_complete {
                        " (the input was complete)"
                    } else {
                        ""
                    }
                );
                if r.damaged_chunks > 0 {
                    println!("  {} damaged chunk(s) skipped", r.damaged_chunks);
                }
                if r.refused_chunks > 0 {
                    println!(
                        "  {} chunk(s) refused unread: each declares over {} MiB uncompressed or inflates more than {}x",
                        r.refused_chunks,
                        asv_recorder::reader::CHUNK_LIMIT >> 20,
                        asv_recorder::reader::INFLATION_LIMIT
                    );
                }
                if r.salvaged_from_partial_chunk > 0 {
                    println!(
                        "  {} message(s) salvaged from the chunk cut off at the end",
                        r.salvaged_from_partial_chunk
                    );
                }
                if r.unreadable_tail_bytes > 0 {
                    println!(
                        "  the last {} bytes held no complete record (messages there cannot be counted)",
                        r.unreadable_tail_bytes
                    );
                }
            }
            Ok(())
        }
        LogCommand::Resim {
            file,
            controller,
            config,
            json: as_json,
        } => {
            let log = ResimLog::open(std::slice::from_ref(file))?;
            let mut cfg = match config {
                Some(path) => asv_shared::Config::load(Some(path))?,
                None => {
                    let text = log.config_toml().ok_or_else(|| {
                        DaemonError::Usage(format!(
                            "{}: the log stores no configuration; pass --config FILE",
                            file.display()
                        ))
                    })?;
                    asv_shared::Config::from_toml(
                        text,
                        &format!("the configuration stored in {}", file.display()),
                    )?
                }
            };
            if let Some(law) = controller {
                cfg.controller.law = *law;
            }
            let recorded = log.recorded_law();
            let purpose = if config.is_none() && recorded == Some(cfg.controller.law) {
                ResimPurpose::Reproduce
            } else {
                ResimPurpose::Compare
            };
            let r = log.resim(&cfg, purpose)?;
            if *as_json {
                println!("{}", json(&r)?);
            } else {
                print!("{}", r.to_text());
            }
            match (&r.first_difference, purpose) {
                (Some(d), ResimPurpose::Reproduce) => Err(DaemonError::NotReproduced {
                    log: file.clone(),
                    differing: r.differing,
                    steps: r.steps,
                    detail: format!(
                        "command {} (state {}), {} recorded {:e}, re-simulated {:e}",
                        d.command_seq, d.state_seq, d.field, d.recorded, d.resim
                    ),
                }),
                _ => Ok(()),
            }
        }
        LogCommand::Replay {
            file,
            rate,
            topics,
            looped,
            instance,
            lockstep,
            from,
            to,
            force,
        } => {
            asv_shared::timing::install_stop_handler();
            let opts = ReplayOptions {
                rate: *rate,
                topics: topics.clone(),
                looped: *looped,
                instance: instance.clone(),
                lockstep: *lockstep,
                from_s: *from,
                to_s: *to,
                force: *force,
            };
            let r = replay(file, &opts)?;
            tracing::info!(
                published = r.published,
                passes = r.passes,
                max_late_us = r.max_late_ns / 1000,
                reordered_late = r.reordered_late,
                interrupted = r.interrupted,
                "replay finished"
            );
            Ok(())
        }
        LogCommand::Plot { files, out } => super::plot::log_plot(files, out.as_deref()),
    }
}
