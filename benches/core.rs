//! Criterion benchmarks of the pure core: one step of each law (and of the QP laws with their
//! limits binding), one physics step, one step of the state estimator, and the 40 s paper
//! scenario simulated in-process (1 kHz physics, 100 Hz control).

use std::hint::black_box;
use std::time::Duration;

use asv::sim;
use asv_controller::estimator::{Estimator, Observation};
use asv_controller::{ControlInput, Controller};
use asv_plant::Plant;
use asv_shared::config::{Config, LawKind};
use asv_shared::messages::MEAS_ALL;
use asv_shared::model::Vec3;
use criterion::{Criterion, criterion_group, criterion_main};

fn law_steps(c: &mut Criterion) {
    let input = ControlInput {
        t_s: 12.3,
        eta: Vec3::new(0.45, 0.02, 1.2),
        nu: Vec3::new(0.01, -0.03, 0.2),
        tau_applied: None,
    };
    let mut group = c.benchmark_group("law_step");
    for law in LawKind::ALL {
        let mut cfg = Config::paper();
        cfg.controller.law = law;
        let mut controller = Controller::new(&cfg);
        group.bench_function(law.name(), |b| {
            b.iter(|| controller.step(black_box(&input)))
        });
    }
    group.finish();
}

/// The two QP laws where their limits bind (configs/thrust-limits.toml's limits, the vessel
/// well behind the reference): every step solves a QP. On the paper config above they never
/// form one.
fn qp_law_steps_with_binding_limits(c: &mut Criterion) {
    let input = ControlInput {
        t_s: 20.0,
        eta: Vec3::new(-2.0, 1.5, -0.5),
        nu: Vec3::new(-0.2, 0.1, 0.0),
        tau_applied: None,
    };
    let mut group = c.benchmark_group("law_step_limited");
    for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
        let mut cfg = Config::paper();
        cfg.controller.law = law;
        cfg.actuator.thrust_limit = Some([8.0, 6.0, 2.0]);
        let mut controller = Controller::new(&cfg);
        let out = controller.step(&input);
        assert!(
            out.qp.iterations > 0,
            "{law}: the limits do not bind at this state"
        );
        group.bench_function(law.name(), |b| {
            b.iter(|| controller.step(black_box(&input)))
        });
    }
    group.finish();
}

/// Thrust allocation among six thrusters (`six_thrusters`): a force within the limits (stage
/// 1, no QP) and one beyond them (stage 2, a QP and its polish).
fn allocation_steps(c: &mut Criterion) {
    use asv_controller::allocation::{Allocator, Stage, six_thrusters};
    use asv_controller::qp::QpBudget;
    let budget = QpBudget {
        max_iter: 100,
        time_budget_s: f64::INFINITY,
        tolerance: 1e-9,
    };
    let mut group = c.benchmark_group("allocation_six");
    for (name, tau, stage) in [
        ("within", Vec3::new(12.0, -4.0, 1.5), Stage::Exact),
        ("beyond", Vec3::new(300.0, -80.0, 40.0), Stage::Nearest),
    ] {
        let mut a = Allocator::new(&six_thrusters(), [1.0; 3], 1e-6, budget).expect("allocator");
        // Far from any rate limit: the bounds of every step are the same.
        a.allocate(&tau, 1.0).expect("finite");
        assert_eq!(a.allocate(&tau, 1.0).expect("finite").stage, stage);
        group.bench_function(name, |b| {
            b.iter(|| a.allocate(black_box(&tau), 1.0).expect("finite"))
        });
    }
    group.finish();
}

fn physics_step(c: &mut Criterion) {
    let mut plant = Plant::new(&Config::paper());
    plant.set_state(Vec3::new(0.4, 0.0, 1.0), Vec3::new(0.01, 0.02, 0.1));
    let _ = plant.set_thrust(Vec3::new(1.0, 2.0, 0.5));
    c.bench_function("physics_step_rk4", |b| b.iter(|| black_box(plant.step())));
    // The control period of the paper scenario: ten steps with the thrust held.
    c.bench_function("physics_10_steps_rk4", |b| {
        b.iter(|| black_box(plant.run_steps(10)))
    });
}

fn estimator_step(c: &mut Criterion) {
    // configs/sensor-noise.toml's filter, every channel fresh (the costliest step: a
    // prediction and six scalar updates).
    let mut cfg = Config::paper();
    cfg.sensors.enabled = true;
    cfg.estimator.enabled = true;
    cfg.sensors.position.std = [0.02, 0.02];
    cfg.sensors.heading.std = [0.0087];
    cfg.sensors.velocity.std = [0.05, 0.05, 0.0087];
    let mut filter = Estimator::from_config(&cfg);
    let mut obs = Observation {
        t_s: 0.0,
        eta: Vec3::new(0.45, 0.02, 1.2),
        nu: Vec3::new(0.01, -0.03, 0.2),
        fresh: MEAS_ALL,
        tau_applied: Vec3::new(1.0, 2.0, 0.5),
    };
    c.bench_function("estimator_step", |b| {
        b.iter(|| {
            obs.t_s += 0.01;
            black_box(filter.step(black_box(&obs)))
        })
    });
}

fn paper_scenario(c: &mut Criterion) {
    let cfg = Config::paper();
    let mut group = c.benchmark_group("sim");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(5));
    group.bench_function("paper_40s_mp-stsmc", |b| {
        b.iter(|| black_box(sim::simulate(black_box(&cfg)).metrics))
    });
    group.finish();
}

criterion_group!(
    benches,
    law_steps,
    qp_law_steps_with_binding_limits,
    allocation_steps,
    physics_step,
    estimator_step,
    paper_scenario
);
criterion_main!(benches);
