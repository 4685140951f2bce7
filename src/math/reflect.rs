//! Mirror reflection, `R = V - 2 (V·N) N`, with `V` pointing from the eye to the surface.
//! (The seed tutorial's prose once calls R "the reversed view vector plus the normal":
//! that is wrong; this formula is right. See `docs/sphere-mapping.md` §4.)

use num_traits::Float;

/// Reflects `v` about the unit normal `n`. `n` must be unit length for `R` to keep the
/// length of `v`; nothing is normalised here (the caller owns the normals).
#[inline]
pub fn reflect<T: Float>(v: [T; 3], n: [T; 3]) -> [T; 3] {
    let d = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
    let two_d = d + d;
    [
        v[0] - two_d * n[0],
        v[1] - two_d * n[1],
        v[2] - two_d * n[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_on_view_reflects_straight_back() {
        assert_eq!(reflect([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]), [0.0, 0.0, 1.0]);
    }

    #[test]
    fn reflection_keeps_length_and_flips_the_normal_component() {
        let n = [0.6_f64, 0.0, 0.8];
        let v = [0.3, -0.4, -0.866_025_403_784_438_6];
        let r = reflect(v, n);
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        // 1e-15: a handful of f64 roundings on unit-sized values.
        assert!((dot(r, r) - dot(v, v)).abs() < 1e-15);
        assert!((dot(r, n) + dot(v, n)).abs() < 1e-15);
    }
}
