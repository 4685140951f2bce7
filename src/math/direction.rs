//! Directions as plain `[T; 3]` arrays, and the one normalisation policy of the core.
//!
//! Policy: every function that takes a *direction* normalises it first (the GL sphere-map
//! formula is not scale-invariant, so a non-unit input would otherwise give a different
//! texel). A zero or non-finite vector has no direction: [`normalize`] returns `None` and the
//! batch layer turns that into an error naming the offending index. Normalisation first
//! scales by the largest component, so 1e-30 or 1e30 coordinates neither underflow nor
//! overflow in float32.

use num_traits::Float;

/// The two float types of the element-wise API, with the constants its kernels need as
/// associated constants: `T::from(0.5).unwrap()` is a checked conversion that the compiler
/// does not fold away in every loop, and made the GL sphere-map pass ~5× slower.
pub trait Real: Float + Send + Sync {
    const HALF: Self;
    const TWO: Self;
    /// Below and above these magnitudes the sphere-map kernel rescales (squares stay normal).
    const SAFE_LO: Self;
    const SAFE_HI: Self;
    /// `max(|x|, |y|) / |z|` below which a direction with `z < 0` is treated as the limit
    /// along its azimuth: `q²/(x² + y²) ≈ ρ²/4 < 3e-19`, under half an ulp of either type.
    const BACK_RATIO: Self;
}

impl Real for f32 {
    const HALF: Self = 0.5;
    const TWO: Self = 2.0;
    const SAFE_LO: Self = 1e-18;
    const SAFE_HI: Self = 1e18;
    const BACK_RATIO: Self = 1e-9;
}

impl Real for f64 {
    const HALF: Self = 0.5;
    const TWO: Self = 2.0;
    const SAFE_LO: Self = 1e-18;
    const SAFE_HI: Self = 1e18;
    const BACK_RATIO: Self = 1e-9;
}

/// The unit vector along `v`, or `None` when `v` is zero or has a NaN/Inf component.
#[inline]
pub fn normalize<T: Float>(v: [T; 3]) -> Option<[T; 3]> {
    if !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite()) {
        return None;
    }
    let a = v[0].abs().max(v[1].abs()).max(v[2].abs());
    if !(a > T::zero()) {
        return None;
    }
    let (x, y, z) = (v[0] / a, v[1] / a, v[2] / a);
    let n = (x * x + y * y + z * z).sqrt();
    Some([x / n, y / n, z / n])
}

/// The dot product.
#[inline]
pub fn dot<T: Float>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The angle between two non-zero vectors in radians, by `atan2(|a×b|, a·b)`: accurate near
/// 0 and π, where `acos` of the dot product loses all precision.
#[inline]
pub fn angle_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    let c = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    dot(c, c).sqrt().atan2(dot(a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalises_tiny_and_huge_vectors_without_underflow() {
        let t = normalize([1e-30_f32, 0.0, -1e-30]).unwrap();
        // 1e-6: a few f32 ulps on unit-sized components.
        assert!((t[0] - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        let h = normalize([3e37_f32, 4e37, 0.0]).unwrap();
        assert!((h[0] - 0.6).abs() < 1e-6 && (h[1] - 0.8).abs() < 1e-6);
    }

    #[test]
    fn zero_and_non_finite_vectors_have_no_direction() {
        assert!(normalize([0.0_f64; 3]).is_none());
        assert!(normalize([f64::NAN, 0.0, 1.0]).is_none());
        assert!(normalize([f32::INFINITY, 0.0, 1.0]).is_none());
    }

    #[test]
    fn angle_is_precise_near_zero() {
        let e = 1e-9;
        let a = angle_between([0.0, 0.0, 1.0], [e.sin(), 0.0, e.cos()]);
        // 1e-6 relative: atan2 keeps full precision at 1e-9 rad (acos would return 0).
        assert!((a - e).abs() < 1e-6 * e);
    }
}
