//! A rendered frame's buffers: owned ([`Frame`], fresh for each render unless the caller
//! passes its own) or borrowed ([`FrameOut`], what the renderer writes into).

use crate::error::{invalid, Result};
use crate::image::Image;

/// One rendered frame. Per-pixel arrays are row-major, row 0 at the top.
#[derive(Debug)]
pub struct Frame {
    /// H×W×channels colour.
    pub color: Image,
    /// True where the pixel-centre ray hits the object.
    pub mask: Vec<bool>,
    /// Fraction of the pixel's k² rays that hit the object.
    pub coverage: Vec<f32>,
    /// H×W×3 world shading normal at the pixel-centre hit, 0 on a miss.
    pub normals: Vec<f32>,
    /// Distance from the camera origin to the pixel-centre hit, 0 on a miss.
    pub depth: Vec<f32>,
    /// Wall time of the render (validation, per-vertex texgen, every ray), in seconds.
    pub time_s: f64,
}

/// A frame's five outputs, borrowed (lengths as in [`Frame`]): what the renderer writes,
/// every value of it. A caller that renders frame after frame at one size passes the same
/// buffers again ([`super::render_checked_into`]; Python's `render(..., out=...)`) instead of
/// having fresh ones made for each frame ([`Frame::zeros`]).
#[derive(Debug)]
pub struct FrameOut<'a> {
    pub color: &'a mut [f32],
    pub mask: &'a mut [bool],
    pub coverage: &'a mut [f32],
    pub normals: &'a mut [f32],
    pub depth: &'a mut [f32],
}

impl Frame {
    /// A fresh frame of `w`×`h` pixels of `ch` channels, every value zero.
    ///
    /// Fresh allocations, never recycled ones: a pool that kept dropped frames for the next
    /// one was hidden state that handed out old contents. `vec![0; n]` is `calloc`: at these
    /// sizes fresh pages from the kernel, zeroed as the workers first write them, so the fast
    /// path (which writes every value) loses nothing to the zeros themselves; what a fresh
    /// frame costs is the page faults and, when it is dropped, the `munmap`. Measured with
    /// `benchmarks/render_out.py` (a 1024² `spheremap-pixel` frame of the mirror sphere, 512²
    /// map from the courtyard; 15 interleaved rounds, medians of the whole call, 2 vCPUs,
    /// 2026-12-17, four runs): fresh 14.6, 16.6, 18.9, 20.6 ms; into the previous frame's
    /// arrays 8.9, 8.9, 9.2, 9.7 ms (1.6-2.1x faster, and far steadier: fresh calls ranged
    /// 13-50 ms, reused ones 8.4-12 ms). The huge-page hint
    /// ([`crate::math::simd::advise_huge_pages`]) made no difference there (14.6-20.6 ms without
    /// it); it is kept for machines whose kernel honours it. Decision: fresh outputs by
    /// default (no hidden state), and reuse made explicit: a caller that renders frame after
    /// frame passes the previous frame's buffers ([`FrameOut`], [`super::render_checked_into`];
    /// Python's `render(..., out=frame)`).
    pub fn zeros(w: usize, h: usize, ch: usize) -> Result<Self> {
        crate::util::limits::check_image("image", w, h, ch)?;
        let n = w * h;
        Ok(Self {
            color: Image {
                width: w,
                height: h,
                channels: ch,
                data: crate::math::simd::zeroed(n * ch),
            },
            mask: crate::math::simd::zeroed(n),
            coverage: crate::math::simd::zeroed(n),
            normals: crate::math::simd::zeroed(n * 3),
            depth: crate::math::simd::zeroed(n),
            time_s: 0.0,
        })
    }

    /// The frame's buffers, to render into.
    pub fn as_out(&mut self) -> FrameOut<'_> {
        FrameOut {
            color: &mut self.color.data,
            mask: &mut self.mask,
            coverage: &mut self.coverage,
            normals: &mut self.normals,
            depth: &mut self.depth,
        }
    }
}

impl FrameOut<'_> {
    /// Checks the lengths against a `w`×`h` frame of `ch` channels.
    pub(super) fn check(&self, w: usize, h: usize, ch: usize) -> Result<()> {
        let n = w * h;
        for (name, got, want) in [
            ("color", self.color.len(), n * ch),
            ("mask", self.mask.len(), n),
            ("coverage", self.coverage.len(), n),
            ("normals", self.normals.len(), n * 3),
            ("depth", self.depth.len(), n),
        ] {
            if got != want {
                return Err(invalid!(
                    "render output {name} has {got} values, a {w}x{h} frame of {ch} channel(s) \
                     needs {want}"
                ));
            }
        }
        Ok(())
    }
}
