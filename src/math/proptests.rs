//! Property-based tests (proptest) of the direction functions over their whole input space,
//! the singular back direction and float32's extremes included: no NaN or Inf out of any
//! finite input, sphere-map coordinates always in the disk, round trips where defined.

use crate::envmap::param::latlong_mitsuba::{latlong_dir, latlong_uv};
use crate::envmap::param::sphere_gl::{sphere_dir, sphere_uv, sphere_uv_batch};
use crate::math::direction::angle_between;
use proptest::prelude::*;

/// Any finite float32, with the special values overrepresented.
fn f32_any() -> impl Strategy<Value = f32> {
    prop_oneof![
        prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO,
        Just(f32::MAX),
        Just(-f32::MIN_POSITIVE),
        Just(-1.0_f32),
        Just(1e-30_f32),
    ]
}

/// 20 000 cases per property (~0.1 s), unless `PROPTEST_CASES` says otherwise (`make
/// explore` runs many more). CI fixes `PROPTEST_RNG_SEED` so that its gate is reproducible;
/// elsewhere each run draws new cases, and a failure is saved under `proptest-regressions/`
/// to be re-run first.
fn config() -> ProptestConfig {
    let d = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_some() {
        d
    } else {
        ProptestConfig { cases: 20_000, ..d }
    }
}

fn nonzero(v: &[f32; 3]) -> bool {
    v.iter().any(|&c| c != 0.0)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn sphere_uv_f32_is_finite_and_in_the_disk(v in [f32_any(), f32_any(), f32_any()]) {
        prop_assume!(nonzero(&v));
        let [u, w] = sphere_uv(v).unwrap();
        prop_assert!(u.is_finite() && w.is_finite());
        let (s, t) = (2.0 * f64::from(u) - 1.0, 2.0 * f64::from(w) - 1.0);
        // 1e-6: float32 rounding of s and t (see the in-disk tests in `envmap/param/sphere_gl.rs`).
        prop_assert!(s * s + t * t <= 1.0 + 1e-6, "{v:?} -> ({s}, {t})");
        // The batched kernel gives the same bits.
        let mut out = [0.0_f32; 2];
        sphere_uv_batch(&v, &mut out).unwrap();
        prop_assert_eq!(out, [u, w]);
    }

    #[test]
    fn sphere_dir_f32_is_finite_and_unit(u in f32_any(), w in f32_any()) {
        let d = sphere_dir([u, w]).unwrap();
        prop_assert!(d.iter().all(|c| c.is_finite()), "{u} {w} -> {d:?}");
        let n = d.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
        // 1e-6: |d| = 1 up to float32 rounding of three components.
        prop_assert!((n - 1.0).abs() < 1e-6);
    }

    #[test]
    fn sphere_round_trip_f64_away_from_the_back_direction(
        x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0
    ) {
        let n = (x * x + y * y + z * z).sqrt();
        prop_assume!(n > 1e-6 && z / n > -0.999);
        let d = [x / n, y / n, z / n];
        let back = sphere_dir(sphere_uv(d).unwrap()).unwrap();
        // 1e-11 rad: f64 at up to ~2.6° from -Z, where the rim stretch 1/(1-r²) ≈ 2000
        // amplifies one f64 ulp of uv.
        prop_assert!(angle_between(back, d) < 1e-11);
    }

    #[test]
    fn latlong_round_trip_f64(x in -1e3f64..1e3, y in -1e3f64..1e3, z in -1e3f64..1e3) {
        let n = (x * x + y * y + z * z).sqrt();
        prop_assume!(n > 1e-9);
        let [u, v] = latlong_uv([x, y, z]).unwrap();
        prop_assert!((0.0..1.0).contains(&u) && (0.0..=1.0).contains(&v));
        let back = latlong_dir([u, v]).unwrap();
        // 1e-12 rad: f64 atan2, sin and cos (measured ~1e-15).
        prop_assert!(angle_between(back, [x / n, y / n, z / n]) < 1e-12);
    }
}
