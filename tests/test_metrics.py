"""Tests of spheremap.metrics on synthetic images with analytic answers.

Images are small (<= 32x32) so the whole file runs in about a second on 2 cores.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import pytest

from spheremap import metrics as M

H, W = 24, 32


def ramp(h: int = H, w: int = W, c: int = 3) -> np.ndarray:
    """A positive HDR ramp, 0.05 .. ~4, distinct per channel (no two pixels alike)."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = 0.05 + 4.0 * (yy * w + xx) / (h * w)
    return np.stack([base * (1.0 + 0.1 * k) for k in range(c)], axis=-1)


def object_mask(h: int = H, w: int = W) -> np.ndarray:
    """A centred rectangle, away from the border."""
    m = np.zeros((h, w), dtype=bool)
    m[6 : h - 6, 8 : w - 8] = True
    return m


FIXED_EXPOSURES = {"start_exposure": -2.0, "stop_exposure": 3.0, "num_exposures": 6}

# Every function that takes (test, reference) and must gate finiteness and shapes.
PAIR_FUNCS: list[tuple[str, Callable[..., Any]]] = [
    ("rmse", M.rmse),
    ("relmse", M.relmse),
    ("mean_abs", M.mean_abs),
    ("max_abs", M.max_abs),
    ("p99_abs", M.p99_abs),
    ("compare", M.compare),
    ("error_map_abs", partial(M.error_map, kind="abs")),
    ("error_map_rel", partial(M.error_map, kind="rel")),
    ("flip_hdr", partial(M.flip_hdr, **FIXED_EXPOSURES)),
    ("psnr_tonemapped", M.psnr_tonemapped),
    ("ssim_tonemapped", M.ssim_tonemapped),
]
PAIR_IDS = [name for name, _ in PAIR_FUNCS]
MASKED_FUNCS = [M.rmse, M.relmse, M.mean_abs, M.max_abs, M.p99_abs, M.compare]


# --------------------------------------------------------------------------- import


def test_module_imports_only_numpy() -> None:
    """The module file, loaded on its own, must not pull in skimage or flip_evaluator."""
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('m', {M.__file__!r})\n"
        "mod = importlib.util.module_from_spec(spec); sys.modules['m'] = mod\n"
        "spec.loader.exec_module(mod)\n"
        "heavy = [k for k in sys.modules if k.split('.')[0] in "
        "('skimage', 'flip_evaluator', 'scipy', 'OpenImageIO')]\n"
        "print(heavy); sys.exit(1 if heavy else 0)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


# --------------------------------------------------------------------------- analytic values


