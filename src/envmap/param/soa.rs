//! Structure-of-arrays batches for [`Parametrization::dir_to_pixel_batch`]: directions as
//! three component slices and pixel coordinates as two, so a kind can convert a whole batch
//! in one branch-free loop that LLVM vectorises (two f64 lanes under SSE2).

use super::Parametrization;
use glam::DVec3;

/// Directions, one per index, as separate x, y, z arrays (any positive length each).
#[derive(Clone, Debug, Default)]
pub struct Dirs {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
}

impl Dirs {
    /// Empties the batch, keeping its capacity.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    /// Appends `d`.
    #[inline]
    pub fn push(&mut self, d: DVec3) {
        self.x.push(d.x);
        self.y.push(d.y);
        self.z.push(d.z);
    }

    /// Sets the length to `n` (contents unspecified until written).
    pub fn resize(&mut self, n: usize) {
        self.x.resize(n, 0.0);
        self.y.resize(n, 0.0);
        self.z.resize(n, 0.0);
    }

    /// Writes direction `i`.
    #[inline]
    pub fn set(&mut self, i: usize, d: DVec3) {
        self.x[i] = d.x;
        self.y[i] = d.y;
        self.z[i] = d.z;
    }

    /// The number of directions.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Direction `i`.
    #[inline]
    pub fn get(&self, i: usize) -> DVec3 {
        DVec3::new(self.x[i], self.y[i], self.z[i])
    }
}

/// What [`Parametrization::dir_to_pixel_batch`] writes, one entry per direction: the face,
/// the continuous pixel coordinates, and whether the direction had a pixel at all (`false`
/// exactly where `dir_to_pixel` returns `None`; face and coordinates are then 0).
#[derive(Clone, Debug, Default)]
pub struct Pixels {
    pub face: Vec<usize>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub ok: Vec<bool>,
}

impl Pixels {
    /// Sets the length to `n` (contents unspecified until written).
    pub fn resize(&mut self, n: usize) {
        self.face.resize(n, 0);
        self.x.resize(n, 0.0);
        self.y.resize(n, 0.0);
        self.ok.resize(n, false);
    }

    /// Writes entry `i` from one `dir_to_pixel` result.
    #[inline]
    pub fn set(&mut self, i: usize, r: Option<(usize, glam::DVec2)>) {
        let (face, p, ok) = match r {
            Some((f, p)) => (f, p, true),
            None => (0, glam::DVec2::ZERO, false),
        };
        self.face[i] = face;
        self.x[i] = p.x;
        self.y[i] = p.y;
        self.ok[i] = ok;
    }
}

/// The default [`Parametrization::dir_to_pixel_batch`]: `dir_to_pixel` per direction.
pub fn dir_to_pixel_each<P: Parametrization + ?Sized>(
    param: &P,
    d: &Dirs,
    dims: (usize, usize),
    out: &mut Pixels,
) {
    out.resize(d.len());
    for i in 0..d.len() {
        out.set(i, param.dir_to_pixel(d.get(i), dims));
    }
}

/// The default [`Parametrization::pixel_to_dir_batch`]: `pixel_to_dir` per point.
pub fn pixel_to_dir_each<P: Parametrization + ?Sized>(
    param: &P,
    face: usize,
    px: &[f64],
    py: &[f64],
    dims: (usize, usize),
    out: &mut Dirs,
    ok: &mut Vec<bool>,
) {
    let n = px.len();
    out.resize(n);
    ok.resize(n, false);
    for i in 0..n {
        let d = param.pixel_to_dir(face, glam::DVec2::new(px[i], py[i]), dims);
        ok[i] = d.is_some();
        out.set(i, d.unwrap_or(DVec3::NEG_Z));
    }
}
