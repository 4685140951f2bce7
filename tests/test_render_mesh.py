"""The reflection renderer on triangle meshes (``spheremap.render(mesh=...)``).

- ``exact`` renders of every built-in mesh equal Mitsuba's pixel-centre renders
  (:func:`spheremap.mitsuba.scene.render_mirror_mesh`, ``path`` with ``max_depth = 2``: one bounce,
  so where the reflected ray hits the mesh again both sides show black) to float32 level on
  interior pixels, silhouettes excluded and counted, for several cameras including a close-up
  with a wide fov;
- per-vertex texgen (``spheremap-vertex``) against per-pixel (``spheremap-pixel``): the error
  shrinks with tessellation and is worst near the silhouette;
- the mesh arguments, the gate's report, and the errors for bad input.
"""

from __future__ import annotations

import importlib.util
import itertools

import numpy as np
import pytest

import independent as ind
import spheremap as sm
from mitsuba_helpers import interior, smooth_env
from spheremap.study.vertex import smooth_environment, vertex_error_study

#: Modest tessellations (a few hundred to ~1k triangles) of every built-in mesh.
MESHES = {
    "uv_sphere": {"rings": 12, "segments": 24},
    "icosphere": {"subdivisions": 2},
    "torus": {"rings": 24, "segments": 12},
    "bowl": {"rings": 8, "segments": 24},
    "flat_mirror": {"subdivisions": 2},
    "faceted": {"subdivisions": 1},
}

CAMERAS = {
    "front": {"origin": (0.3, 0.4, 4.0), "target": (0, 0, 0), "up": (0, 1, 0), "fov": 40.0},
    "close-up-wide": {"origin": (0.2, 0.9, 1.9), "target": (0, -0.1, 0), "up": (0, 1, 0),
                      "fov": 90.0},
    "side": {"origin": (-3.0, 1.5, 2.0), "target": (0, 0, 0), "up": (0, 1, 0), "fov": 45.0},
}  # fmt: skip

ENV = smooth_env(96, 192, noise=0.05, seed=1)
W, H = 96, 72


@pytest.mark.mitsuba
@pytest.mark.skipif(importlib.util.find_spec("mitsuba") is None, reason="needs mitsuba")
@pytest.mark.parametrize("kind", list(MESHES))
def test_exact_mesh_render_matches_mitsuba(kind):
    from spheremap.mitsuba import scene as reference

    mesh = sm.generate_mesh(kind, **MESHES[kind])
    for cam_name, cam in CAMERAS.items():
        what = f"{kind}/{cam_name}"
        ref = reference.render_mirror_mesh(ENV, mesh, width=W, height=H, spp=1, **cam)
        out = sm.render(ENV, mesh=mesh, width=W, height=H, method="exact", **cam)
        img, mask = out["color"], out["mask"]
        assert img.shape == (H, W, 3) and mask.shape == (H, W)
        # Masks: the same pixel-centre hit test on the same float32 vertices; our f64
        # intersection vs Mitsuba's f32 can flip only a centre within ~1e-7 of an edge
        # (measured: 0 flips in all 18 renders): more than 2 is a bug.
        assert int((mask != ref.mask).sum()) <= 2, what
        hits = interior(mask & ref.mask)
        misses = interior(~mask & ~ref.mask)
        band = ~(hits | misses)  # silhouettes: excluded from the comparison, counted here
        n_hit = int(mask.sum())
        # The silhouette band is 2-3 px wide along the outline: at 96x72 it is 324-544 px
        # (measured), under half of the hit area for every mesh and camera.
        assert hits.sum() > 0.5 * n_hit, f"{what}: only {int(hits.sum())} of {n_hit} interior"
        assert band.sum() < 0.2 * W * H, f"{what}: band {int(band.sum())} px"
        err = np.abs(img - ref.image).max(axis=-1)
        # The float32-level bounds of the sphere test (test_render.py): 3e-4 on hits (float32
        # reflection vs float64, amplified by the env's texel gradients), 2e-4 on misses, mean
        # 1e-5. Measured (llvm_ad_rgb): max 1.1e-4 on hits (torus), 7.6e-6 on misses, mean
        # <= 2.1e-6. A wrong normal interpolation or a missed occlusion costs >= 1e-2.
        assert err[hits].max() <= 3e-4, f"{what}: {err[hits].max():.3g}"
        assert err[misses].max(initial=0.0) <= 2e-4, what
        assert err[hits].mean() <= 1e-5, what
        # The one-bounce black (reflected ray hits the mesh again, or the interpolated normal
        # faces away) is on both sides: count it so the comparison is seen to cover it.
        black = hits & (img.max(axis=-1) == 0.0)
        assert np.array_equal(black, hits & (ref.image.max(axis=-1) == 0.0)), what
    if kind in ("bowl", "torus"):
        # Concave meshes see themselves: the close-up of the bowl's inside and the torus's
        # hole show black second bounces (measured: 91-482 px), compared above.
        assert black.sum() > 50, f"{kind}: only {int(black.sum())} self-occluded pixels"


