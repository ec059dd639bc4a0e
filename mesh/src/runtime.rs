//! Zenoh's own threads. Zenoh 1.x runs its I/O on five tokio runtimes of its own, one per
//! role — `app` (the API's futures), `acc` (accepting links), `tx`, `rx` (the links' send and
//! receive tasks), `net` — built lazily on first use, process-wide (every session of the
//! process shares them). By default they have 1, 1, 1, 2 and 1 worker threads (6), each with
//! a blocking pool of up to 50 threads spawned on demand. Zenoh's configuration file has no
//! say in this: the one knob is the environment variable `ZENOH_RUNTIME` (RON), read once,
//! when the first runtime is built.
//!
//! On a 2-core machine shared by 4–6 agent processes, six workers an agent are
//! oversubscription for nothing: an agent's traffic is a few 40-byte messages a millisecond.
//! [`COMPACT`] hands every role over to `app` and gives it one worker and a blocking pool of
//! at most 4 ([`limit_threads`] sets it); [`zenoh_threads`] counts what a process really has.

use std::collections::BTreeMap;

/// The environment variable Zenoh reads its runtime parameters from.
pub const ENV: &str = "ZENOH_RUNTIME";

/// One runtime (`app`, one worker, at most 4 blocking threads) for all of Zenoh's roles.
/// The blocking pool is not 1: a worker that enters `block_in_place` hands its core to a
/// blocking thread, and a link's set-up and tear-down callbacks run there too.
pub const COMPACT: &str = "(app: (worker_threads: 1, max_blocking_threads: 4), \
                           acc: (handover: app), tx: (handover: app), rx: (handover: app), \
                           net: (handover: app))";

/// The names Zenoh gives its runtimes' threads (`app-0`, `rx-1`, …: the role, a dash, a
/// number).
pub const ROLES: [&str; 5] = ["app", "acc", "tx", "rx", "net"];

/// What [`limit_threads`] found or did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RuntimeSetting {
    /// `ZENOH_RUNTIME` was unset and is now [`COMPACT`].
    Compact,
    /// `ZENOH_RUNTIME` was already set (the operator's choice, kept): its value.
    FromEnvironment(String),
    /// Left alone: the process already runs other threads, and writing the environment while
    /// another thread may read it (a C library's `getenv`) is a data race. Zenoh's defaults
    /// apply unless the variable is set before the process starts.
    NotSingleThreaded,
}

impl std::fmt::Display for RuntimeSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RuntimeSetting::Compact => write!(f, "{ENV}={COMPACT} (set by resync)"),
            RuntimeSetting::FromEnvironment(v) => write!(f, "{ENV}={v} (from the environment)"),
            RuntimeSetting::NotSingleThreaded => {
                write!(f, "{ENV} unset: Zenoh's default runtimes")
            }
        }
    }
}

/// Sets `ZENOH_RUNTIME` to [`COMPACT`] unless the environment already sets it. Call it first
/// thing in `main`, before any thread is spawned and before any Zenoh session is opened: it
/// does nothing once the process has a second thread (read from `/proc/self/task`), and Zenoh
/// reads the variable once only. O(1) syscalls.
pub fn limit_threads() -> RuntimeSetting {
    if let Some(v) = std::env::var_os(ENV) {
        return RuntimeSetting::FromEnvironment(v.to_string_lossy().into_owned());
    }
    let single = std::fs::read_dir("/proc/self/task").is_ok_and(|d| d.count() == 1);
    if !single {
        return RuntimeSetting::NotSingleThreaded;
    }
    std::env::set_var(ENV, COMPACT);
    RuntimeSetting::Compact
}

/// This process's threads of each Zenoh runtime role (workers and blocking pools together),
/// by thread name from `/proc/self/task/*/comm`; roles with none are left out. Linux only
/// (empty elsewhere). Reads one small file a thread.
pub fn zenoh_threads() -> BTreeMap<String, usize> {
    let mut by_role = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return by_role;
    };
    for t in dir.flatten() {
        let Ok(comm) = std::fs::read_to_string(t.path().join("comm")) else {
            continue;
        };
        if let Some(role) = role_of(comm.trim()) {
            *by_role.entry(role.to_owned()).or_insert(0) += 1;
        }
    }
    by_role
}

/// The role of a thread named `name` if it is one of Zenoh's (`rx-3` → `rx`).
fn role_of(name: &str) -> Option<&'static str> {
    let (role, n) = name.split_once('-')?;
    let role = ROLES.into_iter().find(|&r| r == role)?;
    (!n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())).then_some(role)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_thread_names() {
        assert_eq!(role_of("rx-1"), Some("rx"));
        assert_eq!(role_of("app-12"), Some("app"));
        assert_eq!(role_of("rx-"), None);
        assert_eq!(role_of("mesh-pub"), None);
        assert_eq!(role_of("tokio-runtime-w"), None);
        assert_eq!(role_of("txt-1"), None);
    }
}
