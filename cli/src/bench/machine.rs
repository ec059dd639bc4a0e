//! Facts about the machine a bench ran on, written beside its results: load average, kernel
//! and preemption model, CPUs, governor, isolated cores; and which core is "the other one".

use serde_json::json;

fn read_trim(p: &str) -> Option<String> {
    std::fs::read_to_string(p).ok().map(|s| s.trim().to_owned())
}

pub(super) fn loadavg() -> String {
    read_trim("/proc/loadavg").unwrap_or_default()
}

pub(super) fn machine() -> serde_json::Value {
    let version = read_trim("/proc/sys/kernel/version").unwrap_or_default();
    let preempt = read_trim("/sys/kernel/debug/sched/preempt").unwrap_or_else(|| {
        if read_trim("/sys/kernel/realtime").as_deref() == Some("1")
            || version.contains("PREEMPT_RT")
        {
            "PREEMPT_RT".into()
        } else if version.contains("PREEMPT_DYNAMIC") {
            "PREEMPT_DYNAMIC".into()
        } else if version.contains("PREEMPT") {
            "PREEMPT".into()
        } else {
            "unknown".into()
        }
    });
    let cpus = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let governor = read_trim("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
        .unwrap_or_else(|| "none (no cpufreq: a VM)".into());
    json!({
        "kernel": read_trim("/proc/sys/kernel/osrelease").unwrap_or_default(),
        "version": version,
        "preemption": preempt,
        "cpus": cpus,
        "governor": governor,
        "isolcpus": read_trim("/sys/devices/system/cpu/isolated").unwrap_or_default(),
        "nohz_full": read_trim("/sys/devices/system/cpu/nohz_full").unwrap_or_default(),
        "sched_rt_runtime_us": read_trim("/proc/sys/kernel/sched_rt_runtime_us"),
    })
}

/// The other core of a two-core machine (or the next one).
pub(super) fn other_cpu(cpu: usize) -> usize {
    let n = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(2);
    if n <= 1 {
        cpu
    } else {
        (cpu + 1) % n
    }
}

/// `/proc/stat` counts CPU time in USER_HZ ticks, 100 a second on every Linux architecture (the
/// kernel's ABI, whatever its own HZ).
const USER_HZ: f64 = 100.0;

/// The CPU time counters of one `/proc/stat` line (`cpu ` for the whole machine, `cpuN` for
/// core N), ticks of 1/[`USER_HZ`] s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct CpuTimes {
    /// The 8th value: time the hypervisor ran something else while this guest wanted the CPU.
    pub(super) steal: u64,
    /// user + nice + system + idle + iowait + irq + softirq + steal (guest time is already in
    /// user and nice).
    pub(super) total: u64,
}

/// Parses the line `name` (`"cpu"`, `"cpu0"`, …) of `/proc/stat`'s text. `None` when the line
/// is missing or has fewer than 8 numbers (a kernel before 2.6.11 has no steal column).
pub(super) fn parse_cpu_times(stat: &str, name: &str) -> Option<CpuTimes> {
    let line = stat.lines().find(|l| {
        l.strip_prefix(name)
            .is_some_and(|rest| rest.starts_with(char::is_whitespace))
    })?;
    let v: Vec<u64> = line[name.len()..]
        .split_whitespace()
        .take(8)
        .map(str::parse)
        .collect::<Result<_, _>>()
        .ok()?;
    (v.len() == 8).then(|| CpuTimes {
        steal: v[7],
        total: v.iter().sum(),
    })
}

/// The line `name` of this machine's `/proc/stat` now.
pub(super) fn cpu_times(name: &str) -> Option<CpuTimes> {
    parse_cpu_times(&std::fs::read_to_string("/proc/stat").ok()?, name)
}

/// The steal time between two readings of the same line: ms, and the share of the CPU time
/// that passed (all of the line's CPUs together).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub(super) struct Steal {
    pub(super) steal_ms: f64,
    /// steal / all CPU time counted, 0..=1 (`None` when no tick passed).
    pub(super) share: Option<f64>,
}

impl Steal {
    /// From `before` to `after`.
    pub(super) fn between(before: CpuTimes, after: CpuTimes) -> Steal {
        let steal = after.steal.saturating_sub(before.steal);
        let total = after.total.saturating_sub(before.total);
        Steal {
            steal_ms: steal as f64 * 1e3 / USER_HZ,
            share: (total > 0).then(|| steal as f64 / total as f64),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  4705 356 584 3699176 23060 0 277 812 0 0\n\
                        cpu0 1393 280 216 1849720 11449 0 162 400 0 0\n\
                        cpu1 3312 76 368 1849456 11611 0 115 412 0 0\n\
                        intr 1462898 0 0\n\
                        cpu10 1 2 3 4 5 6 7 99 0 0\n";

    #[test]
    fn steal_is_the_8th_value_of_the_named_line() {
        let all = parse_cpu_times(STAT, "cpu").unwrap();
        assert_eq!(all.steal, 812);
        assert_eq!(all.total, 4705 + 356 + 584 + 3699176 + 23060 + 277 + 812);
        assert_eq!(parse_cpu_times(STAT, "cpu1").unwrap().steal, 412);
        // `cpu1` is not the start of `cpu10`.
        assert_eq!(parse_cpu_times(STAT, "cpu10").unwrap().steal, 99);
        assert_eq!(parse_cpu_times(STAT, "cpu7"), None);
        assert_eq!(parse_cpu_times("cpu  1 2 3 4 5 6 7\n", "cpu"), None);
        assert_eq!(parse_cpu_times("cpu  1 2 x 4 5 6 7 8\n", "cpu"), None);
    }

    #[test]
    fn steal_between_two_readings() {
        let a = CpuTimes {
            steal: 100,
            total: 1000,
        };
        let b = CpuTimes {
            steal: 150,
            total: 1200,
        };
        let s = Steal::between(a, b);
        assert_eq!(s.steal_ms, 500.0);
        assert_eq!(s.share, Some(0.25));
        assert_eq!(Steal::between(a, a).share, None);
        // A counter that went backwards (a reading swapped) counts as none.
        assert_eq!(Steal::between(b, a).steal_ms, 0.0);
    }
}
