//! A warmed-up MLP training step (and the no-grad forwards, with and without a tape)
//! performs no heap allocation: every buffer comes from the
//! workspace pool. Counted with a global counting allocator (in its own test binary so the
//! allocator does not affect other tests).

use faer::Par;
use graphop_tensor::perf::MlpStepBench;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static LIVE_BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
        LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn warmed_up_training_step_does_not_allocate() {
    let mut b = MlpStepBench::new(256, Par::Seq).unwrap();
    // Warm-up: the pool fills, its per-length free lists reach their peak length, and faer
    // allocates its per-thread packing memory once.
    for _ in 0..5 {
        b.step().unwrap();
        b.forward().unwrap();
        b.forward_into().unwrap();
    }
    let mut losses = Vec::with_capacity(20);
    let (a0, l0) = (
        ALLOCS.load(Ordering::SeqCst),
        LIVE_BYTES.load(Ordering::SeqCst),
    );
    for _ in 0..20 {
        losses.push(b.step().unwrap());
        b.forward().unwrap();
        b.forward_into().unwrap();
    }
    let (a1, l1) = (
        ALLOCS.load(Ordering::SeqCst),
        LIVE_BYTES.load(Ordering::SeqCst),
    );
    assert_eq!(l1, l0, "live heap bytes grew over 20 steps");
    assert_eq!(a1 - a0, 0, "{} allocations in 20 warmed-up steps", a1 - a0);
    // The steps did train: the loss decreased.
    assert!(losses[19] < losses[0], "{losses:?}");
}
