//! Start-up tuning of the C heap for the firmware binary (and the benches that time it). Called
//! by the binary at start-up; the library never calls it on its own.
//!
//! tract allocates its intermediate tensors on every run (141 allocations, 7.6 MB per frame for
//! the f32 CNN; `tests/local_alloc.rs` counts them). With glibc's default heap policy the largest
//! of those (the 1 MB padded activation in front of `stem1`) are returned to the kernel when
//! they are freed (mmap'd chunks, or the heap top trimmed past `M_TRIM_THRESHOLD`), so the next
//! frame takes a page fault on every 4 KiB page it writes: `examples/tract_profile.rs` shows
//! `stem1.pad` at 0.56-0.60 ms with the default policy against 0.08-0.11 ms with the memory
//! kept, the whole run 7.0 ms against 5.8-6.3 ms (one pinned core).
//!
//! [`retain_freed_memory`] raises both thresholds once at start-up, so freed blocks stay in the
//! process and the next frame reuses warm pages. The process keeps its peak heap (tens of MB;
//! the replay's peak RSS is reported by `egopose replay`), which a device that runs one pipeline
//! wants anyway: the memory is needed again 40 ms later. Not part of the core (which never
//! allocates per frame and has no `unsafe`); only glibc has `mallopt`, elsewhere this does
//! nothing and says so.

/// Threshold above which glibc serves an allocation by `mmap` (its maximum on 64-bit targets,
/// `HEAP_MAX_SIZE / 2`); tract's largest per-run tensor is about 1 MB.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 32 << 20;
/// Free memory at the top of the heap that glibc keeps instead of giving back with `sbrk`.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: libc::c_int = 256 << 20;

/// Keeps freed heap memory in the process (glibc: `mallopt` of the mmap and trim thresholds).
/// Returns whether the policy was applied; call once, before the first model run.
#[allow(unsafe_code)] // the device edge's second `unsafe` (crate doc): one libc call
pub fn retain_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: `mallopt` only changes two numeric parameters of glibc's allocator; it takes no
        // pointers, is documented as callable at any time, and returns 0 on an invalid value
        // (checked below) without changing anything.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
