"""The camera in GL's terms (``spheremap.scene.gl_camera``): the view and projection matrices
reproduce Mitsuba's camera ray for ray, ``fov_axis = "y"`` is converted once and agrees with
Mitsuba's own ``fov_axis``, a camera given as GL matrices round-trips, and bad matrices are
specific errors naming key and line.

Each agreement test is shown to be able to fail by a wrong convention in the same test: a
half-pixel shift of the pixel centres and a flipped row order both move the rays by far more
than the tolerance (``test_the_tolerance_sees_a_half_pixel_shift_and_a_row_flip``)."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from spheremap.scene import SceneError, parse_scene
from spheremap.scene.gl_camera import (
    camera_from_gl,
    camera_json,
    pixel_rays,
    projection_matrix,
    view_matrix,
)
from spheremap.scene.model import Camera, horizontal_fov

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not installed")

#: The issue's bound: the same pixel's ray within 1e-6 (Mitsuba traces float32 rays, whose
#: unit directions carry ~1e-7 rounding; a half-pixel shift at 64 px and 40 degrees moves a
#: ray by ~5e-3, a flipped row order by up to the whole fov).
RAY_TOLERANCE = 1e-6

CAMERAS = [
    Camera(),
    Camera(origin=(2.5, 2.0, 2.5), up=(0.2, 1.0, 0.0), fov=35.0, width=48, height=32),
    Camera(origin=(0.3, -1.2, -5.0), target=(0.1, 0.4, 0.2), fov=70.0, width=24, height=40),
    Camera(origin=(1.0, 2.0, 3.0), fov=50.0, fov_axis="y", width=40, height=24),
]


def core_rays(c: Camera) -> np.ndarray:
    """The rays of ``src/render/camera.rs`` (Mitsuba's perspective + look_at, fov along x), written
    out in float64 from its convention: ``f + (2sx-1) t right + (1-2sy) t (H/W) up'``."""
    o, tgt, up = (np.asarray(v, np.float64) for v in (c.origin, c.target, c.up))
    f = (tgt - o) / np.linalg.norm(tgt - o)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = math.tan(math.radians(c.fov_x) / 2)
    sx = (np.arange(c.width) + 0.5) / c.width
    sy = (np.arange(c.height) + 0.5) / c.height
    cx = (2 * sx - 1) * t
    cy = (1 - 2 * sy) * t * c.height / c.width
    d = f + cx[None, :, None] * r + cy[:, None, None] * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def mitsuba_rays(c: Camera, sensor: dict | None = None) -> np.ndarray:
    """Mitsuba's own pixel-centre rays of ``c``'s sensor (or of ``sensor``), (H, W, 3)."""
    from spheremap.mitsuba.scene import sensor_dict
    from spheremap.mitsuba.variant import mitsuba

    mi = mitsuba()
    s = mi.load_dict(sensor or sensor_dict(mi, c))
    jj, ii = np.meshgrid(np.arange(c.height), np.arange(c.width), indexing="ij")
    x = ((ii.ravel() + 0.5) / c.width).astype(np.float32)
    y = ((jj.ravel() + 0.5) / c.height).astype(np.float32)
    if mi.variant().startswith("scalar"):
        d = [
            np.array(s.sample_ray(0.0, 0.5, [a, b], [0.5, 0.5])[0].d)
            for a, b in zip(x, y, strict=True)
        ]
        out = np.array(d, dtype=np.float64)
    else:
        n = x.size
        ray, _ = s.sample_ray(
            mi.Float(np.zeros(n, np.float32)),
            mi.Float(np.full(n, 0.5, np.float32)),
            mi.Point2f(x, y),
            mi.Point2f(np.full(n, 0.5, np.float32), np.full(n, 0.5, np.float32)),
        )
        out = np.array(ray.d, dtype=np.float64).T
    return out.reshape(c.height, c.width, 3)


def gl_rays(c: Camera) -> np.ndarray:
    return pixel_rays(view_matrix(c), projection_matrix(c), c.width, c.height)


def worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).max())


@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: f"{c.width}x{c.height}-{c.fov_axis}")
def test_the_gl_matrices_give_the_cores_rays(cam):
    # Both float64: the only difference is rounding (1e-12 is ~1e4 ulps of headroom for the
    # 4x4 inverse inside pixel_rays).
    assert worst(gl_rays(cam), core_rays(cam)) < 1e-12


@needs_mitsuba
@pytest.mark.mitsuba
@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: f"{c.width}x{c.height}-{c.fov_axis}")
def test_the_gl_matrices_reproduce_mitsubas_camera_rays(cam):
    assert worst(gl_rays(cam), mitsuba_rays(cam)) < RAY_TOLERANCE


