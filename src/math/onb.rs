//! An orthonormal basis about a unit vector: the local shading frame of a BSDF (`n` = +Z) and
//! of a prefilter lobe (its axis = +Z). Duff et al., *Building an Orthonormal Basis,
//! Revisited* (JCGT 6(1), 2017): branchless up to the sign of `n.z`, continuous elsewhere.

use glam::DVec3;

/// A right-handed frame `(s, t, n)`: `to_local(n) = +Z`.
#[derive(Clone, Copy, Debug)]
pub struct Onb {
    pub s: DVec3,
    pub t: DVec3,
    pub n: DVec3,
}

impl Onb {
    /// The frame about the unit vector `n`.
    #[inline]
    pub fn new(n: DVec3) -> Self {
        let sign = 1.0_f64.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let s = DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = DVec3::new(b, sign + n.y * n.y * a, -n.y);
        Onb { s, t, n }
    }

    #[inline]
    pub fn to_local(&self, v: DVec3) -> DVec3 {
        DVec3::new(v.dot(self.s), v.dot(self.t), v.dot(self.n))
    }

    #[inline]
    pub fn to_world(&self, v: DVec3) -> DVec3 {
        v.x * self.s + v.y * self.t + v.z * self.n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_orthonormal_and_right_handed_everywhere() {
        let dirs = [
            DVec3::Z,
            -DVec3::Z,
            DVec3::X,
            DVec3::new(0.3, -0.4, 0.866).normalize(),
            DVec3::new(1e-9, 0.0, -1.0).normalize(),
        ];
        for n in dirs {
            let f = Onb::new(n);
            // 1e-12: f64 rounding of unit-length products.
            assert!((f.s.length() - 1.0).abs() < 1e-12 && (f.t.length() - 1.0).abs() < 1e-12);
            assert!(f.s.dot(f.t).abs() < 1e-12 && f.s.dot(n).abs() < 1e-12);
            assert!((f.s.cross(f.t) - n).length() < 1e-12, "{n}");
            let v = DVec3::new(0.2, -0.7, 0.1);
            assert!((f.to_world(f.to_local(v)) - v).length() < 1e-12);
            assert!((f.to_local(n) - DVec3::Z).length() < 1e-12);
        }
    }
}
