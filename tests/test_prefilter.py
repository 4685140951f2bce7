"""Prefiltered maps for rough and diffuse materials (src/envmap/prefilter/): the white
furnace for every form, roughness and parametrization; SH9 against closed forms; the split
sum's maps converging to the map-free prefilter as they grow while the texel-space blur does
not (its error sits at the rim); the roughness chain's in-between rule; clear errors."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from spheremap import _core, panoramas
from spheremap.scene import parse_scene
from spheremap.scene.prefilter import prefilter
from spheremap.scene.render import render_material

#: The white furnace's bound: a normalised mean of float32 ones, stored as float32.
FURNACE = 1e-6
MATERIALS = [
    {"type": "roughconductor", "alpha": 0.05, "distribution": "ggx"},
    {"type": "roughconductor", "alpha": 0.2, "distribution": "ggx"},
    {"type": "roughconductor", "alpha": 0.5, "distribution": "ggx"},
    {"type": "roughconductor", "alpha": 1.0, "distribution": "ggx"},
    {"type": "roughconductor", "alpha": 0.3, "distribution": "beckmann"},
    {"type": "diffuse", "color": [0.5, 0.5, 0.5]},
]
ONE = np.ones((32, 64, 3), np.float32)


def is_one(a) -> bool:
    return bool(np.all(np.abs(np.asarray(a, dtype=np.float64) - 1.0) <= FURNACE))


def unit_dirs(n: int, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("material", MATERIALS, ids=lambda m: f"{m['type']}-{m.get('alpha')}")
@pytest.mark.parametrize("kind", _core.kinds())
def test_a_white_furnace_gives_one_in_every_prefiltered_map(material, kind):
    m, _ = _core.prefilter_map(ONE, material=material, kind=kind, size=16, prefilter_samples=32)
    assert is_one(m.faces), (float(m.faces.min()), float(m.faces.max()))


def test_a_white_furnace_gives_one_for_sh9_the_chain_and_the_texel_blur():
    sh = _core.sh9_project(ONE)
    d = unit_dirs(500)
    for material in MATERIALS:
        g = _core.sh9_band_factors(material)
        assert is_one(_core.sh9_eval(sh, d, g)), material
    alphas, maps, _ = _core.prefilter_chain(ONE, size=32, levels=6, prefilter_samples=32)
    assert alphas[0] == 0.0 and alphas[-1] == 1.0
    for a in np.linspace(0.0, 1.0, 23):  # levels and the roughness in between
        assert is_one(_core.chain_lookup(maps, d, float(a))), a
    plain = _core.latlong_to_spheremap(ONE, 32)
    assert is_one(_core.texel_blur(plain, 3.7))


def test_the_furnace_check_fails_on_what_is_not_one():
    """The split sum's matcap in the furnace is the albedo: E(n·v) < 1 for a rough conductor,
    the colour for diffuse. The furnace check sees it; the values are the albedo curve's."""
    rough = {"type": "roughconductor", "alpha": 0.6}
    img, _, _ = _core.build_matcap(ONE, material=rough, size=32, samples=1)
    assert not is_one(img)
    n = 32
    s = 2 * (np.arange(n) + 0.5) / n - 1
    ss, tt = np.meshgrid(s, -s)
    inside = ss**2 + tt**2 < 1
    pz = np.sqrt(np.clip(1 - ss**2 - tt**2, 0, 1))
    curve = np.asarray(_core.albedo_curve(rough))
    e = np.interp(pz, np.linspace(0, 1, curve.size), curve)
    # 1e-6: f32 storage; the matcap texel at normal P is E(P_z) times a prefiltered 1.
    assert np.abs(img[inside][:, 0] - e[inside]).max() < 1e-6
    dif, _, _ = _core.build_matcap(ONE, material={"type": "diffuse", "color": [0.25, 0.5, 1]})
    assert np.allclose(dif, [0.25, 0.5, 1.0], atol=FURNACE)


def latlong_of(f, h=256):
    w = 2 * h
    u = (np.arange(w) + 0.5) / w
    v = np.arange(h) / (h - 1)
    d = _core.latlong_dir(np.stack(np.meshgrid(u, v), -1).reshape(-1, 2))
    return np.repeat(f(d)[:, None], 3, axis=1).reshape(h, w, 3).astype(np.float32)