def test_per_vertex_error_shrinks_with_tessellation_and_is_worst_near_the_silhouette():
    rows = vertex_error_study(smooth_environment())
    means = [r["mean"] for r in rows]
    # Measured (128x96, 256² map): mean 0.022, 0.0047, 0.0012, 0.0003 for 120..9024
    # triangles: about 4x per doubling of rings and segments (the interpolation error of a
    # smooth function, O(h²)). Asserted: strictly falling, and by >= 2x per level (well under
    # the measured 4x, well over what noise or a fixed offset could give).
    for a, b in itertools.pairwise(means):
        assert b < a / 2, f"mean per-vertex error {means}"
    for r in rows:
        # Measured rim/core ratio 5.6-7.7 at every level (rim 0.083 -> 0.00097, core 0.011 ->
        # 0.00016): near the silhouette R swings fastest across a triangle. Asserted: >= 3x.
        assert r["rim_px"] > 300 and r["core_px"] > 1000  # both bands well populated
        assert r["rim"] > 3 * r["core"], f"{r['triangles']} tris: rim {r['rim']} core {r['core']}"


def test_mesh_arguments_and_the_gate_report():
    cam = CAMERAS["front"]
    mesh = sm.generate_mesh("icosphere", subdivisions=1)
    out = sm.render(ENV, mesh=mesh, width=32, height=24, **cam)
    rep = out["mesh_report"]
    assert rep == {
        "triangles": 80,
        "normals_computed": False,
        "skipped_degenerate": 0,
        "skipped_non_finite": 0,
    }
    assert out["bvh_build_s"] >= 0.0
    as_tuple = sm.render(
        ENV, mesh=(mesh["positions"], mesh["normals"], mesh["faces"]), width=32, height=24, **cam
    )
    assert np.array_equal(as_tuple["color"], out["color"])
    # Without normals, with one degenerate and one NaN triangle added: reported, not fatal.
    p = np.vstack([mesh["positions"], [[np.nan, 0, 0]]]).astype(np.float32)
    nan_v = len(p) - 1
    f = np.vstack([mesh["faces"], [[0, 0, 1], [0, 1, nan_v]]]).astype(np.uint32)
    bad = sm.render(ENV, mesh={"positions": p, "faces": f}, width=32, height=24, **cam)
    assert bad["mesh_report"] == {
        "triangles": 80,
        "normals_computed": True,
        "skipped_degenerate": 1,
        "skipped_non_finite": 1,
    }
    assert "mesh_report" not in sm.render(ENV, width=8, height=8, **cam)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"center": (0, 0, 0)}, ValueError, "either mesh or center"),
        ({"radius": 1.0}, ValueError, "either mesh or center"),
    ],
)
def test_mesh_with_sphere_arguments_is_an_error(kwargs, exc, match):
    mesh = sm.generate_mesh("icosphere", subdivisions=0)
    with pytest.raises(exc, match=match):
        sm.render(ENV, mesh=mesh, width=8, height=8, **CAMERAS["front"], **kwargs)


@pytest.mark.parametrize(
    ("mesh", "exc", "match"),
    [
        ({"positions": np.zeros((3, 3), np.float32)}, ValueError, 'no key "faces"'),
        ("mesh.obj", TypeError, "mesh must be a dict"),
        ((np.zeros((3, 3), np.float32),), ValueError, "got 1 items"),
        (
            {"positions": np.eye(3, dtype=np.float32), "faces": np.array([[0, 1, 5]])},
            ValueError,
            "indexes past",
        ),
    ],
)
def test_bad_mesh_arguments_are_clear_errors(mesh, exc, match):
    with pytest.raises(exc, match=match):
        sm.render(ENV, mesh=mesh, width=8, height=8, **CAMERAS["front"])


