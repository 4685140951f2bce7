//! Float images and bilinear sampling.
//!
//! # Convention (written once here)
//! An image is `height` rows of `width` pixels of `channels` f32 values, row-major,
//! interleaved: the value of channel `c` at (row `j`, column `i`) is
//! `data[(j * width + i) * channels + c]`. **Row 0 is the top** of the picture (as in a
//! file, numpy and Mitsuba's film). Pixel centres lie at integer sample coordinates: the
//! sample position `(x, y) = (i, j)` is the centre of pixel (row `j`, column `i`), so a
//! continuous texture coordinate `u ∈ [0, 1]` across `width` texels is at `x = u·width - ½`
//! (texel-centred). Parametrizations that differ (Mitsuba's align-corners `v`) say so in
//! their own module.

pub mod exr;
pub mod files;
pub(crate) mod lanes;
pub mod png;

use crate::error::{invalid, Result};

/// A borrowed image (zero-copy view of a caller's buffer, e.g. a numpy array).
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: &'a [f32],
}

/// An owned image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<f32>,
}

/// How sample coordinates outside `[0, n-1]` are folded back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    /// Clamp to the edge texel.
    Clamp,
    /// Periodic: texel `n` is texel 0.
    Repeat,
}

impl<'a> ImageView<'a> {
    /// Wraps `data` after checking that its length matches the shape.
    pub fn new(width: usize, height: usize, channels: usize, data: &'a [f32]) -> Result<Self> {
        if width == 0 || height == 0 || channels == 0 {
            return Err(invalid!(
                "image of shape ({height}, {width}, {channels}) is empty"
            ));
        }
        if data.len() != width * height * channels {
            return Err(invalid!(
                "image buffer has {} values, shape ({height}, {width}, {channels}) needs {}",
                data.len(),
                width * height * channels
            ));
        }
        Ok(Self {
            width,
            height,
            channels,
            data,
        })
    }

    /// The pixel at (row `j`, column `i`).
    #[inline]
    pub fn pixel(&self, i: usize, j: usize) -> &'a [f32] {
        let o = (j * self.width + i) * self.channels;
        &self.data[o..o + self.channels]
    }

    /// Bilinear sample at sample coordinates `(x, y)` (integers are pixel centres), each axis
    /// folded by its own [`Wrap`]; writes `channels` values to `out`.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64, wrap_x: Wrap, wrap_y: Wrap, out: &mut [f32]) {
        if self.channels == 3 {
            out[..3].copy_from_slice(&self.bilinear3(x, y, wrap_x, wrap_y));
            return;
        }
        let (i0, i1, fx) = axis(x, self.width, wrap_x);
        let (j0, j1, fy) = axis(y, self.height, wrap_y);
        let (p00, p10) = (self.pixel(i0, j0), self.pixel(i1, j0));
        let (p01, p11) = (self.pixel(i0, j1), self.pixel(i1, j1));
        let (w00, w10) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy));
        let (w01, w11) = ((1.0 - fx) * fy, fx * fy);
        for c in 0..self.channels {
            let v = w00 * f64::from(p00[c])
                + w10 * f64::from(p10[c])
                + w01 * f64::from(p01[c])
                + w11 * f64::from(p11[c]);
            out[c] = v as f32;
        }
    }
}

impl ImageView<'_> {
    /// [`ImageView::bilinear`] of a 3-channel image (the common RGB case, with fixed-size
    /// loops), returned by value. Always inlined: hot loops that pass constant wrap modes get
    /// the folding for just those modes.
    #[allow(clippy::inline_always)] // the point: constant wrap modes fold the branches away.
    #[inline(always)]
    pub fn bilinear3(&self, x: f64, y: f64, wrap_x: Wrap, wrap_y: Wrap) -> [f32; 3] {
        debug_assert_eq!(self.channels, 3);
        let (i0, i1, fx) = axis(x, self.width, wrap_x);
        let (j0, j1, fy) = axis(y, self.height, wrap_y);
        let px = |i: usize, j: usize| -> [f32; 3] {
            let o = (j * self.width + i) * 3;
            let p = &self.data[o..o + 3];
            [p[0], p[1], p[2]]
        };
        let (a, b, c, d) = (px(i0, j0), px(i1, j0), px(i0, j1), px(i1, j1));
        let (gx, gy) = (1.0 - fx, 1.0 - fy);
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = gx * f64::from(a[k]) + fx * f64::from(b[k]);
            let bottom = gx * f64::from(c[k]) + fx * f64::from(d[k]);
            out[k] = (gy * top + fy * bottom) as f32;
        }
        out
    }
}

/// The two texels around sample coordinate `x` on an axis of `n` texels, and the weight of
/// the second.
#[allow(clippy::inline_always)] // inside bilinear3, for its constant wrap modes.
#[inline(always)]
fn axis(x: f64, n: usize, wrap: Wrap) -> (usize, usize, f64) {
    // Coordinates beyond ±2⁶² texels are folded to the edge by the clamp below (or wrapped);
    // floor_i64 saturates there, which keeps them finite.
    let k = crate::math::fastmath::floor_i64(x);
    let t = x - k as f64;
    let n = n as i64;
    match wrap {
        Wrap::Clamp => {
            let a = k.clamp(0, n - 1) as usize;
            let b = (k + 1).clamp(0, n - 1) as usize;
            (a, b, t)
        }
        Wrap::Repeat => {
            // Callers pass coordinates within a period of the face almost always: fold with
            // comparisons, and fall back to the modulo only for far-away coordinates.
            let a = if (0..n).contains(&k) {
                k
            } else {
                k.rem_euclid(n)
            };
            let b = if a + 1 == n { 0 } else { a + 1 };
            (a as usize, b as usize, t)
        }
    }
}

impl Image {
    /// A zero image (after the memory guard).
    pub fn zeros(width: usize, height: usize, channels: usize) -> Result<Self> {
        crate::util::limits::check_image("image", width, height, channels)?;
        Ok(Self {
            width,
            height,
            channels,
            data: vec![0.0; width * height * channels],
        })
    }

    /// A borrowed view.
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            channels: self.channels,
            data: &self.data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_coordinates_are_pixel_centres() {
        let data: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let img = ImageView::new(4, 3, 1, &data).unwrap();
        let mut out = [0.0];
        img.bilinear(2.0, 1.0, Wrap::Clamp, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 6.0);
        img.bilinear(2.5, 1.0, Wrap::Clamp, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 6.5);
        img.bilinear(2.0, 1.5, Wrap::Clamp, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 8.0);
    }

    #[test]
    fn wrap_modes_fold_outside_coordinates() {
        let data = [0.0_f32, 1.0, 2.0, 3.0];
        let img = ImageView::new(4, 1, 1, &data).unwrap();
        let mut out = [0.0];
        img.bilinear(3.5, 0.0, Wrap::Repeat, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 1.5); // halfway between texel 3 and texel 0
        img.bilinear(-0.5, 0.0, Wrap::Repeat, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 1.5);
        img.bilinear(3.5, 0.0, Wrap::Clamp, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 3.0);
        img.bilinear(-7.0, 5.0, Wrap::Clamp, Wrap::Clamp, &mut out);
        assert_eq!(out[0], 0.0);
    }

    #[test]
    fn shape_mismatch_is_an_error() {
        assert!(ImageView::new(4, 3, 3, &[0.0; 5]).is_err());
        assert!(ImageView::new(0, 3, 3, &[]).is_err());
    }
}
