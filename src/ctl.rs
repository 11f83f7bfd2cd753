//! `asv ctl`: one operator request to a running system, and its answer.
//!
//! The words after the options are the request (`status`, `mode estop`, `law stsmc`,
//! `reference station --x 1 --y 2 --psi 0`, `reference waypoints FILE`, `gains k1=3 ...`),
//! parsed by the shared grammar ([`Request::parse_words`]), sent to the plant's operator service
//! and answered with accepted or refused, the reason and the status. Exit code 0 accepted; 1
//! refused or no running system (the message says which); 2 usage.

use asv_shared::operator::RequestWire;
use std::process::ExitCode;
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::config::Config;
use asv_shared::ipc::{Ipc, TopicSettings, live_node_pid};
use asv_shared::messages::{OperatorAckMsg, OperatorRequestMsg, StatusMsg, topic};
use asv_shared::operator::json::{outcome_json, status_json};
use asv_shared::operator::{Refusal, Request};

/// How long `asv ctl` waits for the plant's answer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(3);

/// Options of `asv ctl`.
#[derive(Debug, Clone, clap::Args)]
pub struct CtlArgs {
    /// IPC instance of the running system (runtime.instance)
    #[arg(long, value_name = "NAME", default_value_t = Config::default().runtime.instance)]
    pub instance: String,
    /// Print one JSON object {accepted, reason, status}
    #[arg(long)]
    pub json: bool,
    /// The request: status | mode auto|hold|estop | law NAME | reference paper |
    /// reference station --x X --y Y --psi PSI | reference waypoints FILE | gains KEY=VALUE...
    #[arg(
        required = true,
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "COMMAND"
    )]
    pub command: Vec<String>,
}

/// The outcome `asv ctl` reports.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    Accepted(StatusMsg),
    /// Refused by the plant (with its status) or before sending (no status).
    Refused {
        reason: String,
        status: Option<StatusMsg>,
    },
    /// No plant serves the instance, or it did not answer.
    NoSystem(String),
}

/// Rewrites `reference station --x X --y Y --psi PSI` (any order) into the grammar's
/// `reference station X Y PSI`; other words pass unchanged.
fn grammar_words(words: &[String]) -> Result<Vec<String>, DaemonError> {
    let [first, second, rest @ ..] = words else {
        return Ok(words.to_vec());
    };
    if first != "reference" || second != "station" || !rest.iter().any(|w| w.starts_with("--")) {
        return Ok(words.to_vec());
    }
    let mut pose: [Option<&String>; 3] = [None; 3];
    let mut it = rest.iter();
    while let Some(flag) = it.next() {
        let slot = match flag.as_str() {
            "--x" => 0,
            "--y" => 1,
            "--psi" => 2,
            other => {
                return Err(DaemonError::Usage(format!(
                    "reference station: unknown option {other} (expected --x, --y, --psi)"
                )));
            }
        };
        pose[slot] = Some(it.next().ok_or_else(|| {
            DaemonError::Usage(format!("reference station: {flag} needs a value"))
        })?);
    }
    let mut out = vec![first.clone(), second.clone()];
    for (name, v) in ["--x", "--y", "--psi"].iter().zip(pose) {
        out.push(
            v.ok_or_else(|| DaemonError::Usage(format!("reference station: {name} is missing")))?
                .clone(),
        );
    }
    Ok(out)
}

/// Parses the request; grammar errors are usage errors, content errors refusals.
fn parse(words: &[String]) -> Result<Result<Request, Refusal>, DaemonError> {
    let words = grammar_words(words)?;
    let refs: Vec<&str> = words.iter().map(String::as_str).collect();
    match Request::parse_words(&refs) {
        Err(Refusal::Syntax) => Err(DaemonError::Usage(Refusal::Syntax.to_string())),
        other => Ok(other),
    }
}

/// Sends `request` to the plant of `instance`.
fn send(instance: &str, request: &Request) -> Result<Outcome, DaemonError> {
    asv_shared::ipc::quiet_logging();
    let plant = format!("{instance}-plant");
    let Some(pid) = live_node_pid(&plant) else {
        return Ok(Outcome::NoSystem(format!(
            "no running system: no plant for instance {instance:?}"
        )));
    };
    let ipc = Ipc::open(instance, "ctl", TopicSettings::real_time())?;
    let client = ipc.client::<OperatorRequestMsg, OperatorAckMsg>(topic::OPERATOR_SERVICE)?;
    let id =
        (u64::from(std::process::id()) << 32) | u64::from(asv_shared::timing::mono_ns() as u32);
    match client.call(request.encode(id), ANSWER_TIMEOUT)? {
        None => Ok(Outcome::NoSystem(format!(
            "no running system: the plant (pid {pid}) did not answer within {ANSWER_TIMEOUT:?}"
        ))),
        Some(ack) if ack.accepted == 1 => Ok(Outcome::Accepted(ack.status)),
        Some(ack) => Ok(Outcome::Refused {
            reason: ack.reason().to_owned(),
            status: Some(ack.status),
        }),
    }
}

