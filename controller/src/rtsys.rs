//! The operating-system calls of the real-time loop, and nothing else: the monotonic clock,
//! absolute sleeps, SCHED_FIFO, `mlockall`, CPU affinity, the SIGINT/SIGTERM flag, and the
//! process's resource usage (for summaries).
//!
//! Every request reports what was granted ([`RtReport`]); whether a refusal is fatal is the
//! caller's decision (`--require-rt`), and printing the report is the binary's job. SCHED_FIFO is
//! asked for on any kernel: a PREEMPT_RT kernel is reported ([`RtReport::preempt_rt`]), never
//! required, because on a stock `PREEMPT_DYNAMIC` kernel a FIFO thread still beats CFS threads.
#![allow(unsafe_code)] // the one module that talks to the OS (see the crate doc)

use serde::Serialize;
use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};

/// Nanoseconds of `CLOCK_MONOTONIC`. O(1), no allocation, no lock (a vDSO call).
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Nanoseconds of `CLOCK_REALTIME` since 1970 (the wall clock villas-binary stamps carry).
/// O(1), no allocation, no lock (a vDSO call).
#[inline]
pub fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_REALTIME always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reads `t_ns` (`clock_nanosleep`, `TIMER_ABSTIME`), resuming
/// after signals. Returns at once if `t_ns` has passed. No allocation, no lock.
#[inline]
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is valid; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// The outcome of one real-time request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grant {
    /// The configuration did not ask for it.
    NotRequested,
    /// The kernel did it.
    Granted,
    /// The kernel said no; the `errno` value.
    Refused {
        /// The `errno` of the refusal (e.g. `EPERM`).
        errno: i32,
    },
}

impl Grant {
    fn from_rc(rc: i32) -> Grant {
        if rc == 0 {
            Grant::Granted
        } else {
            Grant::Refused { errno: rc }
        }
    }

    fn last_os_error(rc: i32) -> Grant {
        if rc == 0 {
            Grant::Granted
        } else {
            Grant::Refused {
                errno: std::io::Error::last_os_error().raw_os_error().unwrap_or(0),
            }
        }
    }

    /// Whether the kernel refused the request.
    pub fn is_refused(&self) -> bool {
        matches!(self, Grant::Refused { .. })
    }
}

impl fmt::Display for Grant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Grant::NotRequested => f.write_str("not requested"),
            Grant::Granted => f.write_str("granted"),
            Grant::Refused { errno } => {
                write!(f, "refused ({})", std::io::Error::from_raw_os_error(*errno))
            }
        }
    }
}

impl Serialize for Grant {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// What the real-time thread asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority 1..=99; 0 keeps the default scheduler.
    pub priority: u8,
    /// Lock current and future pages (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
    pub mlockall: bool,
    /// Pin the calling thread to this CPU.
    pub cpu: Option<usize>,
}

/// What the kernel granted. Printed by the binary at start and written into the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RtReport {
    /// The SCHED_FIFO priority asked for (0: none).
    pub priority: u8,
    /// SCHED_FIFO at `priority`.
    pub sched_fifo: Grant,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub mlockall: Grant,
    /// The CPU the thread was to be pinned to.
    pub cpu: Option<usize>,
    /// Pinning to `cpu`.
    pub affinity: Grant,
    /// Timer slack set to 1 ns (`PR_SET_TIMERSLACK`; always asked — a SCHED_OTHER thread's
    /// default 50 µs slack delays every absolute-deadline wake by up to 50 µs).
    pub timer_slack: Grant,
    /// The running kernel is PREEMPT_RT (informative only).
    pub preempt_rt: bool,
}

impl RtReport {
    /// True if any request was refused (fatal only under `--require-rt`).
    pub fn any_refused(&self) -> bool {
        self.sched_fifo.is_refused()
            || self.mlockall.is_refused()
            || self.affinity.is_refused()
            || self.timer_slack.is_refused()
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SCHED_FIFO")?;
        if self.priority > 0 {
            write!(f, " {}", self.priority)?;
        }
        write!(
            f,
            ": {}; mlockall: {}; affinity",
            self.sched_fifo, self.mlockall
        )?;
        if let Some(cpu) = self.cpu {
            write!(f, " cpu {cpu}")?;
        }
        write!(
            f,
            ": {}; kernel {}",
            self.affinity,
            if self.preempt_rt {
                "PREEMPT_RT"
            } else {
                "not PREEMPT_RT"
            }
        )
    }
}

