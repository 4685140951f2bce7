//! Tests of the reflection renderer ([`super`]). Mesh paths use a brute-force [`Shape`] over a
//! small hand-built mesh (test-only; the crate's BVH is tested on its own).

use super::*;
use crate::envmap::convert::resample::latlong_to_spheremap;
use crate::envmap::param::sphere_gl::texel_uv;
use crate::image::Image;

/// Every triangle of a mesh, intersected one by one (Möller–Trumbore in f64).
struct BruteMesh<'a>(&'a Mesh);

impl Shape for BruteMesh<'_> {
    fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let m = self.0;
        let p = |i: u32| DVec3::from(m.positions[i as usize].map(f64::from));
        let n = |i: u32| DVec3::from(m.normals[i as usize].map(f64::from));
        let mut best: Option<Hit> = None;
        for (k, t) in m.triangles.iter().enumerate() {
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let (e1, e2) = (b - a, c - a);
            let q = d.cross(e2);
            let det = e1.dot(q);
            if det.abs() < 1e-300 {
                continue;
            }
            let s = o - a;
            let b1 = s.dot(q) / det;
            let r = s.cross(e1);
            let b2 = d.dot(r) / det;
            let tt = e2.dot(r) / det;
            let lim = best.map_or(t_max, |h| h.t);
            if b1 < 0.0 || b2 < 0.0 || b1 + b2 > 1.0 || !(tt > t_min && tt < lim) {
                continue;
            }
            let nn = ((1.0 - b1 - b2) * n(t[0]) + b1 * n(t[1]) + b2 * n(t[2])).normalize();
            best = Some(Hit {
                t: tt,
                position: o + tt * d,
                normal: nn,
                prim: k as u32,
                bary: [b1, b2],
            });
        }
        best
    }
}

/// A UV sphere of radius 1 at the origin, `rings` × `segments`, normals = positions.
fn uv_sphere(rings: u32, segments: u32) -> Mesh {
    let mut p = Vec::new();
    for r in 0..=rings {
        let th = std::f64::consts::PI * f64::from(r) / f64::from(rings);
        for s in 0..segments {
            let ph = std::f64::consts::TAU * f64::from(s) / f64::from(segments);
            p.push([
                (th.sin() * ph.cos()) as f32,
                th.cos() as f32,
                (-th.sin() * ph.sin()) as f32,
            ]);
        }
    }
    let mut t = Vec::new();
    for r in 0..rings {
        for s in 0..segments {
            let (a, b) = (r * segments + s, r * segments + (s + 1) % segments);
            let (c, d) = (a + segments, b + segments);
            t.push([a, c, b]);
            t.push([b, c, d]);
        }
    }
    let n = p.clone();
    Mesh::new(p, Some(n), t).unwrap().0
}

fn octahedron() -> Mesh {
    let p = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let t = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    let n = p.clone();
    Mesh::new(p, Some(n), t).unwrap().0
}

/// A lat-long image whose value is the direction, `0.5 + 0.5 d` per channel (smooth).
fn direction_env(w: usize, h: usize) -> Image {
    let mut img = Image::zeros(w, h, 3).unwrap();
    for j in 0..h {
        for i in 0..w {
            let u = (i as f64 + 0.5) / w as f64;
            let v = j as f64 / (h as f64 - 1.0);
            let d = crate::envmap::param::latlong_mitsuba::latlong_dir([u, v]).unwrap();
            for c in 0..3 {
                img.data[(j * w + i) * 3 + c] = (0.5 + 0.5 * d[c]) as f32;
            }
        }
    }
    img
}

fn constant(w: usize, h: usize, v: f32) -> Image {
    Image {
        width: w,
        height: h,
        channels: 3,
        data: vec![v; w * h * 3],
    }
}

fn cam(origin: [f64; 3], fov: f64, w: usize, h: usize) -> Camera {
    Camera::look_at(origin, [0.0; 3], [0.0, 1.0, 0.0], fov, w, h).unwrap()
}

const UNIT: Sphere = Sphere {
    center: DVec3::ZERO,
    radius: 1.0,
};

#[allow(clippy::unnecessary_wraps)] // the Option is what render() takes
fn with_map(map: &Image, view: Option<DMat3>) -> Option<SphereMapInput<'_>> {
    Some(SphereMapInput {
        map: map.view(),
        view,
        texgen: Texgen::Stable,
    })
}

/// GL_SPHERE_MAP at one vertex, written out literally from the GL specification (f64).
fn gl_texgen_literal(c: &Camera, p: [f32; 3], n: [f32; 3]) -> [f64; 2] {
    let m = c.frame().transpose();
    let e = m * (DVec3::from(p.map(f64::from)) - c.origin);
    let u = e.normalize();
    let n = (m * DVec3::from(n.map(f64::from))).normalize(); // GL_NORMALIZE
    let r = u - 2.0 * n * n.dot(u);
    let mm = 2.0 * (r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0)).sqrt();
    [r.x / mm + 0.5, r.y / mm + 0.5]
}

