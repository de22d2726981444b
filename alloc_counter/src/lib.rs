//! A counting global allocator for the no-allocation tests.
//!
//! A test binary installs it once,
//! `#[global_allocator] static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;`,
//! and measures a closure with [`count`] or [`allocations`]. Counts are per thread, so the
//! other tests of the binary (which the harness runs on their own threads) cannot disturb a
//! measurement. Every allocation and reallocation counts; frees do not.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // `const` initialization: reading it inside the allocator cannot allocate.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    // During thread teardown the counter may be gone; such allocations are not ours to count.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// The system allocator, counting allocations per thread.
pub struct Counting;

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only a
// thread-local `Cell`.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// The allocator `A`, counting allocations per thread like [`Counting`] (e.g. over a pool
/// allocator): `static GLOBAL: CountingOver<MyAlloc> = CountingOver(MyAlloc::new());`.
pub struct CountingOver<A>(pub A);

// SAFETY: every call is forwarded unchanged to `A`; counting touches only a thread-local
// `Cell`.
unsafe impl<A: GlobalAlloc> GlobalAlloc for CountingOver<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { self.0.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { self.0.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `A` with this layout.
        unsafe { self.0.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: `ptr` came from `A` with this layout.
        unsafe { self.0.realloc(ptr, layout, new_size) }
    }
}

/// Allocations made so far on this thread.
pub fn so_far() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// Run `f` and return its result with the number of allocations it made on this thread.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = so_far();
    let r = f();
    (r, so_far() - before)
}

/// The number of allocations `f` makes on this thread.
pub fn allocations(f: impl FnOnce()) -> usize {
    count(f).1
}
