"""Tests of the Mitsuba ground truth (spheremap.mitsuba) against analytic answers.

These pin the reference itself, independently of the Rust core: if they pass, a mismatch in
test_against_mitsuba.py is the core's problem. Images are small (<= 128x96) to stay fast.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from mitsuba_helpers import interior, smooth_env
from spheremap.mitsuba import variant as reference
from spheremap.mitsuba.lookup import envmap_eval
from spheremap.mitsuba.scene import GroundTruth as RenderResult
from spheremap.mitsuba.scene import render_mirror_sphere
from spheremap.mitsuba.variant import LLVM_VARIANT, MitsubaUnavailable, choose_variant, mitsuba_info

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")
mitsuba = pytest.mark.mitsuba

F64 = npt.NDArray[np.float64]


# ----------------------------------------------------------------------------------------------
# Analytic helpers (float64): the camera model, the sphere, the lat-long rule of mitsuba.md
# ----------------------------------------------------------------------------------------------


def pixel_rays(origin, target, up, fov: float, width: int, height: int) -> F64:
    """Unit directions (H, W, 3) of Mitsuba's pixel-centre rays (mitsuba.md, 'Cameras')."""
    o = np.asarray(origin, float)
    f = np.asarray(target, float) - o
    f /= np.linalg.norm(f)
    right = np.cross(f, np.asarray(up, float))
    right /= np.linalg.norm(right)
    up2 = np.cross(right, f)
    t = np.tan(np.deg2rad(fov) / 2)
    sx = ((np.arange(width) + 0.5) / width)[None, :, None]
    sy = ((np.arange(height) + 0.5) / height)[:, None, None]
    d = f + (2 * sx - 1) * t * right + (1 - 2 * sy) * t * (height / width) * up2
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def sphere_hits(origin, d: F64, center, radius: float) -> tuple[npt.NDArray[np.bool_], F64, F64]:
    """(hit, unit normal at the first hit, |closest-approach distance - radius| / radius)."""
    oc = np.asarray(origin, float) - np.asarray(center, float)
    b = d @ oc
    closest = np.sqrt(np.maximum(oc @ oc - b * b, 0.0))
    hit = (closest < radius) & (b < 0)
    disc = np.maximum(radius * radius - closest * closest, 0.0)
    p = oc + (-b - np.sqrt(disc))[..., None] * d
    return hit, p / radius, np.abs(closest - radius) / radius


def reflect(d: F64, n: F64) -> F64:
    return d - 2 * np.sum(d * n, axis=-1, keepdims=True) * n


def latlong_replica(env: npt.NDArray[np.float32], d: F64, *, v_rule: str = "mitsuba") -> F64:
    """numpy replica of the envmap lookup: u texel-centred periodic, v align-corners."""
    h, w, _ = env.shape
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.arctan2(d[:, 0], -d[:, 2]) / (2 * np.pi)
    u -= np.floor(u)
    v = np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi
    x = u * w - 0.5
    y = v * (h - 1) if v_rule == "mitsuba" else np.clip(v * h - 0.5, 0, h - 1)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0i, y0i = x0.astype(int) % w, y0.astype(int)
    x1i, y1i = (x0i + 1) % w, np.minimum(y0i + 1, h - 1)
    e = env.astype(np.float64)
    return (
        (1 - fx) * (1 - fy) * e[y0i, x0i]
        + fx * (1 - fy) * e[y0i, x1i]
        + (1 - fx) * fy * e[y1i, x0i]
        + fx * fy * e[y1i, x1i]
    )


def child_env(**extra: str) -> dict[str, str]:
    """Environment for a child Python that imports this very checkout's spheremap."""
    env = {k: v for k, v in os.environ.items() if k not in ("SPHEREMAP_VARIANT",)}
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    env.update(extra)
    return env


HEAD_ON = {"origin": (0.0, 0.0, 5.0), "target": (0.0, 0.0, 0.0), "up": (0.0, 1.0, 0.0)}


# ----------------------------------------------------------------------------------------------
# No Mitsuba needed: imports, parsing, input checks
# ----------------------------------------------------------------------------------------------


def test_import_does_not_import_mitsuba():
    code = "import sys, spheremap.mitsuba.scene; print('mitsuba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], env=child_env(), capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


def test_missing_mitsuba_raises_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)  # makes find_spec/import see no mitsuba
    with pytest.raises(MitsubaUnavailable, match="pip install"):
        reference._import_mitsuba()
    assert issubclass(MitsubaUnavailable, RuntimeError)


