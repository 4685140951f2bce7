//! Footprint-aware lookups in a [`MipMap`]: trilinear mip-mapping and an elliptical weighted
//! average (EWA), for any [`Kind`]. They matter for the sphere map most: at its rim a texel
//! is stretched without bound (anisotropy `1/(1-r²)`, `docs/sphere-mapping.md`), so a
//! screen pixel's footprint on the map can be long and thin, or — where neighbouring pixels'
//! reflection vectors straddle the back direction — span the whole disk.
//!
//! # Footprint (written once here)
//! A [`Footprint`] is the face, the centre and two axis vectors in **level-0 continuous pixel
//! coordinates** of the map (integer = texel centre, row 0 at the top; see
//! [`crate::envmap::param`]). From a lookup direction `d` and its screen-space differentials
//! `dd_dx`, `dd_dy` (the change of the lookup direction per pixel step, e.g. the neighbouring
//! pixels' reflection vectors minus this one's), each axis is the *secant*
//! `pixel(d + dd) - pixel(d)` through [`Parametrization::dir_to_pixel`] — what a GPU's
//! `ddx`/`ddy` of the texture coordinates gives — with two rules at seams:
//! - on an axis the kind wraps periodically ([`Wrap::Repeat`]: the lat-long u), the
//!   difference is folded into `(-W/2, W/2]`;
//! - when `d + dd` lands on another face (a cube edge) or maps nowhere, the axis is the
//!   *tangent* instead: the differential's component orthogonal to `d` mapped through the
//!   pseudo-inverse of the Jacobian of `d`'s face at `d`'s pixel (central differences, one-sided
//!   at a face edge).
//!
//! A fold seam inside one face that the wrap modes do not describe (an octahedral map's
//! edges) is not recognised: a differential across it gives a large footprint (a blurrier,
//! never a wrong-face, lookup). Likewise for a sphere map, differentials that straddle the
//! back direction land on opposite sides of the rim and give a footprint about a disk
//! diameter long along the radial axis — the GL behaviour under test, which selects the
//! coarsest levels there. Non-finite differentials, a tangent that cannot be formed, and any
//! axis longer than twice the face's larger side are set to that length ("huge": the
//! coarsest level); a zero differential gives a zero axis (level 0).
//!
//! # Level selection
//! Level `l` has texels `s_l = n_0/n_l` level-0 texels wide (`2^l` for power-of-two sizes). A
//! footprint radius `ρ` (level-0 texels) selects the fractional level `λ` where
//! `log2 ρ = log2 s_λ`, interpolating `log2 s_l` linearly between levels, clamped to
//! `[0, levels-1]`; the lookup blends the two levels around `λ` linearly. Trilinear uses
//! `ρ = max(|axis_x|, |axis_y|)` (GL's choice) and reads each level bilinearly at
//! [`MipMap::to_level`] of the centre.
//!
//! # EWA
//! After Heckbert, *Fundamentals of Texture Mapping and Image Warping* (1989) §3.5.8, and
//! Greene & Heckbert, *Creating raster Omnimax images from multiple perspective views using
//! the elliptical weighted average filter* (1986); written here from the math.
//! - The ellipse is the image of the unit disk under `J = [axis_x axis_y]`: its shape matrix
//!   is `Σ = J Jᵀ`, semi-axes `M ≥ m` the singular values of `J`.
//! - Anisotropy is clamped to [`MAX_ANISOTROPY`] (16) by growing the minor axis:
//!   `m ← max(m, M/16)` (the major axis is kept, so the blur never shrinks).
//! - Level: `ρ = m`, so at the finer blended level the minor semi-axis spans 1–2 texels;
//!   both blended levels are filtered and mixed linearly.
//! - At level `l` the ellipse is `Σ_l = S Σ S + I` (`S` = the level's scale, `+ I` a one-texel
//!   reconstruction term, Heckbert's "A += 1, C += 1", so at least one texel centre is always
//!   inside). Texel centres `x` with `q = (x-c)ᵀ Σ_l⁻¹ (x-c) < 1` are weighted by the Gaussian
//!   `exp(-2q)` less its value at the cutoff, `exp(-2q) - e⁻²` (as pbrt's Gaussian filter
//!   does, so weights fall to 0 continuously at the edge and a texel entering the ellipse
//!   does not pop): σ is half the semi-axis along each axis, the cutoff is at 2σ, where the
//!   Gaussian is `e⁻² ≈ 0.135` of its peak. The sum is normalised by the weight sum.
//! - Texels beyond a face edge are folded by the kind's wrap modes (the lat-long u wraps, all
//!   else clamps; no blending across cube faces, like GL without seamless cube maps). Texels
//!   where a face shows no direction (outside a sphere map's disk) hold fill values
//!   ([`crate::envmap::convert::resample`]) and are read like any other.
//!
//! Every finite input gives finite output (see the tests): the axes are clamped before any
//! level or ellipse is formed, which also bounds EWA's work (the ellipse spans at most ~33
//! texels of its level on its major semi-axis).

use crate::envmap::filter::mip::MipMap;
use crate::envmap::param::{Kind, Parametrization};
use crate::envmap::Filter;
use crate::image::{ImageView, Wrap};
use glam::{DVec2, DVec3};

/// The largest ratio of the EWA ellipse's axes; a longer footprint's minor axis is grown.
pub const MAX_ANISOTROPY: f64 = 16.0;

/// The EWA Gaussian's value at its cutoff, `e⁻²`, subtracted from every weight so that the
/// weights fall continuously to 0 at the ellipse's edge.
const CUTOFF_WEIGHT: f64 = 0.135_335_283_236_612_7;

/// Finite-difference step in pixels for the tangent fallback (as in [`crate::envmap::param`]).
const H: f64 = 1e-4;

/// How [`lookup_filtered`] reconstructs a value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilterMode {
    /// The nearest texel of level 0; the differentials are ignored.
    Nearest,
    /// Bilinear in level 0; the differentials are ignored.
    Bilinear,
    /// Bilinear in the two levels around the footprint's size, blended ([`trilinear`]).
    Trilinear,
    /// The elliptical weighted average ([`ewa`]).
    Ewa,
}

