//! `GL_SPHERE_MAP` texture generation from eye-space **positions and normals** in float32:
//! the (s, t) a vertex gets, computed two ways.
//!
//! GL is given a vertex position `p` and a normal `n` in eye space (not a view vector: it
//! normalises `p` itself), reflects `u = p/|p|` about `n̂ = n/|n|`, `R = u - 2(n̂·u) n̂`, and
//! applies the formula of [`super::sphere_gl`], `(s, t) = R_xy / m + ½`, `m = 2|R + ẑ|`.
//! (s, t) here are GL's texture coordinates in [0, 1]: what [`super::sphere_gl::sphere_uv`]
//! calls (u, v).
//!
//! # Why float32 loses its digits near the back direction
//! Near `R = -Z` (the silhouette of a mirror: the map's rim) (s, t) is the azimuth of `R_xy`,
//! which is tiny: at an angle δ from -Z, `|R_xy| = sin δ`. A perturbation `ε` of R across its
//! direction moves (s, t) by `ε / (2 sin(δ/2)) ≈ ε/δ` (the disk radius is `sin(θ/2)`, θ the
//! angle from +Z; along the rim, one radian of azimuth is half a unit of (s, t)). Any
//! formulation that forms `R = u - 2(n̂·u) n̂` from rounded float32 vectors subtracts O(1)
//! numbers whose difference is O(δ) (a vertex seen off-axis reflecting straight back), so
//! `ε ≈ 2⁻²⁴` and (s, t) is off by ~`6e-8/δ`: 6e-2 at δ = 1e-6 — GL's fixed-function
//! pipeline ([`Texgen::Gl`]) and the core's own `sphere_uv(reflect(normalize(p), n))` alike.
//! The three-term `m` itself is not the problem ([`super::sphere_gl::sphere_uv`] evaluates
//! it without cancellation); forming R is.
//!
//! # The stable formulation ([`texgen_stable`])
//! Everything in float32 (with fused multiply-add, as GLSL's `fma`), in four steps:
//!
//! 1. **No normalisation.** R is linear in `p` and the formula of (s, t) is invariant under
//!    scaling R, so `R' = |p| R = p - k n` with `k = 2 (p·n)/(n·n)` gives the same (s, t)
//!    without ever rounding `p/|p|` or `n/|n|` (the `Vz + 1 = (Vx² + Vy²)/(1 - Vz)` rewrite of
//!    a normalised V is then not needed at all). `p` and `n` are first scaled by powers of
//!    two (exact) so that their largest component is in [1, 2): no square under- or
//!    overflows.
//! 2. **`k` in float-float.** `p·n` and `n·n` are summed from error-free products
//!    (`a·b = fl(a·b) + fma(a, b, -fl(a·b))`) and error-free sums (Knuth's TwoSum), the low
//!    parts added in float32; `k = 2A/B` is divided in float-float (one correction step).
//! 3. **`R' = p - k n` in float-float**, component by component (error-free product of `k_hi
//!    n_i`, TwoSum with `p_i`, the low parts added), then rounded once to float32: each
//!    component correct to its own relative precision, however much cancelled.
//! 4. (s, t) of that float32 R' by [`super::sphere_gl::sphere_uv`] in float32: `Rz + |R|` is
//!    formed without cancellation (`(Rx² + Ry²)/(|R| - Rz)` when `Rz < 0`), and within 1e-9
//!    rad of -Z its rim branch keeps the azimuth; the exact back direction is the documented
//!    rim point (s, t) = (½, 0). Never NaN.
//!
//! ## Error bound
//! With `u = 2⁻²⁴` and inputs scaled as in step 1 (`|p|, |n| ≤ 2√3`):
//! - step 2: the low parts of a three-term dot product are 5 float32 numbers, each ≤
//!   `u Σ|pᵢnᵢ|`, summed with 4 roundings: `|ΔA| ≤ 8u² Σ|pᵢnᵢ| ≤ 8u²|p||n|`, and `|ΔB| ≤
//!   8u²|n|²`; with `|A| ≤ |p||n|` and the division's own `2u²|k|`, `|Δk| ≤ 2(|ΔA| + |k/2||ΔB|)/B
//!   + 2u²|k| ≤ 36u²|p|/|n|`;
//! - step 3: `|ΔR'ᵢ| ≤ |Δk||nᵢ| + u|k_lo nᵢ| + u²|p| ≤ 40u²|p|` before the final rounding,
//!   i.e. `|ΔR'| ≤ 70u²|R'|` as a vector (`|R'| = |p|`), plus the rounding of each component
//!   to float32, a relative `u` per component;
//! - the effect on (s, t): the vector error moves (s, t) by at most `70u²/(2 sin(δ/2))`; the
//!   per-component rounding moves R across its direction by at most `u |R_xy| = u sin δ |R|`
//!   near -Z (and `√3 u |R|` elsewhere), i.e. (s, t) by `u cos(δ/2) ≤ u` (`√3u/2` elsewhere)
//!   — relative errors do not grow as `R_xy` shrinks;
//! - step 4 in float32 from R': `Rx² + Ry²` (2u), `|R|` (3.5u), `|R| - Rz` (4.5u), `q`
//!   (7.5u), `Rx² + Ry² + q²` (17u), its inverse square root (10u), `Rx·k` (11u): `(2s - 1)`
//!   within `11u`, i.e. `s` within `5.5u`, plus `u/2` for the final `·½ + ½`.
//!
//! In all, per coordinate: **`|Δs|, |Δt| ≤ 8u + 35u²/sin(δ/2)`** (`≈ 4.8e-7 + 2.5e-13/δ`):
//! 7.3e-7 at δ = 1e-6, against GL's ~`u/δ` (6e-2). Measured on 100 000 points at 1e-6 … 0.3
//! rad from -Z (log-uniform), against 50-digit decimal arithmetic on the same float32 inputs
//! (`benchmarks/stability.py`, the figures in `BENCHMARKS.md`): well inside the bound, which
//! `tests/test_stability.py` checks point by point.
//!
//! # GL's own arithmetic ([`texgen_gl`])
//! The fixed-function `GL_SPHERE_MAP` as Mesa builds it (`ffvertex_prog.c`'s
//! `build_sphere_texgen`, modelview the identity, `GL_NORMALIZE` on), operation for operation
//! in float32, in the order and rounding Mesa's llvmpipe executes it (established against its
//! fixed-function output and against GLSL probes of each intermediate on Mesa 22.3):
//! `u = p · rsq(p·p)`, `n̂ = n · rsq(n·n)`, `d = n̂·u`, `t = d + d`, `r = -t n̂ + u`,
//! `h = r + (0, 0, 1)`, `inv = rsq(h·h) · ½`, `(s, t) = r_xy · inv + ½`, where `rsq(x) =
//! 1/√x` (both correctly rounded), every dot product is `x₀y₀ + (x₁y₁ + x₂y₂)` and no
//! multiply-add is fused. On random inputs it equals Mesa's output bit for bit on ~90% of
//! them and within 2 units of 2⁻²⁴ on all (the rest differ in how Mesa's compiler schedules
//! a few roundings); `tests/test_stability.py` pins it. Where `h·h` rounds to 0 (R within
//! ~1e-19 of -Z, in float32) GL computes `0·∞`: NaN or ±∞, as Mesa returns;
//! [`texgen_gl`] returns `None` there (the callers say so) rather than a NaN.

