//! An environment map: face image(s) plus the [`Kind`] of parametrization that reads them.

pub mod convert;
pub mod filter;
pub mod param;
pub mod prefilter;
pub mod sampling;

use crate::envmap::param::{Kind, Parametrization};
use crate::error::{invalid, Result};
use crate::image::{Image, ImageView};
use glam::DVec3;

/// How a lookup reconstructs a value between texel centres.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    /// The texel whose centre is nearest.
    Nearest,
    /// Bilinear between the four nearest texel centres, folded by the kind's wrap modes
    /// (per face: cube-map lookups do not blend across face edges).
    Bilinear,
}

impl Filter {
    /// The filter with this name (`"nearest"`, `"bilinear"`).
    pub fn from_name(name: &str) -> Option<Filter> {
        match name {
            "nearest" => Some(Filter::Nearest),
            "bilinear" => Some(Filter::Bilinear),
            _ => None,
        }
    }
}

/// Face images of one size and channel count, read through `kind`.
#[derive(Clone, Debug)]
pub struct EnvMap {
    pub kind: Kind,
    pub faces: Vec<Image>,
}

impl EnvMap {
    /// Checks that `faces` fit `kind`: the right count, each of `kind.face_dims(n)` for one
    /// `n`, one channel count.
    pub fn new(kind: Kind, faces: Vec<Image>) -> Result<Self> {
        EnvView::new(kind, faces.iter().map(Image::view).collect())?;
        Ok(Self { kind, faces })
    }

    /// `(width, height)` of each face.
    pub fn dims(&self) -> (usize, usize) {
        (self.faces[0].width, self.faces[0].height)
    }

    /// The nominal size `n` (see [`Parametrization::face_dims`]).
    pub fn size(&self) -> usize {
        self.dims().1
    }

    /// Channels per texel.
    pub fn channels(&self) -> usize {
        self.faces[0].channels
    }

    /// A borrowed view, for lookups.
    pub fn view(&self) -> EnvView<'_> {
        EnvView {
            kind: self.kind,
            faces: self.faces.iter().map(Image::view).collect(),
        }
    }
}

/// A borrowed environment map (e.g. over numpy buffers): what lookups and resampling read.
#[derive(Clone, Debug)]
pub struct EnvView<'a> {
    pub kind: Kind,
    pub faces: Vec<ImageView<'a>>,
}

impl<'a> EnvView<'a> {
    /// Checks `faces` against `kind` as [`EnvMap::new`] does.
    pub fn new(kind: Kind, faces: Vec<ImageView<'a>>) -> Result<Self> {
        if faces.len() != kind.faces() {
            return Err(invalid!(
                "{} needs {} face image(s), got {}",
                kind.name(),
                kind.faces(),
                faces.len()
            ));
        }
        let f0 = faces[0];
        if kind.size_of((f0.width, f0.height)).is_none() {
            let (w, h) = kind.face_dims(f0.height);
            return Err(invalid!(
                "{} faces must be {w}x{h} for height {}, got {}x{}",
                kind.name(),
                f0.height,
                f0.width,
                f0.height
            ));
        }
        if faces
            .iter()
            .any(|f| (f.width, f.height, f.channels) != (f0.width, f0.height, f0.channels))
        {
            return Err(invalid!("{} faces differ in size or channels", kind.name()));
        }
        Ok(Self { kind, faces })
    }

    /// `(width, height)` of each face.
    pub fn dims(&self) -> (usize, usize) {
        (self.faces[0].width, self.faces[0].height)
    }

    /// Channels per texel.
    pub fn channels(&self) -> usize {
        self.faces[0].channels
    }

    /// The value in direction `d` (the map's frame); false for a zero or non-finite `d`.
    #[inline]
    pub fn lookup(&self, d: DVec3, filter: Filter, out: &mut [f32]) -> bool {
        let Some((face, p)) = self.kind.dir_to_pixel(d, self.dims()) else {
            return false;
        };
        let img: ImageView<'_> = self.faces[face];
        let (wx, wy) = self.kind.wrap();
        match filter {
            Filter::Bilinear => img.bilinear(p.x, p.y, wx, wy, out),
            Filter::Nearest => img.bilinear(p.x.round(), p.y.round(), wx, wy, out),
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_must_fit_the_kind() {
        let ll = Image::zeros(8, 4, 3).unwrap();
        assert!(EnvMap::new(Kind::LatLongMitsuba, vec![ll.clone()]).is_ok());
        assert!(EnvMap::new(Kind::SphereGl, vec![ll.clone()]).is_err());
        assert!(EnvMap::new(Kind::LatLongMitsuba, vec![ll.clone(), ll]).is_err());
    }

    #[test]
    fn nearest_and_bilinear_agree_at_texel_centres() {
        let mut img = Image::zeros(8, 4, 1).unwrap();
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = k as f32;
        }
        let m = EnvMap::new(Kind::LatLongMitsuba, vec![img]).unwrap();
        let d = m
            .kind
            .pixel_to_dir(0, glam::DVec2::new(3.0, 1.0), m.dims())
            .unwrap();
        let m = m.view();
        let (mut a, mut b) = ([0.0], [0.0]);
        assert!(m.lookup(d, Filter::Nearest, &mut a) && m.lookup(d, Filter::Bilinear, &mut b));
        // 1e-4: bilinear weights at a texel centre are exact up to trig rounding.
        assert_eq!(a[0], 11.0);
        assert!((b[0] - 11.0).abs() < 1e-4);
    }
}
