//! Building a sphere map from a lat-long panorama (the seed's third route), with k×k
//! stratified samples per texel and a box filter over the texel.
//!
//! A texel's value is the mean over those of its k×k stratified sample points that fall
//! inside the disk, each looked up bilinearly in the panorama (Mitsuba's pixel rule, see
//! [`crate::latlong_mitsuba`]); a texel straddling the rim is averaged over its in-disk part
//! only. Texels wholly outside the disk hold the colour of the back direction (eye -Z): the
//! disk's rim *is* that direction, so this is the continuous extension and bilinear lookups
//! next to the rim do not blend in black.

use crate::error::Result;
use crate::image::{Image, ImageView};
use crate::latlong_mitsuba::latlong_lookup;
use crate::limits::{check_image, check_samples};
use crate::sphere_gl::{in_disk, sphere_dir, texel_uv};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Resamples the lat-long `env` into a `size`×`size` sphere map made for a viewer whose
/// eye→world rotation is `view` (columns: eye x, y, z in world; identity = a camera looking
/// down world -Z with +Y up), with `samples`×`samples` stratified samples per texel.
pub fn latlong_to_spheremap(
    env: &ImageView<'_>,
    size: usize,
    samples: usize,
    view: DMat3,
) -> Result<Image> {
    check_image("sphere map", size, size, env.channels)?;
    check_samples("latlong_to_spheremap", samples)?;
    let ch = env.channels;
    let mut out = Image::zeros(size, size, ch)?;
    let mut back = vec![0.0_f32; ch];
    latlong_lookup(env, (view * DVec3::NEG_Z).to_array(), &mut back);
    let k = samples;
    out.data
        .par_chunks_mut(size * ch)
        .enumerate()
        .for_each(|(j, row)| {
            let mut acc = vec![0.0_f64; ch];
            let mut px = vec![0.0_f32; ch];
            for i in 0..size {
                acc.fill(0.0);
                let mut count = 0usize;
                for b in 0..k {
                    for a in 0..k {
                        let fx = (a as f64 + 0.5) / k as f64;
                        let fy = (b as f64 + 0.5) / k as f64;
                        let uv = texel_uv(i, j, size, fx, fy);
                        if !in_disk(uv) {
                            continue;
                        }
                        let Some(r_eye) = sphere_dir(uv) else {
                            continue;
                        };
                        let r_world = view * DVec3::from(r_eye);
                        latlong_lookup(env, r_world.to_array(), &mut px);
                        for c in 0..ch {
                            acc[c] += f64::from(px[c]);
                        }
                        count += 1;
                    }
                }
                let dst = &mut row[i * ch..(i + 1) * ch];
                if count == 0 {
                    dst.copy_from_slice(&back);
                } else {
                    for c in 0..ch {
                        dst[c] = (acc[c] / count as f64) as f32;
                    }
                }
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::latlong_mitsuba::latlong_dir;
    use crate::sphere_gl::spheremap_lookup;

    /// A smooth environment: value = the direction's x, y, z mapped to [0, 1].
    fn direction_env(w: usize, h: usize) -> Image {
        let mut img = Image::zeros(w, h, 3).unwrap();
        for j in 0..h {
            for i in 0..w {
                let u = (i as f64 + 0.5) / w as f64;
                let v = j as f64 / (h as f64 - 1.0);
                let d = latlong_dir([u, v]).unwrap();
                let o = (j * w + i) * 3;
                for c in 0..3 {
                    img.data[o + c] = (0.5 + 0.5 * d[c]) as f32;
                }
            }
        }
        img
    }

    #[test]
    fn constant_environment_gives_a_constant_map() {
        let env = Image {
            width: 8,
            height: 4,
            channels: 3,
            data: vec![0.25; 96],
        };
        let m = latlong_to_spheremap(&env.view(), 16, 2, DMat3::IDENTITY).unwrap();
        assert!(m.data.iter().all(|&v| v == 0.25));
    }

    #[test]
    fn the_map_shows_each_direction_where_the_gl_formula_says() {
        let env = direction_env(512, 256);
        let m = latlong_to_spheremap(&env.view(), 256, 2, DMat3::IDENTITY).unwrap();
        let mut out = [0.0_f32; 3];
        for d in [
            [0.0, 0.0, 1.0],
            [0.6, 0.0, 0.8],
            [0.0, 0.8, 0.6],
            [-0.48, -0.6, 0.64],
        ] {
            assert!(spheremap_lookup(&m.view(), d, &mut out));
            for c in 0..3 {
                let want = 0.5 + 0.5 * d[c];
                // 5e-3: the value changes by ~1/256 per texel of a 256² map; two resamplings.
                assert!(
                    (f64::from(out[c]) - want).abs() < 5e-3,
                    "{d:?} c{c}: {}",
                    out[c]
                );
            }
        }
    }

    #[test]
    fn a_view_frame_rotates_the_map() {
        let env = direction_env(256, 128);
        // A viewer looking down world +X: eye z (towards viewer) is world -X.
        let view = DMat3::from_cols(DVec3::Z, DVec3::Y, DVec3::NEG_X);
        let m = latlong_to_spheremap(&env.view(), 64, 1, view).unwrap();
        let centre = &m.data[(32 * 64 + 32) * 3..(32 * 64 + 32) * 3 + 3];
        // The map centre shows eye +Z = world -X: channel x ≈ 0. 0.05: a texel off centre.
        assert!(centre[0] < 0.05 && (centre[1] - 0.5).abs() < 0.05);
    }

    #[test]
    fn outside_texels_hold_the_back_direction_and_bad_sizes_fail() {
        let env = direction_env(64, 32);
        let m = latlong_to_spheremap(&env.view(), 16, 1, DMat3::IDENTITY).unwrap();
        // Corner texel: outside the disk, world -Z → channel z ≈ 0.
        assert!(m.data[2] < 0.05);
        assert!(latlong_to_spheremap(&env.view(), 0, 1, DMat3::IDENTITY).is_err());
        assert!(latlong_to_spheremap(&env.view(), 1 << 20, 1, DMat3::IDENTITY).is_err());
        assert!(latlong_to_spheremap(&env.view(), 16, 0, DMat3::IDENTITY).is_err());
    }
}