@pytest.mark.parametrize(
    ("path", "major"),
    [
        ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
        ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", 19),
        ("/usr/lib/x86_64-linux-gnu/libLLVM-14.0.6.so.1", 14),
        ("/usr/lib64/libLLVM.so.17", 17),
        ("/opt/homebrew/opt/llvm@18/lib/libLLVM.dylib", 18),
        ("/somewhere/libLLVM.so", None),
    ],
)
def test_llvm_version_from_path(path, major):
    assert reference._llvm_major(path) == major


@pytest.fixture
def mitsuba_imported() -> None:
    """Mitsuba imported the proper way (variant chosen first), before a test pokes internals.

    Dr.Jit loads libLLVM at import: a test that made the first import with a patched
    environment could leave the whole session on the wrong (possibly aborting) library.
    """
    if not HAVE_MITSUBA:
        pytest.skip("mitsuba is not installed")
    reference.mitsuba()


@mitsuba
@needs_mitsuba
def test_forced_unknown_variant_is_an_error(monkeypatch, mitsuba_imported):
    monkeypatch.setenv("SPHEREMAP_VARIANT", "no_such_variant")
    # __wrapped__: bypass the per-process cache so the real choice is not disturbed.
    with pytest.raises(ValueError, match="no_such_variant"):
        reference._variant_and_llvm.__wrapped__()


@pytest.mark.parametrize(
    ("env", "exc", "match"),
    [
        (np.zeros((8, 16, 3), np.uint8), TypeError, "float32"),
        (np.zeros((8, 16, 3), np.float64), TypeError, "float32"),
        ([[[0.0, 0.0, 0.0]]], TypeError, "numpy"),
        (np.zeros((8, 16), np.float32), ValueError, r"shape \(H, W, 3\)"),
        (np.zeros((8, 16, 4), np.float32), ValueError, r"shape \(H, W, 3\)"),
        (np.zeros((1, 16, 3), np.float32), ValueError, "2x2"),
        (np.full((8, 16, 3), np.nan, np.float32), ValueError, "non-finite"),
        (np.full((8, 16, 3), np.inf, np.float32), ValueError, "non-finite"),
    ],
)
def test_bad_env_is_rejected(env, exc, match):
    with pytest.raises(exc, match=match):
        render_mirror_sphere(env, **HEAD_ON, width=8, height=8)
    with pytest.raises(exc, match=match):
        envmap_eval(env, [[0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"origin": (0, 0, 0.5), "target": (0, 0, 0)}, "inside the sphere"),
        ({"origin": (0, 0, 5), "target": (0, 0, 0), "up": (0, 0, 1)}, "parallel"),
        ({"origin": (0, 0, 5), "target": (0, 0, 5)}, "coincide"),
        ({"origin": (0, 0, 5), "target": (0, 0, 0), "fov": 180.0}, "fov"),
        ({"origin": (0, 0, 5), "target": (0, 0, 0), "width": 0}, "width"),
        ({"origin": (0, 0, 5), "target": (0, 0, 0), "spp": 1.5}, "spp"),
        ({"origin": (0, 0), "target": (0, 0, 0)}, "origin"),
    ],
)
def test_bad_camera_is_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        render_mirror_sphere(np.zeros((4, 8, 3), np.float32), **kwargs)


