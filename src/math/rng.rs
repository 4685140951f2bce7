//! Reproducible random and quasi-random numbers for the core's Monte-Carlo integrals.
//!
//! - [`Pcg32`]: O'Neill's PCG32 (*PCG: A Family of Simple Fast Space-Efficient Statistically
//!   Good Algorithms for Random Number Generation*, 2014; XSH-RR output, 64-bit LCG state), the
//!   generator Mitsuba's `independent` sampler uses too. A render seeds one stream per pixel
//!   from `(seed, pixel index)` ([`Pcg32::new`]), so an image depends on the seed alone, never
//!   on the thread count or the order rows are done in.
//! - [`hammersley`]: the 2D Hammersley point set (`k/n`, base-2 radical inverse), the
//!   deterministic sample pattern of the prefilters (every texel uses the same points about
//!   its own direction, so a prefiltered map is a smooth function of direction, not noise).

/// PCG32: 64-bit state, 32-bit output (XSH-RR). Two generators with different `stream`s are
/// independent sequences.
#[derive(Clone, Debug)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

const MULT: u64 = 6_364_136_223_846_793_005;

impl Pcg32 {
    /// The generator of `seed` on `stream` (O'Neill's `pcg32_srandom_r`).
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = Pcg32 {
            state: 0,
            inc: (stream << 1) | 1,
        };
        r.next_u32();
        r.state = r.state.wrapping_add(seed);
        r.next_u32();
        r
    }

    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// A uniform double in `[0, 1)` from 53 random bits (two outputs).
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        let hi = u64::from(self.next_u32()) << 21;
        let lo = u64::from(self.next_u32()) >> 11;
        ((hi | lo) as f64) * (1.0 / (1u64 << 53) as f64)
    }
}

/// The base-2 radical inverse of `k` (van der Corput), in `[0, 1)`.
#[inline]
pub fn radical_inverse_2(k: u32) -> f64 {
    f64::from(k.reverse_bits()) * (1.0 / 4_294_967_296.0)
}

/// Point `k` of the `n`-point 2D Hammersley set: `((k + ½)/n, radical_inverse_2(k))`.
#[inline]
pub fn hammersley(k: usize, n: usize) -> [f64; 2] {
    [(k as f64 + 0.5) / n as f64, radical_inverse_2(k as u32)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcg32_matches_the_reference_implementation() {
        // pcg32-demo (O'Neill's pcg-c-basic) with seed 42, stream 54: its first outputs.
        let mut r = Pcg32::new(42, 54);
        let got: Vec<u32> = (0..6).map(|_| r.next_u32()).collect();
        assert_eq!(
            got,
            [
                0xa15c_02b7,
                0x7b47_f409,
                0xba1d_3330,
                0x83d2_f293,
                0xbfa4_784b,
                0xcbed_606e
            ]
        );
    }

    #[test]
    fn uniform_doubles_are_in_range_and_unbiased() {
        let mut r = Pcg32::new(1, 2);
        let n = 200_000;
        let mut s = 0.0;
        for _ in 0..n {
            let x = r.next_f64();
            assert!((0.0..1.0).contains(&x));
            s += x;
        }
        // 4σ of the mean of n uniforms (σ = 1/sqrt(12 n) = 6.5e-4).
        assert!((s / n as f64 - 0.5).abs() < 4.0 * (1.0 / (12.0 * n as f64)).sqrt());
    }

    #[test]
    fn hammersley_points_are_stratified() {
        let n = 256;
        let mut cells = vec![0u32; 16 * 16];
        for k in 0..n {
            let [x, y] = hammersley(k, n);
            cells[(y * 16.0) as usize * 16 + (x * 16.0) as usize] += 1;
        }
        // A (0, 8, 2)-net in base 2: every 1/16 x 1/16 cell holds exactly one point.
        assert!(cells.iter().all(|&c| c == 1));
    }
}
