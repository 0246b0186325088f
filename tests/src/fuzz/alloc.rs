//! A global allocator that records the largest single allocation per thread, so the fuzzer can
//! flag a reader that trusts a declared size before checking it against the file. A binary opts
//! in with `#[global_allocator] static A: tests::fuzz::alloc::Counting = tests::fuzz::alloc::Counting;`.
//!
//! Requests above [`HARD_LIMIT`] are refused (null, which makes the process abort with Rust's
//! allocation-failure message) after printing that the fuzzer refused them, rather than letting a
//! blow-up take the machine's memory.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// Largest single allocation granted: 8 GiB.
pub const HARD_LIMIT: usize = 8 << 30;

static ACTIVE: AtomicBool = AtomicBool::new(false);

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// The recording allocator (wraps [`System`]).
#[derive(Debug)]
pub struct Counting;

fn note(size: usize) -> bool {
    if !ACTIVE.load(Ordering::Relaxed) {
        ACTIVE.store(true, Ordering::Relaxed);
    }
    let _ = LARGEST.try_with(|l| {
        if size > l.get() {
            l.set(size)
        }
    });
    if size > HARD_LIMIT {
        // No allocation here: write straight to stderr.
        let msg = b"fuzz allocator: refused a single allocation above 8 GiB (allocation blow-up)\n";
        write_stderr(msg);
        return false;
    }
    true
}

fn write_stderr(msg: &[u8]) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(msg);
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !note(layout.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !note(layout.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if !note(new_size) {
            return std::ptr::null_mut();
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Whether [`Counting`] is this process's allocator (it has seen an allocation).
pub fn active() -> bool {
    ACTIVE.load(Ordering::Relaxed)
}

/// Starts a new measurement on this thread.
pub fn reset_largest() {
    let _ = LARGEST.try_with(|l| l.set(0));
}

/// Largest single allocation on this thread since [`reset_largest`].
pub fn largest() -> usize {
    LARGEST.try_with(|l| l.get()).unwrap_or(0)
}
