//! The counting global allocator of the allocation tests (`tests/*_alloc.rs`), in one place.
//!
//! Each test crate installs it with
//! `#[global_allocator] static GLOBAL: alloc_support::Counting = alloc_support::Counting;`
//! and measures a closure with [`count`] (allocations) or [`count_bytes`] (allocations, bytes).
//! Counts are per thread: the test harness's own threads allocate whenever they like (a
//! process-wide counter made these tests flaky).
#![allow(dead_code)] // each test crate uses part of it

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Forwards to `System`, counting this thread's allocations and requested bytes.
pub struct Counting;

thread_local! {
    /// (allocations, bytes) made by this thread.
    static ALLOCS: Cell<(usize, usize)> = const { Cell::new((0, 0)) };
}

fn bump(bytes: usize) {
    // `try_with`: the slot may already be gone while a thread is being torn down.
    let _ = ALLOCS.try_with(|c| {
        let (n, b) = c.get();
        c.set((n + 1, b + bytes));
    });
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so `System`'s
// guarantees hold; the only addition is a thread-local counter (a const-initialised `Cell`, which
// itself never allocates), which cannot affect memory safety.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        // SAFETY: same contract as `GlobalAlloc::alloc`, forwarded.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        // SAFETY: forwarded.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump(new_size);
        // SAFETY: forwarded.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Runs `f`, returning its result and the allocations this thread made meanwhile.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let (r, (n, _)) = count_bytes(f);
    (r, n)
}

/// Runs `f`, returning its result and this thread's (allocations, bytes) meanwhile.
pub fn count_bytes<R>(f: impl FnOnce() -> R) -> (R, (usize, usize)) {
    let before = ALLOCS.with(Cell::get);
    let r = f();
    let after = ALLOCS.with(Cell::get);
    (r, (after.0 - before.0, after.1 - before.1))
}

/// This thread's (allocations, bytes) so far: for windows that open and close inside a loop.
pub fn allocated() -> (usize, usize) {
    ALLOCS.with(Cell::get)
}
