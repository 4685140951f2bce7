//! Which vector instruction set the hot loops run, chosen once at run time, and the one
//! memory hint they share.
//!
//! The hot loops (the renderer's sphere rows, the `sphere_uv` batch, the lat-long → cube
//! rows, the lat-long direction pass) are each compiled for AVX-512, AVX2 and the baseline
//! (`#[target_feature]` on the same generic body) and dispatch on [`Level::detect`]. The
//! values never depend on the level: Rust does not contract into FMA implicitly, so every
//! build runs the same IEEE operations in the same order; each loop's tests pin its builds
//! bit-identical over [`Level::available`]. `SPHEREMAP_NO_AVX512` caps the level at AVX2 and
//! `SPHEREMAP_NO_AVX2` at the baseline (set before the first call; for comparisons).

use std::mem::MaybeUninit;
use std::sync::OnceLock;

/// The instruction set a loop is compiled for, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512 F, DQ, VL and BW.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Level {
    /// The widest level this CPU runs, capped by the environment variables above; detected
    /// once per process.
    pub fn detect() -> Self {
        static LEVEL: OnceLock<Level> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            let capped = |v: &str| std::env::var_os(v).is_some();
            let widest = Self::available().pop().unwrap_or(Self::Baseline);
            #[cfg(target_arch = "x86_64")]
            {
                if capped("SPHEREMAP_NO_AVX2") {
                    return Self::Baseline;
                }
                if capped("SPHEREMAP_NO_AVX512") {
                    return widest.min(Self::Avx2);
                }
            }
            let _ = capped;
            widest
        })
    }

    /// Every level this CPU runs, narrowest first (the tests compare their builds).
    pub fn available() -> Vec<Self> {
        #[allow(unused_mut)]
        let mut v = vec![Self::Baseline];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(Self::Avx2);
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                {
                    v.push(Self::Avx512);
                }
            }
        }
        v
    }
}