def test_bad_directions_are_rejected():
    env = np.zeros((4, 8, 3), np.float32)
    with pytest.raises(ValueError, match="non-zero"):
        envmap_eval(env, [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        envmap_eval(env, [[1.0, 0.0]])


# ----------------------------------------------------------------------------------------------
# Variant choice
# ----------------------------------------------------------------------------------------------


@mitsuba
@needs_mitsuba
def test_variant_is_llvm_and_recorded():
    if os.environ.get("SPHEREMAP_VARIANT"):
        pytest.skip("SPHEREMAP_VARIANT forces a variant")
    # This machine and CI install Debian's libllvm19: the fast variant must be chosen.
    assert choose_variant() == LLVM_VARIANT
    info = mitsuba_info()
    assert info["variant"] == LLVM_VARIANT
    assert info["libllvm"] and os.path.isfile(info["libllvm"])
    assert int(info["llvm_version"].split(".")[0]) >= reference.MIN_LLVM_MAJOR
    assert info["mitsuba"].startswith("3.")
    assert str(reference._llvm_major(info["libllvm"])) == info["llvm_version"].split(".")[0]
    res = render_mirror_sphere(np.ones((4, 8, 3), np.float32), **HEAD_ON, width=8, height=6)
    assert isinstance(res, RenderResult)
    assert (res.variant, res.spp) == (LLVM_VARIANT, 1)
    assert res.time_s > 0 and res.build_s > 0


def _unusable_llvm() -> str:
    """An old libLLVM (< 16, makes Dr.Jit abort) if this machine has one, else a missing file."""
    old = [path for major, path in reference._libllvm_candidates() if major < 16]
    return old[0] if old else "/nonexistent/libLLVM.so.19"


@mitsuba
@needs_mitsuba
def test_unusable_llvm_falls_back_to_scalar_with_warning():
    # With LLVM 14/15 Dr.Jit aborts the process ("LLVM ERROR: Cannot select"); with a missing
    # library it raises at set_variant. Either way the subprocess probe must catch it, and the
    # choice fall back to scalar_rgb with one warning that names the library.
    bad = _unusable_llvm()
    code = (
        "import json, warnings\n"
        "from spheremap.mitsuba import variant as reference\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    v = reference.choose_variant()\n"
        "print(json.dumps([v, [str(x.message) for x in w]]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=child_env(DRJIT_LIBLLVM_PATH=bad),
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    variant, messages = json.loads(out.stdout.strip().splitlines()[-1])
    assert variant == "scalar_rgb"
    assert len(messages) == 1
    assert bad in messages[0] and "scalar_rgb" in messages[0]


@mitsuba
@needs_mitsuba
def test_probe_abort_falls_back_to_scalar(monkeypatch, mitsuba_imported):
    # Hermetic version of the above: a probe that dies of SIGABRT, as Dr.Jit does with an old
    # LLVM, must give scalar_rgb and a warning, whatever libLLVMs this machine has.
    monkeypatch.delenv("SPHEREMAP_VARIANT", raising=False)
    monkeypatch.setattr(reference, "_PROBE_SCRIPT", "import os; os.abort()")
    before = dict(os.environ)
    with pytest.warns(reference.VariantFallbackWarning, match="scalar_rgb"):
        # __wrapped__: the uncached choice, so this process's real choice is left alone.
        variant, libllvm = reference._variant_and_llvm.__wrapped__()
    assert (variant, libllvm) == ("scalar_rgb", None)
    assert dict(os.environ) == before  # a failed probe sets nothing


@mitsuba
@needs_mitsuba
def test_scalar_and_llvm_renders_agree(tmp_path: Path):
    # The forced scalar variant, in a child process, renders the same pixel-centre image.
    env = smooth_env(32, 64, noise=0.05)
    np.save(tmp_path / "env.npy", env)
    code = (
        "import sys, numpy as np\n"
        "from spheremap.mitsuba import scene as reference\n"
        "env = np.load(sys.argv[1])\n"
        "r = reference.render_mirror_sphere(env, origin=(2, 1.5, 2.5), target=(0, 0, 0),"
        " fov=60, width=48, height=32)\n"
        "assert r.variant == 'scalar_rgb', r.variant\n"
        "np.save(sys.argv[2], r.image); np.save(sys.argv[3], r.mask)\n"
    )
    paths = [str(tmp_path / n) for n in ("env.npy", "img.npy", "mask.npy")]
    subprocess.run(
        [sys.executable, "-c", code, *paths],
        env=child_env(SPHEREMAP_VARIANT="scalar_rgb"),
        check=True,
        timeout=120,
    )
    scalar_img, scalar_mask = np.load(paths[1]), np.load(paths[2])
    res = render_mirror_sphere(
        env, origin=(2, 1.5, 2.5), target=(0, 0, 0), fov=60, width=48, height=32
    )
    assert np.array_equal(scalar_mask, res.mask)
    inner = interior(res.mask) | interior(~res.mask)
    err = np.abs(scalar_img - res.image)[inner].max()
    # Both trace the same rays in float32 with different code paths (scalar C++ vs JIT-ed
    # LLVM vectors, FMA contraction differs): measured 5.6e-6 on this scene (mitsuba.md saw up
    # to 3.4e-4 scalar / 1.3e-4 llvm against float64 on busier ones). 1e-4 leaves ~20x for other
    # CPUs' vector widths; a convention difference between the variants would be >= 1e-2.
    assert err <= 1e-4, f"scalar vs llvm max |diff| = {err:.3g}"


# ----------------------------------------------------------------------------------------------
# Renders against analytic answers
# ----------------------------------------------------------------------------------------------


@mitsuba
@needs_mitsuba
@pytest.mark.parametrize("spp", [1, 4])
def test_render_is_finite_and_deterministic(spp):
    env = smooth_env(32, 64, noise=0.1)
    a = render_mirror_sphere(env, **HEAD_ON, width=64, height=48, spp=spp, seed=7)
    b = render_mirror_sphere(env, **HEAD_ON, width=64, height=48, spp=spp, seed=7)
    assert a.image.dtype == np.float32 and a.image.shape == (48, 64, 3)
    assert a.mask.dtype == np.bool_ and a.mask.shape == (48, 64)
    assert np.isfinite(a.image).all()
    assert np.array_equal(a.image, b.image) and np.array_equal(a.mask, b.mask)  # bitwise
    if spp > 1:  # jittered: another seed gives another (but close) image
        c = render_mirror_sphere(env, **HEAD_ON, width=64, height=48, spp=spp, seed=8)
        assert not np.array_equal(a.image, c.image)


@mitsuba
@needs_mitsuba
@pytest.mark.parametrize("spp", [1, 4])
@pytest.mark.parametrize("origin", [(0.0, 0.0, 5.0), (2.0, 1.5, 2.5)])
def test_constant_environment_gives_the_constant(spp, origin):
    # A mirror of reflectance exactly 1 in a constant environment shows exactly that
    # constant on every pixel, hit or miss: the analytic answer, no geometry involved.
    c = np.array([0.25, 0.5, 2.0], np.float32)
    env = np.broadcast_to(c, (16, 32, 3)).copy()
    res = render_mirror_sphere(env, origin=origin, target=(0, 0, 0), width=64, height=48, spp=spp)
    assert res.mask.any() and not res.mask.all()
    # Bilinear weights (and box-filter weights for spp > 1) sum to 1 only up to float32
    # rounding, so c comes back within 1 ulp (measured: 1 ulp below c on some pixels at spp=1,
    # exact at spp=4); 2**-22 relative = 2 ulp.
    np.testing.assert_allclose(res.image, np.broadcast_to(c, res.image.shape), rtol=2**-22, atol=0)


@mitsuba
@needs_mitsuba
def test_mask_is_the_expected_disk_head_on():
    width, height, fov = 128, 96, 40.0
    res = render_mirror_sphere(
        np.ones((8, 16, 3), np.float32), **HEAD_ON, fov=fov, width=width, height=height
    )
    # Head-on, the silhouette is the cone of half-angle asin(R/D) around the optical axis: a
    # circle of radius tan(asin(R/D)) / tan(fov/2) * W/2 pixels about the image centre.
    r_img = np.tan(np.arcsin(1 / 5)) / np.tan(np.deg2rad(fov / 2)) * width / 2  # ~35.9 px
    area = np.pi * r_img**2  # ~4040 px
    count = int(res.mask.sum())
    # Counting pixel centres inside a circle misses its area by the lattice-point error,
    # ~r^(2/3) (here ~11 px, 0.3%); a wrong fov axis would scale the area by (W/H)^2 = 1.8 and
    # a fov off by 1 degree changes it by 5%. 1.5% is 5x the expected lattice error.
    assert abs(count - area) <= 0.015 * area, f"mask {count} px vs disk area {area:.1f} px"
    rows, cols = np.nonzero(res.mask)
    # Pixel centres are symmetric about the image centre, and so is the disk: its centroid is
    # the image centre up to rounding of the few silhouette pixels (0.05 px).
    assert abs(cols.mean() - (width - 1) / 2) < 0.05 and abs(rows.mean() - (height - 1) / 2) < 0.05
    # Every pixel (row, column) agrees with the analytic pixel-centre ray test.
    d = pixel_rays(fov=fov, width=width, height=height, **HEAD_ON)
    hit, _, edge = sphere_hits(HEAD_ON["origin"], d, (0, 0, 0), 1.0)
    bad = hit != res.mask
    # A pixel centre closer than ~1e-5 R to the silhouette could flip in float32; none do here.
    assert not (bad & (edge > 1e-5)).any(), f"{bad.sum()} mask pixels differ from analytic"


@mitsuba
@needs_mitsuba
@pytest.mark.parametrize(
    ("center", "where"),
    [((1.2, 0.0, 0.0), "right"), ((0.0, 1.0, 0.0), "top"), ((-1.0, -0.5, 0.0), "left-bottom")],
)
def test_mask_orientation_off_centre(center, where):
    # Film row 0 is up and column 0 is left: a sphere moved to +X appears on the right.
    width, height = 64, 48
    res = render_mirror_sphere(
        np.ones((8, 16, 3), np.float32),
        **HEAD_ON,
        center=center,
        radius=0.5,
        width=width,
        height=height,
    )
    rows, cols = np.nonzero(res.mask)
    assert ("right" in where) == (cols.mean() > width / 2 + 5)
    assert ("left" in where) == (cols.mean() < width / 2 - 5)
    assert ("top" in where) == (rows.mean() < height / 2 - 5)
    assert ("bottom" in where) == (rows.mean() > height / 2 + 5)
    d = pixel_rays(fov=40.0, width=width, height=height, **HEAD_ON)
    hit, _, edge = sphere_hits(HEAD_ON["origin"], d, center, 0.5)
    assert not ((hit != res.mask) & (edge > 1e-5)).any()


CAMERAS = [
    pytest.param(dict(HEAD_ON, fov=40.0, center=(0, 0, 0)), id="head-on"),
    pytest.param(
        {
            "origin": (2, 1.5, 2.5),
            "target": (0.2, 0, 0),
            "up": (0, 1, 0),
            "fov": 60.0,
            "center": (0.3, -0.1, 0.2),
        },
        id="off-axis",
    ),
    pytest.param(dict(HEAD_ON, origin=(0, 0, 1.6), fov=90.0, center=(0, 0, 0)), id="close-up"),
]


@mitsuba
@needs_mitsuba
@pytest.mark.parametrize("cam", CAMERAS)
def test_render_is_env_of_reflected_ray(cam):
    """Misses show env(d); hits show env(reflect(d, n)): the whole reference, analytically."""
    env = smooth_env(64, 128, noise=0.05)
    width, height = 128, 96
    res = render_mirror_sphere(env, width=width, height=height, **cam)
    d = pixel_rays(cam["origin"], cam["target"], cam["up"], cam["fov"], width, height)
    hit, n, edge = sphere_hits(cam["origin"], d, cam["center"], 1.0)
    assert not ((hit != res.mask) & (edge > 1e-5)).any()

    miss = ~hit & ~res.mask
    miss_err = np.abs(envmap_eval(env, d[miss]) - res.image[miss]).max()
    # Misses: the same lookup at the same direction, Mitsuba's ray built in float32 vs ours in
    # float64 (~1e-7 rad apart). With this env's texel-noise steps that moves a value by at most
    # ~3e-6 (measured 1.4e-6..2.4e-6); 2e-5 is ~10x that and far below any convention error.
    assert miss_err <= 2e-5, f"miss pixels: max |mitsuba - env(d)| = {miss_err:.3g}"

    inner = interior(hit & res.mask)
    assert (hit | res.mask).sum() - inner.sum() < 0.1 * hit.sum()  # the band is a thin ring
    hit_err = np.abs(envmap_eval(env, reflect(d, n)[inner]) - res.image[inner])
    # Hits: Mitsuba intersects and reflects in float32; the reflected direction's error grows
    # like 1/cos(incidence) towards the rim, and the noisy env turns ~1e-6 rad into ~1e-5..1e-4
    # in value (measured max 1.7e-5..7e-5, mean ~5e-7; mitsuba.md saw 1.3e-4 on other scenes).
    # 2e-4 is that float32 level; a half-texel shift or a wrong normal would give >= 1e-2.
    assert hit_err.max() <= 2e-4, f"hit pixels: max |mitsuba - env(reflect)| = {hit_err.max():.3g}"
    assert hit_err.mean() <= 5e-6, f"hit pixels: mean error {hit_err.mean():.3g}"


# ----------------------------------------------------------------------------------------------
# envmap_eval: Mitsuba's lat-long convention
# ----------------------------------------------------------------------------------------------


@mitsuba
@needs_mitsuba
def test_envmap_eval_matches_the_latlong_rule():
    rng = np.random.default_rng(3)
    env = rng.random((32, 64, 3), dtype=np.float32)
    d = rng.standard_normal((5000, 3))
    got = envmap_eval(env, d)
    assert got.dtype == np.float32 and got.shape == (5000, 3)
    err = np.abs(got - latlong_replica(env, d)).max()
    # Mitsuba's float32 atan2/acos put u*W, v*(H-1) within ~1e-5 texel of the float64 ones;
    # with texel-to-texel steps up to 1 (white noise) that is ~1e-5 in value (measured 4e-6).
    assert err <= 5e-5, f"envmap_eval vs lat-long rule: max error {err:.3g}"
    # ... and the test has power: the common y = v*H - 0.5 rule is off by far more.
    wrong = np.abs(got - latlong_replica(env, d, v_rule="texel-centred")).max()
    assert wrong > 0.05


@mitsuba
@needs_mitsuba
def test_envmap_eval_axes_and_seam():
    h, w = 8, 16
    env = np.zeros((h, w, 3), np.float32)
    env[..., 0] = np.arange(w)[None, :]  # R = column index
    env[..., 1] = np.arange(h)[:, None]  # G = row index
    dirs = {
        "+Y": (0, 1, 0),
        "-Y": (0, -1, 0),
        "-Z": (0, 0, -1),
        "+X": (1, 0, 0),
        "+Z": (0, 0, 1),
        "-X": (-1, 0, 0),
    }
    got = dict(zip(dirs, envmap_eval(env, np.array(list(dirs.values()), float)), strict=True))
    # Rows: v = acos(dy)/pi, align-corners y = v*(H-1): +Y is row 0, -Y row H-1, horizon
    # (H-1)/2. Columns: x = u*W - 0.5 with u = 0.25 at +X, 0.5 at +Z, 0.75 at -X.
    # 1e-5: float32 rounding of u*W and v*(H-1) at these exact directions (values <= 16).
    assert got["+Y"][1] == pytest.approx(0, abs=1e-5)
    assert got["-Y"][1] == pytest.approx(h - 1, abs=1e-5)
    for name, u in (("+X", 0.25), ("+Z", 0.5), ("-X", 0.75)):
        assert got[name][1] == pytest.approx((h - 1) / 2, abs=1e-5), name
        assert got[name][0] == pytest.approx(u * w - 0.5, abs=1e-5), name
    # -Z is the seam u = 0: x = -0.5, halfway between the last and the first column.
    assert got["-Z"][0] == pytest.approx((w - 1) / 2, abs=1e-5)
    # Either side of the seam the lookup blends column W-1 and column 0, continuously.
    near = envmap_eval(env, [[1e-3, 0, -1], [-1e-3, 0, -1]])[:, 0]
    assert near[0] == pytest.approx((w - 1) * (0.5 - 1e-3 * w / (2 * np.pi)), abs=1e-3)
    assert near[1] == pytest.approx((w - 1) * (0.5 + 1e-3 * w / (2 * np.pi)), abs=1e-3)


@mitsuba
@needs_mitsuba
def test_envmap_eval_keeps_leading_shape():
    env = smooth_env(8, 16)
    d = np.random.default_rng(0).standard_normal((4, 5, 3))
    got = envmap_eval(env, d)
    assert got.shape == (4, 5, 3)
    np.testing.assert_array_equal(got.reshape(-1, 3), envmap_eval(env, d.reshape(-1, 3)))
    assert envmap_eval(env, np.zeros((0, 3))).shape == (0, 3)


@mitsuba
@needs_mitsuba
def test_envmap_eval_exact_poles_read_the_seam():
    # Measured fact of Mitsuba 3.9 (llvm and scalar): at an exact pole (x = z = 0, either sign
    # of zero) the envmap reads u = 0, i.e. x = -1/2: the blend of the last and first columns
    # of row 0 (+Y) or row H-1 (-Y). The core must make the same choice.
    h, w = 8, 16
    env = np.zeros((h, w, 3), np.float32)
    env[..., 0] = (np.arange(w) ** 2)[None, :]  # asymmetric in x, so u = 0 and 0.5 differ
    env[..., 1] = np.arange(h)[:, None]
    d = [[sx, y, sz] for y in (1.0, -1.0) for sx in (0.0, -0.0) for sz in (0.0, -0.0)]
    got = envmap_eval(env, np.array(d, np.float32))
    # Exact: the blend weights are exactly 1/2 (u = 0) and 0/1 (v = 0 or 1).
    np.testing.assert_array_equal(got[:, 0], np.full(8, (w - 1) ** 2 / 2, np.float32))
    np.testing.assert_array_equal(got[:, 1], [0.0] * 4 + [h - 1.0] * 4)
