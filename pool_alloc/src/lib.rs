//! A global allocator whose small allocations take bounded time: blocks of up to
//! [`BLOCK_BYTES`] bytes (alignment up to 64) come from a fixed pool of [`BLOCKS`] blocks in
//! the binary's zero-initialised data (512 KiB, locked with the rest of the process by
//! `mlockall`), through a lock-free free list; everything else, and small blocks when the pool
//! is exhausted or not yet enabled, goes to the system allocator.
//!
//! Why: after start-up the only heap allocation left in ramp's loops is iceoryx2 0.10's one
//! 48-byte block per published message (`shared_types::rt::IPC_ALLOCATIONS_PER_LOAN`). With
//! this allocator that block is a pop from the pool and its release a push: a few atomic
//! operations, never a system call, a lock or a search — the loop never reaches malloc.
//!
//! The pool serves only the threads that called [`Pool::enable_current_thread`] (the loop's
//! thread, just before the loop), so that start-up's long-lived small allocations (names,
//! configuration, iceoryx2's setup) and helper threads do not use it up. A block is returned
//! to the pool by address, from any thread. [`Pool::stats`] reports pooled allocations,
//! system fallbacks on enabled threads (0 in a healthy loop) and the high-water mark.
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: pool_alloc::Pool = pool_alloc::Pool::new();
//! // ... start-up ...
//! GLOBAL.enable_current_thread();
//! ```
//!
//! The free list is a Treiber stack of block indices with a 32-bit ABA tag; its links live
//! in a separate array, never in the blocks handed out, so no access races with user data.
//! Operations are lock-free: constant time without contention, a retry per concurrent
//! success otherwise (the loop thread is normally alone in allocating).

use core::alloc::{GlobalAlloc, Layout};
use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::alloc::System;
use std::cell::Cell;

thread_local! {
    // `const` initialisation: reading it inside the allocator cannot allocate.
    static ENABLED: Cell<bool> = const { Cell::new(false) };
}

/// Largest allocation (bytes) the pool serves; also the largest alignment.
pub const BLOCK_BYTES: usize = 64;
/// Number of blocks: 8192 × 64 B = 512 KiB.
pub const BLOCKS: usize = 8192;

/// Index mask of the free-list head (low 32 bits: block index + 1, 0 = empty).
const INDEX_MASK: u64 = 0xffff_ffff;

#[repr(C, align(64))]
struct Block([u8; BLOCK_BYTES]);

/// What the pool has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PoolStats {
    /// Allocations served from the pool.
    pub pooled: u64,
    /// Allocations on enabled threads that went to the system allocator (too large,
    /// over-aligned, or the pool exhausted).
    pub fallbacks: u64,
    /// Blocks ever carved out of the pool (its high-water mark, at most [`BLOCKS`]).
    pub carved: usize,
}

/// The pool allocator; see the crate docs.
pub struct Pool {
    storage: UnsafeCell<[Block; BLOCKS]>,
    next: [AtomicU32; BLOCKS],
    head: AtomicU64,
    bump: AtomicUsize,
    pooled: AtomicU64,
    fallbacks: AtomicU64,
}

// SAFETY: the blocks are handed out to one owner at a time (the free list and the bump index
// are atomic); every other field is atomic.
unsafe impl Sync for Pool {}

impl Default for Pool {
    fn default() -> Self {
        Self::new()
    }
}

impl Pool {
    /// An empty pool, serving no thread yet (a `const fn`, for a `static` global allocator).
    pub const fn new() -> Self {
        Self {
            storage: UnsafeCell::new([const { Block([0; BLOCK_BYTES]) }; BLOCKS]),
            next: [const { AtomicU32::new(0) }; BLOCKS],
            head: AtomicU64::new(0),
            bump: AtomicUsize::new(0),
            pooled: AtomicU64::new(0),
            fallbacks: AtomicU64::new(0),
        }
    }

    /// Serves the calling thread's small allocations from the pool from now on.
    pub fn enable_current_thread(&self) {
        ENABLED.with(|e| e.set(true));
    }

    /// Whether the pool serves the calling thread.
    pub fn serves_current_thread(&self) -> bool {
        ENABLED.try_with(Cell::get).unwrap_or(false)
    }

    /// What the pool has done so far.
    pub fn stats(&self) -> PoolStats {
        PoolStats {
            pooled: self.pooled.load(Ordering::Relaxed),
            fallbacks: self.fallbacks.load(Ordering::Relaxed),
            carved: self.bump.load(Ordering::Relaxed).min(BLOCKS),
        }
    }

    fn base(&self) -> *mut Block {
        self.storage.get().cast::<Block>()
    }

    /// The block index of `ptr`, if it lies in the pool.
    fn index_of(&self, ptr: *mut u8) -> Option<usize> {
        let base = self.base() as usize;
        let p = ptr as usize;
        let end = base + BLOCKS * BLOCK_BYTES;
        (p >= base && p < end).then(|| (p - base) / BLOCK_BYTES)
    }

