"""The scene library: the scene files shipped with the package (``spheremap/data/scenes/``,
with their meshes under ``meshes/``), and how a name on the command line becomes a scene.

A library scene is named by its file's stem (``hdri_sphere``); :func:`resolve_scene` takes
that or the path of a scene file of the user's own (anything ending in ``.toml``, relative to
the current folder). The references of library scenes are cached by
:mod:`spheremap.mitsuba.cache`.
"""

from __future__ import annotations

from pathlib import Path

from spheremap.scene.model import Scene
from spheremap.scene.parse import load_scene

__all__ = [
    "LIBRARY",
    "glossy_scene_names",
    "load_library_scene",
    "mirror_scene_names",
    "resolve_scene",
    "scene_names",
    "scene_path",
]

#: The folder of the library's scene files (package data).
LIBRARY = Path(__file__).resolve().parent.parent / "data" / "scenes"


def scene_names() -> list[str]:
    """The library scenes' names, sorted."""
    return sorted(p.stem for p in LIBRARY.glob("*.toml"))


def mirror_scene_names() -> list[str]:
    """The library scenes whose object under test is a perfect mirror (the sphere-map
    suite's), sorted."""
    return [n for n in scene_names() if load_library_scene(n).material.is_mirror]


def glossy_scene_names() -> list[str]:
    """The library scenes whose object under test is rough, diffuse or a matcap (the glossy
    study's, :mod:`spheremap.study.glossy`), sorted."""
    return [n for n in scene_names() if not load_library_scene(n).material.is_mirror]


def scene_path(name: str) -> Path:
    """The file of library scene ``name``; FileNotFoundError naming the library's scenes."""
    p = LIBRARY / f"{name}.toml"
    if not p.is_file() or Path(name).name != name:
        raise FileNotFoundError(
            f"no library scene {name!r} (library scenes: {', '.join(scene_names())}; "
            "or give the path of a .toml scene file)"
        )
    return p


def load_library_scene(name: str) -> Scene:
    """The library scene ``name``."""
    return load_scene(scene_path(name))


def resolve_scene(spec: str | Path) -> Scene:
    """A scene from a command-line word: a ``.toml`` file's path (the user's own scene), else
    a library scene's name. Raises SceneError for a bad file, FileNotFoundError otherwise."""
    text = str(spec)
    if text.endswith(".toml") or Path(text).is_file():
        return load_scene(Path(text))
    return load_library_scene(text)
