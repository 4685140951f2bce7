//! Multithreaded element-wise passes over flat buffers (numpy arrays of shape (..., k)),
//! written in place into a preallocated output: the zero-copy path of the bindings.

use rayon::prelude::*;

/// Elements per parallel task: large enough to amortise scheduling, small enough to balance
/// two cores and keep each task's slices in cache.
const CHUNK: usize = 1 << 14;

/// Applies `f` to each `in_stride`-long record of `input`, writing each `out_stride`-long
/// record of `output`. `f` returns false for an input it refuses (a zero or non-finite
/// direction); the pass then reports the index of the first such record.
pub fn try_map<A, B, F>(
    input: &[A],
    in_stride: usize,
    output: &mut [B],
    out_stride: usize,
    f: F,
) -> Result<(), usize>
where
    A: Sync,
    B: Send,
    F: Fn(&[A], &mut [B]) -> bool + Sync,
{
    try_map_chunks(input, in_stride, output, out_stride, |a, b| {
        let records = a
            .chunks_exact(in_stride)
            .zip(b.chunks_exact_mut(out_stride));
        for (r, (x, y)) in records.enumerate() {
            if !f(x, y) {
                return Err(r);
            }
        }
        Ok(())
    })
}

/// Like [`try_map`], with `f` working on whole slices of records (a batched kernel such as
/// [`crate::envmap::param::sphere_gl::sphere_uv_batch`]) and returning the index of its first refused record.
pub fn try_map_chunks<A, B, F>(
    input: &[A],
    in_stride: usize,
    output: &mut [B],
    out_stride: usize,
    f: F,
) -> Result<(), usize>
where
    A: Sync,
    B: Send,
    F: Fn(&[A], &mut [B]) -> Result<(), usize> + Sync,
{
    assert_eq!(
        input.len() / in_stride,
        output.len() / out_stride,
        "record counts differ"
    );
    input
        .par_chunks(CHUNK * in_stride)
        .zip(output.par_chunks_mut(CHUNK * out_stride))
        .enumerate()
        .filter_map(|(k, (a, b))| f(a, b).err().map(|i| k * CHUNK + i))
        .min()
        .map_or(Ok(()), Err)
}

/// The first index of a non-finite value in `data`, if any: in parallel, each task scanning
/// blocks of 256 values without a branch per value (a block's OR of `!is_finite`, which
/// vectorises), the exact index found only inside a block that has one. Every value is read.
pub fn first_non_finite<T: num_traits::Float + Sync>(data: &[T]) -> Option<usize> {
    first_where(data, |v: T| !v.is_finite())
}

/// The index of `data`'s first value that is not a radiance: NaN, ±∞ or negative (the rule
/// for images handed to the core as arrays; see `crate::bindings`). One pass, like
/// [`first_non_finite`].
pub fn first_bad_radiance<T: num_traits::Float + Sync>(data: &[T]) -> Option<usize> {
    first_where(data, |v: T| !(v >= T::zero() && v.is_finite()))
}

/// Values per parallel task of [`first_where`], and per branch-free block inside one.
const SCAN_TASK: usize = 1 << 16;
const SCAN_BLOCK: usize = 256;

