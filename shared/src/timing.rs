//! Clocks, the absolute-deadline sleep, stop signals and real-time process settings.

use std::sync::atomic::{AtomicBool, Ordering};

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_MONOTONIC in nanoseconds: every `_ns` stamp in the messages.
pub fn mono_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CLOCK_REALTIME in nanoseconds since the Unix epoch (MCAP's time base).
pub fn wall_ns() -> u64 {
    clock_ns(libc::CLOCK_REALTIME)
}

/// Sleeps until CLOCK_MONOTONIC reaches `target_ns` (clock_nanosleep, TIMER_ABSTIME): a
/// deadline, not a duration, so a loop built on it does not drift. Returns early only when a
/// stop was requested by signal.
pub fn sleep_until_ns(target_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (target_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (target_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR || stop_requested() {
            return;
        }
    }
}

/// Sleeps until `spin_margin_ns` before `target_ns`, then spins on the clock until the
/// deadline (hybrid wait; `spin_margin_ns = 0` is a plain sleep).
pub fn wait_until_ns(target_ns: u64, spin_margin_ns: u64) {
    if spin_margin_ns == 0 {
        sleep_until_ns(target_ns);
        return;
    }
    sleep_until_ns(target_ns.saturating_sub(spin_margin_ns));
    while mono_ns() < target_ns {
        std::hint::spin_loop();
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs SIGINT, SIGTERM and SIGHUP handlers that request a clean stop (see
/// [`stop_requested`]): a closed terminal or a hang-up finishes the log like SIGTERM. Blocking
/// calls are interrupted (no SA_RESTART) so that loops notice promptly. SIGPIPE and SIGXFSZ are
/// ignored, so a closed pipe or a file-size limit is an error a write returns (EPIPE, EFBIG),
/// never a death in the middle of a chunk.
pub fn install_stop_handler() {
    for sig in [libc::SIGPIPE, libc::SIGXFSZ] {
        // SAFETY: installing the ignore disposition has no preconditions.
        unsafe { libc::signal(sig, libc::SIG_IGN) };
    }
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_stop_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT, SIGTERM or SIGHUP arrived since [`install_stop_handler`].
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Sets the calling thread's timer slack to 1 ns: by default Linux may delay a sleeping
/// SCHED_OTHER thread's wake-up by up to 50 µs to batch timers, which shows up as wake jitter.
pub fn minimise_timer_slack() {
    // SAFETY: prctl with integer arguments only.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
}

/// Sets the nice value of the calling thread, and so of the threads it starts afterwards (on
/// Linux a nice value is per thread and inherited): a daemon outside the loop calls it first
/// thing, so that under load it yields the CPUs to the loop's daemons.
pub fn set_nice(nice: i32) -> std::io::Result<()> {
    // SAFETY: plain syscall; `who` 0 is the calling thread.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Applies the configured real-time settings to the calling thread/process (and always a
/// minimal timer slack). Returns a warning for each setting the machine did not permit; none of
/// them is fatal.
pub fn apply_realtime(rt: &crate::config::RuntimeConfig) -> Vec<String> {
    let mut warnings = Vec::new();
    let errno = || std::io::Error::last_os_error();
    minimise_timer_slack();
    if rt.mlockall {
        // SAFETY: plain syscall with flags.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warnings.push(format!("mlockall not permitted: {}", errno()));
        }
    }
    if !rt.cpu_affinity.is_empty() {
        // SAFETY: cpu_set_t is plain data, filled with the CPU_* helpers.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            for &cpu in &rt.cpu_affinity {
                libc::CPU_SET(cpu, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                warnings.push(format!(
                    "CPU affinity {:?} not applied: {}",
                    rt.cpu_affinity,
                    errno()
                ));
            }
        }
    }
    if let Some(us) = rt.cpu_dma_latency_us {
        // The limit holds while the file stays open: keep it open for the life of the process.
        use std::io::Write;
        let limit = i32::try_from(us).unwrap_or(i32::MAX);
        match std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
        {
            Ok(mut f) => match f.write_all(&limit.to_ne_bytes()) {
                Ok(()) => std::mem::forget(f),
                Err(e) => warnings.push(format!("cpu_dma_latency {us} µs not applied: {e}")),
            },
            Err(e) => warnings.push(format!("cpu_dma_latency {us} µs not applied: {e}")),
        }
    }
    // Lockstep has no deadlines and runs as fast as the machine allows: at SCHED_FIFO the plant
    // and the controller would take two whole CPUs from everything else.
    if rt.sched_fifo_priority > 0 && !rt.lockstep {
        let param = libc::sched_param {
            sched_priority: rt.sched_fifo_priority,
        };
        // SAFETY: valid sched_param for the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {} not permitted ({}): running at normal scheduling \
                 (grant CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {}, or set \
                 runtime.sched_fifo_priority = 0 to not ask)",
                rt.sched_fifo_priority,
                errno(),
                rt.sched_fifo_priority
            ));
        }
    }
    warnings
}

/// Fixed-capacity loop statistics over a reporting window; recording never allocates.
#[derive(Debug)]
pub struct LoopWindow {
    periods: Box<[u32]>,
    execs: Box<[u32]>,
    wakes: Box<[u32]>,
    n: usize,
    last_start_ns: u64,
}

/// Order statistics of one window (ns).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WindowSummary {
    pub min: u64,
    pub mean: u64,
    pub max: u64,
    pub p99: u64,
}

fn summarise(xs: &mut [u32]) -> WindowSummary {
    if xs.is_empty() {
        return WindowSummary::default();
    }
    let mean = xs.iter().map(|&x| u64::from(x)).sum::<u64>() / xs.len() as u64;
    let idx = ((xs.len() as f64 * 0.99).ceil() as usize).clamp(1, xs.len()) - 1;
    let (_, p99, _) = xs.select_nth_unstable(idx);
    let p99 = u64::from(*p99);
    WindowSummary {
        min: u64::from(xs.iter().copied().min().unwrap_or(0)),
        mean,
        max: u64::from(xs.iter().copied().max().unwrap_or(0)),
        p99,
    }
}

impl LoopWindow {
    /// A window holding up to `capacity` iterations (more are summarised by the first ones).
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            periods: vec![0; capacity].into_boxed_slice(),
            execs: vec![0; capacity].into_boxed_slice(),
            wakes: vec![0; capacity].into_boxed_slice(),
            n: 0,
            last_start_ns: 0,
        }
    }

    /// Records one iteration that started at `start_ns`, woke `wake_late_ns` after its deadline
    /// and ran for `exec_ns`.
    pub fn record(&mut self, start_ns: u64, wake_late_ns: u64, exec_ns: u64) {
        if self.n < self.periods.len() && self.last_start_ns != 0 {
            let clamp = |x: u64| x.min(u64::from(u32::MAX)) as u32;
            self.periods[self.n] = clamp(start_ns.saturating_sub(self.last_start_ns));
            self.execs[self.n] = clamp(exec_ns);
            self.wakes[self.n] = clamp(wake_late_ns);
            self.n += 1;
        }
        self.last_start_ns = start_ns;
    }

    /// Summarises and clears the window into `stats` (next seq, stamps, iterations, period,
    /// execution and wake figures); the caller fills the totals it keeps itself.
    pub fn report(&mut self, stats: &mut crate::messages::LoopStats, stamp_ns: u64) {
        let (n, period, exec, wake) = self.take();
        stats.seq += 1;
        stats.stamp_ns = stamp_ns;
        stats.stamp_wall_ns = wall_ns();
        stats.iterations = n;
        (
            stats.period_min_ns,
            stats.period_mean_ns,
            stats.period_max_ns,
            stats.period_p99_ns,
        ) = (period.min, period.mean, period.max, period.p99);
        (
            stats.exec_min_ns,
            stats.exec_mean_ns,
            stats.exec_max_ns,
            stats.exec_p99_ns,
        ) = (exec.min, exec.mean, exec.max, exec.p99);
        (stats.wake_mean_ns, stats.wake_max_ns, stats.wake_p99_ns) =
            (wake.mean, wake.max, wake.p99);
    }

    /// Summarises and clears the window: (iterations, period, execution, wake latency).
    pub fn take(&mut self) -> (u32, WindowSummary, WindowSummary, WindowSummary) {
        let n = self.n;
        self.n = 0;
        (
            n as u32,
            summarise(&mut self.periods[..n]),
            summarise(&mut self.execs[..n]),
            summarise(&mut self.wakes[..n]),
        )
    }
}