use super::sphere_gl::sphere_uv;
use crate::error::{invalid, Error};
use std::fmt;
use std::str::FromStr;

/// Which formulation computes GL sphere-map texture coordinates from positions and normals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Texgen {
    /// The cancellation-free formulation ([`texgen_stable`]; the renderer evaluates the same
    /// cancellation-free `sphere_uv` of its float64 reflection).
    #[default]
    Stable,
    /// GL's fixed-function float32 arithmetic ([`texgen_gl`]).
    Gl,
}

impl Texgen {
    /// Both, in the order they are documented.
    pub const ALL: [Texgen; 2] = [Texgen::Stable, Texgen::Gl];

    /// The name used by the scene files (`[approximation] texgen`) and the Python API.
    pub fn name(self) -> &'static str {
        match self {
            Texgen::Stable => "stable",
            Texgen::Gl => "gl",
        }
    }
}

impl fmt::Display for Texgen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Texgen {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        Texgen::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| invalid!("unknown texgen {s:?}; choose from stable, gl"))
    }
}

/// Why a record has no texture coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The position is zero (the vertex is at the eye: no view direction) or not finite.
    Position,
    /// The normal is zero or not finite.
    Normal,
    /// GL's arithmetic divides by zero (`h·h` rounds to 0: R is -Z to float32 precision).
    GlDivision,
}