@needs_mitsuba
@pytest.mark.mitsuba
def test_fov_axis_y_is_converted_once_and_agrees_with_mitsubas_own_fov_axis():
    from spheremap.mitsuba.scene import sensor_dict
    from spheremap.mitsuba.variant import mitsuba

    cam = Camera(fov=50.0, fov_axis="y", width=40, height=24)
    own = sensor_dict(mitsuba(), cam)
    assert own["fov_axis"] == "x" and own["fov"] == pytest.approx(cam.fov_x, abs=0)
    theirs = dict(own, fov=cam.fov, fov_axis="y")  # Mitsuba converts it itself
    assert worst(mitsuba_rays(cam, theirs), mitsuba_rays(cam)) < RAY_TOLERANCE
    assert worst(gl_rays(cam), mitsuba_rays(cam, theirs)) < RAY_TOLERANCE
    # fov along y on a square film is fov along x; on a wide film fov_x > fov_y.
    assert horizontal_fov(50.0, "y", 32, 32) == pytest.approx(50.0, abs=1e-12)
    assert cam.fov_x > cam.fov and cam.fov_y == pytest.approx(50.0, abs=1e-12)


def test_the_tolerance_sees_a_half_pixel_shift_and_a_row_flip():
    """The wrong conventions a GL port makes, against the right rays: each moves them by far
    more than RAY_TOLERANCE, so the agreement tests above can fail."""
    cam = CAMERAS[1]
    right = core_rays(cam)
    # The same camera's rays through the pixels' corners instead of their centres:
    v, p = view_matrix(cam), projection_matrix(cam)
    inv = np.linalg.inv(p @ v)
    x = 2.0 * np.arange(cam.width) / cam.width - 1.0  # i instead of i + 1/2
    y = 1.0 - 2.0 * (np.arange(cam.height) + 0.5) / cam.height
    xx, yy = np.meshgrid(x, y)
    ends = []
    for z in (-1.0, 1.0):
        w = np.stack([xx, yy, np.full_like(xx, z), np.ones_like(xx)], -1) @ inv.T
        ends.append(w[..., :3] / w[..., 3:])
    shifted = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0], axis=-1, keepdims=True)
    assert worst(shifted, right) > 1000 * RAY_TOLERANCE
    assert worst(right[::-1], right) > 1000 * RAY_TOLERANCE


@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: f"{c.width}x{c.height}-{c.fov_axis}")
def test_a_camera_given_as_gl_matrices_round_trips(cam):
    fields = camera_from_gl(view_matrix(cam), projection_matrix(cam), cam.width, cam.height)
    back = Camera(**fields, width=cam.width, height=cam.height)
    assert back.fov_axis == "y"
    assert back.fov_y == pytest.approx(cam.fov_y, rel=1e-12)
    assert (back.near, back.far) == pytest.approx((cam.near, cam.far), rel=1e-9)
    assert worst(gl_rays(back), core_rays(cam)) < 1e-12
    np.testing.assert_allclose(view_matrix(back), view_matrix(cam), atol=1e-12)


def _look_at(eye, centre, up) -> np.ndarray:
    """gluLookAt, as the GL manual writes it (an independent spelling of the view matrix)."""
    eye, centre, up = (np.asarray(v, float) for v in (eye, centre, up))
    f = (centre - eye) / np.linalg.norm(centre - eye)
    s = np.cross(f, up / np.linalg.norm(up))
    u = np.cross(s / np.linalg.norm(s), f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s / np.linalg.norm(s), u, -f
    t = np.eye(4)
    t[:3, 3] = -eye
    return m @ t


def _rows(m) -> str:
    """A matrix as a TOML array of rows (a string is passed through: malformed input)."""
    if isinstance(m, str):
        return m
    return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in m) + "]"