/// Lets through at most one report per interval and counts the ones it held back, so a flood
/// of bad input yields one event per interval with a count, never one per message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReportLimiter {
    interval_ns: u64,
    next_ns: Option<u64>,
    held_back: u64,
}

impl ReportLimiter {
    /// At most one report per `interval_ns`.
    pub const fn new(interval_ns: u64) -> Self {
        Self {
            interval_ns,
            next_ns: None,
            held_back: 0,
        }
    }

    /// One occurrence at `now_ns`: `Some(n)` to report it now, `n` being the occurrences held
    /// back since the last report; `None` to hold it back.
    pub fn admit(&mut self, now_ns: u64) -> Option<u64> {
        if self.next_ns.is_some_and(|next| now_ns < next) {
            self.held_back += 1;
            return None;
        }
        self.next_ns = Some(now_ns.saturating_add(self.interval_ns));
        Some(std::mem::take(&mut self.held_back))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scheduling policy a fresh thread ends up with after `apply_realtime(rt)`, and the
    /// warnings (the thread ends, so the test runner's threads keep theirs).
    fn policy_after(rt: crate::config::RuntimeConfig) -> (i32, Vec<String>) {
        std::thread::spawn(move || {
            let warnings = apply_realtime(&rt);
            // SAFETY: plain query of the calling thread.
            (unsafe { libc::sched_getscheduler(0) }, warnings)
        })
        .join()
        .expect("thread")
    }

    #[test]
    fn real_time_asks_for_fifo_by_default_and_lockstep_never() {
        let rt = crate::config::RuntimeConfig::default();
        assert_eq!(
            rt.sched_fifo_priority, 80,
            "the default asks for SCHED_FIFO"
        );
        let (policy, warnings) = policy_after(rt.clone());
        if warnings.is_empty() {
            assert_eq!(policy, libc::SCHED_FIFO);
        } else {
            // Not permitted here: normal scheduling, and the warning says how to permit it.
            assert_eq!(policy, libc::SCHED_OTHER);
            assert!(warnings[0].contains("CAP_SYS_NICE"), "{warnings:?}");
        }
        let lockstep = crate::config::RuntimeConfig {
            lockstep: true,
            ..rt.clone()
        };
        assert_eq!(policy_after(lockstep), (libc::SCHED_OTHER, vec![]));
        let normal = crate::config::RuntimeConfig {
            sched_fifo_priority: 0,
            ..rt
        };
        assert_eq!(policy_after(normal), (libc::SCHED_OTHER, vec![]));
    }

    #[test]
    fn absolute_sleep_reaches_deadline() {
        let start = mono_ns();
        let target = start + 2_000_000;
        sleep_until_ns(target);
        assert!(mono_ns() >= target);
        wait_until_ns(mono_ns() + 1_000_000, 500_000);
    }

    #[test]
    fn window_statistics() {
        let mut w = LoopWindow::with_capacity(1000);
        for k in 0..=100u64 {
            w.record(1_000 + k * 10_000, k, 500 + k);
        }
        let (n, period, exec, wake) = w.take();
        assert_eq!(n, 100);
        assert_eq!(
            (period.min, period.max, period.mean),
            (10_000, 10_000, 10_000)
        );
        assert_eq!((exec.min, exec.max, exec.p99), (501, 600, 599));
        assert_eq!(wake.max, 100);
        assert_eq!(w.take().0, 0);
    }

    #[test]
    fn report_limiter_lets_one_through_per_interval_with_a_count() {
        let mut l = ReportLimiter::new(1_000);
        assert_eq!(l.admit(5), Some(0));
        assert_eq!(l.admit(6), None);
        assert_eq!(l.admit(1_004), None);
        assert_eq!(l.admit(1_005), Some(2));
        assert_eq!(l.admit(1_005), None);
        assert_eq!(l.admit(10_000), Some(1));
    }
}
