//! Recycled output buffers for work that is done again and again at one size (a frame
//! rendered per call, a sweep rendering the same camera many times).
//!
//! Why: a 1024² frame with its mask, coverage, normals and depth is 33 MB. A fresh
//! allocation of that size is a fresh `mmap` on Linux, so every call pays a page fault
//! and the kernel's zeroing for each page (both the fault and the zeroing are more than a
//! quarter of the frame's own time), and the `munmap` when the caller drops the arrays.
//! A buffer given back here ([`give`]) is handed out again by [`take`] without either:
//! the same thing Dr.Jit's allocator does for Mitsuba's buffers.
//!
//! Policy (documented, the only one):
//! - [`take`] returns a buffer of exactly the requested length, its values *not*
//!   initialised (old contents or fresh memory): only for callers that write every value;
//!   [`take_initialised`] the same as a `Vec<T>` of unspecified values (old ones, or zeros
//!   in fresh memory), for callers that write every value through `&mut [T]`.
//!   It reuses a retained buffer whose capacity is in `[n, 2n]` (so a small request never
//!   pins a huge buffer), else allocates (with the huge-page hint,
//!   [`crate::simd::advise_huge_pages`]).
//! - [`give`] retains a buffer while the retained total stays within [`MAX_RETAINED_BYTES`]
//!   and [`MAX_RETAINED_BUFFERS`]; otherwise it frees it at once. Buffers below
//!   [`MIN_POOLED_BYTES`] are freed at once (the allocator serves those well).
//! - Who gives back: the numpy arrays of the binding (`bindings/pooled.rs`) when numpy
//!   frees them, and the binding's `EnvMap` its faces when it is dropped.
//! - [`release`] frees everything retained (Python: `spheremap.release_buffers()`).
//!
//! The pool is per element type ([`Pooled`]: `f32` and `bool`), global, and thread-safe.

use crate::simd::advise_huge_pages;
use std::mem::MaybeUninit;
use std::sync::Mutex;

/// At most this many bytes are retained: room for several 1024² frames (33 MB each) and
/// a 2048² one (134 MB), small beside the 24 GiB of the machines this runs on.
pub const MAX_RETAINED_BYTES: usize = 256 << 20;
/// At most this many buffers are retained (a frame is five, a cube map six).
pub const MAX_RETAINED_BUFFERS: usize = 32;
/// Buffers smaller than this are not retained (the allocator serves those from its free
/// lists). Above it glibc either maps fresh pages (at or above its `mmap` threshold,
/// 128 KiB at first) or takes them from the top of the heap, which it trims back to the
/// system when a few such buffers are freed together (a cube map's six 786 KB faces at
/// 256²): either way a fresh call faults and zeroes them again.
pub const MIN_POOLED_BYTES: usize = 256 << 10;

/// The retained buffers of one element type.
pub struct Pool<T> {
    free: Mutex<Vec<Vec<T>>>,
}

impl<T> Pool<T> {
    /// An empty pool (for the statics of [`Pooled`]).
    pub const fn new() -> Self {
        Self {
            free: Mutex::new(Vec::new()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Vec<T>>> {
        // A panic while holding the lock leaves only a list of buffers behind: still valid.
        self.free
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl<T> Default for Pool<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// Element types with a global pool. Only plain-data types (any bit pattern is written
/// over before it is read, and dropping needs nothing).
pub trait Pooled: Copy + Sized + 'static {
    fn pool() -> &'static Pool<Self>;
}

static F32: Pool<f32> = Pool::new();
static BOOL: Pool<bool> = Pool::new();

impl Pooled for f32 {
    fn pool() -> &'static Pool<Self> {
        &F32
    }
}

impl Pooled for bool {
    fn pool() -> &'static Pool<Self> {
        &BOOL
    }
}

fn bytes<T>(capacity: usize) -> usize {
    capacity.saturating_mul(std::mem::size_of::<T>())
}

impl<T: Copy> Pool<T> {
    /// A retained buffer with capacity in `[n, 2n]` (the smallest such), as given back.
    fn reuse(&self, n: usize) -> Option<Vec<T>> {
        if bytes::<T>(n) < MIN_POOLED_BYTES {
            return None;
        }
        let mut free = self.lock();
        let best = free
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= n && v.capacity() / 2 <= n)
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i)?;
        Some(free.swap_remove(best))
    }

    /// [`take`] from this pool.
    pub fn take(&self, n: usize) -> Vec<MaybeUninit<T>> {
        if let Some(v) = self.reuse(n) {
            return into_uninit(v, n);
        }
        let mut v = Vec::with_capacity(n);
        // SAFETY: MaybeUninit values need no initialisation.
        unsafe { v.set_len(n) };
        advise_huge_pages(&v);
        v
    }

    /// [`take_initialised`] from this pool.
    pub fn take_initialised(&self, n: usize) -> Vec<T>
    where
        T: Default,
    {
        // A retained buffer's first `len` values are initialised (it was given back as a
        // Vec<T>); any beyond are written now.
        if let Some(mut v) = self.reuse(n) {
            v.resize(n, T::default());
            return v;
        }
        let v = vec![T::default(); n];
        advise_huge_pages(&v);
        v
    }

    /// [`give`] to this pool.
    pub fn give(&self, v: Vec<T>) {
        let size = bytes::<T>(v.capacity());
        if size < MIN_POOLED_BYTES {
            return;
        }
        let mut free = self.lock();
        let held: usize = free.iter().map(|b| bytes::<T>(b.capacity())).sum();
        if free.len() < MAX_RETAINED_BUFFERS && held.saturating_add(size) <= MAX_RETAINED_BYTES {
            free.push(v);
        }
    }

