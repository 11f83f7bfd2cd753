//! One control step of every law on a closed loop (the nominal model, Euler at 1 ms, the
//! paper's reference), timed per step and with its heap allocations counted after setup. Each
//! step is timed twice: wall time, and the thread's CPU time, which leaves out the time the
//! thread was preempted (on a loaded host the wall-time p99 of a step of a few hundred µs is a
//! scheduler time slice, not the step). Prints one JSON line per law and scenario, and one for
//! thrust allocation alone among six thrusters (`allocation::six_thrusters`) over a force that
//! sweeps in and out of what they can make:
//! `cargo bench -p asv-controller --bench qp_step [-- STEPS]`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use asv_controller::allocation::{Allocator, Stage, six_thrusters};
use asv_controller::qp::QpBudget;
use asv_controller::{ControlInput, Controller};
use asv_shared::config::{Config, LawKind};
use asv_shared::model::{Vec3, rotation};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// This thread's CPU time (ns).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write; the clock id is a constant.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "CLOCK_THREAD_CPUTIME_ID is available on Linux");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// The JSON fields of the wall and CPU times of the steps (ns; sorted here):
/// `"p50_us":…,"p99_us":…,"max_us":…,"cpu_p50_us":…,"cpu_p99_us":…,"cpu_max_us":…`.
fn timing_fields(times: &mut [u64], cpu_times: &mut [u64]) -> String {
    times.sort_unstable();
    cpu_times.sort_unstable();
    format!(
        "\"p50_us\":{:.2},\"p99_us\":{:.2},\"max_us\":{:.2},\
         \"cpu_p50_us\":{:.2},\"cpu_p99_us\":{:.2},\"cpu_max_us\":{:.2}",
        percentile(times, 0.5),
        percentile(times, 0.99),
        percentile(times, 1.0),
        percentile(cpu_times, 0.5),
        percentile(cpu_times, 0.99),
        percentile(cpu_times, 1.0),
    )
}

/// A per-axis limit, if any.
type Limit = Option<[f64; 3]>;

/// Allocation among six thrusters, `steps` control periods of 10 ms of a force sweeping beyond
/// their limits (and their rate limits) part of the time.
fn allocation(steps: usize) {
    let budget = QpBudget {
        max_iter: 50,
        time_budget_s: f64::INFINITY,
        tolerance: 1e-8,
    };
    let mut a = Allocator::new(&six_thrusters(), [1.0; 3], 1e-6, budget).expect("allocator");
    let (mut times, mut cpu_times) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    let mut beyond = 0u64;
    ALLOCATIONS.store(0, Ordering::Relaxed);
    for k in 0..steps {
        let s = k as f64 * 0.01;
        let tau = Vec3::new(
            150.0 * s.sin(),
            200.0 * (1.3 * s).cos(),
            60.0 * (0.7 * s).sin(),
        );
        COUNTING.store(true, Ordering::Relaxed);
        let (t0, c0) = (Instant::now(), thread_cpu_ns());
        let out = a.allocate(&tau, 0.01).expect("finite");
        let (dt, dc) = (t0.elapsed(), thread_cpu_ns() - c0);
        COUNTING.store(false, Ordering::Relaxed);
        times.push(dt.as_nanos() as u64);
        cpu_times.push(dc);
        beyond += u64::from(out.stage != Stage::Exact);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    println!(
        "{{\"bench\":\"allocation\",\"thrusters\":6,\"steps\":{steps},\
         \"qp_steps\":{beyond},{},\"fallbacks\":{},\"allocations_per_step\":{:.3}}}",
        timing_fields(&mut times, &mut cpu_times),
        a.fallbacks(),
        allocations as f64 / steps as f64,
    );
}

fn main() {
    let steps: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(4000);
    allocation(steps);
    let scenarios: [(&str, Limit, Limit); 3] = [
        ("thrust-limits", Some([8.0, 6.0, 2.0]), None),
        (
            "tight-limits+rate",
            Some([3.0, 2.0, 0.6]),
            Some([20.0, 15.0, 5.0]),
        ),
        ("unlimited", None, None),
    ];
    for (scenario, limit, rate) in scenarios {
        for law in LawKind::ALL {
            let mut cfg = Config::paper();
            cfg.controller.law = law;
            cfg.actuator.thrust_limit = limit;
            cfg.actuator.rate_limit = rate;
            let model = cfg.nominal_model();
            let mut controller = Controller::new(&cfg);
            let (mut eta, mut nu) = (Vec3::zeros(), Vec3::zeros());
            let mut times = Vec::with_capacity(steps);
            let mut cpu_times = Vec::with_capacity(steps);
            let (mut iterations, mut fallbacks) = (0u64, 0u64);
            ALLOCATIONS.store(0, Ordering::Relaxed);
            for k in 0..steps {
                let input = ControlInput {
                    t_s: k as f64 * 0.01,
                    eta,
                    nu,
                    tau_applied: None,
                };
                COUNTING.store(true, Ordering::Relaxed);
                let (t0, c0) = (Instant::now(), thread_cpu_ns());
                let out = controller.step(&input);
                let (dt, dc) = (t0.elapsed(), thread_cpu_ns() - c0);
                COUNTING.store(false, Ordering::Relaxed);
                times.push(dt.as_nanos() as u64);
                cpu_times.push(dc);
                iterations += u64::from(out.qp.iterations);
                fallbacks = out.qp_fallbacks;
                for _ in 0..10 {
                    let nu_dot = model.nu_dot(eta[2], &nu, &out.tau, &Vec3::zeros());
                    eta += rotation(eta[2]) * nu * 1e-3;
                    nu += nu_dot * 1e-3;
                }
            }
            let allocations = ALLOCATIONS.load(Ordering::Relaxed);
            println!(
                "{{\"bench\":\"law_step\",\"law\":\"{law}\",\"scenario\":\"{scenario}\",\
                 \"steps\":{steps},{},\"mean_iterations\":{:.2},\"fallbacks\":{fallbacks},\
                 \"allocations_per_step\":{:.3}}}",
                timing_fields(&mut times, &mut cpu_times),
                iterations as f64 / steps as f64,
                allocations as f64 / steps as f64,
            );
        }
    }
}
