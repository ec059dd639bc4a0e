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
