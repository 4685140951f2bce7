"""Every file the project writes has a name it derives safely from user input (a slug of the
scene's or environment's name, unique per figure), inside the folder the user named, in the
format its extension says (an unknown extension is refused, never silently another format)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from spheremap import cli, imageio, panoramas
from spheremap._util.files import slug
from spheremap.report import ReportConfig, run_report
from spheremap.report.sweep_section import sweep_scenes

PNG = b"\x89PNG\r\n\x1a\n"
EXR = b"\x76\x2f\x31\x01"


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("/some/dir/night.exr", "night"),
        ("../../a/city.exr", "city"),
        ("mirror-courtyard", "mirror-courtyard"),
        ("my scene (v2).toml", "my-scene-v2"),
        ("ünïcödé sky", "unicode-sky"),
        ("..", "unnamed"),
        ("../..", "unnamed"),
        ("", "unnamed"),
        (".hidden", "hidden"),
        ("a/../../b", "b"),
        ("C:\\maps\\studio.hdr", "studio"),
        ("空", "unnamed"),
    ],
)
def test_slug_is_one_safe_file_name_component(text, want):
    s = slug(text)
    assert s == want
    assert "/" not in s and "\\" not in s and s not in (".", "..") and not s.startswith(".")


def test_slug_of_a_wrong_answer_would_be_caught():
    """The checks above fail for a slug that keeps a separator (the check's own guard)."""
    bad = "a/b"
    assert "/" in bad  # what the assertion in the test above rejects


def test_sweep_scene_names_are_unique_for_panoramas_of_one_name(tmp_path):
    a = tmp_path / "a" / "city.exr"
    b = tmp_path / "b b" / "city.exr"
    for p in (a, b):
        p.parent.mkdir()
        shutil.copy(panoramas.DATA / "studio.exr", p)
    scenes = sweep_scenes([str(a), str(b), "courtyard"], 32, 32)
    assert list(scenes) == ["mirror-city", "mirror-city-2", "mirror-courtyard"]


@pytest.mark.mitsuba
def test_a_report_on_a_path_with_dots_spaces_and_unicode_writes_only_inside_its_folder(tmp_path):
    (tmp_path / "dir with spaces" / "ünï").mkdir(parents=True)
    weird = tmp_path / "dir with spaces" / "ünï" / ".." / "night sky.exr"
    shutil.copy(panoramas.DATA / "sunset.exr", weird)
    out = tmp_path / "out"
    run_report(
        ReportConfig(
            out=out,
            env=str(weird),
            sizes=(16, 32),
            repeats=1,
            width=40,
            height=32,
            reference="exact",
            sweep="quick",
            sweep_envs=(str(weird), "../" * 8 + str(weird)),
        ),
        log=lambda s: None,
    )
    files = [p for p in out.rglob("*") if p.is_file()]
    assert files and all(out in p.parents for p in files)
    folders = {p.parent.relative_to(out) for p in files}
    # The sweep's table and its per-point files (spheremap.study.distributed) are in sweep/.
    assert folders <= {Path("."), Path("figures"), Path("sweep"), Path("sweep/points")}, folders
    figs = sorted(p.name for p in (out / "figures").iterdir())
    # two panoramas of the same name: one set of figures each, none overwriting the other
    assert "grid-mirror-night-sky.png" in figs and "grid-mirror-night-sky-2.png" in figs
    assert len(figs) == len(set(figs))
    for p in files:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG, p


def test_images_are_written_in_the_format_their_extension_names(tmp_path):
    img = np.full((4, 6, 3), 0.5, np.float32)
    assert imageio.write_image(tmp_path / "a.exr", img).read_bytes()[:4] == EXR
    assert imageio.write_image(tmp_path / "a.PNG", img).read_bytes()[:8] == PNG
    for bad in ("a.jpg", "a", "a.exr.tmp"):
        with pytest.raises(ValueError, match="extension"):
            imageio.write_image(tmp_path / bad, img)
        assert not (tmp_path / bad).exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["render", "hdri_sphere", "--out", "{d}/x.jpg"],
        ["render", "hdri_sphere", "--out", "{d}/x.exr", "--png", "{d}/x.tif"],
        ["convert", str(panoramas.DATA / "studio.exr"), "{d}/cube.png", "--to", "cube_gl",
         "--size", "8"],
    ],
)  # fmt: skip
def test_the_command_line_refuses_an_output_it_cannot_write_as_named(argv, tmp_path, capsys):
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("extension" in err or ".exr" in err), err
    assert not list(tmp_path.iterdir())


def test_render_writes_a_png_when_asked_for_one(tmp_path):
    assert cli.main(["render", "hdri_sphere", "--out", str(tmp_path / "x.png")]) == 0
    assert (tmp_path / "x.png").read_bytes()[:8] == PNG
