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
}
