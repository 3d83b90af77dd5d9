//! A global allocator that counts every allocation and reallocation per thread, for the
//! crates' zero-allocation tests. Include it with
//! `#[path = "../../../tests/support/counting_allocator.rs"] mod counting_allocator;`
//! and compare [`allocations`] before and after the code under test, on the thread that runs
//! it: other threads (the test harness, a telemetry writer) do not disturb the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // const-initialised: reading it never allocates, so the allocator may use it
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // during a thread's teardown the slot may be gone; that allocation is not the test's
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (and reallocations) made by the calling thread so far.
pub fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// The counter really is the process's allocator, and it counts the calling thread only: a
/// zero-allocation test that passes could otherwise be a counter that never moves.
#[test]
fn the_counting_allocator_sees_an_allocation() {
    let before = allocations();
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    assert!(allocations() > before);
    drop(v);
    let here = allocations();
    std::thread::spawn(|| drop(std::hint::black_box(vec![0u8; 64]))).join().unwrap();
    // spawning allocates on this thread (the thread's handle), the vector on the other one
    let spawned = allocations() - here;
    let again = allocations();
    std::thread::spawn(|| drop(std::hint::black_box(vec![0u8; 64 * 1024]))).join().unwrap();
    assert_eq!(allocations() - again, spawned, "the other thread's allocation was counted here");
}
