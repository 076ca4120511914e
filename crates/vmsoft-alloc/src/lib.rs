//! A global allocator for vmsoft's programs: the system allocator, with
//! every allocation of [`HugePageAllocator::THRESHOLD`] bytes or more
//! advised to the kernel as a candidate for transparent huge pages
//! (`madvise(MADV_HUGEPAGE)` on Linux; elsewhere it is the system allocator
//! unchanged).
//!
//! Why: a time step of a large tissue walks arrays of hundreds of
//! megabytes (about 600 MB at 2^20 cells), and with 4 KiB pages most of
//! its cache misses also miss the TLB. Backed by 2 MiB pages the step at
//! 2^20 cells took about 0.95 of the time (docs/benchmarks.md, "Session
//! 22"); systems that fit the caches see no change. Many kernels (Ubuntu's,
//! and the project's test machines') run transparent huge pages in
//! `madvise` mode, where only advised memory gets them, hence the advice;
//! in `always` mode it adds little, in `never` mode it is ignored.
//! The advice is aligned to 2 MiB, the huge page of x86-64 and of arm64
//! with 4 KiB base pages; where huge pages are larger (arm64 with 64 KiB
//! pages: 512 MiB) it is harmless but mostly gives nothing.
//!
//! The library crates do not choose an allocator: the binaries do (the
//! `vmsoft` CLI, the Python module, the benches and examples), each with
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;
//! ```
//!
//! The environment variable `VMSOFT_HUGE_PAGES=0` turns the advice off
//! (read once, at the first large allocation), as does
//! [`HugePageAllocator::set_advice`].

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU8, Ordering};

/// The system allocator, with large allocations advised for huge pages.
#[derive(Debug, Clone, Copy, Default)]
pub struct HugePageAllocator;

/// Whether large allocations are advised: unset (read the environment at
/// the first large allocation), on, or off.
static ADVICE: AtomicU8 = AtomicU8::new(UNSET);
const UNSET: u8 = 0;
const ON: u8 = 1;
const OFF: u8 = 2;

/// The huge page size the advice aligns to (x86-64 and most arm64 kernels).
const HUGE_PAGE: usize = 2 << 20;

impl HugePageAllocator {
    /// Allocations of at least this many bytes are advised: two huge pages,
    /// so that one whole aligned huge page always lies inside.
    pub const THRESHOLD: usize = 2 * HUGE_PAGE;

    /// Turn the advice on or off for allocations made from now on (for
    /// measurements that compare the two in one process).
    pub fn set_advice(on: bool) {
        ADVICE.store(if on { ON } else { OFF }, Ordering::Relaxed);
    }

    /// Whether allocations made now are advised.
    pub fn advice() -> bool {
        match ADVICE.load(Ordering::Relaxed) {
            ON => true,
            OFF => false,
            _ => {
                let read = if environment_says_off() { OFF } else { ON };
                // A `set_advice` made meanwhile wins over the environment.
                match ADVICE.compare_exchange(UNSET, read, Ordering::Relaxed, Ordering::Relaxed) {
                    Ok(_) => read == ON,
                    Err(set) => set == ON,
                }
            }
        }
    }
}

/// Whether `VMSOFT_HUGE_PAGES` is `0`. Read with the C library's `getenv`,
/// which neither allocates nor takes the lock of `std::env` (an allocation
/// made while another thread holds that lock would otherwise wait on it).
fn environment_says_off() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: a NUL-terminated name; the value, if any, is a
        // NUL-terminated string owned by the environment, read at once.
        unsafe {
            let value = libc::getenv(c"VMSOFT_HUGE_PAGES".as_ptr());
            !value.is_null() && std::ffi::CStr::from_ptr(value).to_bytes() == b"0"
        }
    }
    #[cfg(not(target_os = "linux"))]
    false
}

/// Advise the whole huge pages inside `size` bytes at `ptr`, if the
/// allocation is large and advice is on. The advice only shapes how the
/// kernel backs pages touched later; it never changes their contents, and a
/// refusal (an old kernel, huge pages disabled) is ignored.
#[inline]
fn advise(ptr: *mut u8, size: usize) {
    if ptr.is_null() || size < HugePageAllocator::THRESHOLD || !HugePageAllocator::advice() {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        let start = (ptr as usize).next_multiple_of(HUGE_PAGE);
        let end = (ptr as usize + size) / HUGE_PAGE * HUGE_PAGE;
        if end > start {
            // SAFETY: the range lies inside an allocation this process owns;
            // MADV_HUGEPAGE changes no data and no permissions.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
}

// SAFETY: every call forwards to `System` with the caller's arguments;
// `advise` only gives the kernel a hint about memory `System` returned.
unsafe impl GlobalAlloc for HugePageAllocator {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract, passed on.
        let ptr = unsafe { System.alloc(layout) };
        advise(ptr, layout.size());
        ptr
    }

    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract, passed on.
        let ptr = unsafe { System.alloc_zeroed(layout) };
        advise(ptr, layout.size());
        ptr
    }

    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }

    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller's contract, passed on.
        let moved = unsafe { System.realloc(ptr, layout, new_size) };
        advise(moved, new_size);
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOCATOR: HugePageAllocator = HugePageAllocator;

    /// The tests switch the process-wide advice: one at a time.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn large_buffers_keep_their_contents_through_growth() {
        // Grown past the threshold by reallocation, filled, shrunk: every
        // value survives, advised or not.
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        for on in [true, false] {
            HugePageAllocator::set_advice(on);
            let mut values: Vec<u64> = Vec::new();
            for i in 0..(3 * HugePageAllocator::THRESHOLD / 8) as u64 {
                values.push(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            }
            let zeroed = vec![0u64; HugePageAllocator::THRESHOLD];
            assert!(zeroed.iter().all(|&v| v == 0));
            for (i, &v) in values.iter().enumerate() {
                assert_eq!(v, (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            }
            values.truncate(10);
            values.shrink_to_fit();
            assert_eq!(values[9], 9u64.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn an_advised_buffer_is_marked_for_huge_pages() {
        // The kernel lists advised ranges with the flag `hg` in their
        // VmFlags (/proc/self/smaps), whatever the huge-page mode.
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        if !std::path::Path::new("/sys/kernel/mm/transparent_hugepage").exists() {
            eprintln!("this kernel has no transparent huge pages: nothing to check");
            return;
        }
        HugePageAllocator::set_advice(true);
        let buffer = vec![1u8; 4 * HugePageAllocator::THRESHOLD];
        let address = buffer.as_ptr() as usize;
        let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap();
        let mut inside = false;
        let mut flagged = false;
        for line in smaps.lines() {
            if let Some((range, _)) = line.split_once(' ') {
                if let Some((lo, hi)) = range.split_once('-') {
                    if let (Ok(lo), Ok(hi)) =
                        (usize::from_str_radix(lo, 16), usize::from_str_radix(hi, 16))
                    {
                        inside = lo <= address + HUGE_PAGE * 2 && address + HUGE_PAGE * 2 < hi;
                        continue;
                    }
                }
            }
            if inside && line.starts_with("VmFlags:") {
                flagged |= line.split_whitespace().any(|f| f == "hg");
            }
        }
        assert!(
            flagged,
            "no VMA holding the buffer is advised for huge pages"
        );
        drop(buffer);
    }
}