/// Applies `req` to the calling thread (call it on the real-time thread, before the loop).
/// Start-up work: it may allocate. After `mlockall` it pre-faults 256 KiB of stack so the loop
/// takes no page fault there.
pub fn apply(req: &RtRequest) -> RtReport {
    let sched_fifo = if req.priority == 0 {
        Grant::NotRequested
    } else {
        let param = libc::sched_param {
            sched_priority: i32::from(req.priority.min(99)),
        };
        // SAFETY: pthread_self is always valid; `param` is a valid pointer.
        Grant::from_rc(unsafe {
            libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param)
        })
    };
    let mlockall = if req.mlockall {
        // SAFETY: plain syscall.
        let g =
            Grant::last_os_error(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) });
        if g == Grant::Granted {
            prefault_stack();
        }
        g
    } else {
        Grant::NotRequested
    };
    let affinity = match req.cpu {
        None => Grant::NotRequested,
        Some(cpu) if cpu >= libc::CPU_SETSIZE as usize => Grant::Refused {
            errno: libc::EINVAL,
        },
        Some(cpu) => {
            // SAFETY: a zeroed cpu_set_t is a valid empty set; `cpu` is in range (checked above).
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                Grant::last_os_error(libc::sched_setaffinity(
                    0,
                    std::mem::size_of::<libc::cpu_set_t>(),
                    &set,
                ))
            }
        }
    };
    // SAFETY: plain prctl with an integer argument.
    let timer_slack = Grant::last_os_error(unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0)
    });
    RtReport {
        timer_slack,
        priority: req.priority,
        sched_fifo,
        mlockall,
        cpu: req.cpu,
        affinity,
        preempt_rt: kernel_is_preempt_rt(),
    }
}

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; 256 * 1024];
    // Keep the writes: the point is to touch every page.
    for b in buf.iter_mut().step_by(4096) {
        // SAFETY: `b` is a valid, aligned reference into `buf`.
        unsafe { std::ptr::write_volatile(b, 1) };
    }
    std::hint::black_box(&buf);
}

fn kernel_is_preempt_rt() -> bool {
    std::fs::read_to_string("/sys/kernel/realtime")
        .map(|s| s.trim() == "1")
        .unwrap_or(false)
        || std::fs::read_to_string("/proc/sys/kernel/version")
            .map(|s| s.contains("PREEMPT_RT"))
            .unwrap_or(false)
}

/// Asks process `pid` to end (SIGTERM), as a shell's `kill` would: `resync sil --distributed`
/// passes its own interrupt on to its agents. An error names the OS's reason (no such
/// process, not permitted).
pub fn terminate(pid: u32) -> std::io::Result<()> {
    let pid =
        libc::pid_t::try_from(pid).map_err(|_| std::io::Error::from_raw_os_error(libc::ESRCH))?;
    // SAFETY: kill has no memory preconditions; a bad pid is an error return.
    if unsafe { libc::kill(pid, libc::SIGTERM) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// What the process has used so far (`getrusage(RUSAGE_SELF)`): CPU time of all its threads
/// and its peak resident set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Usage {
    /// User CPU time, s.
    pub user_s: f64,
    /// System CPU time, s.
    pub system_s: f64,
    /// Peak resident set size, KiB (`ru_maxrss`).
    pub max_rss_kib: u64,
}

/// The process's [`Usage`] (an error names the OS's reason). Not for the real-time path.
pub fn usage() -> std::io::Result<Usage> {
    // SAFETY: an all-zero rusage is a valid value of the plain C struct.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid out-pointer.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Ok(Usage {
        user_s: secs(ru.ru_utime),
        system_s: secs(ru.ru_stime),
        max_rss_kib: u64::try_from(ru.ru_maxrss).unwrap_or(0),
    })
}

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// Whether the process runs as root (the effective user id is 0). O(1).
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() == 0 }
}

/// The process-wide shutdown flag, set by SIGINT/SIGTERM once [`install_shutdown_signals`] ran.
/// Pass it to [`crate::executor::Executor::run`] as the stop flag.
pub fn shutdown_flag() -> &'static AtomicBool {
    &SHUTDOWN
}

extern "C" fn on_shutdown_signal(_: libc::c_int) {
    // Async-signal-safe: a single atomic store.
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Routes SIGINT and SIGTERM to [`shutdown_flag`] (`sigaction`, no `SA_RESTART`, so a blocking
/// `recv` returns `EINTR`). The handler does nothing but one atomic store.
pub fn install_shutdown_signals() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is valid; the handler is async-signal-safe.
        let rc = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_shutdown_signal as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_advances_and_sleep_until_past_returns() {
        let a = monotonic_ns();
        sleep_until_ns(a.saturating_sub(1_000_000));
        sleep_until_ns(a + 100_000);
        assert!(monotonic_ns() >= a + 100_000);
    }

    #[test]
    fn nothing_requested_is_reported_as_such() {
        let r = apply(&RtRequest {
            priority: 0,
            mlockall: false,
            cpu: None,
        });
        assert_eq!(r.sched_fifo, Grant::NotRequested);
        assert_eq!(r.mlockall, Grant::NotRequested);
        assert_eq!(r.affinity, Grant::NotRequested);
        assert_eq!(r.timer_slack, Grant::Granted);
        assert!(!r.any_refused());
        assert!(r.to_string().contains("SCHED_FIFO: not requested"), "{r}");
    }

    #[test]
    fn refusal_text_names_the_errno() {
        let g = Grant::Refused { errno: libc::EPERM };
        assert!(g.to_string().contains("not permitted"), "{g}");
    }

    #[test]
    fn signal_sets_the_flag() {
        install_shutdown_signals().unwrap();
        assert!(!shutdown_flag().load(Ordering::SeqCst));
        // SAFETY: raising a signal whose handler we just installed.
        unsafe { libc::raise(libc::SIGTERM) };
        assert!(shutdown_flag().load(Ordering::SeqCst));
        SHUTDOWN.store(false, Ordering::SeqCst);
    }
}