impl FilterMode {
    /// All modes, from cheapest to dearest.
    pub const ALL: &'static [FilterMode] = &[
        FilterMode::Nearest,
        FilterMode::Bilinear,
        FilterMode::Trilinear,
        FilterMode::Ewa,
    ];

    /// The mode with this name (`"nearest"`, `"bilinear"`, `"trilinear"`, `"ewa"`).
    pub fn from_name(name: &str) -> Option<FilterMode> {
        FilterMode::ALL.iter().copied().find(|m| m.name() == name)
    }

    /// The name [`FilterMode::from_name`] reads.
    pub fn name(self) -> &'static str {
        match self {
            FilterMode::Nearest => "nearest",
            FilterMode::Bilinear => "bilinear",
            FilterMode::Trilinear => "trilinear",
            FilterMode::Ewa => "ewa",
        }
    }
}

impl From<Filter> for FilterMode {
    fn from(f: Filter) -> Self {
        match f {
            Filter::Nearest => FilterMode::Nearest,
            Filter::Bilinear => FilterMode::Bilinear,
        }
    }
}

/// A lookup's footprint on a map: the face, the centre and two axis vectors, all in level-0
/// continuous pixel coordinates (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    pub face: usize,
    pub centre: DVec2,
    pub axis_x: DVec2,
    pub axis_y: DVec2,
}

impl Footprint {
    /// The footprint on faces of `dims` of the lookup in direction `d` (any positive length)
    /// with screen-space differentials `dd_dx`, `dd_dy` (same scale as `d`); `None` for a zero
    /// or non-finite `d`. Axes are clamped as [`Footprint::clamped`] does.
    pub fn new(
        kind: Kind,
        dims: (usize, usize),
        d: DVec3,
        dd_dx: DVec3,
        dd_dy: DVec3,
    ) -> Option<Footprint> {
        // Only ratios matter: scale so d's largest component is 1 (no overflow in d + dd or |d|).
        let a = d.abs().max_element();
        if !(a > 0.0 && a.is_finite()) {
            return None;
        }
        let (d, ex, ey) = (d / a, dd_dx / a, dd_dy / a);
        let (face, centre) = kind.dir_to_pixel(d, dims)?;
        if !centre.is_finite() {
            return None;
        }
        let axis = |e: DVec3| secant_axis(kind, dims, face, centre, d, e);
        Some(
            Footprint {
                face,
                centre,
                axis_x: axis(ex),
                axis_y: axis(ey),
            }
            .clamped(dims),
        )
    }

    /// This footprint with each axis that is non-finite or longer than twice the larger side
    /// of `dims` set to that length (its direction kept where it has one, else along x).
    #[must_use]
    pub fn clamped(self, dims: (usize, usize)) -> Footprint {
        let big = huge(dims);
        let clamp = |v: DVec2| {
            if v.is_nan() {
                DVec2::new(big, 0.0)
            } else if !v.is_finite() {
                let dir = DVec2::new(inf_sign(v.x), inf_sign(v.y));
                dir.normalize_or(DVec2::X) * big
            } else if v.length() > big {
                v * (big / v.length())
            } else {
                v
            }
        };
        Footprint {
            axis_x: clamp(self.axis_x),
            axis_y: clamp(self.axis_y),
            ..self
        }
    }

    /// `max(|axis_x|, |axis_y|)`: the radius trilinear filtering selects its level by.
    pub fn max_axis(&self) -> f64 {
        self.axis_x.length().max(self.axis_y.length())
    }

    /// The ellipse's semi-axes `(M, m)`, `M ≥ m ≥ 0`, and the unit direction of the major
    /// one: the singular values of `[axis_x axis_y]`.
    pub fn semi_axes(&self) -> (f64, f64, DVec2) {
        let s = Sym::outer(self.axis_x, 1.0).add(Sym::outer(self.axis_y, 1.0));
        let (l1, l2, e1) = s.eigen();
        (l1.sqrt(), l2.sqrt(), e1)
    }
}

/// The "huge" axis length for faces of `dims`: twice the larger side.
fn huge(dims: (usize, usize)) -> f64 {
    2.0 * dims.0.max(dims.1) as f64
}

/// ±1 for an infinite value, 0 for a finite one.
fn inf_sign(x: f64) -> f64 {
    if x.is_infinite() {
        x.signum()
    } else {
        0.0
    }
}

/// `x` folded into `(-n/2, n/2]` by whole periods `n`.
fn fold_period(x: f64, n: usize) -> f64 {
    let n = n as f64;
    x - n * (x / n - 0.5).ceil()
}

/// One footprint axis: the secant through `dir_to_pixel`, folded on periodic axes; the
/// tangent where `d + e` leaves `face`; infinite (clamped later) where neither works.
fn secant_axis(
    kind: Kind,
    dims: (usize, usize),
    face: usize,
    p: DVec2,
    d: DVec3,
    e: DVec3,
) -> DVec2 {
    if !e.is_finite() {
        return DVec2::INFINITY;
    }
    if e == DVec3::ZERO {
        return DVec2::ZERO;
    }
    match kind.dir_to_pixel(d + e, dims) {
        Some((f2, p2)) if f2 == face && p2.is_finite() => {
            let mut v = p2 - p;
            let (wx, wy) = kind.wrap();
            if wx == Wrap::Repeat {
                v.x = fold_period(v.x, dims.0);
            }
            if wy == Wrap::Repeat {
                v.y = fold_period(v.y, dims.1);
            }
            v
        }
        _ => tangent_axis(kind, dims, face, p, d, e).unwrap_or(DVec2::INFINITY),
    }
}

