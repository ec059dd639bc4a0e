//! Wall time for the loops: nanoseconds since the run's start (the link's clock) and a sleep
//! to a deadline that spins (yielding) its last part and honours the stop flag.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Nanoseconds from `start` to `now` (0 if `now` is earlier; saturates at `u64::MAX`).
pub(crate) fn ns_since(start: Instant, now: Instant) -> u64 {
    u64::try_from(now.saturating_duration_since(start).as_nanos()).unwrap_or(u64::MAX)
}

/// Sleep until `deadline − spin`, then spin (yielding) to the deadline. Returns early if `stop`
/// is set (sleeps are cut into ≤ 10 ms pieces for that).
pub(crate) fn sleep_until(deadline: Instant, spin: Duration, stop: &AtomicBool) {
    const SLICE: Duration = Duration::from_millis(10);
    loop {
        let now = Instant::now();
        if now >= deadline || stop.load(Ordering::Relaxed) {
            return;
        }
        let left = deadline - now;
        if left > spin {
            std::thread::sleep((left - spin).min(SLICE));
        } else {
            std::thread::yield_now();
        }
    }
}