fn status_lines(st: &StatusMsg) -> String {
    let j = status_json(st);
    let age = match st.controller_age_ns {
        u64::MAX => "never".to_owned(),
        ns => format!("{:.3} s ago", ns as f64 * 1e-9),
    };
    let mut text = format!(
        "mode {}  law {}  reference {}  settings #{}\n\
         gains lambda {:?} k1 {:?} k2 {:?} t_d {}\n\
         controller: last command {age}; recorder: {}\n\
         deadline misses {}  uptime {:.1} s\n",
        j["mode"].as_str().unwrap_or("?"),
        j["law"].as_str().unwrap_or("none"),
        j["reference"]["kind"].as_str().unwrap_or("?"),
        st.settings_seq,
        st.lambda,
        st.k1,
        st.k2,
        st.t_d_s,
        if st.recorder_alive == 1 {
            "alive"
        } else {
            "not running"
        },
        st.deadline_misses,
        st.uptime_ns as f64 * 1e-9,
    );
    text.push_str(&route_line(st));
    text
}

/// The route progress line of the status text (empty when no route is flown).
fn route_line(st: &StatusMsg) -> String {
    match (st.route_legs, st.route_done) {
        (0, _) => String::new(),
        (legs, 1) => format!("route: done, all {legs} waypoints reached\n"),
        (legs, _) => format!(
            "route: leg {} of {legs}, {:.0} % of the leg flown, cross-track {:.3} m\n",
            st.route_leg + 1,
            100.0 * st.route_fraction,
            st.route_cross_track_m
        ),
    }
}

/// Runs `asv ctl`.
pub fn run(args: &CtlArgs) -> Result<ExitCode, DaemonError> {
    let outcome = match parse(&args.command)? {
        Err(refusal) => Outcome::Refused {
            reason: refusal.to_string(),
            status: None,
        },
        Ok(request) => send(&args.instance, &request)?,
    };
    let (accepted, reason, status) = match &outcome {
        Outcome::Accepted(st) => (true, String::new(), Some(*st)),
        Outcome::Refused { reason, status } => (false, format!("refused: {reason}"), *status),
        Outcome::NoSystem(why) => (false, why.clone(), None),
    };
    if args.json {
        let out = outcome_json(accepted, &reason, status.as_ref());
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        if accepted {
            println!("accepted");
        } else {
            eprintln!("{reason}");
        }
        if let Some(st) = &status {
            print!("{}", status_lines(st));
        }
    }
    Ok(if accepted {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn station_options_become_the_grammar_in_any_order() {
        let w = grammar_words(&words("reference station --psi 0.5 --x 1 --y -2")).expect("ok");
        assert_eq!(w, words("reference station 1 -2 0.5"));
        assert_eq!(
            parse(&words("reference station --x 1 --y -2 --psi 0.5")).expect("usage"),
            Request::parse("reference station 1 -2 0.5")
        );
        for bad in [
            "reference station --x 1 --y 2",
            "reference station --x 1 --y 2 --psi",
            "reference station --x 1 --y 2 --psi 0 --z 3",
        ] {
            assert!(
                matches!(grammar_words(&words(bad)), Err(DaemonError::Usage(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn the_status_text_shows_the_route_progress() {
        let st = StatusMsg {
            route_leg: 1,
            route_legs: 4,
            route_fraction: 0.375,
            route_cross_track_m: 0.0125,
            ..StatusMsg::default()
        };
        assert!(
            status_lines(&st)
                .ends_with("route: leg 2 of 4, 38 % of the leg flown, cross-track 0.013 m\n"),
            "{}",
            status_lines(&st)
        );
        let done = StatusMsg {
            route_done: 1,
            route_leg: 4,
            ..st
        };
        assert!(status_lines(&done).ends_with("route: done, all 4 waypoints reached\n"));
        assert!(!status_lines(&StatusMsg::default()).contains("route"));
    }

    #[test]
    fn grammar_errors_are_usage_and_content_errors_refusals() {
        assert!(matches!(parse(&words("mode")), Err(DaemonError::Usage(_))));
        assert_eq!(
            parse(&words("law pid")).expect("not usage"),
            Err(Refusal::UnknownLaw)
        );
        assert!(matches!(
            parse(&words("gains k1=NaN")).expect("not usage"),
            Ok(Request::Gains(_))
        ));
    }
}