/// An N×N "map" whose texel (row j, col i) holds its own (u, v): bilinear lookups of it return
/// the (u, v) they were made at (a linear function is reproduced exactly), inside the clamp band.
fn uv_map(n: usize) -> Image {
    let mut m = Image::zeros(n, n, 3).unwrap();
    for j in 0..n {
        for i in 0..n {
            let [u, v] = texel_uv(i, j, n, 0.5, 0.5);
            m.data[(j * n + i) * 3] = u as f32;
            m.data[(j * n + i) * 3 + 1] = v as f32;
        }
    }
    m
}

#[test]
fn per_vertex_texcoords_are_the_gl_formula_at_each_vertex_and_blend_barycentrically() {
    let mesh = uv_sphere(8, 12);
    let c = Camera::look_at(
        [1.5, 1.0, 3.0],
        [0.1, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        50.0,
        48,
        40,
    )
    .unwrap();
    let uv = vertex_texcoords(&c, &mesh, Texgen::Stable).unwrap();
    for (k, (p, n)) in mesh.positions.iter().zip(&mesh.normals).enumerate() {
        let want = gl_texgen_literal(&c, *p, *n);
        // 1e-12: the same formula in f64, sphere_uv's scale-invariant form vs the literal one.
        assert!(
            (uv[k][0] - want[0]).abs() < 1e-12 && (uv[k][1] - want[1]).abs() < 1e-12,
            "vertex {k}: {:?} vs {want:?}",
            uv[k]
        );
    }
    let n = 256;
    let map = uv_map(n);
    let env = constant(8, 4, 0.0);
    let shape = BruteMesh(&mesh);
    let obj = Object {
        shape: &shape,
        mesh: Some(&mesh),
    };
    let f = render(
        &env.view(),
        &c,
        obj,
        Method::SpheremapVertex,
        with_map(&map, None),
        1,
    )
    .unwrap();
    let mut checked = 0;
    for j in 0..c.height {
        for i in 0..c.width {
            let d = c.ray_dir(i, j, 0.5, 0.5);
            let Some(h) = shape.intersect(c.origin, d, 0.0, f64::INFINITY) else {
                assert!(!f.mask[j * c.width + i]);
                continue;
            };
            let t = mesh.triangles[h.prim as usize];
            let lit = t.map(|v| {
                gl_texgen_literal(&c, mesh.positions[v as usize], mesh.normals[v as usize])
            });
            let [b1, b2] = h.bary;
            let b0 = 1.0 - b1 - b2;
            let want = [0, 1].map(|a| b0 * lit[0][a] + b1 * lit[1][a] + b2 * lit[2][a]);
            let lo = 1.0 / n as f64;
            if want.iter().any(|&x| x < lo || x > 1.0 - lo) {
                continue; // in the clamp band the uv map is not linear
            }
            let got = &f.color.data[(j * c.width + i) * 3..][..2];
            for a in 0..2 {
                // 1e-6: the map stores (u, v) in f32 (half-ulp 3e-8 at 0.5) and the bilinear
                // result is rounded to f32 once; 1e-6 leaves room for neither to grow.
                assert!(
                    (f64::from(got[a]) - want[a]).abs() < 1e-6,
                    "pixel ({j}, {i}) axis {a}: {} vs {}",
                    got[a],
                    want[a]
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 300, "only {checked} pixels checked");
}

/// Mean absolute colour error of a sphere-map render against `exact` over the hit pixels
/// whose eye-space R is at least 60° from the map's back direction (the rim, where a sphere
/// map compresses a whole hemisphere into a thin ring).
fn mean_err_vs_exact(size: usize) -> f64 {
    let env = direction_env(512, 256);
    let c = Camera::look_at([2.0, 1.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 35.0, 96, 96).unwrap();
    let ex = render_sphere(&env.view(), &c, &UNIT, Method::Exact, None, 1).unwrap();
    let map = latlong_to_spheremap(&env.view(), size, 1, c.frame()).unwrap();
    let px = render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapPixel,
        with_map(&map, None),
        1,
    )
    .unwrap();
    let to_eye = c.frame().transpose();
    let (mut sum, mut cnt) = (0.0, 0usize);
    for p in 0..c.width * c.height {
        if !ex.mask[p] {
            continue;
        }
        let (j, i) = (p / c.width, p % c.width);
        let d = c.ray_dir(i, j, 0.5, 0.5);
        let n = DVec3::from_slice(
            &ex.normals[3 * p..3 * p + 3]
                .iter()
                .map(|&x| f64::from(x))
                .collect::<Vec<_>>(),
        );
        let r = to_eye * DVec3::from(reflect(d.to_array(), n.normalize().to_array()));
        if r.z < -0.5 {
            continue;
        }
        for k in 0..3 {
            sum += f64::from((ex.color.data[3 * p + k] - px.color.data[3 * p + k]).abs());
        }
        cnt += 3;
    }
    assert!(cnt > 3000);
    sum / cnt as f64
}

#[test]
fn spheremap_pixel_approaches_exact_as_the_exact_map_grows() {
    let (coarse, fine) = (mean_err_vs_exact(64), mean_err_vs_exact(1024));
    // Bilinear reconstruction of the map is second order in its texel size: 16x finer should
    // shrink the error ~256x (measured: 230x); 64x leaves room for the env's own texel kinks.
    assert!(fine * 64.0 < coarse, "coarse {coarse:.3e}, fine {fine:.3e}");
    // 1e-5 of a [0, 1] colour range: the coarse error / 256 (~1e-6) with a 10x margin.
    assert!(fine < 1e-5, "fine {fine:.3e}");
}

#[test]
fn stale_with_the_maps_own_view_equals_pixel_bit_for_bit() {
    let env = direction_env(64, 32);
    let map = latlong_to_spheremap(&env.view(), 64, 1, DMat3::IDENTITY).unwrap();
    // A camera on +Z looking at the origin: its frame is the identity.
    let c = cam([0.0, 0.0, 4.0], 40.0, 40, 30);
    let run = |m, v| render_sphere(&env.view(), &c, &UNIT, m, with_map(&map, v), 1).unwrap();
    let px = run(Method::SpheremapPixel, None);
    let st = run(Method::SpheremapStale, Some(DMat3::IDENTITY));
    assert_eq!(px.color, st.color);
    // Any camera: stale with the camera's own frame is pixel.
    let c = Camera::look_at([1.0, 2.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 40, 30).unwrap();
    let run = |m, v| render_sphere(&env.view(), &c, &UNIT, m, with_map(&map, v), 1).unwrap();
    assert_eq!(
        run(Method::SpheremapPixel, None).color,
        run(Method::SpheremapStale, Some(c.frame())).color
    );
}

#[test]
fn eyelocked_shows_the_environment_rotated_by_the_maps_view() {
    let env = direction_env(1024, 512);
    // The map was made for a camera on +X; we look from +Z-ish.
    let other = cam([4.0, 0.0, 0.0], 40.0, 1, 1).frame();
    let map = latlong_to_spheremap(&env.view(), 1024, 1, other).unwrap();
    let c = Camera::look_at([0.5, 1.0, 4.0], [0.0; 3], [0.0, 1.0, 0.0], 35.0, 64, 64).unwrap();
    let f = render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapEyelocked,
        with_map(&map, Some(other)),
        1,
    )
    .unwrap();
    let (fr, rot) = (c.frame(), other * c.frame().transpose());
    let (mut worst, mut worst_unrotated, mut n) = (0.0_f64, 0.0_f64, 0);
    for p in 0..c.width * c.height {
        if !f.mask[p] {
            continue;
        }
        let (j, i) = (p / c.width, p % c.width);
        let d = c.ray_dir(i, j, 0.5, 0.5);
        let hit = UNIT.intersect(c.origin, d, 0.0, f64::INFINITY).unwrap();
        let r = DVec3::from(reflect(d.to_array(), hit.normal.to_array()));
        if (fr.transpose() * r).z < -0.5 {
            continue; // near the map's rim (see mean_err_vs_exact)
        }
        let want = rot * r;
        for k in 0..3 {
            let got = f64::from(f.color.data[3 * p + k]);
            worst = worst.max((got - (0.5 + 0.5 * want[k])).abs());
            worst_unrotated = worst_unrotated.max((got - (0.5 + 0.5 * r[k])).abs());
        }
        n += 1;
    }
    assert!(n > 1000);
    // 3e-5: the colour is linear in d, so only interpolation curvature errs: |f''| h²/8 with
    // |f''| <= 0.5 per rad², for the env's 1024-wide texels (h = 6.1e-3 rad: 2.3e-6) and for
    // the 1024² map's texels, widest at the 60° cut (h = (2/N)·2/cos 60° = 7.8e-3 rad: 3.8e-6);
    // three such interpolations (env -> map texel, map -> pixel, env itself) stay below 1e-5,
    // 3x margin. (Measured: 7.6e-6.)
    assert!(
        worst < 3e-5,
        "eyelocked vs the rotated environment: {worst:.3e}"
    );
    // And the rotation is really there: a 90° turn moves colours by a large fraction of 1.
    assert!(worst_unrotated > 0.3, "{worst_unrotated}");
}

#[test]
fn a_constant_environment_renders_constant_with_every_method() {
    let env = constant(16, 8, 0.25);
    let map = constant(32, 32, 0.25);
    let c = Camera::look_at([1.0, 1.5, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 45.0, 24, 20).unwrap();
    let frame = Some(c.frame());
    for k in [1, 3] {
        for (m, v) in [
            (Method::Exact, None),
            (Method::SpheremapPixel, None),
            (Method::SpheremapStale, frame),
            (Method::SpheremapEyelocked, None),
        ] {
            let map = if m == Method::Exact {
                None
            } else {
                with_map(&map, v)
            };
            let f = render_sphere(&env.view(), &c, &UNIT, m, map, k).unwrap();
            assert!(f.color.data.iter().all(|&x| x == 0.25), "{m} k={k}");
            assert!(f.mask.iter().any(|&x| x) && f.mask.iter().any(|&x| !x));
        }
        let mesh = octahedron();
        let shape = BruteMesh(&mesh);
        let obj = Object {
            shape: &shape,
            mesh: Some(&mesh),
        };
        for m in [Method::SpheremapVertex, Method::SpheremapPixel] {
            let f = render(&env.view(), &c, obj, m, with_map(&map, None), k).unwrap();
            assert!(f.color.data.iter().all(|&x| x == 0.25), "{m} k={k} mesh");
        }
    }
}

#[test]
fn one_sample_is_the_pixel_centre_and_k_samples_average_the_finer_grid() {
    let env = direction_env(128, 64);
    let (w, h) = (20, 16);
    let c1 = cam([1.0, 0.5, 3.0], 50.0, w, h);
    let f1 = render_sphere(&env.view(), &c1, &UNIT, Method::Exact, None, 1).unwrap();
    for j in 0..h {
        for i in 0..w {
            let d = c1.ray_dir(i, j, 0.5, 0.5);
            let mut want = [0.0_f32; 3];
            match UNIT.intersect(c1.origin, d, 0.0, f64::INFINITY) {
                None => assert!(latlong_lookup(&env.view(), d.to_array(), &mut want)),
                Some(hit) => {
                    let r = reflect(d.to_array(), hit.normal.to_array());
                    assert!(latlong_lookup(&env.view(), r, &mut want));
                    // Distance along the unit ray, in f32.
                    assert_eq!(f1.depth[j * w + i], hit.t as f32);
                }
            }
            assert_eq!(&f1.color.data[(j * w + i) * 3..][..3], &want);
        }
    }
    // k = 2 over W×H samples exactly the pixel centres of a 2W×2H film.
    let k = 2;
    let fk = render_sphere(&env.view(), &c1, &UNIT, Method::Exact, None, k).unwrap();
    let cf = cam([1.0, 0.5, 3.0], 50.0, k * w, k * h);
    let ff = render_sphere(&env.view(), &cf, &UNIT, Method::Exact, None, 1).unwrap();
    for j in 0..h {
        for i in 0..w {
            let mut cov = 0.0;
            for ch in 0..3 {
                let mut s = 0.0_f64;
                for b in 0..k {
                    for a in 0..k {
                        let q = (k * j + b) * k * w + k * i + a;
                        s += f64::from(ff.color.data[q * 3 + ch]);
                        if ch == 0 {
                            cov += f64::from(u8::from(ff.mask[q]));
                        }
                    }
                }
                let got = f64::from(fk.color.data[(j * w + i) * 3 + ch]);
                // 1e-6: the two films compute the same sub-pixel positions in a different
                // order ((i + f/k)/W vs (k i + f)/(kW)), one or two ulps of a direction, and
                // round the average to f32 (3e-8); a silhouette flip would be ~0.1 or more.
                assert!(
                    (got - s / 4.0).abs() < 1e-6,
                    "({j}, {i}) ch {ch}: {got} vs {}",
                    s / 4.0
                );
            }
            assert_eq!(f64::from(fk.coverage[j * w + i]), cov / 4.0);
        }
    }
    assert!(
        fk.coverage.iter().any(|&x| x > 0.0 && x < 1.0),
        "no partial pixels"
    );
}

#[test]
#[allow(clippy::too_many_lines)] // one case per bad input, as rustfmt spreads them
fn bad_inputs_are_errors_naming_the_problem() {
    let env = constant(16, 8, 0.5);
    let map = constant(16, 16, 0.5);
    let c = cam([0.0, 0.0, 4.0], 40.0, 8, 8);
    let err = |r: Result<Frame>| r.unwrap_err().to_string();
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapVertex,
        with_map(&map, None),
        1,
    ));
    assert!(e.contains("mesh vertices"), "{e}");
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapPixel,
        None,
        1,
    ));
    assert!(e.contains("needs a sphere map"), "{e}");
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::Exact,
        with_map(&map, None),
        1,
    ));
    assert!(e.contains("reads no sphere map"), "{e}");
    let rect = constant(16, 8, 0.5);
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapPixel,
        with_map(&rect, None),
        1,
    ));
    assert!(e.contains("square"), "{e}");
    let one = Image {
        width: 16,
        height: 16,
        channels: 1,
        data: vec![0.5; 256],
    };
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapPixel,
        with_map(&one, None),
        1,
    ));
    assert!(e.contains("channels"), "{e}");
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapStale,
        with_map(&map, None),
        1,
    ));
    assert!(e.contains("needs the view"), "{e}");
    let turned = cam([4.0, 0.0, 0.0], 40.0, 1, 1).frame();
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapPixel,
        with_map(&map, Some(turned)),
        1,
    ));
    assert!(e.contains("spheremap-stale"), "{e}");
    let e = err(render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::Exact,
        None,
        0,
    ));
    assert!(e.contains("samples"), "{e}");
    let inside = Sphere {
        center: DVec3::new(0.0, 0.0, 4.0),
        radius: 1.0,
    };
    let e = err(render_sphere(
        &env.view(),
        &c,
        &inside,
        Method::Exact,
        None,
        1,
    ));
    assert!(e.contains("inside"), "{e}");
    let mut nan = constant(16, 8, 0.5);
    nan.data[3 * 17 + 1] = f32::NAN;
    let e = err(render_sphere(
        &nan.view(),
        &c,
        &UNIT,
        Method::Exact,
        None,
        1,
    ));
    assert!(e.contains("(row 1, col 1)"), "{e}");
}