/// Asks Linux to back `data` with transparent huge pages where it can (`MADV_HUGEPAGE`; a
/// hint, its result ignored: no value depends on it; elsewhere nothing). Large outputs come
/// fresh from the allocator and are first written by the workers page by page: with 4 KiB
/// pages a 1024² frame's outputs (33 MB) take some eight thousand page faults, the six
/// 512² cube faces (18 MB) 4.6 thousand, ~20% of a conversion's time on one thread
/// (measured); 2 MiB pages take 512x fewer. numpy does the same for its own large arrays.
pub fn advise_huge_pages<T>(data: &[T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = data.as_ptr() as usize;
        let end = start + std::mem::size_of_val(data);
        // Only whole 2 MiB pages inside the buffer can be huge: the aligned range within it.
        let (a, b) = (start.next_multiple_of(HUGE), end / HUGE * HUGE);
        if b > a {
            // SAFETY: madvise only changes how the pages of [a, b), inside `data`'s own
            // allocation, are backed, never their contents or the mapping's validity; a
            // refusal is harmless (the pages stay small).
            unsafe {
                libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = data;
}

/// A fresh buffer of `n` zeros with the huge-page hint ([`advise_huge_pages`]). `vec![0; n]`
/// is `calloc`: at these sizes fresh pages from the kernel, zero already and untouched until
/// the first write, so the hint comes before any page is faulted in.
pub fn zeroed<T: Clone + Default>(n: usize) -> Vec<T> {
    let v = vec![T::default(); n];
    advise_huge_pages(&v);
    v
}

/// `K` fresh buffers of `n` values each, every value written by `fill` (which gets them all
/// at once), never zeroed: what `zeroed` would cost twice over (its `calloc` clears memory
/// the allocator reuses, then `fill` writes it again), with the same huge-page hint.
///
/// # Safety
/// `fill` must write every element of the slices it is given.
pub unsafe fn written<T, const K: usize>(
    n: usize,
    fill: impl FnOnce([&mut [MaybeUninit<T>]; K]),
) -> [Vec<T>; K] {
    let mut v: [Vec<T>; K] = std::array::from_fn(|_| Vec::with_capacity(n));
    let spare = v.each_mut().map(|b| &mut b.spare_capacity_mut()[..n]);
    for b in &spare {
        advise_huge_pages(b);
    }
    fill(spare);
    for b in &mut v {
        // SAFETY: the caller's `fill` wrote all n elements (a panic in it leaves v empty).
        unsafe { b.set_len(n) };
    }
    v
}

/// `out[3i + k] = [a, b, c][k][i]`: three planes into interleaved triples (a row's colour
/// or normals). At [`Level::Avx512`] the 64-byte-aligned middle is written with
/// non-temporal stores: the outputs are far larger than the caches and written once, so
/// they skip the read-for-ownership of every line (then a store fence, so the values are
/// visible to any thread that synchronises with this one afterwards). The values written
/// do not depend on the level.
pub fn interleave3(level: Level, a: &[f32], b: &[f32], c: &[f32], out: &mut [f32]) {
    let n = a.len().min(b.len()).min(c.len()).min(out.len() / 3);
    #[cfg(target_arch = "x86_64")]
    if level == Level::Avx512 {
        // SAFETY: the level was chosen only where the CPU has AVX-512 F.
        unsafe { interleave3_stream(&a[..n], &b[..n], &c[..n], &mut out[..3 * n]) };
        return;
    }
    let _ = level;
    interleave3_scalar(&a[..n], &b[..n], &c[..n], &mut out[..3 * n]);
}

fn interleave3_scalar(a: &[f32], b: &[f32], c: &[f32], out: &mut [f32]) {
    for (o, ((&x, &y), &z)) in out.chunks_exact_mut(3).zip(a.iter().zip(b).zip(c)) {
        o[0] = x;
        o[1] = y;
        o[2] = z;
    }
}

/// The AVX-512 form of [`interleave3`]: scalar up to the first pixel whose triple starts on
/// a 64-byte boundary, then 16 pixels (three 64-byte lines) per step, then scalar.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn interleave3_stream(a: &[f32], b: &[f32], c: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::{
        __m512i, _mm512_loadu_epi32, _mm512_loadu_ps, _mm512_mask_permutexvar_ps,
        _mm512_permutex2var_ps, _mm512_stream_ps, _mm_sfence,
    };
    // Output lane p of line k holds element (16k + p) of the triples: pixel q = (16k+p)/3,
    // plane (16k+p)%3. Planes a and b come from one two-source permute (index q, or q + 16
    // for b), plane c from a masked one-source permute.
    const fn indices() -> ([[i32; 16]; 3], [[i32; 16]; 3], [u16; 3]) {
        let (mut ab, mut cc, mut mc) = ([[0; 16]; 3], [[0; 16]; 3], [0u16; 3]);
        let mut k = 0;
        while k < 3 {
            let mut p = 0;
            while p < 16 {
                let e = 16 * k + p;
                let (q, plane) = ((e / 3) as i32, e % 3);
                ab[k][p] = if plane == 1 { q + 16 } else { q };
                cc[k][p] = q;
                if plane == 2 {
                    mc[k] |= 1 << p;
                }
                p += 1;
            }
            k += 1;
        }
        (ab, cc, mc)
    }
    const IDX: ([[i32; 16]; 3], [[i32; 16]; 3], [u16; 3]) = indices();
    let n = a.len();
    // The first pixel whose triple starts 64-byte aligned (12·i ≡ -addr mod 64 has a
    // solution below 16 for any 4-byte-aligned address).
    let base = out.as_ptr() as usize;
    let head = (0..16)
        .find(|&i| (base + 12 * i).is_multiple_of(64))
        .unwrap_or(n)
        .min(n);
    interleave3_scalar(&a[..head], &b[..head], &c[..head], &mut out[..3 * head]);
    let mut i = head;
    // SAFETY (the block): loads read 16 values at i..i+16 < n of each plane; stores write
    // three 64-byte-aligned lines at out[3i..3i+48], inside `out` (3n values).
    unsafe {
        let ab: [__m512i; 3] = IDX.0.map(|v| _mm512_loadu_epi32(v.as_ptr()));
        let cc: [__m512i; 3] = IDX.1.map(|v| _mm512_loadu_epi32(v.as_ptr()));
        while i + 16 <= n {
            let va = _mm512_loadu_ps(a.as_ptr().add(i));
            let vb = _mm512_loadu_ps(b.as_ptr().add(i));
            let vc = _mm512_loadu_ps(c.as_ptr().add(i));
            let dst = out.as_mut_ptr().add(3 * i).cast::<f32>();
            for k in 0..3 {
                let t = _mm512_permutex2var_ps(va, ab[k], vb);
                let v = _mm512_mask_permutexvar_ps(t, IDX.2[k], cc[k], vc);
                _mm512_stream_ps(dst.add(16 * k), v);
            }
            i += 16;
        }
        _mm_sfence();
    }
    interleave3_scalar(&a[i..], &b[i..], &c[i..], &mut out[3 * i..]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_is_one_of_the_available_levels() {
        let all = Level::available();
        assert_eq!(all[0], Level::Baseline);
        assert!(all.windows(2).all(|w| w[0] < w[1]));
        assert!(all.contains(&Level::detect()));
    }

    #[test]
    fn huge_page_advice_keeps_the_values() {
        let v: Vec<f32> = (0..3_000_000).map(|i| i as f32).collect();
        advise_huge_pages(&v);
        advise_huge_pages::<f32>(&[]);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f32));
    }

    /// Every length (a partial 16-pixel block, several, none), every start offset (so every
    /// alignment of the head), at every level: each triple in place, nothing else written.
    #[test]
    fn interleave3_writes_each_triple_in_place_at_every_level() {
        for level in Level::available() {
            for n in [0, 1, 5, 15, 16, 17, 47, 100, 1024] {
                let (a, b, c): (Vec<f32>, Vec<f32>, Vec<f32>) = (0..n)
                    .map(|i| (i as f32, -(i as f32), 0.5 + i as f32))
                    .fold(
                        (vec![], vec![], vec![]),
                        |(mut a, mut b, mut c), (x, y, z)| {
                            a.push(x);
                            b.push(y);
                            c.push(z);
                            (a, b, c)
                        },
                    );
                for off in 0..16 {
                    let mut got = vec![f32::NAN; 3 * n + off + 3];
                    interleave3(level, &a, &b, &c, &mut got[off..off + 3 * n]);
                    for i in 0..n {
                        let t = &got[off + 3 * i..off + 3 * i + 3];
                        assert_eq!(t, [a[i], b[i], c[i]], "{level:?} n={n} off={off} i={i}");
                    }
                    let outside = got[..off].iter().chain(&got[off + 3 * n..]);
                    assert!(outside.into_iter().all(|x| x.is_nan()), "{level:?} n={n}");
                }
            }
        }
    }
}