def sh_basis(d):
    x, y, z = d
    k0, k1 = np.sqrt(1 / (4 * np.pi)), np.sqrt(3 / (4 * np.pi))
    k2, k20, k22 = np.sqrt(15 / (4 * np.pi)), np.sqrt(5 / (16 * np.pi)), np.sqrt(15 / (16 * np.pi))
    band1 = [k1 * y, k1 * z, k1 * x]
    band2 = [k2 * x * y, k2 * y * z, k20 * (3 * z * z - 1), k2 * x * z, k22 * (x * x - y * y)]
    return np.array([k0, *band1, *band2])


def test_sh9_of_the_cosine_sky_is_its_closed_form():
    """L = max(0, d·ŷ): by Funk-Hecke the coefficients are λ_l Y_k(ŷ) with λ = (π, 2π/3, π/4)
    (the clamped cosine's own, Ramamoorthi & Hanrahan 2001)."""
    sky = latlong_of(lambda d: np.maximum(d[:, 1], 0.0))
    c = _core.sh9_project(sky)[:, 0]
    lam = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5)
    want = lam * sh_basis(np.array([0.0, 1.0, 0.0]))
    # 5e-4: the horizon's kink, rounded off by the bilinear panorama over one row of 256.
    assert np.abs(c - want).max() < 5e-4, (c, want)
    # The same sky about another axis is not this one (the check can fail).
    tilted = _core.sh9_project(latlong_of(lambda d: np.maximum(d[:, 0], 0.0)))[:, 0]
    assert np.abs(tilted - want).max() > 0.1


def test_sh9_irradiance_is_exact_for_a_quadratic_sky_and_close_to_the_irradiance_map():
    """L = 1 + 2y + 3y² is band-limited to 2: SH9's irradiance/π is exactly
    1 + (4/3) n_y + (3/4)(n_y² + 1). On a real HDRI SH9 (27 numbers) stands beside the
    irradiance map; its relative error there is measured (3.9% on the courtyard)."""
    quad = latlong_of(lambda d: 1 + 2 * d[:, 1] + 3 * d[:, 1] ** 2)
    n = unit_dirs(300)
    e = _core.sh9_eval(_core.sh9_project(quad), n, [1, 2 / 3, 0.25])[:, 0]
    want = 1 + (4 / 3) * n[:, 1] + 0.75 * (n[:, 1] ** 2 + 1)
    # 2e-4: the bilinear panorama between its rows (256 rows).
    assert np.abs(e - want).max() < 2e-4
    env = panoramas.embedded("courtyard").image
    m, _ = _core.prefilter_map(
        env,
        material={"type": "diffuse", "color": [1, 1, 1]},
        kind="octahedral_equal_area",
        size=64,
        prefilter_samples=256,
    )
    probe = unit_dirs(20000, 3)
    ref = m.lookup(probe)
    sh = _core.sh9_eval(_core.sh9_project(env), probe, [1, 2 / 3, 0.25])
    rel = float(np.sqrt(((sh - ref) ** 2).mean() / (ref**2).mean()))
    # Measured 3.9%; R&H report ~1-3% on their probes, the courtyard's small bright sun
    # puts more energy above band 2. 6%: the measured value with margin for the map's own
    # FIS error; an SH9 with a wrong band factor (g1 = 1) misses by more than 15%.
    assert rel < 0.06, rel
    wrong = _core.sh9_eval(_core.sh9_project(env), probe, [1, 1, 0.25])
    assert float(np.sqrt(((wrong - ref) ** 2).mean() / (ref**2).mean())) > 0.15


SPHERE = """
[camera]
width = 96
height = 96
samples = 16
[environment]
file = "courtyard"
[[objects]]
type = "sphere"
material = {type = "roughconductor", alpha = 0.2}
"""
SIZES = (32, 64, 128, 256, 512)


@pytest.fixture(scope="module")
def sphere_renders():
    s = parse_scene(SPHERE)
    direct = render_material(s, "spheremap-pixel", prefiltered=prefilter(s, "direct"))
    out = {"direct": direct}
    for form in ("direction", "texel"):
        for n in SIZES:
            out[(form, n)] = render_material(
                s, "spheremap-pixel", prefiltered=prefilter(s, form, size=n)
            )
    return s, out


def _rmse(a, b, region):
    return float(np.sqrt(((a - b)[region] ** 2).mean()))


