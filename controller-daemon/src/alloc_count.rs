//! Counts heap allocations made on the control thread while its loop runs, so
//! the claim "the hot path does not allocate" is measured in every run (the
//! summary's `loop_allocations`) rather than assumed.

use core::cell::Cell;
use core::sync::atomic::{AtomicU64, Ordering};
use std::alloc::{GlobalAlloc, Layout, System};

pub struct Counting;

thread_local! {
    static ON_LOOP: Cell<bool> = const { Cell::new(false) };
}

thread_local! {
    static IN_IPC: Cell<bool> = const { Cell::new(false) };
}

static LOOP_ALLOCS: AtomicU64 = AtomicU64::new(0);
static IPC_ALLOCS: AtomicU64 = AtomicU64::new(0);

#[inline]
fn note() {
    if ON_LOOP.try_with(|f| f.get()).unwrap_or(false) {
        if IN_IPC.try_with(|f| f.get()).unwrap_or(false) {
            IPC_ALLOCS.fetch_add(1, Ordering::Relaxed);
        } else {
            LOOP_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; the only
// addition is a thread-local read and an atomic increment, neither of which
// allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Marks the calling thread as the control loop (from here on its allocations count).
pub fn enter_loop() {
    ON_LOOP.with(|f| f.set(true));
}

pub fn leave_loop() {
    ON_LOOP.with(|f| f.set(false));
}

/// Allocations made on the loop thread while it was marked, outside `ipc`.
pub fn loop_allocations() -> u64 {
    LOOP_ALLOCS.load(Ordering::Relaxed)
}

/// Allocations made inside iceoryx2 calls wrapped in [`ipc`] on the loop.
pub fn ipc_allocations() -> u64 {
    IPC_ALLOCS.load(Ordering::Relaxed)
}

/// Runs an iceoryx2 call, counting its allocations apart from ours:
/// iceoryx2 0.10's `Publisher::loan_uninit` allocates one small shared-state
/// object per sample (`ChunkMutSharedState`), and `send`/`receive` allocate
/// when a peer connects or goes (connection bookkeeping); our code cannot
/// avoid either.
#[inline]
pub fn ipc<R>(f: impl FnOnce() -> R) -> R {
    IN_IPC.with(|x| x.set(true));
    let r = f();
    IN_IPC.with(|x| x.set(false));
    r
}