/// True when `v` is finite and not zero.
#[inline]
fn usable(v: [f32; 3]) -> bool {
    v.iter().all(|c| c.is_finite()) && v.iter().any(|&c| c != 0.0)
}

/// `v` scaled by a power of two (exact) so that its largest component is in [1, 2); `v` is
/// finite and not zero.
#[inline]
fn scaled(v: [f32; 3]) -> [f32; 3] {
    let a = v[0].abs().max(v[1].abs()).max(v[2].abs());
    // The exponent of `a` from its bits; for a subnormal `a`, scale by 2⁶⁴ first.
    let (a, pre) = if a < f32::MIN_POSITIVE {
        (a * 2f32.powi(64), 2f32.powi(64))
    } else {
        (a, 1.0)
    };
    let e = ((a.to_bits() >> 23) & 0xff) as i32 - 127;
    // 2^-e as a float (e in [-126, 127]); two factors keep each one normal.
    let k = 2f32.powi(-e / 2) * 2f32.powi(-e + e / 2);
    v.map(|c| c * pre * k)
}

/// `a·b = p + e` exactly (with FMA).
#[inline]
fn two_prod(a: f32, b: f32) -> (f32, f32) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// `a + b = s + e` exactly (Knuth's TwoSum, no precondition on the magnitudes).
#[inline]
fn two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// `a + b = s + e` exactly when `|a| ≥ |b|` (or a = 0).
#[inline]
fn fast_two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    (s, b - (s - a))
}

/// `a·b` for three-vectors as a float-float `(hi, lo)` (see the module's error bound).
#[inline]
fn dot_ff(a: [f32; 3], b: [f32; 3]) -> (f32, f32) {
    let (p0, e0) = two_prod(a[0], b[0]);
    let (p1, e1) = two_prod(a[1], b[1]);
    let (p2, e2) = two_prod(a[2], b[2]);
    let (s, c1) = two_sum(p0, p1);
    let (s, c2) = two_sum(s, p2);
    fast_two_sum(s, (e0 + e1) + (e2 + (c1 + c2)))
}

/// The reflection `|p| R = p - 2 (p·n)/(n·n) n` of the (unnormalised) eye vector `p` about
/// the (unnormalised) normal `n`, in float-float and rounded once per component (steps 1-3
/// of the module docs). Both inputs finite and not zero.
#[inline]
pub fn reflect_stable(p: [f32; 3], n: [f32; 3]) -> [f32; 3] {
    let (p, n) = (scaled(p), scaled(n));
    let (a_hi, a_lo) = dot_ff(p, n);
    let (b_hi, b_lo) = dot_ff(n, n);
    // k = 2A/B: q = A/B to float32, then one correction from the exact remainder
    // A - q B (fl(q b_hi) is within an ulp of a_hi, so a_hi - qb is exact by Sterbenz).
    let q = a_hi / b_hi;
    let (qb, qe) = two_prod(q, b_hi);
    let r = (((a_hi - qb) - qe) + a_lo) - q * b_lo;
    let (k_hi, k_lo) = fast_two_sum(q + q, (r + r) / b_hi);
    std::array::from_fn(|i| {
        let (m, me) = two_prod(k_hi, n[i]);
        let (s, se) = two_sum(p[i], -m);
        s + ((se - me) - k_lo * n[i])
    })
}