    fn pop(&self) -> Option<usize> {
        let mut head = self.head.load(Ordering::Acquire);
        loop {
            let idx = (head & INDEX_MASK) as usize;
            if idx == 0 {
                return None;
            }
            let next = u64::from(self.next[idx - 1].load(Ordering::Relaxed));
            let tag = (head >> 32).wrapping_add(1);
            match self.head.compare_exchange_weak(
                head,
                (tag << 32) | next,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => return Some(idx - 1),
                Err(h) => head = h,
            }
        }
    }

    fn push(&self, index: usize) {
        let mut head = self.head.load(Ordering::Relaxed);
        loop {
            self.next[index].store((head & INDEX_MASK) as u32, Ordering::Relaxed);
            let tag = (head >> 32).wrapping_add(1);
            match self.head.compare_exchange_weak(
                head,
                (tag << 32) | (index as u64 + 1),
                Ordering::Release,
                Ordering::Relaxed,
            ) {
                Ok(_) => return,
                Err(h) => head = h,
            }
        }
    }

    fn take_block(&self) -> Option<usize> {
        if let Some(i) = self.pop() {
            return Some(i);
        }
        if self.bump.load(Ordering::Relaxed) >= BLOCKS {
            return None;
        }
        let i = self.bump.fetch_add(1, Ordering::Relaxed);
        (i < BLOCKS).then_some(i)
    }
}

// SAFETY: pool blocks are 64-byte aligned, 64 bytes long and handed to one owner until they
// are freed; everything else is forwarded to the system allocator with the caller's layout,
// and a pointer is returned to the allocator it came from (decided by its address).
unsafe impl GlobalAlloc for Pool {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if self.serves_current_thread() {
            if layout.size() <= BLOCK_BYTES
                && layout.align() <= BLOCK_BYTES
                && let Some(i) = self.take_block()
            {
                self.pooled.fetch_add(1, Ordering::Relaxed);
                // SAFETY: `i < BLOCKS`, so the block lies inside `storage`.
                return unsafe { self.base().add(i) }.cast::<u8>();
            }
            self.fallbacks.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        match self.index_of(ptr) {
            Some(i) => self.push(i),
            // SAFETY: not a pool block, so it came from `System` with this layout.
            None => unsafe { System.dealloc(ptr, layout) },
        }
    }
}

/// Steady-state allocation accounting of a process loop: a baseline taken when the loop
/// first counts as warmed up, and the last sample of an iteration that ended normally (the
/// one a shutdown signal interrupts is not steady state). Every process binary reports the
/// difference.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SteadyState {
    baseline: Option<SteadySample>,
    end: SteadySample,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct SteadySample {
    allocations: usize,
    messages: u64,
    pool: PoolStats,
}

/// What a loop did in its steady state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SteadyTotals {
    /// Allocations counted on the loop thread.
    pub allocations: usize,
    /// Messages published (one iceoryx2 loan each).
    pub messages: u64,
    /// Allocations the pool served.
    pub pooled: u64,
    /// Allocations that went to the system allocator.
    pub system: u64,
}

impl SteadyState {
    /// Record the loop's counters after an iteration. `warm`: the loop counts as warmed up
    /// (the first such call sets the baseline). Returns whether this call set it.
    pub fn observe(
        &mut self,
        warm: bool,
        allocations: usize,
        messages: u64,
        pool: PoolStats,
    ) -> bool {
        let sample = SteadySample {
            allocations,
            messages,
            pool,
        };
        self.end = sample;
        if self.baseline.is_none() && warm {
            self.baseline = Some(sample);
            return true;
        }
        false
    }

    /// Totals from the baseline to the last sample (zero if the loop never warmed up).
    pub fn totals(&self) -> SteadyTotals {
        let Some(b) = self.baseline else {
            return SteadyTotals::default();
        };
        let e = self.end;
        SteadyTotals {
            allocations: e.allocations - b.allocations,
            messages: e.messages - b.messages,
            pooled: e.pool.pooled - b.pool.pooled,
            system: e.pool.fallbacks - b.pool.fallbacks,
        }
    }
}

#[cfg(test)]
mod steady_state_tests {
    use super::*;

    #[test]
    fn totals_run_from_the_first_warm_sample_to_the_last() {
        let mut s = SteadyState::default();
        let pool = |p, f| PoolStats {
            pooled: p,
            fallbacks: f,
            carved: 0,
        };
        assert!(!s.observe(false, 5, 1, pool(1, 0)));
        assert_eq!(s.totals(), SteadyTotals::default());
        assert!(s.observe(true, 10, 3, pool(2, 1)));
        assert!(!s.observe(true, 14, 7, pool(6, 1)));
        assert_eq!(
            s.totals(),
            SteadyTotals {
                allocations: 4,
                messages: 4,
                pooled: 4,
                system: 0
            }
        );
    }
}