/// The first-order pixel step of the differential `e` at `d` on `face`: the component of `e`
/// orthogonal to `d`, over `|d|`, through the least-squares inverse of the face's Jacobian at
/// `p`. `None` where the Jacobian cannot be formed or is singular.
fn tangent_axis(
    kind: Kind,
    dims: (usize, usize),
    face: usize,
    p: DVec2,
    d: DVec3,
    e: DVec3,
) -> Option<DVec2> {
    let len = d.length();
    let n = d / len;
    let dn = (e - n * n.dot(e)) / len;
    let (jx, jy) = face_jacobian(kind, face, p, dims)?;
    let (a, b, c) = (jx.dot(jx), jx.dot(jy), jy.dot(jy));
    let det = a * c - b * b;
    if !(det > 1e-12 * a * c && det.is_finite()) {
        return None;
    }
    let (rx, ry) = (jx.dot(dn), jy.dot(dn));
    let v = DVec2::new((c * rx - b * ry) / det, (a * ry - b * rx) / det);
    v.is_finite().then_some(v)
}

/// `∂d/∂x`, `∂d/∂y` at `p` of `face`: central differences, one-sided where one side shows no
/// direction (a face edge); `None` where neither side does.
fn face_jacobian(
    kind: Kind,
    face: usize,
    p: DVec2,
    dims: (usize, usize),
) -> Option<(DVec3, DVec3)> {
    let f = |q: DVec2| kind.pixel_to_dir(face, q, dims);
    let centre = f(p);
    let diff = |h: DVec2| match (f(p + h), f(p - h), centre) {
        (Some(a), Some(b), _) => Some((a - b) / (2.0 * H)),
        (Some(a), None, Some(c)) => Some((a - c) / H),
        (None, Some(b), Some(c)) => Some((c - b) / H),
        _ => None,
    };
    Some((diff(DVec2::new(H, 0.0))?, diff(DVec2::new(0.0, H))?))
}

/// A symmetric 2×2 matrix `[[xx, xy], [xy, yy]]`.
#[derive(Clone, Copy, Debug)]
struct Sym {
    xx: f64,
    xy: f64,
    yy: f64,
}

impl Sym {
    /// `w · v vᵀ`.
    fn outer(v: DVec2, w: f64) -> Sym {
        Sym {
            xx: w * v.x * v.x,
            xy: w * v.x * v.y,
            yy: w * v.y * v.y,
        }
    }

    fn add(self, o: Sym) -> Sym {
        Sym {
            xx: self.xx + o.xx,
            xy: self.xy + o.xy,
            yy: self.yy + o.yy,
        }
    }

    /// Eigenvalues `l1 ≥ l2 ≥ 0` (negative rounding clamped) and the unit eigenvector of `l1`.
    fn eigen(self) -> (f64, f64, DVec2) {
        let mean = 0.5 * (self.xx + self.yy);
        let half = 0.5 * (self.xx - self.yy);
        let disc = half.hypot(self.xy);
        let (l1, l2) = ((mean + disc).max(0.0), (mean - disc).max(0.0));
        // Of the two forms of the eigenvector, the longer one is the better conditioned.
        let (u, v) = (
            DVec2::new(l1 - self.yy, self.xy),
            DVec2::new(self.xy, l1 - self.xx),
        );
        let e = if u.length_squared() >= v.length_squared() {
            u
        } else {
            v
        };
        (l1, l2, e.normalize_or(DVec2::X))
    }
}