def _perspective(fovy, aspect, near, far) -> np.ndarray:
    """gluPerspective, as the GL manual writes it."""
    f = 1 / math.tan(math.radians(fovy) / 2)
    return np.array(
        [
            [f / aspect, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
            [0, 0, -1, 0],
        ]
    )


def test_a_scene_file_takes_a_gl_programs_matrices():
    view = _look_at((1, 2, 5), (0, 0, 0), (0, 1, 0))
    proj = _perspective(45.0, 4 / 3, 0.1, 100.0)
    s = parse_scene(
        f"[camera]\nwidth = 64\nheight = 48\nview = {_rows(view)}\nprojection = {_rows(proj)}\n"
    )
    c = s.camera
    assert c.fov_axis == "y" and c.fov == pytest.approx(45.0, rel=1e-12)
    assert c.origin == pytest.approx((1, 2, 5), abs=1e-12)
    assert (c.near, c.far) == pytest.approx((0.1, 100.0), rel=1e-9)
    assert worst(pixel_rays(view, proj, 64, 48), core_rays(c)) < 1e-12
    js = camera_json(c)
    np.testing.assert_allclose(js["view"], view, atol=1e-12)
    np.testing.assert_allclose(js["projection"], proj, rtol=1e-9, atol=1e-12)
    assert js["fov_y_degrees"] == pytest.approx(45.0) and js["width"] == 64
    assert "row 0" in js["row_order"]


def test_fov_axis_in_a_scene_file():
    c = parse_scene('[camera]\nfov = 30\nfov_axis = "y"\nwidth = 64\nheight = 32\n').camera
    assert c.fov_y == pytest.approx(30.0) and c.fov_x == pytest.approx(
        math.degrees(2 * math.atan(math.tan(math.radians(15)) * 2))
    )
    e = _err('[camera]\nfov_axis = "diagonal"\n')
    assert e.line == 2 and e.key == "camera.fov_axis" and "x, y" in e.message


def _err(text: str) -> SceneError:
    with pytest.raises(SceneError) as e:
        parse_scene(text)
    return e.value


GOOD_VIEW = view_matrix(Camera())
GOOD_PROJ = projection_matrix(Camera())


def _toml(view=GOOD_VIEW, proj=GOOD_PROJ, extra: str = "") -> str:
    return f"[camera]\n{extra}view = {_rows(view)}\nprojection = {_rows(proj)}\n"


def _scaled() -> np.ndarray:
    v = GOOD_VIEW.copy()
    v[0, :3] *= 1.001
    return v


def _mirrored() -> np.ndarray:
    v = GOOD_VIEW.copy()
    v[0] *= -1
    return v


def _ortho() -> np.ndarray:
    p = np.diag([1.0, 1.0, -0.01, 1.0])
    return p


def _off_centre() -> np.ndarray:
    p = GOOD_PROJ.copy()
    p[0, 2] = 0.1
    return p


def _wide() -> np.ndarray:
    p = GOOD_PROJ.copy()
    p[0, 0] *= 0.75
    return p


def _bad_clip() -> np.ndarray:
    p = GOOD_PROJ.copy()
    p[2, 3] = 0.02
    return p


@pytest.mark.parametrize(
    ("view", "proj", "key", "words"),
    [
        ("[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", GOOD_PROJ, "camera.view", "shape (3, 3)"),
        (GOOD_VIEW, "[[1, 0, 0, 0]]", "camera.projection", "shape (1, 4)"),
        (
            "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 'x'], [0, 0, 0, 1]]",
            GOOD_PROJ,
            "camera.view",
            "4x4 matrix of numbers",
        ),
        (
            "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, nan], [0, 0, 0, 1]]",
            GOOD_PROJ,
            "camera.view",
            "non-finite value (nan) at row 2, column 3",
        ),
        (
            GOOD_VIEW,
            "[[inf, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, -0.02], [0, 0, -1, 0]]",
            "camera.projection",
            "non-finite value (inf) at row 0, column 0",
        ),
        (_scaled(), GOOD_PROJ, "camera.view", "not a rigid motion"),
        (_mirrored(), GOOD_PROJ, "camera.view", "mirrors"),
        (GOOD_VIEW, _ortho(), "camera.projection", "orthographic"),
        (GOOD_VIEW, _off_centre(), "camera.projection", "off-centre"),
        (GOOD_VIEW, _wide(), "camera.projection", "aspect"),
        (GOOD_VIEW, _bad_clip(), "camera.projection", "clip planes"),
    ],
    ids=[
        "view-3x3",
        "proj-1x4",
        "view-text",
        "view-nan",
        "proj-inf",
        "scaled",
        "mirrored",
        "orthographic",
        "off-centre",
        "wrong-aspect",
        "bad-clip",
    ],
)
def test_bad_gl_matrices_are_specific_errors_naming_key_and_line(view, proj, key, words):
    e = _err(_toml(view, proj))
    assert e.key == key and words in e.message, str(e)
    assert e.line == (2 if key == "camera.view" else 3), str(e)


def test_gl_matrices_and_look_at_keys_do_not_mix():
    e = _err(_toml(extra="origin = [0, 0, 4]\n"))
    assert e.key == "camera.origin" and "either view and projection" in e.message
    e = _err(f"[camera]\nview = {GOOD_VIEW.tolist()}\n")
    assert "needs both view and projection" in e.message and "projection" in e.message