/// GL sphere-map (s, t) of eye-space position `p` and normal `n` (any positive length), by
/// the stable float32 formulation of the module docs (error bound there). `None` when `p`
/// or `n` is zero or not finite.
#[inline]
pub fn texgen_stable(p: [f32; 3], n: [f32; 3]) -> Option<[f32; 2]> {
    if !(usable(p) && usable(n)) {
        return None;
    }
    sphere_uv(reflect_stable(p, n))
}

/// `x₀y₀ + (x₁y₁ + x₂y₂)`: the order Mesa's llvmpipe sums a `dot` in.
#[inline]
fn dot_gl(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + (a[1] * b[1] + a[2] * b[2])
}

/// GL's `rsq` (llvmpipe: `1/sqrt(x)`, both correctly rounded).
#[inline]
fn rsq_gl(x: f32) -> f32 {
    1.0 / x.sqrt()
}

/// GL's fixed-function `GL_SPHERE_MAP` (s, t) of `p` and `n`, exactly as its float32
/// arithmetic goes (see the module docs), non-finite where GL's is (`h·h = 0`, or inputs that
/// are zero or not finite).
#[inline]
pub fn texgen_gl_raw(p: [f32; 3], n: [f32; 3]) -> [f32; 2] {
    let rp = rsq_gl(dot_gl(p, p));
    let u = p.map(|c| c * rp);
    let rn = rsq_gl(dot_gl(n, n));
    let nh = n.map(|c| c * rn);
    let d = dot_gl(nh, u);
    let t = d + d;
    let r: [f32; 3] = std::array::from_fn(|i| -t * nh[i] + u[i]);
    let h = [r[0], r[1], r[2] + 1.0];
    let inv = rsq_gl(dot_gl(h, h)) * 0.5;
    [r[0] * inv + 0.5, r[1] * inv + 0.5]
}

/// [`texgen_gl_raw`] with the refusals made explicit: `None` for zero or non-finite inputs,
/// and where GL's arithmetic divides by zero (its result would be NaN or ±∞).
#[inline]
pub fn texgen_gl(p: [f32; 3], n: [f32; 3]) -> Option<[f32; 2]> {
    if !(usable(p) && usable(n)) {
        return None;
    }
    let st = texgen_gl_raw(p, n);
    (st[0].is_finite() && st[1].is_finite()).then_some(st)
}

/// The (s, t) of one record by `kind`, or why there is none.
#[inline]
pub fn texgen(kind: Texgen, p: [f32; 3], n: [f32; 3]) -> Result<[f32; 2], Refusal> {
    if !usable(p) {
        return Err(Refusal::Position);
    }
    if !usable(n) {
        return Err(Refusal::Normal);
    }
    match kind {
        Texgen::Stable => sphere_uv(reflect_stable(p, n)).ok_or(Refusal::Position),
        Texgen::Gl => texgen_gl(p, n).ok_or(Refusal::GlDivision),
    }
}

