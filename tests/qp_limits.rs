//! The QP laws on limited scenarios, simulated in process: every command they send is inside
//! the thrust limits and the rate limit, whether a step's QP was solved or fell back, and the
//! vessel stays stable.

use std::path::Path;

use asv::sim;
use asv_controller::qp::QpStatus;
use asv_shared::config::{Config, LawKind};

fn scenario(file: &str, law: LawKind) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(file);
    let mut cfg = Config::load(Some(&path)).expect("the shipped scenario is valid");
    cfg.controller.law = law;
    cfg
}

#[test]
fn qp_laws_never_command_beyond_the_thrust_and_rate_limits() {
    for file in ["thrust-limits.toml", "tight-limits.toml"] {
        for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
            let cfg = scenario(file, law);
            let limit = cfg.actuator.thrust_limit.expect("a limited scenario");
            let step_limit = cfg
                .actuator
                .rate_limit
                .map(|r| r.map(|x| x * cfg.control_period_s()));
            let (mut prev, mut commands, mut solved, mut active) = ([0.0; 3], 0, 0, 0);
            let diverged = sim::run_observed(&cfg, |r| {
                let c = r.command;
                assert_eq!(c.controller_id, law.id());
                let status = QpStatus::from_u32(c.qp_status).expect("a known status");
                solved += usize::from(status.usable());
                active += usize::from(c.saturated == 1);
                for i in 0..3 {
                    assert!(
                        c.tau[i].abs() <= limit[i] * (1.0 + 1e-12),
                        "{file} {law}: tau {:?} at t = {}",
                        c.tau,
                        c.t
                    );
                    if let Some(s) = step_limit {
                        let d = (c.tau[i] - prev[i]).abs();
                        assert!(
                            d <= s[i] * (1.0 + 1e-9),
                            "{file} {law}: step {d} at {}",
                            c.t
                        );
                    }
                }
                prev = c.tau;
                commands += 1;
            });
            assert!(!diverged, "{file} {law} diverged");
            assert_eq!(commands, cfg.control_steps() as usize);
            // The limits bind, and (on any machine that is not starved) nearly every solve is
            // usable; fallbacks only ever come from the time budget.
            assert!(
                active > 100,
                "{file} {law}: limits active in {active} steps only"
            );
            assert!(
                solved * 10 > commands * 8,
                "{file} {law}: {solved}/{commands} solved"
            );
        }
    }
}
