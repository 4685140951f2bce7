"""Meshes from Python: the file readers' errors, the gate, and the same meshes in Mitsuba
(``mi.Mesh`` through :mod:`spheremap.mitsuba_mesh`) hit where our BVH hits."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

import spheremap
from spheremap.mitsuba.mesh import MeshGateWarning, mitsuba_mesh, mitsuba_mesh_from

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")


def test_missing_file_is_file_not_found_naming_it(tmp_path: Path) -> None:
    p = tmp_path / "absent.obj"
    with pytest.raises(FileNotFoundError, match=r"absent\.obj"):
        spheremap.load_mesh(p)


def test_unknown_format_is_unsupported_naming_it(tmp_path: Path) -> None:
    p = tmp_path / "model.stl"
    p.write_bytes(b"solid x\nendsolid x\n")
    with pytest.raises(spheremap.UnsupportedFormatError, match=r"model\.stl"):
        spheremap.load_mesh(p)
    q = tmp_path / "weird.ply"
    q.write_text("ply\nformat binary_middle_endian 1.0\nend_header\n")
    with pytest.raises(spheremap.UnsupportedFormatError, match="binary_middle_endian"):
        spheremap.load_mesh(q)


def test_malformed_obj_is_bad_file_naming_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(spheremap.BadFileError, match="line 4"):
        spheremap.load_mesh(p)


def test_obj_without_normals_and_with_bad_triangles_reports_them(tmp_path: Path) -> None:
    p = tmp_path / "sq.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 2\n")
    m = spheremap.load_mesh(p)
    assert m["normals_computed"]
    assert (m["skipped_degenerate"], m["skipped_non_finite"]) == (1, 1)
    assert m["faces"].shape == (1, 3) and m["faces"].dtype == np.uint32
    np.testing.assert_array_equal(m["normals"][:3], [[0, 0, 1]] * 3)


@needs_mitsuba
@pytest.mark.mitsuba
def test_mitsuba_mesh_from_warns_about_what_the_gate_changed(tmp_path: Path) -> None:
    p = tmp_path / "sq.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 2\n")
    with pytest.warns(MeshGateWarning, match="computed.*1 degenerate.*1 non-finite"):
        mitsuba_mesh_from(spheremap.load_mesh(p))
    clean = spheremap.generate_mesh("icosphere", subdivisions=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mitsuba_mesh_from(clean)


def test_make_mesh_and_generate_mesh_errors() -> None:
    with pytest.raises(ValueError, match="unknown mesh kind"):
        spheremap.generate_mesh("cube")
    with pytest.raises(ValueError, match="no parameter"):
        spheremap.generate_mesh("torus", radius=2)
    with pytest.raises(TypeError, match="must be a number"):
        spheremap.generate_mesh("torus", rings="many")
    p = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match="faces\\[0\\]\\[2\\]"):
        spheremap.make_mesh(p, None, np.array([[0, 1, -1]]))
    with pytest.raises(TypeError, match="integer"):
        spheremap.make_mesh(p, None, np.array([[0.0, 1.0, 2.0]]))
    with pytest.raises(ValueError, match="no usable triangles"):
        spheremap.make_mesh(p, None, np.array([[0, 1, 2]], np.uint32))
    assert set(spheremap.mesh_kinds()) >= {"bowl", "torus", "faceted"}


def _rays(n: int, seed: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Rays from radius 3 towards points within radius 1.3 (hits, misses and near-misses),
    rounded to float32 so both tracers see the same rays."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= 3.0 / np.linalg.norm(o, axis=1, keepdims=True)
    t = rng.uniform(-1.3, 1.3, size=(n, 3))
    d = t - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), d.astype(np.float32)


def _mitsuba_hits(mesh: dict, o: npt.NDArray, d: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
    from spheremap.mitsuba.variant import mitsuba as _mitsuba

    mi = _mitsuba()
    scene = mi.load_dict(
        {"type": "scene", "m": mitsuba_mesh(mesh["positions"], mesh["normals"], mesh["faces"])}
    )
    if mi.variant().startswith("scalar_"):
        ts, prims = [], []
        for a, b in zip(o, d, strict=True):
            si = scene.ray_intersect(mi.Ray3f(mi.Point3f(*a), mi.Vector3f(*b)))
            ts.append(float(si.t))
            prims.append(int(si.prim_index))
        return np.array(ts), np.array(prims)
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(o.T), mi.Vector3f(d.T)))
    return np.array(si.t, dtype=np.float64), np.array(si.prim_index, dtype=np.int64)


@needs_mitsuba
@pytest.mark.mitsuba
@pytest.mark.parametrize("kind", spheremap.mesh_kinds())
def test_mitsuba_and_our_bvh_agree_on_every_generator(kind: str) -> None:
    mesh = spheremap.generate_mesh(kind)
    o, d = _rays(400, seed=len(kind))
    ours = spheremap.intersect_mesh(mesh["positions"], mesh["normals"], mesh["faces"], o, d)
    t_mi, prim_mi = _mitsuba_hits(mesh, o, d)
    hit_ours, hit_mi = np.isfinite(ours["t"]), np.isfinite(t_mi)
    assert hit_ours.sum() > 50, "the rays must hit the mesh"
    # Mitsuba intersects in float32, we in float64: they can disagree only for rays within
    # float32 rounding of a silhouette edge, i.e. (on our side) a barycentric weight near 0.
    b = ours["bary"]
    w = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], axis=1)
    near_edge = np.abs(w).min(axis=1) < 1e-4
    differ = hit_ours != hit_mi
    assert not (differ & ~near_edge & hit_ours).any(), "Mitsuba misses a clear hit"
    # The other way round (Mitsuba hits, we miss) is a graze of a silhouette within float32
    # rounding; our test is watertight, so it cannot be a crack. Random rays almost never
    # graze that closely: at most 2 of 400.
    assert (differ & hit_mi).sum() <= 2
    both = hit_ours & hit_mi
    # float32 level: Mitsuba's t carries the rounding of float32 arithmetic on coordinates
    # of size ~3 (a few ulps of 2.4e-7 each), amplified by 1/cos at oblique hits; 2e-5
    # relative is ~80 float32 ulps, far below any geometric disagreement (>1e-3 here).
    np.testing.assert_allclose(t_mi[both], ours["t"][both], rtol=2e-5)
    same_prim = prim_mi[both] == ours["prim"][both]
    assert (same_prim | near_edge[both]).all(), "a different triangle away from any edge"


@needs_mitsuba
@pytest.mark.mitsuba
def test_mitsuba_reads_our_ply(tmp_path: Path) -> None:
    from spheremap.mitsuba.variant import mitsuba as _mitsuba

    mi = _mitsuba()
    mesh = spheremap.generate_mesh("bowl", rings=5, segments=12)
    path = tmp_path / "bowl.ply"
    spheremap.write_mesh_ply(path, mesh["positions"], mesh["normals"], mesh["faces"])
    assert [p.name for p in tmp_path.iterdir()] == ["bowl.ply"], "no temporary left behind"
    shape = mi.load_dict({"type": "ply", "filename": str(path)})
    assert (shape.vertex_count(), shape.face_count()) == (
        len(mesh["positions"]),
        len(mesh["faces"]),
    )
    params = mi.traverse(shape)
    np.testing.assert_array_equal(
        np.array(params["faces"]).reshape(-1, 3), mesh["faces"], "faces round-trip exactly"
    )
    back = spheremap.load_mesh(path)
    np.testing.assert_array_equal(back["positions"], mesh["positions"])
    # Reading passes the normals through the gate again, which renormalises them in float32:
    # a unit vector already rounded to float32 can move by one ulp (<= 2^-24 per component).
    np.testing.assert_allclose(back["normals"], mesh["normals"], rtol=0, atol=2.0**-23)


def test_intersect_mesh_misses_and_refuses_unclean_meshes() -> None:
    m = spheremap.generate_mesh("flat_mirror")
    o = np.array([[0.2, 0.3, 1.0], [5.0, 5.0, 1.0], [0.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    r = spheremap.intersect_mesh(m["positions"], m["normals"], m["faces"], o, d)
    np.testing.assert_allclose(r["t"], [1.0, np.inf, np.inf])  # dirs are normalised
    assert r["prim"].dtype == np.int64 and list(r["prim"][1:]) == [-1, -1]
    np.testing.assert_array_equal(r["normal"], [[0, 0, 1], [0, 0, 0], [0, 0, 0]])
    faces = np.vstack([m["faces"], [[0, 0, 1]]])
    with pytest.raises(ValueError, match="make_mesh first"):
        spheremap.intersect_mesh(m["positions"], m["normals"], faces, o, d)
    with pytest.raises(ValueError, match="non-finite"):
        spheremap.intersect_mesh(m["positions"], m["normals"], m["faces"], o * np.nan, d)