def test_gl_texgen_departs_from_the_stable_one_only_at_the_rim():
    """The issue's grazing icosphere (a silhouette vertex ~5e-9 rad from -Z): per vertex,
    GL's float32 texgen and the stable one differ as the vertex's angle from -Z predicts
    (~u/δ), so only that vertex's triangles render differently; the cause is measured
    independently, as the vertex's reflected angle in float64."""
    from dataclasses import replace

    from spheremap.scene.gl_camera import view_matrix
    from spheremap.scene.meshes import object_mesh
    from spheremap.scene.render import render_scene
    from spheremap.study.conformance import grazing_icosphere, vertex_angles

    scene = grazing_icosphere(size=96)
    mesh, angles = vertex_angles(scene)
    v = view_matrix(scene.camera)
    p = (np.asarray(mesh["positions"], np.float64) @ v[:3, :3].T + v[:3, 3]).astype(np.float32)
    n = (np.asarray(mesh["normals"], np.float64) @ v[:3, :3].T).astype(np.float32)
    stable, gl = sm.texgen(p, n), sm.texgen(p, n, gl=True)
    diff = np.abs(stable.astype(np.float64) - gl).max(axis=1)
    u = 2.0**-24
    # ~20 float32 roundings of GL's arithmetic, amplified by 1/(2 sin(δ/2)) ≈ 1/δ near -Z:
    # within 64u/δ + 16u at every vertex (measured at most 2.2u/δ).
    assert np.all(diff <= 64 * u / angles + 16 * u)
    graze = np.flatnonzero(angles < 1e-6)  # the two mirror-image silhouette vertices
    assert len(graze) == 2 and np.all(angles[graze] < 1e-7)
    assert np.all(diff[graze] > 0.05)  # across the rim: a whole-map jump (measured 0.92)
    assert np.delete(diff, graze).max() < 1e-4  # every other vertex: float32 level (6e-8)
    a = replace(scene.approximation, method="spheremap-vertex")
    out = {
        t: render_scene(replace(scene, approximation=replace(a, texgen=t)))
        for t in ("stable", "gl")
    }
    both = out["stable"].mask & out["gl"].mask
    rel = np.abs(out["gl"].color - out["stable"].color).max(-1) / (
        np.abs(out["stable"].color).max(-1) + 1e-2
    )
    # Pixels of the grazing vertex's triangles, from an independent ray cast.
    from spheremap.scene.gl_camera import pixel_rays, projection_matrix

    c = scene.camera
    dirs = pixel_rays(v, projection_matrix(c), c.width, c.height).reshape(-1, 3)
    origins = np.broadcast_to(np.asarray(c.origin, np.float64), dirs.shape)
    m = object_mesh(scene.objects[0])
    hits = sm.intersect_mesh(
        m["positions"], m["normals"], m["faces"], np.ascontiguousarray(origins), dirs
    )
    prim = np.asarray(hits["prim"]).reshape(c.height, c.width)
    touching = np.zeros(prim.shape, bool)
    hit = prim >= 0
    touching[hit] = np.isin(np.asarray(m["faces"]), graze).any(axis=1)[prim[hit]]
    assert (both & touching).sum() > 10
    # Those triangles smear across the map (measured max 141); everywhere else the two
    # agree to the float32 level of conformance.BOUNDS (2e-4).
    assert rel[both & touching].max() > 1.0
    assert rel[both & ~touching].max() < 2e-4