def _map_radius(scene):
    """Per pixel, the radius in the sphere map (0 centre, 1 rim) that the pixel-centre
    reflection lands on."""
    c = scene.camera
    f = _core.reflection_field(
        origin=c.origin, target=c.target, up=c.up, fov=c.fov_x, width=c.width, height=c.height
    )
    frame = np.asarray(_core.camera_frame(c.origin, c.target, c.up))
    r_eye = f["r"] @ frame  # world -> eye: Fᵀ r, row vectors
    uv = _core.sphere_uv(np.where(f["mask"][..., None], r_eye, [0, 0, 1.0]))
    return f["mask"], np.hypot(2 * uv[..., 0] - 1, 2 * uv[..., 1] - 1)


def test_direction_space_maps_converge_to_the_split_sum_and_the_texel_blur_does_not(sphere_renders):
    scene, out = sphere_renders
    mask, radius = _map_radius(scene)
    region = mask & (out["direct"].coverage == 1.0)
    d = [_rmse(out[("direction", n)].color, out["direct"].color, region) for n in SIZES]
    t = [_rmse(out[("texel", n)].color, out["direct"].color, region) for n in SIZES]
    # Measured (courtyard, GGX 0.2, 96² frame): direction 0.024, 0.0075, 0.0021, 0.00071,
    # 0.00032; texel 0.44, 0.45, 0.46, 0.46, 0.47.
    assert all(b < a for a, b in itertools.pairwise(d)), d
    slope = np.polyfit(np.log(SIZES), np.log(d), 1)[0]
    assert slope < -1.2, slope  # measured -1.7: bilinear reconstruction of a smooth function
    assert t[-1] > 0.8 * t[1], t  # no convergence: the blur's shape is wrong, not its size
    assert t[-1] > 100 * d[-1]
    # The blur's error lives at the rim (map radius > 0.8, where the map stretches by
    # 1/(1 - r²) > 2.8): relative mean error measured 2.5 there (r 0.8-0.9) against 0.13
    # inside r < 0.6; the direction-space map's is 0.001 and 0.0003.
    rel = np.abs(out[("texel", 256)].color - out["direct"].color).mean(axis=-1)
    ref = out["direct"].color.mean(axis=-1)
    rim, inner = region & (radius > 0.8), region & (radius < 0.6)
    ratio = (rel[rim].mean() / ref[rim].mean()) / (rel[inner].mean() / ref[inner].mean())
    assert ratio > 5, ratio


def test_the_chains_in_between_roughness_is_near_a_map_made_at_it():
    """The rule (level (L-1)·sqrt(α), two levels blended): measured relative RMSE against a map
    prefiltered at α itself, at its finer level's size: 7.7% (α 0.02), 6.9% (0.1), 4.0% (0.25),
    2.5% (0.5) on the courtyard."""
    env = panoramas.embedded("courtyard").image
    _, maps, _ = _core.prefilter_chain(env, size=256, levels=6)
    d = unit_dirs(20000)
    d = d[d[:, 2] > -0.5]  # away from the sphere map's rim
    for a, bound in ((0.02, 0.1), (0.1, 0.09), (0.25, 0.06), (0.5, 0.04)):
        lev = 5 * np.sqrt(a)
        # From the chain's source (the panorama's full size: 512² here), so that the
        # difference is the in-between rule's, not the sources' (a lone map's own source is
        # sized for its lobe: Source::for_lobe).
        ref, _ = _core.prefilter_map(
            env,
            material={"type": "roughconductor", "alpha": a},
            size=max(256 >> int(lev), 8),
            source_size=512,
        )
        r, c = ref.lookup(d), _core.chain_lookup(maps, d, a)
        rel = float(np.sqrt(((c - r) ** 2).mean() / (r**2).mean()))
        # bound: the measured value plus ~30% (the two builds' FIS patterns differ).
        assert rel < bound, (a, rel)


