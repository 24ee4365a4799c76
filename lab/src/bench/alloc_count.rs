//! Counting the heap allocations of chosen threads, for the `cp` bench's allocations per step.
//! [`Counting`] wraps the system allocator; `lab`'s binary installs it as the global allocator.
//! A thread opts in with [`track_this_thread`]; from then on each of its allocations (and
//! reallocations) adds one to a process-wide counter read by [`tracked`]. Untracked threads
//! pay one thread-local read per allocation. Where the allocator is not installed (the library
//! used elsewhere, unit tests), [`tracked`] stays 0 and [`installed`] says so.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static TRACKED_ALLOCS: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    static TRACKED: Cell<bool> = const { Cell::new(false) };
}

/// The system allocator, counting the allocations of tracked threads.
#[derive(Debug, Default, Clone, Copy)]
pub struct Counting;

fn count() {
    // `try_with`: allocations during thread teardown, after the thread-local is gone, are not
    // counted rather than aborting
    if TRACKED.try_with(Cell::get).unwrap_or(false) {
        TRACKED_ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract is `System`'s; the counting touches only an atomic and a const-
// initialised thread-local `Cell` (no allocation, no unwinding).
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller upholds `alloc`'s contract, which is `System::alloc`'s
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: as `alloc`
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: as `dealloc`, and the caller upholds `realloc`'s size contract
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Marks the allocator as installed (call once from the binary's `main`).
pub fn mark_installed() {
    INSTALLED.store(true, Ordering::Relaxed);
}

/// Whether the binary installed [`Counting`] as its global allocator.
pub fn installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// Counts this thread's allocations from now on.
pub fn track_this_thread() {
    TRACKED.with(|t| t.set(true));
}

/// Allocations of tracked threads so far.
pub fn tracked() -> u64 {
    TRACKED_ALLOCS.load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit tests' binary does not install the allocator: nothing is counted and the bench
    /// reports no figure (the `lab` binary's count is checked by `lab/tests/bench_smoke.rs`).
    #[test]
    fn without_the_global_allocator_nothing_is_counted() {
        assert!(!installed());
        let before = tracked();
        track_this_thread();
        let v: Vec<u64> = (0..1000).collect();
        std::hint::black_box(&v);
        assert_eq!(tracked(), before);
    }
}