/// [`texgen`] over records `(px, py, pz, nx, ny, nz)` into `(s, t)` records; the index and
/// reason of the first refused record.
pub fn texgen_batch(kind: Texgen, pn: &[f32], out: &mut [f32]) -> Result<(), (usize, Refusal)> {
    for (k, (a, o)) in pn.chunks_exact(6).zip(out.chunks_exact_mut(2)).enumerate() {
        let st = texgen(kind, [a[0], a[1], a[2]], [a[3], a[4], a[5]]).map_err(|e| (k, e))?;
        o.copy_from_slice(&st);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference in f64 from the same f32 inputs: exact products, ~1e-16 relative per
    /// step, so at δ ≥ 1e-6 rad from -Z within ~1e-10 of the exact (s, t).
    fn reference(p: [f32; 3], n: [f32; 3]) -> [f64; 2] {
        let p = p.map(f64::from);
        let n = n.map(f64::from);
        let k = 2.0 * (p[0] * n[0] + p[1] * n[1] + p[2] * n[2])
            / (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        let r: [f64; 3] = std::array::from_fn(|i| p[i] - k * n[i]);
        sphere_uv(r).unwrap()
    }

    /// A deterministic generator (xorshift) of uniform numbers in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// An eye-space vertex in a 60° frustum and the normal that reflects its view ray to
    /// within `delta` of -Z (at a random azimuth), both rounded to f32.
    fn near_back(rng: &mut Rng, delta: f64) -> ([f32; 3], [f32; 3]) {
        let (x, y) = (rng.next() - 0.5, rng.next() - 0.5);
        let depth = 1.0 + 9.0 * rng.next();
        let p = [x * depth, y * depth, -depth];
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let v = p.map(|c| c / l);
        let az = std::f64::consts::TAU * rng.next();
        let r = [delta.sin() * az.cos(), delta.sin() * az.sin(), -delta.cos()];
        // R = V - 2(V·N)N with N ∝ V - R; scaled by a random length (GL_NORMALIZE).
        let s = 0.3 + 3.0 * rng.next();
        let n: [f64; 3] = std::array::from_fn(|i| (v[i] - r[i]) * s);
        (p.map(|c| c as f32), n.map(|c| c as f32))
    }

    /// The angle of the exact (f64) reflection of the f32 inputs from -Z.
    fn angle_from_back(p: [f32; 3], n: [f32; 3]) -> f64 {
        let p = p.map(f64::from);
        let n = n.map(f64::from);
        let k = 2.0 * (p[0] * n[0] + p[1] * n[1] + p[2] * n[2])
            / (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        let r: [f64; 3] = std::array::from_fn(|i| p[i] - k * n[i]);
        (r[0].hypot(r[1])).atan2(-r[2])
    }

    #[test]
    fn stable_texgen_is_within_its_derived_bound_near_the_back_direction() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let u = 2f64.powi(-24);
        let mut worst_ratio = 0.0_f64;
        let mut gl_over = 0;
        let mut cases = 0;
        for k in 0..20_000 {
            let delta = 10f64.powf(-6.0 + 5.5 * (k as f64 / 20_000.0));
            let (p, n) = near_back(&mut rng, delta);
            let d = angle_from_back(p, n);
            if !(1e-6..=0.3).contains(&d) {
                continue;
            }
            cases += 1;
            let want = reference(p, n);
            let bound = 8.0 * u + 35.0 * u * u / (d / 2.0).sin();
            let got = texgen_stable(p, n).unwrap();
            let e = (f64::from(got[0]) - want[0])
                .abs()
                .max((f64::from(got[1]) - want[1]).abs());
            worst_ratio = worst_ratio.max(e / bound);
            // GL's arithmetic on the same inputs, for contrast: the bound fails for it on
            // most of these points (what shows the check can fail).
            let g = texgen_gl_raw(p, n);
            let eg = (f64::from(g[0]) - want[0])
                .abs()
                .max((f64::from(g[1]) - want[1]).abs());
            gl_over += usize::from(!(eg <= bound));
        }
        assert!(cases > 19_000, "{cases}");
        assert!(worst_ratio <= 1.0, "worst error / bound {worst_ratio}");
        // Most: GL's error is ~u/δ, above 8u + 35u²/δ for δ below ~0.1 rad.
        assert!(
            gl_over > cases / 2,
            "GL over the bound on only {gl_over} of {cases}"
        );
    }

    #[test]
    fn stable_texgen_agrees_with_the_reference_everywhere() {
        let mut rng = Rng(12345);
        for _ in 0..20_000 {
            let p = [0; 3].map(|_| (rng.next() - 0.5) as f32 * 8.0);
            let n = [0; 3].map(|_| (rng.next() - 0.5) as f32 * 3.0);
            if !(usable(p) && usable(n)) {
                continue;
            }
            let got = texgen_stable(p, n).unwrap();
            let want = reference(p, n);
            let d = angle_from_back(p, n);
            // The module's bound (the reference's own f64 error is ~1e-16/δ, below it).
            let u = 2f64.powi(-24);
            let bound = 8.0 * u + 35.0 * u * u / (d / 2.0).sin();
            for a in 0..2 {
                assert!(
                    (f64::from(got[a]) - want[a]).abs() <= bound,
                    "{p:?} {n:?}: {got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn scale_invariant_and_extreme_magnitudes_stay_finite() {
        let p = [0.3_f32, -0.2, -2.0];
        let n = [0.1_f32, 0.5, 0.7];
        let base = texgen_stable(p, n).unwrap();
        for s in [
            2f32.powi(-120),
            2f32.powi(-60),
            2f32.powi(60),
            2f32.powi(120),
        ] {
            // Scaling by a power of two is exact, and the formulation scales it away.
            assert_eq!(texgen_stable(p.map(|c| c * s), n).unwrap(), base);
            assert_eq!(texgen_stable(p, n.map(|c| c * s)).unwrap(), base);
        }
        // Huge and subnormal components together.
        let st = texgen_stable([3e38, -1e-40, -3e38], [1e-44, 0.0, 1.0]).unwrap();
        assert!(st.iter().all(|c| c.is_finite() && (0.0..=1.0).contains(c)));
    }

    #[test]
    fn the_exact_back_direction_is_the_documented_rim_point_and_gl_divides_by_zero() {
        // V = -Z, N = +X: R = V exactly.
        let (p, n) = ([0.0_f32, 0.0, -1.0], [1.0_f32, 0.0, 0.0]);
        assert_eq!(texgen_stable(p, n), Some([0.5, 0.0]));
        assert!(texgen_gl_raw(p, n).iter().all(|c| c.is_nan()));
        assert_eq!(texgen_gl(p, n), None);
        assert_eq!(texgen(Texgen::Gl, p, n), Err(Refusal::GlDivision));
        assert_eq!(texgen(Texgen::Stable, [0.0; 3], n), Err(Refusal::Position));
        assert_eq!(
            texgen(Texgen::Stable, p, [f32::NAN, 0.0, 1.0]),
            Err(Refusal::Normal)
        );
    }

    #[test]
    fn gl_texgen_is_the_literal_formula_in_float32_away_from_the_rim() {
        // Head-on: V = -Z, N = +Z reflects to +Z, the centre (exact in every formulation).
        assert_eq!(
            texgen_gl([0.0, 0.0, -3.0], [0.0, 0.0, 2.0]),
            Some([0.5, 0.5])
        );
        let mut rng = Rng(777);
        for _ in 0..5000 {
            let p = [rng.next() - 0.5, rng.next() - 0.5, -1.0 - rng.next()].map(|c| c as f32);
            let n = [rng.next() - 0.5, rng.next() - 0.5, rng.next()].map(|c| c as f32);
            if angle_from_back(p, n) < 0.5 {
                continue;
            }
            let want = reference(p, n);
            let got = texgen_gl(p, n).unwrap();
            // 2e-6: float32 roundings of a well-conditioned formula (δ ≥ 0.5 rad: ~u/δ
            // amplification at most 4x, ~15 roundings of u = 6e-8).
            for a in 0..2 {
                assert!((f64::from(got[a]) - want[a]).abs() < 2e-6);
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for t in Texgen::ALL {
            assert_eq!(t.name().parse::<Texgen>().unwrap(), t);
        }
        assert!("GL"
            .parse::<Texgen>()
            .unwrap_err()
            .to_string()
            .contains("stable, gl"));
    }
}