/// The first index of `data` where `bad` holds: tasks of [`SCAN_TASK`] values in parallel,
/// each scanning blocks of [`SCAN_BLOCK`] with the block's OR of `bad` (no branch per value,
/// so it vectorises; compiled for AVX-512 and AVX2 as well, chosen at run time: every input
/// check of every call reads its whole image, e.g. 2 M values of a 1024x512 panorama), and
/// the exact index found only inside a block that has one.
fn first_where<T, F>(data: &[T], bad: F) -> Option<usize>
where
    T: Copy + Sync,
    F: Fn(T) -> bool + Copy + Sync,
{
    let level = crate::math::simd::Level::detect();
    data.par_chunks(SCAN_TASK)
        .enumerate()
        .find_map_first(|(t, chunk)| {
            let found = match level {
                crate::math::simd::Level::Baseline => scan_task(chunk, bad),
                // SAFETY: Level::detect chose these levels only where the CPU has them.
                #[cfg(target_arch = "x86_64")]
                crate::math::simd::Level::Avx2 => unsafe { scan_task_avx2(chunk, bad) },
                #[cfg(target_arch = "x86_64")]
                crate::math::simd::Level::Avx512 => unsafe { scan_task_avx512(chunk, bad) },
            };
            found.map(|i| t * SCAN_TASK + i)
        })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scan_task_avx2<T: Copy, F: Fn(T) -> bool + Copy>(chunk: &[T], bad: F) -> Option<usize> {
    scan_task(chunk, bad)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw")]
unsafe fn scan_task_avx512<T: Copy, F: Fn(T) -> bool + Copy>(chunk: &[T], bad: F) -> Option<usize> {
    scan_task(chunk, bad)
}

/// One task of [`first_where`]; always inlined, so that each caller's target features compile
/// the block loop (`bad` holds no intrinsics, so it inlines into any of them).
#[allow(clippy::inline_always)]
#[inline(always)]
fn scan_task<T: Copy, F: Fn(T) -> bool + Copy>(chunk: &[T], bad: F) -> Option<usize> {
    chunk.chunks(SCAN_BLOCK).enumerate().find_map(|(b, blk)| {
        let any = blk.iter().fold(false, |a, &v| a | bad(v));
        any.then(|| blk.iter().position(|&v| bad(v)))
            .flatten()
            .map(|i| b * SCAN_BLOCK + i)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_bad_radiance_is_nan_infinite_or_negative() {
        let mut v = vec![0.5_f32; 300_000];
        assert_eq!(first_bad_radiance(&v), None);
        v[0] = -0.0; // negative zero is zero
        assert_eq!(first_bad_radiance(&v), None);
        v[200_001] = -1e-30;
        v[250_000] = f32::NAN;
        assert_eq!(first_bad_radiance(&v), Some(200_001));
        v[70_000] = f32::INFINITY;
        assert_eq!(first_bad_radiance(&v), Some(70_000));
        // The finiteness scan alone lets the negative through.
        v[70_000] = 0.0;
        v[250_000] = 0.0;
        assert_eq!(first_non_finite(&v), None);
    }

    #[test]
    fn maps_records_and_reports_the_first_refusal() {
        let input: Vec<f64> = (0..100_000).map(f64::from).collect();
        let mut out = vec![0.0; 50_000];
        try_map(&input, 2, &mut out, 1, |a, b| {
            b[0] = a[0] + a[1];
            true
        })
        .unwrap();
        assert_eq!(out[3], 13.0);
        let r = try_map(&input, 2, &mut out, 1, |a, _| {
            a[0] < 60_000.0 && a[0] != 10.0
        });
        assert_eq!(r, Err(5));
        assert_eq!(first_non_finite(&[1.0, f64::NAN, f64::INFINITY]), Some(1));
    }

    /// The scan finds the first NaN or infinity wherever it is (in any
    /// block and task, at their boundaries), as a plain scan does.
    #[test]
    fn the_finiteness_scan_finds_the_first_non_finite_value() {
        let n = 3 * (1 << 16) + 1000;
        let mut data = vec![1.5_f32; n];
        assert_eq!(first_non_finite(&data), None);
        for (a, b) in [
            (0, 7),
            (255, 256),
            (256, 70_000),
            (65_535, 65_536),
            (n - 1, n - 1),
        ] {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                data[b] = bad;
                data[a] = bad;
                assert_eq!(first_non_finite(&data), Some(a), "{a} {b} {bad}");
                data[a] = 1.5;
                data[b] = 1.5;
            }
        }
        data[1000] = f32::MAX;
        data[1001] = f32::MIN_POSITIVE / 4.0;
        assert_eq!(first_non_finite(&data), None);
    }
}
