//! Kernel benchmarks (criterion): `make bench` runs them with a short measurement time.
//! Inputs are synthetic and deterministic (a smooth lat-long panorama, unit directions on a
//! fixed spiral) so the numbers do not depend on files.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DMat3;
use spheremap::envmap::convert::resample::{latlong_to_spheremap, resample, Plan, Recon};
use spheremap::envmap::param::sphere_gl::{sphere_uv_batch, spheremap_lookup};
use spheremap::envmap::param::Kind;
use spheremap::envmap::{EnvView, Filter};
use spheremap::geometry::sphere::Sphere;
use spheremap::image::Image;
use spheremap::render::camera::Camera;
use spheremap::render::mirror_sphere::{render_mirror_sphere, Shading};
use std::hint::black_box;
use std::time::Duration;

fn panorama(w: usize, h: usize) -> Image {
    let mut img = Image::zeros(w, h, 3).unwrap();
    for j in 0..h {
        for i in 0..w {
            let (u, v) = (i as f32 / w as f32, j as f32 / h as f32);
            let k = 3 * (j * w + i);
            img.data[k] = 0.5 + 0.5 * (std::f32::consts::TAU * u).sin();
            img.data[k + 1] = v;
            img.data[k + 2] = 0.5 + 0.5 * (12.0 * u * v).cos();
        }
    }
    img
}

/// `n` unit directions on a Fibonacci spiral (interleaved xyz).
fn directions(n: usize) -> Vec<f64> {
    let golden = std::f64::consts::PI * (3.0 - 5.0_f64.sqrt());
    (0..n)
        .flat_map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * k as f64;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

fn kernels(c: &mut Criterion) {
    let env = panorama(1024, 512);
    let dirs = directions(1 << 20);
    let mut g = c.benchmark_group("kernels");
    g.throughput(Throughput::Elements(1 << 20));
    g.bench_function("sphere_uv_batch 1M f64", |b| {
        let mut out = vec![0.0; 2 << 20];
        b.iter(|| sphere_uv_batch(black_box(&dirs), &mut out).unwrap());
    });
    let smap = latlong_to_spheremap(&env.view(), 512, 4, DMat3::IDENTITY).unwrap();
    g.bench_function("spheremap_lookup 1M (512² map)", |b| {
        let mut out = [0.0f32; 3];
        b.iter(|| {
            let mut acc = 0.0f32;
            for d in dirs.chunks_exact(3) {
                spheremap_lookup(&smap.view(), [d[0], d[1], d[2]], &mut out);
                acc += out[0];
            }
            black_box(acc)
        });
    });
    g.throughput(Throughput::Elements(512 * 512));
    g.bench_function("latlong->spheremap 512² 4x4 samples", |b| {
        b.iter(|| latlong_to_spheremap(black_box(&env.view()), 512, 4, DMat3::IDENTITY).unwrap());
    });
    g.throughput(Throughput::Elements(6 * 512 * 512));
    g.bench_function("latlong->cube 6x512² 1 sample (cube_upright)", |b| {
        let src = EnvView::new(Kind::LatLongMitsuba, vec![env.view()]).unwrap();
        let plan = Plan {
            kind: Kind::CubeGl,
            size: 512,
            samples: 1,
            recon: Recon::Box,
            view: DMat3::IDENTITY,
        };
        b.iter(|| resample(black_box(&src), Filter::Bilinear, &plan).unwrap());
    });
    let cam = Camera::look_at([0.0, 0.0, 4.0], [0.0; 3], [0.0, 1.0, 0.0], 40.0, 512, 512).unwrap();
    let sphere = Sphere {
        center: glam::DVec3::ZERO,
        radius: 1.0,
    };
    let view = cam.frame();
    g.bench_function("mirror sphere 512² exact", |b| {
        b.iter(|| render_mirror_sphere(&env.view(), &cam, &sphere, Shading::Exact).unwrap());
    });
    g.bench_function("mirror sphere 512² sphere map 512²", |b| {
        b.iter_batched(
            || (),
            |()| {
                render_mirror_sphere(
                    &env.view(),
                    &cam,
                    &sphere,
                    Shading::SphereMap {
                        map: smap.view(),
                        view,
                    },
                )
                .unwrap()
            },
            BatchSize::SmallInput,
        );
    });
    g.finish();
}

criterion_group! {
    name = benches;
    // Short: `make bench` must take minutes, not tens of minutes, on 2 shared cores.
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(10);
    targets = kernels
}
criterion_main!(benches);
