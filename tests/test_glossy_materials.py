"""Rough and diffuse materials and matcaps in the scene file, for both renderers: parsing with
errors naming key and line, Mitsuba's scene dict (``roughconductor`` with ``material =
"none"``), the derived depths, and the microfacet conventions of ``src/math/microfacet.rs``
pinned against Mitsuba's own ``MicrofacetDistribution`` and ``roughconductor``."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from spheremap import _core
from spheremap.scene import SceneError, parse_scene
from spheremap.scene.model import MIRROR_CHAIN, Material

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")
MATCAP = Path(__file__).resolve().parent / "data" / "matcap" / "fullmetal.exr"


def obj(material: str, extra: str = "") -> str:
    return f'{extra}[[objects]]\ntype = "sphere"\nmaterial = {material}\n'


def err(text: str, **kw) -> SceneError:
    with pytest.raises(SceneError) as e:
        parse_scene(text, **kw)
    return e.value


def test_a_rough_conductor_with_mitsubas_defaults_and_a_stochastic_camera():
    s = parse_scene(obj('{type = "roughconductor"}'))
    m = s.material
    assert (m.kind, m.alpha, m.distribution) == ("roughconductor", 0.1, "ggx")  # Mitsuba's
    assert s.camera.samples == 64 and s.stochastic and not s.delta_only
    # A convex rough conductor alone cannot see itself: one bounce, as a convex mirror.
    assert (s.reference.max_depth, s.reference.rr_depth) == (2, 2)
    b = parse_scene(obj('{type = "roughconductor", alpha = 0.5, distribution = "beckmann"}'))
    assert (b.material.alpha, b.material.distribution) == (0.5, "beckmann")
    assert b.material.core() == {"type": "roughconductor", "alpha": 0.5, "distribution": "beckmann"}
    assert b.material.label() == "Beckmann α=0.5"
    torus = parse_scene(
        '[[objects]]\ntype = "generated"\ngenerator = "torus"\n'
        'material = {type = "roughconductor", alpha = 0.2}\n'
    )
    # Fresnel 1: the torus's rough bounces lose no energy to absorption, like a mirror's.
    assert torus.reference.max_depth == 1 + MIRROR_CHAIN


@pytest.mark.parametrize(
    ("material", "key", "match"),
    [
        ('{type = "roughconductor", alpha = 0}', "alpha", r"\(0, 1\]"),
        ('{type = "roughconductor", alpha = 1.5}', "alpha", r"\(0, 1\]"),
        ('{type = "roughconductor", alpha = -0.1}', "alpha", r"\(0, 1\]"),
        ('{type = "roughconductor", alpha = nan}', "alpha", "finite"),
        ('{type = "roughconductor", alpha = "0.2"}', "alpha", "number"),
        ('{type = "roughconductor", distribution = "phong"}', "distribution", "ggx, beckmann"),
        ('{type = "roughconductor", eta = 1.5}', "eta", "unknown key"),
        ('{type = "diffuse", color = [0.5, -0.1, 0.2]}', "color", "negative"),
        ('{type = "diffuse", color = [0.5, 1.1, 0.2]}', "color", r"\[0, 1\]"),
        ('{type = "velvet"}', "type", "mirror, roughconductor, diffuse, matcap"),
    ],
)
def test_bad_material_values_are_errors_naming_key_and_line(material, key, match):
    e = err("# a comment\n" + obj(material))
    assert e.key == f"objects[0].material.{key}" and e.line == 4, (e.key, e.line)
    assert e.message and re.search(match, str(e)), str(e)


def test_a_matcap_material_reads_its_layer_and_defaults_to_the_matcap_method(tmp_path):
    text = obj(f'{{type = "matcap", file = "{MATCAP}", layer = "specular"}}')
    s = parse_scene(text)
    assert s.material.is_matcap and s.approximation.method == "matcap"
    img = s.material.matcap_image()
    # The DWAA file's small negative values are clamped, by the environments' policy.
    assert img.shape == (512, 512, 3) and img.dtype == np.float32 and img.min() >= 0.0
    assert s.camera.samples == 1  # a lookup: deterministic
    e = err(obj(f'{{type = "matcap", file = "{MATCAP}", layer = "nope"}}'))
    assert e.key == "objects[0].material.layer" and "diffuse.R" in str(e)
    e = err(obj(f'{{type = "matcap", file = "{MATCAP}"}}'))  # two layers, none named
    assert e.key == "objects[0].material.layer" and "give layer" in str(e)
    e = err(obj(f'{{type = "matcap", file = "{tmp_path / "none.exr"}"}}'))
    assert e.key == "objects[0].material.file" and "no such file" in str(e)
    e = err(obj('{type = "matcap"}'))
    assert "a matcap needs file" in str(e)
    # A matcap is drawn by the matcap method; naming another is an error on that key.
    e = err('[approximation]\nmethod = "spheremap-pixel"\n' + text)
    assert e.key == "approximation.method" and "matcap" in str(e)
    # A non-square image is not a lit sphere.
    wide = tmp_path / "wide.exr"
    _core.write_exr(wide, np.ones((8, 16, 3), np.float32))
    e = err(obj(f'{{type = "matcap", file = "{wide}"}}'))
    assert e.key == "objects[0].material.file" and "square" in str(e)
    oiio = pytest.importorskip("OpenImageIO")  # the core refuses to write a NaN
    nan = tmp_path / "nan.exr"
    bad = np.ones((8, 8, 3), np.float32)
    bad[2, 3, 1] = np.nan
    out = oiio.ImageOutput.create(str(nan))
    out.open(str(nan), oiio.ImageSpec(8, 8, 3, oiio.FLOAT))
    out.write_image(bad)
    out.close()
    e = err(obj(f'{{type = "matcap", file = "{nan}"}}'))
    assert e.key == "objects[0].material.file" and "NaN" in str(e)


def test_the_new_keys_of_the_approximation():
    s = parse_scene(
        obj('"roughconductor"', '[approximation]\nprefilter = "sh9"\nmatcap = "exact"\n')
    )
    assert (s.approximation.prefilter, s.approximation.matcap) == ("sh9", "exact")
    e = err(obj('"roughconductor"', '[approximation]\nprefilter = "gaussian"\n'))
    assert e.key == "approximation.prefilter" and "direction, texel, sh9" in str(e)
    e = err("[camera]\nsamples = 1\n" + obj('"roughconductor"'))
    assert e.key == "camera.samples" and "stochastic" in str(e)


@needs_mitsuba
def test_mitsubas_scene_dict_is_a_roughconductor_with_fresnel_one():
    from spheremap.mitsuba.scene import mitsuba_dict

    s = parse_scene(obj('{type = "roughconductor", alpha = 0.3, distribution = "beckmann"}'))
    bsdf = mitsuba_dict(s)["object0"]["bsdf"]
    assert bsdf == {
        "type": "roughconductor",
        "material": "none",
        "distribution": "beckmann",
        "alpha": 0.3,
    }
    m = parse_scene(obj(f'{{type = "matcap", file = "{MATCAP}", layer = "diffuse"}}'))
    with pytest.raises(SceneError, match="not a material Mitsuba can render"):
        mitsuba_dict(m)


def _hemisphere(n: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@needs_mitsuba
@pytest.mark.mitsuba
@pytest.mark.parametrize("dist", ["ggx", "beckmann"])
@pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
def test_the_microfacet_terms_are_mitsubas(dist, alpha):
    """D, Smith's G1, and the BSDF's eval (f·cos, Fresnel 1) at 2000 random pairs of
    directions, against Mitsuba's MicrofacetDistribution and roughconductor in float32."""
    from spheremap.mitsuba.variant import mitsuba

    mi = mitsuba()
    wi, wo = _hemisphere(2000, 1), _hemisphere(2000, 2)
    ours = _core.microfacet_terms(wi, wo, alpha=alpha, distribution=dist)
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    typ = mi.MicrofacetType.GGX if dist == "ggx" else mi.MicrofacetType.Beckmann
    md = mi.MicrofacetDistribution(typ, alpha, True)
    vec = lambda a: mi.Vector3f(a.T.astype(np.float32))  # noqa: E731
    d_mi = np.array(md.eval(vec(h)))
    g1_mi = np.array(md.smith_g1(vec(wi), vec(h)))
    bsdf = mi.load_dict(
        {"type": "roughconductor", "distribution": dist, "alpha": alpha, "material": "none"}
    )
    si = mi.SurfaceInteraction3f()
    si.wi = vec(wi)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ev_mi = np.array(bsdf.eval(mi.BSDFContext(), si, vec(wo)))[0]

    def rel(a, b):
        return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3)))

    # 3e-5 relative: Mitsuba evaluates in float32 (measured at most 8e-6); the floor 1e-3 keeps
    # near-zero values (grazing G1) from dividing by nothing.
    assert rel(ours["d"], d_mi) < 3e-5
    assert rel(ours["g1_wi"], g1_mi) < 3e-5
    assert rel(ours["eval"], ev_mi) < 3e-5
    # The convention is pinned: a roughness² remapping (alpha' = alpha², what some engines
    # call "roughness") would be far off.
    if alpha < 1.0:
        wrong = _core.microfacet_terms(wi, wo, alpha=alpha**2, distribution=dist)
        assert rel(wrong["d"], d_mi) > 0.5


def test_material_core_dicts_round_trip_the_model():
    assert Material("diffuse", (0.1, 0.2, 0.3)).core() == {
        "type": "diffuse",
        "color": [0.1, 0.2, 0.3],
    }
    assert Material().core() == {"type": "mirror"}
    with pytest.raises(ValueError, match="matcap"):
        Material("matcap", file=MATCAP).core()
    bad = {"type": "roughconductor", "alpha": 0.0}
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        _core.lobe_sigma(bad)
