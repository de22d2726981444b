//! The pool as a test binary's global allocator: small blocks come from the pool on the
//! threads that enabled it and are reused after being freed, large ones and an exhausted pool fall back to
//! the system allocator, contents survive concurrent use, and frees return blocks by address.

use std::sync::Mutex;

use pool_alloc::{BLOCK_BYTES, BLOCKS, Pool};

#[global_allocator]
static GLOBAL: Pool = Pool::new();

/// The tests read global counters: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn small_blocks_come_from_the_pool_and_are_reused() {
    let _g = SERIAL.lock().unwrap();
    GLOBAL.enable_current_thread();
    let before = GLOBAL.stats();
    for k in 0..10_000u64 {
        let b = std::hint::black_box(Box::new([k; 6])); // 48 bytes, like iceoryx2's loan
        assert_eq!(b[5], k);
    }
    let after = GLOBAL.stats();
    assert!(after.pooled - before.pooled >= 10_000);
    // One block at a time, reused: the pool grew by (almost) nothing.
    assert!(after.carved - before.carved <= 4, "{before:?} -> {after:?}");
    // Over-sized allocations go to the system allocator.
    let f = GLOBAL.stats().fallbacks;
    let v = std::hint::black_box(vec![1u8; BLOCK_BYTES + 1]);
    assert_eq!(v.len(), BLOCK_BYTES + 1);
    assert!(GLOBAL.stats().fallbacks > f);
}

#[test]
fn exhaustion_falls_back_and_frees_refill_the_pool() {
    let _g = SERIAL.lock().unwrap();
    GLOBAL.enable_current_thread();
    let held: Vec<Box<u64>> = (0..BLOCKS as u64 + 100).map(Box::new).collect();
    let s = GLOBAL.stats();
    assert_eq!(s.carved, BLOCKS);
    assert!(s.fallbacks >= 100, "{s:?}");
    assert!(held.iter().enumerate().all(|(k, b)| **b == k as u64));
    drop(held);
    let f = GLOBAL.stats().fallbacks;
    let again: Vec<Box<u64>> = (0..1000u64).map(Box::new).collect();
    assert!(again.iter().enumerate().all(|(k, b)| **b == k as u64));
    drop(again);
    // The 1000 boxes came from freed blocks (the Vec's buffer itself is large).
    assert!(GLOBAL.stats().fallbacks - f <= 2, "{:?}", GLOBAL.stats());
}

#[test]
fn concurrent_use_keeps_contents_apart() {
    let _g = SERIAL.lock().unwrap();
    GLOBAL.enable_current_thread();
    let threads: Vec<_> = (0..4u64)
        .map(|t| {
            std::thread::spawn(move || {
                GLOBAL.enable_current_thread();
                let mut live: Vec<Box<[u64; 4]>> = Vec::with_capacity(64);
                for k in 0..50_000u64 {
                    live.push(Box::new([t, k, t ^ k, !k]));
                    if live.len() == 64 {
                        for b in live.drain(..) {
                            assert_eq!(b[2], b[0] ^ b[1]);
                            assert_eq!(b[3], !b[1]);
                            assert_eq!(b[0], t);
                        }
                    }
                }
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
    // A thread that did not enable the pool does not use it.
    std::thread::spawn(|| {
        let s = GLOBAL.stats();
        let b = std::hint::black_box(Box::new(7u64));
        assert_eq!(GLOBAL.stats().pooled, s.pooled);
        assert_eq!(*b, 7);
    })
    .join()
    .unwrap();
}