@pytest.mark.parametrize("c", [1e-3, 0.25, 7.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_constant_offset(c: float, sign: float) -> None:
    ref = ramp()
    test = ref + sign * c
    # float64 (ref + c) - ref is off by half an ulp of ref + c (ref <= 4.9: <= 4.4e-16),
    # i.e. 4.4e-13 relative at c = 1e-3; 1e-11 leaves a 20x margin.
    for fn in (M.rmse, M.mean_abs, M.max_abs, M.p99_abs):
        assert fn(test, ref) == pytest.approx(c, rel=1e-11)
    emap = M.error_map(test, ref)
    assert emap.dtype == np.float32 and emap.shape == (H, W)
    # the map is stored in float32: relative 1e-6 is ~8 float32 ulps (1.2e-7 each).
    np.testing.assert_allclose(emap, c, rtol=1e-6)


def test_relmse_by_hand() -> None:
    # One pixel value per channel, repeated over the image:
    #   R: y = 0,   x = 0.1 -> 0.01 / (0 + 0.01)    = 1
    #   G: y = 0.1, x = 0.2 -> 0.01 / (0.01 + 0.01) = 0.5
    #   B: y = 1,   x = 2   -> 1 / (1 + 0.01)       = 100/101
    ref = np.broadcast_to([0.0, 0.1, 1.0], (4, 5, 3))
    test = np.broadcast_to([0.1, 0.2, 2.0], (4, 5, 3))
    expected = (1.0 + 0.5 + 100.0 / 101.0) / 3.0
    # 0.1 and 0.2 are not exact in binary; the terms carry ~1e-16 relative error each.
    assert M.relmse(test, ref) == pytest.approx(expected, rel=1e-12)


def test_relmse_is_mean_over_pixels_and_channels() -> None:
    rng = np.random.default_rng(3)
    ref, test = rng.random((8, 9, 3)), rng.random((8, 9, 3))
    direct = np.mean((test - ref) ** 2 / (ref**2 + 0.01))
    # same sum in a different order: a few ulps of a number ~1.
    assert M.relmse(test, ref) == pytest.approx(direct, rel=1e-12)


def test_p99_is_percentile_of_channel_mean() -> None:
    # per-pixel error = mean over channels; errors 0..99 in the first channel only,
    # 100 pixels -> per-pixel errors k/3, 99th percentile (linear) = 98.01 / 3.
    ref = np.zeros((10, 10, 3))
    test = ref.copy()
    test[..., 0] = np.arange(100.0).reshape(10, 10)
    # one rounding of 98.01 / 3 plus numpy's interpolation: 1e-12 relative is ample.
    assert M.p99_abs(test, ref) == pytest.approx(98.01 / 3.0, rel=1e-12)
    assert M.max_abs(test, ref) == 99.0
    assert M.mean_abs(test, ref) == pytest.approx(49.5 / 3.0, rel=1e-12)


def test_error_map_rel() -> None:
    ref = np.broadcast_to([0.0, 0.99, 9.99], (3, 4, 3))
    test = ref + 0.5
    # |x-y| / (|y| + 0.01) per channel: 50, 0.5, 0.05 -> mean 50.55 / 3
    # float32 storage of ~16.85 rounds by <= 6e-8 relative; 1e-6 is ~8 float32 ulps.
    np.testing.assert_allclose(M.error_map(test, ref, kind="rel"), 50.55 / 3.0, rtol=1e-6)


def test_psnr_20db_for_uniform_tonemapped_error_of_0_1() -> None:
    # Build images in tone-mapped space: t_ref = 0.5, t_test = 0.6 everywhere, i.e. linear
    # values t**2.2; then MSE = 0.01 -> PSNR = 20 dB exactly.
    t_ref = np.full((16, 16, 3), 0.5)
    ref, test = t_ref**2.2, (t_ref + 0.1) ** 2.2
    # pow(pow(t, 2.2), 1/2.2) round trip errs ~1e-16 on t, so MSE errs ~1e-14 relative and
    # PSNR ~1e-13 dB; 1e-9 dB leaves a wide margin and is far below any meaningful change.
    assert M.psnr_tonemapped(test, ref) == pytest.approx(20.0, abs=1e-9)
    # exposure +1 on half the radiance gives the same tone-mapped values.
    assert M.psnr_tonemapped(test / 2, ref / 2, exposure=1.0) == pytest.approx(20.0, abs=1e-9)


def test_psnr_clamps_hdr_above_one() -> None:
    # 5 and 10 both clip to 1 after tone mapping: identical -> inf (never raw-HDR PSNR).
    ref = np.full((12, 12, 3), 10.0)
    assert M.psnr_tonemapped(ref / 2, ref) == math.inf
    assert M.tonemap(np.array([-1.0, 0.0, 0.25, 1.0, 3.0])).tolist() == pytest.approx(
        # 0.25 ** (1/2.2); exact values elsewhere. 1e-12: one pow() rounding.
        [0.0, 0.0, 0.25 ** (1 / 2.2), 1.0, 1.0],
        rel=1e-12,
    )


def test_ssim_identical_is_one_and_matches_skimage() -> None:
    from skimage.metrics import structural_similarity

    ref = ramp() / 4.0
    # identical inputs: every SSIM term is (A/A); float rounding leaves ~1e-16.
    assert M.ssim_tonemapped(ref, ref) == pytest.approx(1.0, abs=1e-12)
    test = ref * 0.8 + 0.02 * np.sin(np.arange(W))[None, :, None]
    got = M.ssim_tonemapped(test, ref)
    want = structural_similarity(
        M.tonemap(test),
        M.tonemap(ref),
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
        channel_axis=-1,
    )
    # same library call, same float64 inputs: equal to rounding.
    assert got == pytest.approx(want, abs=1e-12)
    assert got < 0.999
    # an all-True mask reproduces the unmasked mean (same pixels averaged).
    full = np.ones((H, W), dtype=bool)
    assert M.ssim_tonemapped(test, ref, mask=full) == pytest.approx(got, abs=1e-12)


# --------------------------------------------------------------------------- finiteness


@pytest.mark.parametrize(("name", "fn"), PAIR_FUNCS, ids=PAIR_IDS)
@pytest.mark.parametrize(
    ("bad", "word"),
    [(np.nan, "1 NaN"), (np.inf, "1 \\+Inf"), (-np.inf, "1 -Inf")],
    ids=["nan", "posinf", "neginf"],
)
@pytest.mark.parametrize("which", ["test", "reference"])
def test_nonfinite_pixel_raises(
    name: str, fn: Callable[..., Any], bad: float, word: str, which: str
) -> None:
    ref = ramp()
    test = ref * 1.01
    target = test if which == "test" else ref
    target[2, 3, 1] = bad  # one channel of one pixel
    with pytest.raises(M.NonFiniteImageError, match=rf"^{which} image .*{word}.*\(row 2, col 3\)"):
        fn(test, ref)


def test_nan_outside_mask_still_raises() -> None:
    # OIIO-style absorbing must not happen: a NaN in the background fails the render too.
    ref = ramp()
    test = ref.copy()
    test[0, 0, 0] = np.nan
    assert not object_mask()[0, 0]
    with pytest.raises(M.NonFiniteImageError, match="1 NaN"):
        M.compare(test, ref, object_mask())


def test_error_carries_counts() -> None:
    img = ramp()
    img[1, 2] = np.nan  # all channels of one pixel: counted once
    img[5, 6, 0] = np.nan
    img[7, 8, 2] = np.inf
    with pytest.raises(M.NonFiniteImageError) as info:
        M.check_finite(img, "render")
    err = info.value
    assert isinstance(err, ValueError)
    assert err.name == "render"
    assert (err.counts.nan, err.counts.posinf, err.counts.neginf) == (2, 1, 0)
    assert err.counts.first_nonfinite == (1, 2)
    assert "render image is not finite: 2 NaN, 1 +Inf, 0 -Inf pixel(s) out of 768" in str(err)


def test_negatives_counted_not_raised() -> None:
    ref = ramp()
    test = ref.copy()
    test[0, 0, 0] = -1e-4  # compression-style small negatives
    test[3, 4, :] = -2e-4
    f = M.finiteness(test)
    assert f == M.Finiteness(nan=0, posinf=0, neginf=0, negative=2, n_pixels=H * W)
    assert f.ok
    out = M.compare(test, ref)
    assert (out["test_nan"], out["test_inf"], out["test_negative"]) == (0, 0, 2)
    # negatives inside a mask only
    m = np.zeros((H, W), dtype=bool)
    m[3, 4] = True
    assert M.finiteness(test, m).negative == 1 and M.finiteness(test, m).n_pixels == 1


def test_finiteness_counts_and_ok() -> None:
    img = np.zeros((4, 4))  # (H, W) accepted
    img[0, 1], img[2, 2], img[3, 0] = np.nan, np.inf, -np.inf
    f = M.finiteness(img)
    assert (f.nan, f.posinf, f.neginf, f.inf, f.negative) == (1, 1, 1, 2, 1)
    assert not f.ok and f.first_nonfinite == (0, 1)
    assert M.finiteness(np.ones((2, 2, 3), dtype=np.uint8)).ok


# --------------------------------------------------------------------------- masks


def test_mask_restricts_computation() -> None:
    ref = ramp()
    mask = object_mask()
    test = ref.copy()
    test[~mask] += 0.5  # error only outside the object
    out = M.compare(test, ref, mask)
    for metric in ("rmse", "relmse", "mean_abs", "max_abs", "p99_abs"):
        assert out[f"object_{metric}"] == 0.0
        assert out[f"frame_{metric}"] > 0.0
    # 0.5 offset: exact up to one ulp of ref (~4): 1e-12 relative
    assert out["frame_max_abs"] == pytest.approx(0.5, rel=1e-12)
    frac = 1.0 - mask.mean()
    assert out["frame_mean_abs"] == pytest.approx(0.5 * frac, rel=1e-12)
    assert out["object_pixels"] == int(mask.sum()) == 12 * 16
    assert out["frame_pixels"] == H * W
    for fn in (M.rmse, M.relmse, M.mean_abs, M.max_abs, M.p99_abs):
        assert fn(test, ref, mask) == 0.0
    assert M.psnr_tonemapped(test, ref, mask=mask) == math.inf


def test_compare_keys_and_json() -> None:
    ref = ramp()
    test = ref * 1.1
    out = M.compare(test, ref)
    assert not any(k.startswith("object_") for k in out)
    out = M.compare(test, ref, object_mask())
    metrics = ("rmse", "relmse", "mean_abs", "max_abs", "p99_abs")
    expected = {f"{r}_{m}" for r in ("frame", "object") for m in metrics}
    expected |= {"frame_pixels", "object_pixels", "test_nan", "test_inf", "test_negative"}
    assert set(out) == expected
    assert all(type(v) in (float, int) for v in out.values())
    assert json.loads(json.dumps(out)) == out
    assert out["frame_rmse"] == M.rmse(test, ref)


# --------------------------------------------------------------------------- bad inputs

BAD_INPUTS = [
    ("shape_mismatch", np.ones((4, 5, 3)), np.ones((4, 6, 3)), None, "differs from reference"),
    ("two_dim", np.ones((4, 5)), np.ones((4, 5)), None, r"shape \(H, W, C\)"),
    ("empty", np.ones((0, 5, 3)), np.ones((0, 5, 3)), None, "empty"),
    ("mask_shape", np.ones((4, 5, 3)), np.ones((4, 5, 3)), np.ones((5, 4), bool), "mask shape"),
    ("mask_empty", np.ones((4, 5, 3)), np.ones((4, 5, 3)), np.zeros((4, 5), bool), "mask is empty"),
]


@pytest.mark.parametrize("fn", MASKED_FUNCS, ids=lambda f: f.__name__)
@pytest.mark.parametrize(
    ("test", "ref", "mask", "match"),
    [case[1:] for case in BAD_INPUTS],
    ids=[case[0] for case in BAD_INPUTS],
)
def test_bad_inputs_raise(
    fn: Callable[..., Any], test: np.ndarray, ref: np.ndarray, mask: Any, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        fn(test, ref, mask)


@pytest.mark.parametrize(
    ("call", "exc", "match"),
    [
        (
            lambda: M.rmse(np.ones((2, 2, 3)), np.ones((2, 2, 3)), np.ones((2, 2))),
            TypeError,
            "boolean",
        ),
        (
            lambda: M.rmse(np.ones((2, 2, 3), complex), np.ones((2, 2, 3))),
            TypeError,
            "real numeric",
        ),
        (
            lambda: M.error_map(np.ones((2, 2, 3)), np.ones((2, 2, 3)), kind="sq"),
            ValueError,
            "kind",
        ),
        (
            lambda: M.ssim_tonemapped(np.ones((10, 40, 3)), np.ones((10, 40, 3))),
            ValueError,
            "11x11",
        ),
        (lambda: M.angular_error([1, 0], [0, 1]), ValueError, r"\(\.\.\., 3\)"),
        (lambda: M.angular_error([0, 0, 0], [0, 1, 0]), ValueError, "zero-length"),
        (lambda: M.angular_error([np.nan, 0, 1], [0, 1, 0]), ValueError, "finite"),
        (lambda: M.flip_exposures(np.zeros((8, 8, 3))), ValueError, "positive luminance"),
        (lambda: M.flip_exposures(np.ones((8, 8, 4))), ValueError, r"\(H, W, 3\)"),
    ],
    ids=[
        "int_mask",
        "complex",
        "kind",
        "ssim_small",
        "ang_dim",
        "ang_zero",
        "ang_nan",
        "exp_black",
        "exp_rgba",
    ],
)
def test_other_errors(call: Callable[[], Any], exc: type[Exception], match: str) -> None:
    with pytest.raises(exc, match=match):
        call()


# --------------------------------------------------------------------------- FLIP


def test_flip_identical_is_zero() -> None:
    ref = ramp()
    mean, emap = M.flip_hdr(ref, ref, **FIXED_EXPOSURES)
    assert mean == 0.0
    assert emap.dtype == np.float32 and emap.shape == (H, W)
    assert not emap.any()


def test_flip_matches_flip_evaluator_directly() -> None:
    import flip_evaluator

    ref = ramp().astype(np.float32)
    test = (ref * 1.3).astype(np.float32)
    test[5:9, 5:9] = 0.0
    mean, emap = M.flip_hdr(test, ref, **FIXED_EXPOSURES)
    params = {"startExposure": -2.0, "stopExposure": 3.0, "numExposures": 6}
    want_map, want_mean, used = flip_evaluator.evaluate(
        ref, test, "HDR", applyMagma=False, parameters=params
    )
    assert used["numExposures"] == 6 and used["tonemapper"].lower() == "aces"
    # identical float32 inputs and parameters into the same deterministic code: bitwise.
    assert mean == want_mean
    np.testing.assert_array_equal(emap, want_map[..., 0])
    assert 0.0 < mean < 1.0


def test_flip_default_num_exposures_rule() -> None:
    ref = ramp()
    a, _ = M.flip_hdr(ref * 1.2, ref, start_exposure=-2.0, stop_exposure=2.5)
    b, _ = M.flip_hdr(ref * 1.2, ref, start_exposure=-2.0, stop_exposure=2.5, num_exposures=5)
    assert a == b  # ceil(2.5 - (-2.0)) = 5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        # flip-evaluator would kill the process (C++ exit, status 255):
        ({"start_exposure": 1.0, "stop_exposure": 0.0}, "must be <="),
        # flip-evaluator would silently return a mean of 0.0:
        ({"start_exposure": 0.0, "stop_exposure": 1.0, "num_exposures": 1}, ">= 2"),
        ({"start_exposure": math.nan, "stop_exposure": 1.0}, "finite"),
        # flip-evaluator treats +inf as "not given" and picks its own exposure:
        ({"start_exposure": 0.0, "stop_exposure": math.inf}, "finite"),
        # flip-evaluator raises std::bad_cast:
        ({"start_exposure": 0.0, "stop_exposure": 1.0, "num_exposures": 3.0}, "int"),
        ({"start_exposure": 0.0, "stop_exposure": 1.0, "ppd": 0.0}, "ppd"),
    ],
    ids=["start_gt_stop", "one_exposure", "nan_exposure", "inf_exposure", "float_num", "ppd"],
)
def test_flip_bad_parameters_raise(kwargs: dict[str, Any], match: str) -> None:
    ref = ramp()
    with pytest.raises(ValueError, match=match):
        M.flip_hdr(ref, ref, **kwargs)


@pytest.mark.parametrize(
    ("shape", "match"),
    [((H, W, 1), r"\(H, W, 3\)"), ((H, W, 4), r"\(H, W, 3\)"), ((H, W), r"\(H, W, 3\)")],
    ids=["gray", "rgba", "2d"],
)
def test_flip_needs_rgb(shape: tuple[int, ...], match: str) -> None:
    # flip-evaluator accepts 1 and 4 channels silently; we refuse them.
    img = np.ones(shape)
    with pytest.raises(ValueError, match=match):
        M.flip_hdr(img, img, **FIXED_EXPOSURES)


def test_flip_negatives_clamped() -> None:
    # flip-evaluator itself scores this -0.01 block differently from 0 (0.12986 vs 0.13060
    # measured); flip_hdr clamps first, so the two must be bitwise equal.
    ref = ramp()
    test = ref * 1.1
    neg = test.copy()
    neg[0:3, 0:3] = -0.01
    zero = test.copy()
    zero[0:3, 0:3] = 0.0
    assert M.flip_hdr(neg, ref, **FIXED_EXPOSURES)[0] == M.flip_hdr(zero, ref, **FIXED_EXPOSURES)[0]


def test_flip_exposures_reproduces_flip_rule() -> None:
    import flip_evaluator

    rng = np.random.default_rng(7)
    ref = rng.lognormal(0.0, 2.0, (17, 23, 3)).astype(np.float32)
    _, _, auto = flip_evaluator.evaluate(ref, ref, "HDR", applyMagma=False)
    e = M.flip_exposures(ref)
    # FLIP computes luminance and log2 in float32 (measured differences ~1e-6 stops);
    # 1e-4 stops is still 1e-4 of the spacing between exposures.
    assert e.start_exposure == pytest.approx(auto["startExposure"], abs=1e-4)
    assert e.stop_exposure == pytest.approx(auto["stopExposure"], abs=1e-4)
    assert e.num_exposures == auto["numExposures"]
    assert isinstance(e.num_exposures, int)
    mean, _ = M.flip_hdr(ref * 1.1, ref, **e._asdict())
    assert 0.0 < mean < 1.0


def test_flip_exposures_ignores_black_background() -> None:
    import flip_evaluator

    ref = np.zeros((24, 24, 3), dtype=np.float32)
    ref[8:16, 8:16] = ramp(8, 8).astype(np.float32)
    _, _, auto = flip_evaluator.evaluate(ref, ref, "HDR", applyMagma=False)
    assert auto["numExposures"] > 20  # FLIP's own rule: median 0 -> ~25 exposures
    e = M.flip_exposures(ref)
    assert e == M.flip_exposures(ref[8:16, 8:16])  # black pixels change nothing
    assert e.num_exposures <= 4
    mask = np.zeros((24, 24), dtype=bool)
    mask[8:16, 8:16] = True
    assert M.flip_exposures(ref, mask) == e


# --------------------------------------------------------------------------- directions


@pytest.mark.parametrize("d", [1e-7, 1e-5, 1e-3])
@pytest.mark.parametrize("near", ["zero", "pi"])
def test_angular_error_near_zero_and_pi(d: float, near: str) -> None:
    a = np.array([1.0, 0.0, 0.0])
    sx = 1.0 if near == "zero" else -1.0
    b = np.array([sx * math.cos(d), math.sin(d), 0.0])
    got = float(M.angular_error(a, b))
    small = got if near == "zero" else math.pi - got
    # the brief's bound: 1%.
    assert small == pytest.approx(d, rel=1e-2)
    # the real precision of the atan2 form. acos(a.b) is off by 4e-4 relative at d = 1e-7
    # (measured: 9.996e-8), so 1e-7 separates the two by three orders of magnitude; the
    # floor is ulp(pi) = 4.4e-16 in pi - got, i.e. 4.4e-9 relative at d = 1e-7.
    assert small == pytest.approx(d, rel=1e-7)


@pytest.mark.parametrize("theta", [0.3, math.pi / 2, 2.5])
def test_angular_error_mid_angles(theta: float) -> None:
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([math.cos(theta), math.sin(theta), 0.0])
    # cos/sin rounding (~1e-16 absolute) plus atan2's: 1e-14 relative is ample.
    assert float(M.angular_error(a, b)) == pytest.approx(theta, rel=1e-14)


def test_angular_error_exact_zero_and_pi() -> None:
    a = np.array([0.3, -0.4, 1.2])
    assert float(M.angular_error(a, 2 * a)) == 0.0
    assert float(M.angular_error(a, -a)) == math.pi


def test_angular_error_normalises_and_broadcasts() -> None:
    a = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    b = np.array([3.0, 3.0, 0.0])
    got = M.angular_error(a, b)
    assert got.shape == (2,)
    # pi/4 and pi/2 from exact-ish inputs: one rounding of atan2 and of the norms.
    np.testing.assert_allclose(got, [math.pi / 4, math.pi / 2], rtol=1e-14)
    assert M.angular_error(-a, a).tolist() == [math.pi, math.pi]