def test_bad_input_is_a_clear_error():
    nan = ONE.copy()
    nan[3, 5, 1] = np.nan
    rough = {"type": "roughconductor", "alpha": 0.2}
    with pytest.raises(ValueError, match="non-finite"):
        _core.prefilter_map(nan, material=rough)
    with pytest.raises(ValueError, match="non-finite"):
        _core.sh9_project(nan)
    inf = ONE.copy()
    inf[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        _core.build_matcap(inf, material=rough)
    for alpha in (0.0, -0.2, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"alpha"):
            _core.prefilter_map(ONE, material={"type": "roughconductor", "alpha": alpha})
    with pytest.raises(ValueError, match="mirror has no lobe"):
        _core.prefilter_map(ONE, material={"type": "mirror"})
    with pytest.raises(ValueError, match="must be positive"):
        _core.prefilter_map(ONE, material=rough, size=0)
    with pytest.raises(ValueError, match="levels"):
        _core.prefilter_chain(ONE, levels=1)
    with pytest.raises(ValueError, match=r"\(9, C\)"):
        _core.sh9_eval(np.zeros((8, 3)), unit_dirs(3), [1, 1, 1])
    with pytest.raises(ValueError, match="sigma"):
        _core.texel_blur(ONE, -1.0)
    # A zero or non-finite direction is named by its index (the lookups' rule), not answered
    # with zeros.
    _, maps, _ = _core.prefilter_chain(ONE, size=16, levels=3)
    for bad_d in (np.array([[0, 0, 1], [0, 0, 0]], float), np.array([[0, np.nan, 1]], float)):
        with pytest.raises(ValueError, match=r"directions\[\d\] is zero or non-finite"):
            _core.chain_lookup(maps, bad_d, 0.3)
        with pytest.raises(ValueError, match=r"directions\[\d\] is zero or non-finite"):
            _core.sh9_eval(np.zeros((9, 3)), bad_d, [1, 1, 1])
    with pytest.raises(ValueError, match="square"):
        _core.render_matcap(ONE, origin=(0, 0, 4), target=(0, 0, 0), matcap=ONE, width=8, height=8)
    s = parse_scene(SPHERE)
    bad = replace(s, environment=replace(s.environment, array=nan, file="nan"))
    with pytest.raises(ValueError, match="non-finite"):
        render_material(bad, "exact")


def test_a_given_albedo_curve_is_the_one_computed_inside_and_bad_ones_are_refused():
    """render_prefiltered(albedo=...) takes the caller's copy of albedo_curve(material) (the
    scene layer keeps one per material, ``scene.render.albedo_curve``): the same frame as when
    the core computes it, bit for bit; the memo is keyed by the material (a curve of another
    alpha gives another frame); a curve of the wrong length, out of [0, 1] or non-finite, or
    one given for a diffuse object, is a ValueError."""
    from spheremap.scene.render import albedo_curve

    env = panoramas.embedded("courtyard").image
    rough = {"type": "roughconductor", "alpha": 0.2, "distribution": "ggx"}
    smap = np.asarray(_core.prefilter_map(env, material=rough, size=32)[0].faces[0])
    kw = dict(origin=[0, 0, 4], target=[0, 0, 0], width=48, height=48, center=[0, 0, 0])
    kw.update(radius=1.0, material=rough, smap=smap)
    inside = _core.render_prefiltered(env, **kw)["color"]
    given = _core.render_prefiltered(env, **kw, albedo=albedo_curve("ggx", 0.2))["color"]
    assert given.tobytes() == inside.tobytes()
    other = _core.render_prefiltered(env, **kw, albedo=albedo_curve("ggx", 0.05))["color"]
    assert other.tobytes() != inside.tobytes()
    assert albedo_curve("ggx", 0.05) != albedo_curve("beckmann", 0.05)
    good = list(albedo_curve("ggx", 0.2))
    for bad, match in (
        (good[:-1], "64 values"),
        ([*good[:5], 1.5, *good[6:]], r"albedo\[5\] = 1.5"),
        ([*good[:7], float("nan"), *good[8:]], r"albedo\[7\]"),
        ([*good[:3], -0.1, *good[4:]], r"albedo\[3\]"),
    ):
        with pytest.raises(ValueError, match=match):
            _core.render_prefiltered(env, **kw, albedo=bad)
    diffuse = dict(kw, material={"type": "diffuse", "color": [0.5, 0.5, 0.5]})
    with pytest.raises(ValueError, match="has none"):
        _core.render_prefiltered(env, **diffuse, albedo=good)


@pytest.mark.parametrize(
    "material, kind, form",
    [
        ({"type": "roughconductor", "alpha": 0.3}, "sphere_gl", "direction"),
        ({"type": "diffuse", "color": [1, 1, 1]}, "cube_gl", "direction"),
        ({"type": "roughconductor", "alpha": 0.3}, "sphere_gl", "ball"),
    ],
)
def test_the_batched_evaluation_changes_the_speed_not_the_values(monkeypatch, material, kind, form):
    """SPHEREMAP_GENERIC_KERNELS=1 sends a prefiltered map through the one-direction path
    instead of the batched one (src/envmap/prefilter/lanes.rs; for the ball form, one sample
    at a time instead of its lanes, ball.rs): the same bits (the Rust tests pin it; this pins
    the switch benchmarks/glossy.py times the two with). A real panorama with an HDR spike, so
    that a misplaced read would show."""
    img = panoramas.embedded("courtyard").image.copy()
    img[100, 300] = 5e4
    args = dict(material=material, kind=kind, size=40, prefilter_samples=32, form=form)
    batched = np.asarray(_core.prefilter_map(img, **args)[0].faces)
    monkeypatch.setenv("SPHEREMAP_GENERIC_KERNELS", "1")
    one = np.asarray(_core.prefilter_map(img, **args)[0].faces)
    assert batched.tobytes() == one.tobytes()
    assert float(np.abs(batched).max()) > 0  # a real map, not an empty pair


# ---- The ball form (src/envmap/prefilter/ball.rs) ----


@pytest.mark.parametrize("alpha", [0.05, 0.5])
def test_a_ball_map_of_a_white_furnace_is_the_albedo_at_each_texels_normal(alpha):
    # Each texel (s, t) of a sphere map shows the ball's point of normal (s, t, sqrt(1-s²-t²))
    # seen from +Z: in a white furnace its value is E(n_z), the albedo curve at that μ
    # (computed here from the texel's geometry, independently of the map).
    material = {"type": "roughconductor", "alpha": alpha}
    n = 16
    m, _ = _core.prefilter_map(ONE, material=material, size=n, form="ball", prefilter_samples=32)
    img = np.asarray(m.faces[0], np.float64)
    curve = np.asarray(_core.albedo_curve(material))
    c = (np.arange(n) + 0.5) / n * 2 - 1
    s, t = np.meshgrid(c, c)
    r2 = s * s + t * t
    inside = r2 < 1
    mu = np.sqrt(np.clip(1 - r2, 0, 1))
    want = np.interp(mu, np.linspace(0, 1, len(curve)), curve)
    # FURNACE: E(μ) times a normalised mean of float32 ones, stored as float32.
    assert np.all(np.abs(img[inside] - want[inside, None]) <= FURNACE), alpha
    # Not the split sum's 1 (times E at render time): the albedo is in the map.
    assert np.abs(img[inside] - 1.0).max() > 0.05


def test_the_ball_form_is_closer_to_mitsuba_than_the_split_sum():
    # The committed Mitsuba reference of the GGX 0.2 sphere under the sun: the ball map (the
    # true lobe per texel) against the split sum's map of the same size and samples. Measured
    # RMSE 0.018 against 0.059 (BENCHMARKS.md's glossy section): the bound is half.
    from spheremap.mitsuba.cache import load_reference
    from spheremap.scene.library import load_library_scene
    from spheremap.study.decomposition import metric_region

    scene = load_library_scene("glossy_ggx02_sun").with_camera(samples=1)
    ref = load_reference("glossy_ggx02_sun").image
    err = {}
    for form in ("direction", "ball"):
        pf = prefilter(scene, form, size=32, prefilter_samples=64)
        r = render_material(scene, "spheremap-pixel", samples=1, prefiltered=pf)
        region, _ = metric_region(r.mask, r.mask)
        err[form] = float(np.sqrt(((r.color - ref)[region] ** 2).mean()))
    assert err["ball"] < 0.5 * err["direction"], err


def test_the_ball_form_refuses_what_it_cannot_be():
    rough = {"type": "roughconductor", "alpha": 0.2}
    with pytest.raises(ValueError, match="sphere map"):
        _core.prefilter_map(ONE, material=rough, kind="cube_gl", size=8, form="ball")
    with pytest.raises(ValueError, match="rough conductor"):
        _core.prefilter_map(ONE, material={"type": "diffuse", "color": [1, 1, 1]}, form="ball")
    with pytest.raises(ValueError, match="form must be"):
        _core.prefilter_map(ONE, material=rough, form="balls")
    with pytest.raises(ValueError, match="albedo is the ball form"):
        _core.prefilter_map(ONE, material=rough, albedo=[0.5] * 64)
    with pytest.raises(ValueError, match="albedo_in_map"):
        _core.render_prefiltered(
            ONE,
            origin=(0, 0, 4),
            target=(0, 0, 0),
            material=rough,
            direct=True,
            albedo_in_map=True,
            width=8,
            height=8,
        )
    diffuse = SPHERE.replace('type = "roughconductor", alpha = 0.2', 'type = "diffuse"')
    assert diffuse != SPHERE
    s = parse_scene(diffuse + '\n[approximation]\nprefilter = "ball"\n')
    with pytest.raises(ValueError, match="prefilter"):
        prefilter(s)