#[test]
fn the_mirror_sphere_api_is_exact_and_stale_of_this_renderer() {
    use crate::render::mirror_sphere::{render_mirror_sphere, Shading};
    let env = direction_env(64, 32);
    let map = latlong_to_spheremap(&env.view(), 64, 1, DMat3::IDENTITY).unwrap();
    let c = Camera::look_at([1.0, 2.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 24, 20).unwrap();
    let a = render_mirror_sphere(&env.view(), &c, &UNIT, Shading::Exact).unwrap();
    let b = render_sphere(&env.view(), &c, &UNIT, Method::Exact, None, 1).unwrap();
    assert_eq!((a.image, a.mask), (b.color, b.mask));
    let sh = Shading::SphereMap {
        map: map.view(),
        view: DMat3::IDENTITY,
    };
    let a = render_mirror_sphere(&env.view(), &c, &UNIT, sh).unwrap();
    let b = render_sphere(
        &env.view(),
        &c,
        &UNIT,
        Method::SpheremapStale,
        with_map(&map, Some(DMat3::IDENTITY)),
        1,
    )
    .unwrap();
    assert_eq!(a.image, b.color);
}

#[test]
fn per_vertex_texcoords_are_the_gl_formula_on_every_generated_mesh() {
    let c = Camera::look_at(
        [0.8, 1.4, 3.2],
        [0.0, -0.1, 0.0],
        [0.0, 1.0, 0.0],
        60.0,
        32,
        24,
    )
    .unwrap();
    for kind in crate::geometry::mesh::gen::KINDS {
        let (mesh, _) = crate::geometry::mesh::gen::generate(kind, &[]).unwrap();
        let uv = vertex_texcoords(&c, &mesh, Texgen::Stable).unwrap();
        assert_eq!(uv.len(), mesh.positions.len());
        for (k, (p, n)) in mesh.positions.iter().zip(&mesh.normals).enumerate() {
            let want = gl_texgen_literal(&c, *p, *n);
            // 1e-12: the same formula in f64 (as in the hand-built sphere test above).
            assert!(
                (uv[k][0] - want[0]).abs() < 1e-12 && (uv[k][1] - want[1]).abs() < 1e-12,
                "{kind} vertex {k}: {:?} vs {want:?}",
                uv[k]
            );
        }
    }
}

/// A shape, its mesh, a method and the view of its map.
type Case<'a> = (&'a dyn Shape, Option<&'a Mesh>, Method, Option<DMat3>);

/// The pixel-centre row path (hoisted directions, batched lat-long lookups) gives every
/// output exactly as the per-pixel [`Shader::shade`] with [`Camera::ray_dir`] does, for every
/// method, on the analytic sphere and on a mesh, with misses and hits in every row.
#[test]
fn centre_rows_equal_per_pixel_shading_bit_for_bit() {
    let env = direction_env(64, 32);
    let c = Camera::look_at([0.7, 0.9, 2.6], [0.0; 3], [0.0, 1.0, 0.0], 60.0, 33, 27).unwrap();
    let map = latlong_to_spheremap(&env.view(), 48, 1, c.frame()).unwrap();
    let other = cam([2.0, 0.5, 1.0], 40.0, 8, 8).frame();
    let mesh = octahedron();
    let brute = BruteMesh(&mesh);
    let cases: [Case<'_>; 6] = [
        (&UNIT, None, Method::Exact, None),
        (&UNIT, None, Method::SpheremapPixel, None),
        (&UNIT, None, Method::SpheremapStale, Some(other)),
        (&UNIT, None, Method::SpheremapEyelocked, Some(other)),
        (&brute, Some(&mesh), Method::SpheremapVertex, None),
        (&brute, Some(&mesh), Method::Exact, None),
    ];
    for (shape, mesh, m, view) in cases {
        let input = (m != Method::Exact).then(|| SphereMapInput {
            map: map.view(),
            view,
            texgen: Texgen::Stable,
        });
        let f = render(&env.view(), &c, Object { shape, mesh }, m, input, 1).unwrap();
        let sh = shader(&env.view(), &c, shape, mesh, m, input, 1, false).unwrap();
        let (mut hits, mut misses) = (0, 0);
        for j in 0..c.height {
            for i in 0..c.width {
                let p = j * c.width + i;
                let d = c.ray_dir(i, j, 0.5, 0.5);
                let h = shape.intersect(c.origin, d, 0.0, f64::INFINITY);
                let mut want = [0.0_f32; 3];
                assert!(sh.shade(d, h.as_ref(), &mut want));
                assert_eq!(&f.color.data[p * 3..][..3], &want, "{m} ({j}, {i})");
                assert_eq!(f.mask[p], h.is_some());
                assert_eq!(f.coverage[p], if h.is_some() { 1.0 } else { 0.0 });
                let (n, t) = h.map_or(([0.0; 3], 0.0), |h| {
                    (h.normal.as_vec3().to_array(), h.t as f32)
                });
                assert_eq!(&f.normals[p * 3..][..3], &n);
                assert_eq!(f.depth[p], t);
                if h.is_some() {
                    hits += 1;
                } else {
                    misses += 1;
                }
            }
        }
        assert!(
            hits > 50 && misses > 50,
            "{m}: {hits} hits, {misses} misses"
        );
    }
}

/// Every output of a frame, as bits (so that -0.0 and 0.0 differ), concatenated: colour,
/// mask, coverage, normals, depth.
fn frame_bits(f: &Frame) -> Vec<u32> {
    let b = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut all = b(&f.color.data);
    all.extend(f.mask.iter().map(|&m| u32::from(m)));
    all.extend(b(&f.coverage));
    all.extend(b(&f.normals));
    all.extend(b(&f.depth));
    all
}

/// The sphere fast path ([`kernels`]), compiled for every instruction set this CPU runs,
/// gives every output bit for bit as the general path (`centre_row`), for the three
/// sphere-map methods: cameras near and far (whole rows on the sphere, a small disk, the disk
/// cut by the frame), an off-centre sphere of another radius, a view straight down onto
/// the lat-long pole and one across its seam, non-square frames, RGB and one-channel images.
#[test]
fn fast_sphere_rows_equal_the_general_path_bit_for_bit() {
    let rgb = direction_env(96, 48);
    let grey = {
        let d: Vec<f32> = rgb
            .data
            .chunks_exact(3)
            .map(|p| p[0] * 0.7 + p[2])
            .collect();
        Image {
            width: rgb.width,
            height: rgb.height,
            channels: 1,
            data: d,
        }
    };
    let off = Sphere {
        center: DVec3::new(0.3, -0.2, 0.1),
        radius: 0.7,
    };
    let look = |o: [f64; 3], t: [f64; 3], up: [f64; 3], fov, w, h| {
        Camera::look_at(o, t, up, fov, w, h).unwrap()
    };
    let cams = [
        look([0.0, 0.3, 3.2], [0.0; 3], [0.0, 1.0, 0.0], 45.0, 64, 64),
        look([0.4, 0.2, 1.3], [0.0; 3], [0.0, 1.0, 0.0], 70.0, 41, 37),
        look([9.0, -4.0, 12.0], [0.0; 3], [0.0, 1.0, 0.0], 20.0, 50, 30),
        look(
            [0.2, 1.6, 0.7],
            [0.6, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            60.0,
            33,
            48,
        ),
        look([0.0, 3.0, 0.0], [0.0; 3], [0.0, 0.0, -1.0], 50.0, 40, 40),
        look([0.0, 0.0, -3.0], [0.0; 3], [0.0, 1.0, 0.0], 90.0, 64, 20),
    ];
    let levels = crate::math::simd::Level::available();
    let mut fast_hits = 0usize;
    for env in [&rgb, &grey] {
        for (ci, c) in cams.iter().enumerate() {
            let map = latlong_to_spheremap(&env.view(), 40, 1, c.frame()).unwrap();
            let other = cam([2.0, 0.5, 1.0], 40.0, 8, 8).frame();
            let methods = [
                (Method::SpheremapPixel, None, Texgen::Stable),
                (Method::SpheremapPixel, None, Texgen::Gl),
                (Method::SpheremapStale, Some(other), Texgen::Stable),
                (Method::SpheremapEyelocked, Some(other), Texgen::Stable),
            ];
            for sphere in [&UNIT, &off] {
                if sphere.check_outside(c.origin).is_err() {
                    continue;
                }
                for ((m, view, texgen), k) in
                    methods.iter().flat_map(|&x| (1..=3).map(move |k| (x, k)))
                {
                    let input = Some(SphereMapInput {
                        map: map.view(),
                        view,
                        texgen,
                    });
                    let go = |fast| {
                        let t = Target::Fresh;
                        fresh(render_with(
                            &env.view(),
                            c,
                            sphere,
                            None,
                            m,
                            input,
                            k,
                            fast,
                            false,
                            t,
                        ))
                        .unwrap()
                    };
                    let want = go(None);
                    fast_hits += want.mask.iter().filter(|&&h| h).count();
                    for &level in &levels {
                        let got = go(Some(level));
                        assert!(
                            frame_bits(&got) == frame_bits(&want),
                            "{m} {texgen} camera {ci} {level:?} k={k} channels {}",
                            env.channels
                        );
                    }
                }
            }
        }
    }
    assert!(fast_hits > 10_000, "{fast_hits} hits in all");
}

/// The pre-checked entry points render the same frame as the checking ones, and the check
/// refuses a non-finite value with its index.
#[test]
fn checked_inputs_render_the_same_frame() {
    let env = direction_env(64, 32);
    let c = cam([0.5, 0.4, 3.0], 45.0, 40, 30);
    let map = latlong_to_spheremap(&env.view(), 32, 1, c.frame()).unwrap();
    let fe = FiniteImage::check(env.view()).unwrap();
    let fm = FiniteSphereMap {
        map: FiniteImage::check(map.view()).unwrap(),
        view: None,
        texgen: Texgen::Stable,
    };
    for (m, input, finite) in [
        (Method::Exact, None, None),
        (Method::SpheremapPixel, with_map(&map, None), Some(fm)),
    ] {
        let want = render_sphere(&env.view(), &c, &UNIT, m, input, 2).unwrap();
        let got = render_sphere_checked(fe, &c, &UNIT, m, finite, 2).unwrap();
        assert!(frame_bits(&got) == frame_bits(&want), "{m}");
        let object = Object {
            shape: &UNIT,
            mesh: None,
        };
        let got = render_checked(fe, &c, object, m, finite, 2).unwrap();
        assert!(frame_bits(&got) == frame_bits(&want), "{m}");
    }
    let mut bad = env.clone();
    bad.data[100] = f32::NAN;
    assert_eq!(FiniteImage::check(bad.view()).unwrap_err(), 100);
}

/// Rendering into the caller's buffers, full of old values (NaN colours, true masks), gives
/// the fresh frame bit for bit on the fast path and on the general one (one sample and k×k,
/// with and without a map); buffers of the wrong length are refused.
#[test]
fn frames_rendered_into_dirty_buffers_equal_fresh_ones_bit_for_bit() {
    let env = direction_env(64, 32);
    let c = cam([0.5, 0.4, 3.0], 45.0, 40, 30);
    let map = latlong_to_spheremap(&env.view(), 32, 1, c.frame()).unwrap();
    let fe = FiniteImage::check(env.view()).unwrap();
    let fm = FiniteSphereMap {
        map: FiniteImage::check(map.view()).unwrap(),
        view: None,
        texgen: Texgen::Stable,
    };
    let object = Object {
        shape: &UNIT,
        mesh: None,
    };
    let mut dirty = Frame::zeros(40, 30, 3).unwrap();
    for (m, finite, k) in [
        (Method::SpheremapPixel, Some(fm), 1), // the fast path
        (Method::SpheremapPixel, Some(fm), 2),
        (Method::Exact, None, 1),
        (Method::Exact, None, 3),
    ] {
        let want = render_sphere_checked(fe, &c, &UNIT, m, finite, k).unwrap();
        for into_object in [false, true] {
            dirty.color.data.fill(f32::NAN);
            dirty.mask.fill(true);
            for v in [&mut dirty.coverage, &mut dirty.normals, &mut dirty.depth] {
                v.fill(f32::NAN);
            }
            let out = dirty.as_out();
            let t = if into_object {
                render_checked_into(fe, &c, object, m, finite, k, out).unwrap()
            } else {
                render_sphere_checked_into(fe, &c, &UNIT, m, finite, k, out).unwrap()
            };
            assert!(t >= 0.0);
            dirty.time_s = want.time_s;
            assert!(frame_bits(&dirty) == frame_bits(&want), "{m} k={k}");
        }
    }
    let mut small = Frame::zeros(40, 29, 3).unwrap();
    let e = render_sphere_checked_into(fe, &c, &UNIT, Method::Exact, None, 1, small.as_out());
    assert!(matches!(e, Err(crate::Error::Invalid(msg)) if msg.contains("color has 3480 values")));
}

/// `texgen = gl` per pixel: each hit's (u, v) is GL's float32 arithmetic ([`texgen_gl`]) on
/// its eye-space position `Fᵀ (t V)` and normal `Fᵀ N` rounded to float32, read back through
/// a map whose texels hold their own (u, v); within ~1e-5 of the stable texgen away from
/// the rim (both are the same formula), and refused for the methods that rotate R.
#[test]
fn gl_texgen_per_pixel_is_gls_arithmetic_on_the_hit() {
    let c = cam([0.3, 0.5, 3.5], 45.0, 48, 40);
    let n = 256;
    let map = uv_map(n);
    let env = constant(8, 4, 0.0);
    let input = |texgen| {
        Some(SphereMapInput {
            map: map.view(),
            view: None,
            texgen,
        })
    };
    let m = Method::SpheremapPixel;
    let gl = render_sphere(&env.view(), &c, &UNIT, m, input(Texgen::Gl), 1).unwrap();
    let stable = render_sphere(&env.view(), &c, &UNIT, m, input(Texgen::Stable), 1).unwrap();
    let to_eye = c.frame().transpose();
    let mut checked = 0;
    for j in 0..c.height {
        for i in 0..c.width {
            let d = c.ray_dir(i, j, 0.5, 0.5);
            let Some(h) = UNIT.intersect(c.origin, d, 0.0, f64::INFINITY) else {
                continue;
            };
            let p = (to_eye * (h.position - c.origin)).as_vec3().to_array();
            let nn = (to_eye * h.normal).as_vec3().to_array();
            let want = texgen_gl(p, nn).unwrap();
            let lo = 1.0 / n as f32;
            if want.iter().any(|&x| x < lo || x > 1.0 - lo) {
                continue; // in the clamp band the uv map is not linear
            }
            let k = (j * c.width + i) * 3;
            for a in 0..2 {
                // 1e-6: the map's f32 texels and one f32 rounding of the bilinear result;
                // the position `t V` against `p - origin` differs by ~1e-16 relative.
                assert!((gl.color.data[k + a] - want[a]).abs() < 1e-6, "({j}, {i})");
                // The same formula in another precision: 1e-5 (u/δ at δ > 0.01 rad).
                assert!((gl.color.data[k + a] - stable.color.data[k + a]).abs() < 1e-5);
            }
            checked += 1;
        }
    }
    assert!(checked > 500, "{checked}");
    let other = cam([2.0, 0.5, 1.0], 40.0, 8, 8).frame();
    let stale = Some(SphereMapInput {
        map: map.view(),
        view: Some(other),
        texgen: Texgen::Gl,
    });
    let e = render_sphere(&env.view(), &c, &UNIT, Method::SpheremapStale, stale, 1).unwrap_err();
    assert!(e.to_string().contains("takes texgen stable"), "{e}");
}

/// `texgen = gl` per vertex: GL's float32 arithmetic on the f32 eye-space vertex and normal;
/// a vertex whose reflection is exactly -Z (GL computes 0/0 there) is an error naming it.
#[test]
fn gl_texgen_per_vertex_is_gls_arithmetic_on_the_vertex() {
    let mesh = uv_sphere(8, 12);
    let c = cam([1.5, 1.0, 3.0], 50.0, 48, 40);
    let uv = vertex_texcoords(&c, &mesh, Texgen::Gl).unwrap();
    let to_eye = c.frame().transpose();
    for (k, (p, n)) in mesh.positions.iter().zip(&mesh.normals).enumerate() {
        let e = (to_eye * (DVec3::from(p.map(f64::from)) - c.origin)).as_vec3();
        let nn = (to_eye * DVec3::from(n.map(f64::from))).as_vec3();
        let want = texgen_gl(e.to_array(), nn.to_array()).unwrap();
        assert_eq!(uv[k], want.map(f64::from), "vertex {k}");
    }
    // V = -Z, N = +X: R = -Z exactly.
    let m = Mesh::new(
        vec![[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        Some(vec![[1.0, 0.0, 0.0]; 3]),
        vec![[0, 1, 2]],
    )
    .unwrap()
    .0;
    let straight = Camera::look_at([0.0, 0.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 8, 8).unwrap();
    let e = vertex_texcoords(&straight, &m, Texgen::Gl).unwrap_err();
    assert!(
        e.to_string().contains("vertex 0") && e.to_string().contains("divides by zero"),
        "{e}"
    );
    assert_eq!(
        vertex_texcoords(&straight, &m, Texgen::Stable).unwrap()[0],
        [0.5, 0.0]
    );
}

/// The sphere fast path renders a rough or diffuse object's prefiltered map exactly as the
/// general path of [`super::prefiltered`] does, bit for bit, at every vector level the CPU has:
/// RGB and grey, several cameras and spheres, `spheremap-pixel`, `-stale` and `-eyelocked`.
#[test]
fn fast_prefiltered_rows_equal_the_general_path_bit_for_bit() {
    use super::prefiltered::{render_prefiltered_with, Prefiltered, Scale};
    use crate::envmap::prefilter::dfg::albedo_curve;
    use crate::math::microfacet::{Distribution, Microfacet};
    let rgb = direction_env(96, 48);
    let grey = Image {
        width: rgb.width,
        height: rgb.height,
        channels: 1,
        data: rgb
            .data
            .chunks_exact(3)
            .map(|p| p[1] + 0.3 * p[2])
            .collect(),
    };
    let off = Sphere {
        center: DVec3::new(0.3, -0.2, 0.1),
        radius: 0.7,
    };
    let cams = [
        cam([0.0, 0.3, 3.2], 45.0, 64, 64),
        Camera::look_at([0.4, 0.2, 1.3], [0.0; 3], [0.0, 1.0, 0.0], 70.0, 41, 37).unwrap(),
        Camera::look_at([0.0, 3.0, 0.0], [0.0; 3], [0.0, 0.0, -1.0], 50.0, 40, 40).unwrap(),
    ];
    let curve = albedo_curve(&Microfacet {
        dist: Distribution::Ggx,
        alpha: 0.3,
    });
    let scales = [Scale::Rough(curve), Scale::Diffuse([0.7, 0.5, 0.3, 0.9])];
    let other = cam([2.0, 0.5, 1.0], 40.0, 8, 8).frame();
    let levels = crate::math::simd::Level::available();
    let mut hits = 0usize;
    for env in [&rgb, &grey] {
        for (ci, c) in cams.iter().enumerate() {
            let map = latlong_to_spheremap(&env.view(), 40, 1, c.frame()).unwrap();
            let pf = Prefiltered::Map(map.view());
            for sphere in [&UNIT, &off] {
                for scale in &scales {
                    let methods = [
                        (Method::SpheremapPixel, None),
                        (Method::SpheremapStale, Some(other)),
                        (Method::SpheremapEyelocked, Some(other)),
                    ];
                    for ((m, view), k) in methods.iter().flat_map(|&x| (1..=3).map(move |k| (x, k)))
                    {
                        let go = |fast| {
                            render_prefiltered_with(
                                &env.view(),
                                c,
                                sphere,
                                None,
                                m,
                                &pf,
                                scale,
                                view,
                                k,
                                fast,
                            )
                            .unwrap()
                        };
                        let want = go(None);
                        hits += want.mask.iter().filter(|&&h| h).count();
                        for &level in &levels {
                            assert!(
                                frame_bits(&go(Some(level))) == frame_bits(&want),
                                "{m} camera {ci} {level:?} k={k} channels {}",
                                env.channels
                            );
                        }
                    }
                }
            }
        }
    }
    assert!(hits > 10_000, "{hits} hits in all");
}
