"""Fuzzing the scene-file parser (hypothesis; the parser is Python, out of cargo-fuzz's
reach): any text, and any document built from the scene grammar with random keys, types
and values, either parses or raises a :class:`SceneError` that names the file — never
another exception, never a crash."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from spheremap.scene import SceneError, parse_scene
from spheremap.scene.library import LIBRARY

SECTIONS = ("camera", "environment", "approximation", "reference")
KEYS = (
    "origin target up fov width height samples file procedural rotation scale color size "
    "build method filter cube_size map_from seed passes max_depth rr_depth type name "
    "material radius center generator translate rotate sun_direction sun_radius bogus"
).split()
SCALARS = st.one_of(
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.sampled_from(["sphere", "mesh", "generated", "torus", "mirror", "diffuse", "studio"]),
    st.text(max_size=8),
)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4))


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    assert isinstance(v, list)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


@st.composite
def documents(draw: st.DrawFn) -> str:
    lines = []
    for section in draw(st.lists(st.sampled_from(SECTIONS), unique=True, max_size=4)):
        lines.append(f"[{section}]")
        for key in draw(st.lists(st.sampled_from(KEYS), unique=True, max_size=4)):
            lines.append(f"{key} = {_toml_value(draw(VALUES))}")
    for _ in range(draw(st.integers(0, 2))):
        lines.append("[[objects]]")
        for key in draw(st.lists(st.sampled_from(KEYS), unique=True, max_size=5)):
            lines.append(f"{key} = {_toml_value(draw(VALUES))}")
    return "\n".join(lines) + "\n"


def _parses_or_scene_error(text: str) -> None:
    try:
        parse_scene(text, base=LIBRARY)
    except SceneError as e:
        assert str(e).startswith("<scene>"), e


@given(documents())
def test_grammar_documents_parse_or_raise_scene_errors(text):
    _parses_or_scene_error(text)


@given(
    st.sampled_from(sorted(LIBRARY.glob("*.toml"))),
    st.integers(0, 10_000),
    st.integers(0, 8),
    st.text(max_size=6),
)
def test_mutated_library_scenes_parse_or_raise_scene_errors(path, at, cut, insert):
    text = path.read_text()
    k = at % (len(text) + 1)
    _parses_or_scene_error(text[:k] + insert + text[k + cut :])


@given(st.text(max_size=200))
def test_arbitrary_text_parses_or_raises_scene_errors(text):
    _parses_or_scene_error(text)