/// The fine level, the coarse level and the blend weight of the coarse one for a footprint
/// radius `rho` in level-0 texels (see the module docs).
fn select_levels(mip: &MipMap, rho: f64) -> (usize, usize, f64) {
    let last = mip.len() - 1;
    if !(rho > 1.0) || last == 0 {
        return (0, 0, 0.0);
    }
    let n0 = mip.levels[0].size() as f64;
    let lr = rho.log2();
    let mut prev = 0.0;
    for l in 0..last {
        let next = (n0 / mip.levels[l + 1].size() as f64).log2();
        if lr < next {
            let t = if next > prev {
                ((lr - prev) / (next - prev)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            return (l, l + 1, t);
        }
        prev = next;
    }
    (last, last, 0.0)
}

/// `p` made safe to index with: folded into `[0, n)` on a periodic axis, clamped to within one
/// face width of the face on a clamped one (where farther points read the same edge texels).
fn safe_centre(p: DVec2, dims: (usize, usize), wrap: (Wrap, Wrap)) -> DVec2 {
    let axis = |x: f64, n: usize, w: Wrap| {
        let n = n as f64;
        match w {
            Wrap::Repeat => x.rem_euclid(n),
            Wrap::Clamp => x.clamp(-n, 2.0 * n),
        }
    };
    DVec2::new(axis(p.x, dims.0, wrap.0), axis(p.y, dims.1, wrap.1))
}

/// Runs `f` on a zeroed scratch slice of `n` values, on the stack for small `n`.
fn with_scratch<T: Copy + Default, R>(n: usize, f: impl FnOnce(&mut [T]) -> R) -> R {
    const STACK: usize = 16;
    if n <= STACK {
        let mut a = [T::default(); STACK];
        f(&mut a[..n])
    } else {
        let mut v = vec![T::default(); n];
        f(&mut v)
    }
}

/// The checks both filters share: `Some((clamped footprint, safe centre))` when the mip has
/// levels and the footprint names one of its faces with a finite centre.
fn prepare(mip: &MipMap, fp: &Footprint) -> Option<Footprint> {
    let l0 = mip.levels.first()?;
    if fp.face >= l0.faces.len() || !fp.centre.is_finite() {
        return None;
    }
    let dims = l0.dims();
    let centre = safe_centre(fp.centre, dims, mip.kind().wrap());
    Some(Footprint {
        centre,
        ..fp.clamped(dims)
    })
}

/// Trilinear filtering of `fp` (see the module docs): writes `channels` values to `out`;
/// false (leaving `out` untouched) for an empty mip, a face it lacks or a non-finite centre.
///
/// # Panics
/// If `out` is shorter than the channel count.
pub fn trilinear(mip: &MipMap, fp: &Footprint, out: &mut [f32]) -> bool {
    let Some(fp) = prepare(mip, fp) else {
        return false;
    };
    let (wx, wy) = mip.kind().wrap();
    let (fine, coarse, t) = select_levels(mip, fp.max_axis());
    let sample = |l: usize, out: &mut [f32]| {
        let p = mip.to_level(l, fp.centre);
        mip.levels[l].faces[fp.face]
            .view()
            .bilinear(p.x, p.y, wx, wy, out);
    };
    sample(fine, out);
    if t > 0.0 {
        with_scratch(mip.channels(), |tmp: &mut [f32]| {
            sample(coarse, tmp);
            for (o, &v) in out.iter_mut().zip(tmp.iter()) {
                *o = ((1.0 - t) * f64::from(*o) + t * f64::from(v)) as f32;
            }
        });
    }
    true
}

/// EWA filtering of `fp` (see the module docs): writes `channels` values to `out`; false
/// (leaving `out` untouched) for an empty mip, a face it lacks or a non-finite centre.
///
/// # Panics
/// If `out` is shorter than the channel count.
pub fn ewa(mip: &MipMap, fp: &Footprint, out: &mut [f32]) -> bool {
    let Some(fp) = prepare(mip, fp) else {
        return false;
    };
    let (major, minor, e1) = fp.semi_axes();
    let minor = minor.max(major / MAX_ANISOTROPY);
    let shape = Sym::outer(e1, major * major).add(Sym::outer(e1.perp(), minor * minor));
    let (fine, coarse, t) = select_levels(mip, minor);
    let ch = mip.channels();
    with_scratch(2 * ch, |acc: &mut [f64]| {
        let (a, b) = acc.split_at_mut(ch);
        ewa_level(mip, fine, &fp, shape, a);
        if t > 0.0 {
            ewa_level(mip, coarse, &fp, shape, b);
        }
        for c in 0..ch {
            out[c] = ((1.0 - t) * a[c] + t * b[c]) as f32;
        }
    });
    true
}

/// The normalised Gaussian-weighted sum over the ellipse `shape` (level-0 texels²) around
/// `fp.centre` at `level`, into `acc` (zeroed).
fn ewa_level(mip: &MipMap, level: usize, fp: &Footprint, shape: Sym, acc: &mut [f64]) {
    let img: ImageView<'_> = mip.levels[level].faces[fp.face].view();
    let (w0, h0) = mip.levels[0].dims();
    let (kx, ky) = (img.width as f64 / w0 as f64, img.height as f64 / h0 as f64);
    let c = mip.to_level(level, fp.centre);
    let s = Sym {
        xx: shape.xx * kx * kx + 1.0,
        xy: shape.xy * kx * ky,
        yy: shape.yy * ky * ky + 1.0,
    };
    let det = s.xx * s.yy - s.xy * s.xy; // ≥ 1: Σ_l ⪰ I
    let (qa, qb, qc) = (s.yy / det, -s.xy / det, s.xx / det);
    let ey = s.yy.sqrt();
    let (wx, wy) = mip.kind().wrap();
    let fold = |k: i64, n: usize, w: Wrap| match w {
        Wrap::Clamp => k.clamp(0, n as i64 - 1) as usize,
        Wrap::Repeat => k.rem_euclid(n as i64) as usize,
    };
    let mut total = 0.0;
    for j in (c.y - ey).ceil() as i64..=(c.y + ey).floor() as i64 {
        let dy = j as f64 - c.y;
        // The row's chord of the ellipse: qa·dx² + 2·qb·dy·dx + qc·dy² < 1.
        let disc = (qb * dy).powi(2) - qa * (qc * dy * dy - 1.0);
        if !(disc > 0.0) {
            continue;
        }
        let (mid, half) = (c.x - qb * dy / qa, disc.sqrt() / qa);
        let row = fold(j, img.height, wy);
        for i in (mid - half).ceil() as i64..=(mid + half).floor() as i64 {
            let dx = i as f64 - c.x;
            let q = qa * dx * dx + 2.0 * qb * dx * dy + qc * dy * dy;
            if q < 1.0 {
                let w = (-2.0 * q).exp() - CUTOFF_WEIGHT;
                for (a, &v) in acc.iter_mut().zip(img.pixel(fold(i, img.width, wx), row)) {
                    *a += w * f64::from(v);
                }
                total += w;
            }
        }
    }
    if total > 0.0 {
        for a in acc.iter_mut() {
            *a /= total;
        }
    } else {
        // Unreachable while Σ_l ⪰ I (the unit disk around c holds a texel centre); kept so a
        // rounding corner case still returns a value.
        with_scratch(acc.len(), |tmp: &mut [f32]| {
            img.bilinear(c.x, c.y, wx, wy, tmp);
            for (a, &v) in acc.iter_mut().zip(tmp.iter()) {
                *a = f64::from(v);
            }
        });
    }
}

/// The value of `mip` in direction `d` (the map's frame, any positive length) under `mode`,
/// with screen-space differentials `dd_dx`, `dd_dy` of the direction (ignored by `Nearest`
/// and `Bilinear`, which read level 0 as [`crate::envmap::EnvView::lookup`] does). Writes
/// `channels` values to `out`; false (leaving `out` untouched) for a zero or non-finite `d` or
/// an empty mip. Finite for every finite input.
///
/// # Panics
/// If `out` is shorter than the channel count.
pub fn lookup_filtered(
    mip: &MipMap,
    d: DVec3,
    dd_dx: DVec3,
    dd_dy: DVec3,
    mode: FilterMode,
    out: &mut [f32],
) -> bool {
    let Some(l0) = mip.levels.first() else {
        return false;
    };
    let (kind, dims) = (l0.kind, l0.dims());
    match mode {
        FilterMode::Nearest | FilterMode::Bilinear => {
            let Some((face, p)) = kind.dir_to_pixel(d, dims) else {
                return false;
            };
            let (wx, wy) = kind.wrap();
            let p = if mode == FilterMode::Nearest {
                p.round()
            } else {
                p
            };
            l0.faces[face].view().bilinear(p.x, p.y, wx, wy, out);
            true
        }
        FilterMode::Trilinear | FilterMode::Ewa => {
            let Some(fp) = Footprint::new(kind, dims, d, dd_dx, dd_dy) else {
                return false;
            };
            if mode == FilterMode::Ewa {
                ewa(mip, &fp, out)
            } else {
                trilinear(mip, &fp, out)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::filter::mip::tests::{map_of, noise};
    use glam::Vec3Swizzles;
    use std::f64::consts::PI;

    /// `n` directions spread evenly over the sphere (a Fibonacci spiral), the `k`-th.
    fn fib(k: usize, n: usize) -> DVec3 {
        let z = 1.0 - (2.0 * k as f64 + 1.0) / n as f64;
        let a = k as f64 * PI * (3.0 - 5.0_f64.sqrt());
        let r = (1.0 - z * z).sqrt();
        DVec3::new(r * a.cos(), r * a.sin(), z)
    }

    /// Two unit vectors orthogonal to unit `d` and to each other.
    fn basis(d: DVec3) -> (DVec3, DVec3) {
        let t1 = d.any_orthonormal_vector();
        (t1, d.cross(t1))
    }

    fn look(m: &MipMap, d: DVec3, dx: DVec3, dy: DVec3, mode: FilterMode) -> Vec<f32> {
        let mut out = vec![f32::NAN; m.channels()];
        assert!(
            lookup_filtered(m, d, dx, dy, mode, &mut out),
            "{mode:?} {d}"
        );
        out
    }

    #[test]
    fn the_cutoff_weight_is_e_to_the_minus_2() {
        assert_eq!(CUTOFF_WEIGHT, (-2.0_f64).exp());
    }

    #[test]
    fn names_round_trip() {
        for &m in FilterMode::ALL {
            assert_eq!(FilterMode::from_name(m.name()), Some(m));
        }
        assert_eq!(FilterMode::from_name("anisotropic"), None);
        assert_eq!(FilterMode::from(Filter::Bilinear), FilterMode::Bilinear);
    }

    #[test]
    fn level_selection_follows_log2_of_the_radius() {
        let m = MipMap::build(&map_of(Kind::SphereGl, 256, 1, noise).view()).unwrap();
        assert_eq!(select_levels(&m, 0.0), (0, 0, 0.0));
        assert_eq!(select_levels(&m, f64::NAN), (0, 0, 0.0));
        assert_eq!(select_levels(&m, 8.0), (3, 4, 0.0));
        assert_eq!(select_levels(&m, 2.0_f64.powf(2.25)), (2, 3, 0.25));
        assert_eq!(select_levels(&m, 1e6), (8, 8, 0.0));
        assert_eq!(select_levels(&m, f64::INFINITY), (8, 8, 0.0));
        // Odd sizes: level l is n0/n_l level-0 texels wide (13/7 for level 1 of 13).
        let m = MipMap::build(&map_of(Kind::SphereGl, 13, 1, noise).view()).unwrap();
        let (a, b, t) = select_levels(&m, 13.0 / 7.0);
        // 1e-12: one log2 rounding.
        assert!(a == 1 && b == 2 && t.abs() < 1e-12, "{a} {b} {t}");
    }

    #[test]
    fn trilinear_at_zero_footprint_is_bilinear_at_level_0() {
        for &kind in Kind::ALL {
            let m = MipMap::build(&map_of(kind, 32, 3, noise).view()).unwrap();
            for k in 0..300 {
                let d = fib(k, 300);
                let (t1, t2) = basis(d);
                let bil = look(&m, d, DVec3::ZERO, DVec3::ZERO, FilterMode::Bilinear);
                // Exact: at level 0 the same bilinear call runs at the same coordinates.
                assert_eq!(
                    look(&m, d, DVec3::ZERO, DVec3::ZERO, FilterMode::Trilinear),
                    bil
                );
                // A footprint under one texel still selects level 0 alone.
                let tiny = look(&m, d, t1 * 1e-9, t2 * 1e-9, FilterMode::Trilinear);
                assert_eq!(tiny, bil, "{} {d}", kind.name());
            }
        }
    }

    #[test]
    fn a_checkerboard_under_a_wide_footprint_averages_to_one_half() {
        // 512×256 lat-long, cells of 3×3 texels (not a power of two, so no level is exactly
        // uniform); isotropic differentials of 24 row spacings (π/255 rad each) at latitudes
        // within ±58°.
        let m = MipMap::build(
            &map_of(Kind::LatLongMitsuba, 256, 1, |_, i, j, _| {
                ((i / 3 + j / 3) % 2) as f32
            })
            .view(),
        )
        .unwrap();
        let step = 24.0 * PI / 255.0;
        let mut dev = [(0.0_f64, 0.0_f64); 4]; // (max, sum) of |v - ½| per mode
        let mut count = 0;
        for k in 0..400 {
            let d = fib(k, 400).zxy(); // spiral around the lat-long's +Y axis
            if d.y.abs() > 0.85 {
                continue;
            }
            count += 1;
            let east = DVec3::Y.cross(d).normalize();
            let north = d.cross(east);
            for (s, &mode) in dev.iter_mut().zip(FilterMode::ALL) {
                let v = f64::from(look(&m, d, east * step, north * step, mode)[0]);
                s.0 = s.0.max((v - 0.5).abs());
                s.1 += (v - 0.5).abs();
            }
        }
        let [nearest, bilinear, trilinear, ewa] = dev.map(|(max, sum)| (max, sum / count as f64));
        eprintln!("checkerboard |v-½| (max, mean): nearest {nearest:?} bilinear {bilinear:?} trilinear {trilinear:?} ewa {ewa:?}");
        // 0.02: a level-4/5 texel (16 or 32 level-0 texels wide) holds a non-integer number
        // of 3-texel cells, so its mean is off ½ by up to 2·(1/16)² ≈ 0.008; blending and
        // bilinear weights stay under that bound's double.
        assert!(trilinear.0 < 0.02, "trilinear {trilinear:?}");
        assert!(ewa.0 < 0.02, "ewa {ewa:?}");
        // Aliasing: nearest reads a single 0/1 texel (|v-½| = ½ always); bilinear blends at
        // most 2×2 texels of the 3-texel cells, so most lookups stay at a cell's value.
        assert!(nearest.1 > 0.49, "nearest {nearest:?}");
        assert!(bilinear.1 > 0.3, "bilinear {bilinear:?}");
    }

    /// The value at `centre` of a 256² sphere map of stripes 4 texels wide (period 8), along x
    /// (`vertical` stripes: the value depends on the column) or y, under an axis-aligned
    /// footprint `(ax, 0)`, `(0, ay)`.
    fn stripes(vertical: bool, centre: DVec2, ax: f64, ay: f64, mode: FilterMode) -> f64 {
        let m = MipMap::build(
            &map_of(Kind::SphereGl, 256, 1, |_, i, j, _| {
                (((if vertical { i } else { j }) / 4) % 2) as f32
            })
            .view(),
        )
        .unwrap();
        let fp = Footprint {
            face: 0,
            centre,
            axis_x: DVec2::new(ax, 0.0),
            axis_y: DVec2::new(0.0, ay),
        };
        let mut out = [f32::NAN];
        let ok = match mode {
            FilterMode::Ewa => ewa(&m, &fp, &mut out),
            _ => trilinear(&m, &fp, &mut out),
        };
        assert!(ok);
        f64::from(out[0])
    }

    #[test]
    fn ewa_blurs_along_the_long_axis_and_keeps_detail_across_it() {
        // Footprint 24 texels along x, 1.5 along y (anisotropy 16, at the clamp). Stripe k
        // covers texels [4k, 4k+3]: the centres of a dark (k = 32) and a bright (k = 33) one.
        let (dark, bright) = (129.5, 133.5);
        let contrast = |mode, vertical: bool| {
            let at = |c: f64| {
                let p = if vertical {
                    DVec2::new(c, 120.2)
                } else {
                    DVec2::new(120.2, c)
                };
                stripes(vertical, p, 24.0, 1.5, mode)
            };
            at(bright) - at(dark)
        };
        let (ewa_h, ewa_v) = (
            contrast(FilterMode::Ewa, false),
            contrast(FilterMode::Ewa, true),
        );
        let (tri_h, tri_v) = (
            contrast(FilterMode::Trilinear, false),
            contrast(FilterMode::Trilinear, true),
        );
        eprintln!("stripe contrast: ewa horizontal {ewa_h:.4} vertical {ewa_v:.4}; trilinear horizontal {tri_h:.4} vertical {tri_v:.4}");
        // Horizontal stripes (detail along y): the ellipse's y semi-axis is √(1.5²+1) ≈ 1.8
        // texels (σ ≈ 0.9) against 4-texel stripes, so ≥ 0.9 of the contrast survives.
        assert!(ewa_h > 0.9, "{ewa_h}");
        // Vertical stripes (detail along x): 24 texels span 6 periods; what is left is the
        // Gaussian's imbalance over a non-integer number of periods, ≈ 1e-2.
        assert!(ewa_v.abs() < 0.05, "{ewa_v}");
        // Trilinear picks its level by the long axis (log2 24 ≈ 4.6) and blurs both ways.
        assert!(tri_h.abs() < 0.1 && tri_v.abs() < 0.1, "{tri_h} {tri_v}");
    }

    #[test]
    fn the_anisotropy_clamp_grows_the_minor_axis() {
        let m = MipMap::build(&map_of(Kind::SphereGl, 512, 2, noise).view()).unwrap();
        let fp = |minor: f64| Footprint {
            face: 0,
            centre: DVec2::new(200.3, 300.7),
            axis_x: DVec2::new(0.6, 0.8) * 1000.0,
            axis_y: DVec2::new(-0.8, 0.6) * minor,
        };
        let (mut a, mut b) = ([0.0_f32; 2], [0.0_f32; 2]);
        assert!(ewa(&m, &fp(1e-3), &mut a) && ewa(&m, &fp(1000.0 / MAX_ANISOTROPY), &mut b));
        for c in 0..2 {
            // 1e-6: the same ellipse up to the rounding of its eigen-decomposition.
            assert!((a[c] - b[c]).abs() < 1e-6, "{a:?} {b:?}");
        }
    }

    /// The eye-space direction at angle `phi` from -Z, azimuth `alpha` around it, and the unit
    /// differentials that increase `phi` (radial on the map) and `alpha` (tangential).
    fn near_back(phi: f64, alpha: f64) -> (DVec3, DVec3, DVec3) {
        let (sp, cp) = phi.sin_cos();
        let (sa, ca) = alpha.sin_cos();
        (
            DVec3::new(sp * ca, sp * sa, -cp),
            DVec3::new(cp * ca, cp * sa, sp),
            DVec3::new(-sa, ca, 0.0),
        )
    }

    #[test]
    fn sphere_map_footprints_near_the_back_direction() {
        let n = 256;
        let dims = (n, n);
        let half = n as f64 / 2.0; // pixels per unit of s or t
        let alpha: f64 = 0.7;
        let radial_px = DVec2::new(alpha.cos(), -alpha.sin()); // row 0 at the top: t flips
                                                               // (a) Small isotropic differentials (1e-5 rad) at φ = 20° from -Z: the map point is at
                                                               // r = cos(φ/2); radially it moves δ·sin(φ/2)/2, tangentially δ/(2 sin(φ/2)) (units of
                                                               // s, t), the inverse of the texel stretch: the ratio is the spec's 1/(1-r²).
        let (phi, delta) = (20.0_f64.to_radians(), 1e-5);
        let (d, er, et) = near_back(phi, alpha);
        let fp = Footprint::new(Kind::SphereGl, dims, d, er * delta, et * delta).unwrap();
        let sh = (phi / 2.0).sin();
        let (want_r, want_t) = (delta * sh / 2.0 * half, delta / (2.0 * sh) * half);
        let (got_r, got_t) = (fp.axis_x.length(), fp.axis_y.length());
        eprintln!("φ=20°: radial {got_r:e} px (want {want_r:e}), tangential {got_t:e} px (want {want_t:e}), ratio {:.2} vs 1/(1-r²) = {:.2}", got_t / got_r, 1.0 / (sh * sh));
        // 1e-4 relative: the secant of a 1e-5 rad step against the derivative, O(δ/φ).
        assert!((got_r / want_r - 1.0).abs() < 1e-4 && (got_t / want_t - 1.0).abs() < 1e-4);
        assert!(fp.axis_x.normalize().dot(radial_px).abs() > 1.0 - 1e-6);

        // (b) Neighbouring pixels' directions straddle -Z (φ = 1° on opposite azimuths): the
        // secant crosses the disk, a diameter 2·cos(0.5°)·N/2 along the radial axis; the
        // lookup is the coarsest level's (the map mean) for trilinear, and finite for EWA.
        let m = MipMap::build(&map_of(Kind::SphereGl, n, 3, noise).view()).unwrap();
        let (d, _, et) = near_back(1.0_f64.to_radians(), alpha);
        let (d2, _, _) = near_back(1.0_f64.to_radians(), alpha + PI);
        let dx = d2 - d;
        let dy = et * (4.0 / n as f64); // one centre-texel angle, tangential
        let fp = Footprint::new(Kind::SphereGl, dims, d, dx, dy).unwrap();
        let want = 2.0 * 0.5_f64.to_radians().cos() * half;
        eprintln!(
            "straddling -Z: axis_x {:.3} px (want {want:.3}), axis_y {:.3} px",
            fp.axis_x.length(),
            fp.axis_y.length()
        );
        // 1e-9 relative: both ends are exact map points of f64 formulas.
        assert!((fp.axis_x.length() / want - 1.0).abs() < 1e-9);
        assert!(fp.axis_x.normalize().dot(radial_px).abs() > 1.0 - 1e-9);
        let tri = look(&m, d, dx, dy, FilterMode::Trilinear);
        for (t, &mean) in tri.iter().zip(&m.levels[8].faces[0].data) {
            // 1e-6: bilinear weights on a 1×1 level sum to 1 up to f64 rounding, then f32.
            assert!((t - mean).abs() < 1e-6, "{tri:?}");
        }
        let e = look(&m, d, dx, dy, FilterMode::Ewa);
        assert!(
            e.iter().all(|v| v.is_finite() && (0.0..1.0).contains(v)),
            "{e:?}"
        );

        // (c) Isotropic one-texel differentials ever closer to -Z, and -Z itself: finite,
        // with a tangential axis growing as 1/sin(φ/2).
        for phi_deg in [10.0, 1.0, 0.1, 1e-3, 0.0] {
            let (d, er, et) = near_back(f64::to_radians(phi_deg), alpha);
            let step = 4.0 / n as f64;
            let fp = Footprint::new(Kind::SphereGl, dims, d, er * step, et * step).unwrap();
            eprintln!(
                "φ={phi_deg}°: |axis_x| {:.4} |axis_y| {:.4} px",
                fp.axis_x.length(),
                fp.axis_y.length()
            );
            for &mode in FilterMode::ALL {
                let v = look(&m, d, er * step, et * step, mode);
                assert!(
                    v.iter().all(|v| v.is_finite() && (0.0..1.0).contains(v)),
                    "{mode:?} {v:?}"
                );
            }
        }
    }

    #[test]
    fn lat_long_footprints_follow_its_pixel_rule_and_fold_the_seam() {
        let kind = Kind::LatLongMitsuba;
        let dims = kind.face_dims(64); // 128×64
                                       // On the equator (v = ½: y = 31.5) a step δ east is δ·W/2π pixels, north δ·(H-1)/π.
        let d = kind.pixel_to_dir(0, DVec2::new(40.3, 31.5), dims).unwrap();
        let east = DVec3::Y.cross(d).normalize();
        let north = d.cross(east);
        let delta = 1e-6;
        let fp = Footprint::new(kind, dims, d, east * delta, north * delta).unwrap();
        // 1e-6 relative: the secant of a 1e-6 rad step on a great circle / parallel.
        assert!((fp.axis_x.length() / (delta * 128.0 / (2.0 * PI)) - 1.0).abs() < 1e-6);
        assert!((fp.axis_y.length() / (delta * 63.0 / PI) - 1.0).abs() < 1e-6);
        assert!(fp.axis_x.y.abs() < 1e-12 && fp.axis_y.x.abs() < 1e-12);
        // Across the u seam, one texel either way is ±1 pixel, not W ∓ 1.
        for (from, to) in [(-0.3, -1.3), (127.2, 128.2), (0.2, -0.8)] {
            let d = kind.pixel_to_dir(0, DVec2::new(from, 20.0), dims).unwrap();
            let e = kind.pixel_to_dir(0, DVec2::new(to, 20.0), dims).unwrap() - d;
            let fp = Footprint::new(kind, dims, d, e, DVec3::ZERO).unwrap();
            // 1e-9: both ends are exact map points; f64 trig rounding only.
            assert!(
                (fp.axis_x - DVec2::new(to - from, 0.0)).length() < 1e-9,
                "{from}: {}",
                fp.axis_x
            );
        }
    }

    #[test]
    fn secants_match_tangents_inside_faces_and_seams_use_the_tangent() {
        for &kind in Kind::ALL {
            let dims = kind.face_dims(32);
            let (wx, wy) = kind.wrap();
            let mut worst: f64 = 0.0;
            for face in 0..kind.faces() {
                for j in (2..dims.1 - 2).step_by(3) {
                    for i in (2..dims.0 - 2).step_by(3) {
                        let p = DVec2::new(i as f64 + 0.25, j as f64 + 0.4);
                        let Some(d) = kind.pixel_to_dir(face, p, dims) else {
                            continue;
                        };
                        if crate::envmap::param::anisotropy(&kind, face, p, dims)
                            .is_none_or(|a| a > 50.0)
                        {
                            continue; // next to a singularity (a sphere map's rim, a pole)
                        }
                        let (t1, t2) = basis(d);
                        for e in [t1 * 1e-7, t2 * 1e-7] {
                            let fp = Footprint::new(kind, dims, d, e, DVec3::ZERO).unwrap();
                            let tan = tangent_axis(kind, dims, fp.face, fp.centre, d, e).unwrap();
                            worst = worst.max((fp.axis_x - tan).length() / tan.length());
                        }
                    }
                }
            }
            eprintln!(
                "{}: worst secant/tangent relative difference {worst:e}",
                kind.name()
            );
            // 1e-4: the secant's curvature error for a 1e-7 rad step is ~1e-7 of a pixel
            // step; the tangent's central differences (1e-4 px) add ~1e-8.
            assert!(worst < 1e-4, "{}: {worst}", kind.name());

            // Face edges a lookup can cross (a periodic axis, or another face): a one-texel
            // step outwards is about one texel, not a jump across the face.
            let edges_x = kind.faces() > 1 || wx == Wrap::Repeat;
            let edges_y = kind.faces() > 1 || wy == Wrap::Repeat;
            let (w, h) = (dims.0 as f64, dims.1 as f64);
            let mut edges = Vec::new();
            if edges_x {
                edges.push((DVec2::new(-0.5 + 1e-6, h / 2.0 - 0.3), DVec2::X));
                edges.push((DVec2::new(w - 0.5 - 1e-6, h / 2.0 + 0.2), -DVec2::X));
            }
            if edges_y {
                edges.push((DVec2::new(w / 2.0 - 0.3, -0.5 + 1e-6), DVec2::Y));
                edges.push((DVec2::new(w / 2.0 + 0.2, h - 0.5 - 1e-6), -DVec2::Y));
            }
            for face in 0..kind.faces() {
                for &(p, inward) in &edges {
                    let (Some(d), Some(d_in)) = (
                        kind.pixel_to_dir(face, p, dims),
                        kind.pixel_to_dir(face, p + inward, dims),
                    ) else {
                        continue;
                    };
                    let fp = Footprint::new(kind, dims, d, d - d_in, DVec3::ZERO).unwrap();
                    let len = fp.axis_x.length();
                    // (0.5, 2): texel sizes change by less than 2× across any seam of these maps.
                    assert!(
                        len > 0.5 && len < 2.0,
                        "{} face {face} edge {p}: {len}",
                        kind.name()
                    );
                }
            }
        }
    }

    #[test]
    fn lookups_reproduce_a_linear_ramp_at_every_level() {
        // Value = the level-0 pixel coordinate (x in channel 0, y in channel 1): box filters
        // and bilinear reproduce a linear function, so a correct level-coordinate rule gives
        // back the centre; a half-texel slip would show as 2^(l-1) pixels.
        for n in [64, 61] {
            let m = MipMap::build(
                &map_of(Kind::SphereGl, n, 2, |_, i, j, c| {
                    if c == 0 {
                        i as f32
                    } else {
                        j as f32
                    }
                })
                .view(),
            )
            .unwrap();
            let mut worst = [0.0_f64; 2];
            for centre in [
                DVec2::new(30.3, 27.8),
                DVec2::new(20.0, 40.6),
                DVec2::new(33.5, 29.5),
            ] {
                for rho in [1.5, 4.0, 8.0, 11.0] {
                    let fp = Footprint {
                        face: 0,
                        centre,
                        axis_x: DVec2::new(rho, 0.0),
                        axis_y: DVec2::new(0.0, rho),
                    };
                    for (k, f) in [
                        trilinear as fn(&MipMap, &Footprint, &mut [f32]) -> bool,
                        ewa,
                    ]
                    .iter()
                    .enumerate()
                    {
                        let mut out = [0.0_f32; 2];
                        assert!(f(&m, &fp, &mut out));
                        let err =
                            (DVec2::new(f64::from(out[0]), f64::from(out[1])) - centre).length();
                        worst[k] = worst[k].max(err);
                    }
                }
            }
            eprintln!(
                "ramp n={n}: worst |value - centre| px: trilinear {:.2e}, ewa {:.2e}",
                worst[0], worst[1]
            );
            // Power of two: 1e-4 px, f32 storage of values up to 64. Odd: partial texel weights
            // composed over levels shift a level's texel values by a fraction of a level-0
            // texel (see mip.rs), so 0.5 px.
            let tri_tol = if n == 64 { 1e-4 } else { 0.5 };
            assert!(worst[0] < tri_tol, "n={n} trilinear {}", worst[0]);
            // EWA: Gaussian weights at the few integer texel centres inside a 1–2 texel
            // ellipse are not symmetric about an off-grid centre (measured ≤ 0.4 px, under
            // 0.05 of the level-3/4 texels read); 1 px = 1/8 of a level-3 texel.
            assert!(worst[1] < 1.0, "n={n} ewa {}", worst[1]);
        }
    }

    #[test]
    fn every_finite_input_gives_a_finite_convex_result() {
        let ds = [
            DVec3::Z,
            DVec3::NEG_Z,
            DVec3::X,
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1e-300, 0.0, -1.0),
            DVec3::new(0.0, 0.0, -1e300),
            DVec3::new(1e-320, 1e-320, 0.0),
            DVec3::new(1e300, -1e300, 1e300),
            DVec3::new(0.3, -0.2, -0.93),
            DVec3::new(0.0, 1.0, 0.0),
        ];
        for &kind in Kind::ALL {
            let m = MipMap::build(&map_of(kind, 16, 2, noise).view()).unwrap();
            for &d in &ds {
                let dds = [
                    DVec3::ZERO,
                    DVec3::splat(1e-300),
                    DVec3::new(1e-3, 0.0, 0.0),
                    DVec3::splat(1e300),
                    DVec3::splat(-f64::MAX),
                    DVec3::splat(f64::NAN),
                    DVec3::new(f64::INFINITY, 0.0, 1.0),
                    d,
                    -d,
                    d * 1e12,
                ];
                for &dx in &dds {
                    for &dy in &[DVec3::ZERO, DVec3::new(0.0, 1e-2, 0.0), dx] {
                        for &mode in FilterMode::ALL {
                            let v = look(&m, d, dx, dy, mode);
                            // [0, 1): every mode is a convex combination of noise texels.
                            assert!(
                                v.iter().all(|v| (0.0..1.0).contains(v)),
                                "{} {mode:?} d={d} dx={dx} dy={dy}: {v:?}",
                                kind.name()
                            );
                        }
                    }
                }
            }
            let mut out = [7.0_f32; 2];
            for d in [
                DVec3::ZERO,
                DVec3::splat(f64::NAN),
                DVec3::new(f64::INFINITY, 0.0, 0.0),
            ] {
                for &mode in FilterMode::ALL {
                    assert!(!lookup_filtered(&m, d, DVec3::X, DVec3::Y, mode, &mut out));
                }
            }
            assert_eq!(out, [7.0; 2]);
        }
    }
}