def test_per_vertex_texgen_is_interpolated_perspective_correctly():
    """A quad receding from 1 to 33 units along the view, its vertex normals chosen so that
    the four vertices' (u, v) lie far apart, drawn through a map whose texels hold their own
    (u, v): each pixel shows its interpolated (u, v). Checked against GL's perspective-correct
    formula from the projected vertices (screen-space barycentrics λ and clip w:
    Σ λᵢ aᵢ/wᵢ / Σ λᵢ/wᵢ), independent of the renderer's ray-cast barycentrics, on a case
    where affine interpolation (Σ λᵢ aᵢ) is off by far more than the tolerance."""
    from spheremap.scene.gl_camera import projection_matrix, view_matrix
    from spheremap.scene.model import Camera

    cam = Camera(origin=(0.0, 0.6, 3.0), target=(0.0, -0.5, -10.0), fov=50.0, width=96, height=72)
    v, proj = view_matrix(cam), projection_matrix(cam)
    pos = np.array([[-2, -0.5, 2], [2, -0.5, 2], [2, -0.5, -30], [-2, -0.5, -30]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    # The (s, t) wanted at each vertex, and the normal that reflects its eye ray there:
    # R = 2 Pz P - z (the map's inverse), N ∝ V - R.
    want_st = np.array([[-0.6, -0.4], [0.5, -0.5], [0.4, 0.6], [-0.4, 0.4]])
    eye = pos.astype(np.float64) @ v[:3, :3].T + v[:3, 3]
    vv = eye / np.linalg.norm(eye, axis=1, keepdims=True)
    r = ind.sphere_dir(want_st[:, 0], want_st[:, 1])
    n_eye = (vv - r) / np.linalg.norm(vv - r, axis=1, keepdims=True)
    normals = (n_eye @ v[:3, :3]).astype(np.float32)  # eye -> world: the rotation's transpose
    # The vertices' (u, v) by the literal GL formula from the float32 inputs the core gets.
    n32 = normals.astype(np.float64) @ v[:3, :3].T
    r32 = ind.reflect(vv, n32 / np.linalg.norm(n32, axis=1, keepdims=True))
    vertex_uv = ind.gl_texgen(r32)
    size = 1024
    uvmap = np.zeros((size, size, 3), np.float32)
    c = (np.arange(size) + 0.5) / size
    uvmap[..., 0] = c[None, :]
    uvmap[..., 1] = 1.0 - c[:, None]  # row 0 at the top: v = 1 - (j + 1/2)/N
    env = np.zeros((8, 16, 3), np.float32)
    out = sm.render(
        env,
        mesh={"positions": pos, "normals": normals, "faces": faces},
        origin=cam.origin,
        target=cam.target,
        up=cam.up,
        fov=cam.fov_x,
        width=cam.width,
        height=cam.height,
        method="spheremap-vertex",
        smap=uvmap,
    )
    # Screen positions and clip w of the vertices, and of every pixel centre.
    clip = np.c_[pos.astype(np.float64), np.ones(4)] @ (proj @ v).T
    w = clip[:, 3]
    xy = clip[:, :2] / w[:, None]
    px = 2 * (np.arange(cam.width) + 0.5) / cam.width - 1
    py = 1 - 2 * (np.arange(cam.height) + 0.5) / cam.height
    p = np.stack(np.meshgrid(px, py), -1)
    got = out["color"][..., :2].astype(np.float64)
    perspective = np.full(got.shape, np.nan)
    affine = np.full(got.shape, np.nan)
    for tri in faces:
        a, b, cc = xy[tri]
        m = np.array([b - a, cc - a]).T
        lam12 = np.linalg.solve(m, (p - a).reshape(-1, 2).T).T.reshape(*p.shape[:2], 2)
        lam = np.concatenate([1 - lam12.sum(-1, keepdims=True), lam12], -1)
        inside = np.all(lam >= 0, axis=-1)
        att = vertex_uv[tri]
        q = lam / w[tri]
        pc = (q[..., :, None] * att).sum(-2) / q.sum(-1, keepdims=True)
        af = (lam[..., :, None] * att).sum(-2)
        perspective[inside], affine[inside] = pc[inside], af[inside]
    # Compared where the renderer hit, the formula's pixel is inside a triangle (away from
    # the shared edge, where the two can pick different sides), and the map is linear (not
    # the clamp band of half a texel at its border).
    ok = out["mask"] & np.all(np.isfinite(perspective), axis=-1)
    ok &= np.all((perspective > 1 / size) & (perspective < 1 - 1 / size), axis=-1)
    assert ok.sum() > 1500
    # 1e-5: the map's f32 texels and one f32 rounding of the bilinear result (~1e-7), and the
    # rays of GL's matrices against the core's camera (~1e-7 rad, moving a hit 33 units away
    # by ~3e-6, i.e. (u, v) by ~1e-7 over the quad's span of ~0.5).
    err = np.abs(got - perspective)[ok]
    assert err.max() < 1e-5, err.max()
    # Measured: at most 3.9e-8 on 2994 pixels. The case tells the two apart: affine
    # interpolation is off by far more (measured median 0.33), so an affine renderer fails.
    gap = np.abs(affine - perspective).max(axis=-1)[ok]
    assert np.median(gap) > 1000 * 1e-5
