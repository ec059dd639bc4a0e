//! A counting global allocator, for the tests that prove a loop allocates nothing.
//!
//! A test binary installs it once:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: resync_tests::CountingAllocator = resync_tests::CountingAllocator;
//! ```
//!
//! and then reads [`this_thread`] (the measuring thread only: a logger thread that may
//! allocate is not counted), [`all_threads`] (every thread of the process: for code that runs
//! on a thread the test spawned, such as the emulator's loop) or wraps the measured code in
//! [`count`]. Every allocation entry point that hands out memory is counted: `alloc`,
//! `alloc_zeroed` and `realloc` (one call each; bytes are the size asked for, the new size for
//! `realloc`). `dealloc` is not counted: freeing is not what these tests forbid.
//!
//! Without the `#[global_allocator]` line every count stays 0 and an "allocates nothing"
//! assertion would pass for nothing: [`assert_installed`] checks the counter sees this
//! thread's allocations.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::ops::Sub;
use std::sync::atomic::{AtomicU64, Ordering};

/// The system allocator, counting calls and bytes per thread and for the whole process.
///
/// A unit struct, so `static A: CountingAllocator = CountingAllocator;` initialises it in a
/// constant expression.
#[derive(Clone, Copy, Debug, Default)]
pub struct CountingAllocator;

/// Allocation calls and bytes asked for, as a running total or (after `-`) over a window.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Allocations {
    /// `alloc`, `alloc_zeroed` and `realloc` calls.
    pub calls: u64,
    /// Bytes asked for by those calls (the new size for `realloc`).
    pub bytes: u64,
}

impl Sub for Allocations {
    type Output = Allocations;

    /// What was allocated between two readings (`later - earlier`) of the same counter.
    fn sub(self, earlier: Allocations) -> Allocations {
        Allocations {
            calls: self.calls - earlier.calls,
            bytes: self.bytes - earlier.bytes,
        }
    }
}

thread_local! {
    // Const-initialised `Cell<u64>`: no lazy initialisation, no destructor to register, so
    // reading and writing them inside the allocator neither allocates nor recurses.
    static THREAD_CALLS: Cell<u64> = const { Cell::new(0) };
    static THREAD_BYTES: Cell<u64> = const { Cell::new(0) };
}

static PROCESS_CALLS: AtomicU64 = AtomicU64::new(0);
static PROCESS_BYTES: AtomicU64 = AtomicU64::new(0);

/// Counts one allocation call of `size` bytes on this thread and for the process.
fn record(size: usize) {
    let size = size as u64;
    // `try_with`: on a thread being torn down the slot may be gone; then only the process
    // totals see the call (never a panic inside the allocator).
    let _ = THREAD_CALLS.try_with(|c| c.set(c.get() + 1));
    let _ = THREAD_BYTES.try_with(|b| b.set(b.get() + size));
    PROCESS_CALLS.fetch_add(1, Ordering::Relaxed);
    PROCESS_BYTES.fetch_add(size, Ordering::Relaxed);
}

// SAFETY: every method forwards to `System` with the caller's own arguments, so `System`'s
// guarantees (and the caller's obligations: a non-zero-size `layout`, `ptr` from this
// allocator with its `layout`) carry over unchanged. The bookkeeping before the forward only
// touches const-initialised thread-locals and atomics: it does not allocate, so it cannot
// re-enter the allocator, and it cannot unwind.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        // SAFETY: the caller's `layout` contract is passed on as is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record(new_size);
        // SAFETY: `ptr` was allocated by this allocator, i.e. by `System`, with `layout`; the
        // caller guarantees `new_size` is valid for it.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` (through this allocator) with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// This thread's running totals since it started.
pub fn this_thread() -> Allocations {
    Allocations {
        calls: THREAD_CALLS.with(Cell::get),
        bytes: THREAD_BYTES.with(Cell::get),
    }
}

/// The whole process's running totals: every thread, the test harness's included.
pub fn all_threads() -> Allocations {
    Allocations {
        calls: PROCESS_CALLS.load(Ordering::Relaxed),
        bytes: PROCESS_BYTES.load(Ordering::Relaxed),
    }
}

/// Runs `f` and returns its result with the allocation calls and bytes this thread made while
/// it ran: `(result, calls, bytes)`.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
    let before = this_thread();
    let r = f();
    let d = this_thread() - before;
    (r, d.calls, d.bytes)
}

/// Panics unless [`CountingAllocator`] is this binary's global allocator and sees this
/// thread's allocations: a zero count means nothing without it.
pub fn assert_installed() {
    let (v, calls, bytes) = count(|| std::hint::black_box(Vec::<u8>::with_capacity(64)));
    assert!(
        calls >= 1 && bytes >= 64 && v.capacity() >= 64,
        "CountingAllocator is not the #[global_allocator] of this test binary \
         ({calls} calls, {bytes} bytes counted for a 64-byte Vec)"
    );
}