    /// Frees every retained buffer; returns the bytes freed.
    pub fn release(&self) -> usize {
        let mut free = self.lock();
        let n = free.iter().map(|b| bytes::<T>(b.capacity())).sum();
        free.clear();
        n
    }

    /// The bytes retained now.
    pub fn retained_bytes(&self) -> usize {
        self.lock().iter().map(|b| bytes::<T>(b.capacity())).sum()
    }
}

/// A buffer of `n` values, not initialised (see the module's policy): a retained one with
/// capacity in `[n, 2n]` (the smallest such), else a fresh allocation.
pub fn take<T: Pooled>(n: usize) -> Vec<MaybeUninit<T>> {
    T::pool().take(n)
}

/// [`take`] for callers that write every value through `&mut [T]`: a retained buffer as it
/// is (its old values), else a fresh zeroed one (`calloc`: fresh pages are zero already).
/// The values are unspecified either way.
pub fn take_initialised<T: Pooled + Default>(n: usize) -> Vec<T> {
    T::pool().take_initialised(n)
}

/// `v`'s allocation as `n` uninitialised values (`n <= capacity`).
fn into_uninit<T: Copy>(v: Vec<T>, n: usize) -> Vec<MaybeUninit<T>> {
    let mut v = std::mem::ManuallyDrop::new(v);
    let (p, cap) = (v.as_mut_ptr(), v.capacity());
    assert!(n <= cap, "pooled buffer too small");
    // SAFETY: MaybeUninit<T> has T's size and alignment, so this is the same allocation
    // with the same capacity; MaybeUninit values need no initialisation, and T: Copy
    // needs no drop for the values given up.
    unsafe { Vec::from_raw_parts(p.cast::<MaybeUninit<T>>(), n, cap) }
}

/// `v`, every element of which has been written, as a `Vec<T>` (no copy).
///
/// # Safety
/// Every element of `v` must have been written.
pub unsafe fn assume_init<T>(v: Vec<MaybeUninit<T>>) -> Vec<T> {
    let mut v = std::mem::ManuallyDrop::new(v);
    let (p, len, cap) = (v.as_mut_ptr(), v.len(), v.capacity());
    // SAFETY: MaybeUninit<T> has T's size and alignment, so the allocation is a valid
    // Vec<T> allocation of the same capacity; the caller guarantees the first `len` are set.
    unsafe { Vec::from_raw_parts(p.cast::<T>(), len, cap) }
}

/// Gives `v` back for reuse by [`take`] (or frees it now: see the module's policy).
pub fn give<T: Pooled>(v: Vec<T>) {
    T::pool().give(v);
}

/// Frees every retained buffer of every type; returns the bytes freed.
pub fn release() -> usize {
    f32::pool().release() + bool::pool().release()
}

/// The bytes retained now (all types).
pub fn retained_bytes() -> usize {
    f32::pool().retained_bytes() + bool::pool().retained_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `v` with every value written, as initialised (the same allocation).
    fn filled(mut v: Vec<MaybeUninit<f32>>, x: f32) -> Vec<f32> {
        for e in &mut v {
            e.write(x);
        }
        // SAFETY: every value was written just above.
        unsafe { assume_init(v) }
    }

    // A pool of its own: the global one is shared with every test running in parallel.
    #[test]
    fn buffers_are_reused_within_the_policy_and_released() {
        let pool: Pool<f32> = Pool::new();
        let n = (4 << 20) / 4; // 4 MiB of f32
        let a = vec![1.5_f32; n];
        let p = a.as_ptr();
        pool.give(a);
        assert_eq!(pool.retained_bytes(), n * 4);
        // A request within [cap/2, cap] gets the same allocation, at the requested length.
        let b = pool.take(n - 1000);
        assert_eq!((b.as_ptr().cast::<f32>(), b.len()), (p, n - 1000));
        assert_eq!(pool.retained_bytes(), 0);
        // Given back at its shorter length: the capacity is what counts, and an initialised
        // take keeps the old values and writes the ones beyond them.
        pool.give(filled(b, 2.0));
        let c = pool.take_initialised(n);
        assert_eq!(c.as_ptr(), p);
        assert!(c[..n - 1000].iter().all(|&x| x == 2.0) && c[n - 1000..].iter().all(|&x| x == 0.0));
        pool.give(c);
        // A request below half the capacity, or above it, does not take the buffer.
        assert_eq!(pool.take(n / 3).len(), n / 3);
        assert_eq!(pool.take(n + 1).len(), n + 1);
        assert_eq!(pool.retained_bytes(), n * 4);
        // Small buffers are not retained; nor beyond the byte cap.
        pool.give(vec![0.0_f32; 1000]);
        pool.give(vec![0.0_f32; MAX_RETAINED_BYTES / 4]);
        assert_eq!(pool.retained_bytes(), n * 4);
        // Nor beyond the count cap.
        for _ in 0..MAX_RETAINED_BUFFERS {
            pool.give(vec![0.0_f32; MIN_POOLED_BYTES / 4]);
        }
        assert_eq!(pool.lock().len(), MAX_RETAINED_BUFFERS);
        let held = n * 4 + (MAX_RETAINED_BUFFERS - 1) * MIN_POOLED_BYTES;
        assert_eq!(pool.retained_bytes(), held);
        assert_eq!(pool.release(), held);
        assert_eq!(pool.retained_bytes(), 0);
    }

    #[test]
    fn each_element_type_has_its_own_global_pool() {
        let (a, b): (*const Pool<f32>, *const Pool<bool>) = (f32::pool(), bool::pool());
        assert_ne!(a.cast::<u8>(), b.cast::<u8>());
        // A fresh take has the requested length (its values are written by the caller).
        assert_eq!(take::<bool>(3 << 20).len(), 3 << 20);
    }
}
