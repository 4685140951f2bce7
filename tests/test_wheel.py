"""Installable anywhere: the wheel a user gets, installed with its extras into a fresh virtual
environment and run from a folder outside the checkout, does the main jobs.

Slow (a release wheel build that reuses ``target/``, a venv, pip from its cache, a full
default report): a few minutes. ``make test`` and CI run it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> str:
    proc = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def _tree(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_size for p in folder.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path: Path) -> None:
    maturin = Path(sys.executable).with_name("maturin")
    wheels = tmp_path / "wheels"
    _run(
        [str(maturin), "build", "--release", "-q", "-o", str(wheels)],
        REPO,
        dict(os.environ),
        timeout=1200,
    )
    (wheel,) = wheels.glob("spheremap-*.whl")

    venv = tmp_path / "venv"
    clean = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path, clean, timeout=300)
    py = venv / "bin" / "python"
    _run(
        [str(py), "-m", "pip", "install", "-q", f"{wheel}[reference,report]"],
        tmp_path,
        clean,
        timeout=1200,
    )
    site = Path(_run([str(py), "-c", "import spheremap, os; print(os.path.dirname("
                      "spheremap.__file__))"], tmp_path, clean, 120).strip())  # fmt: skip
    assert REPO not in site.parents, site  # the installed package, not the checkout
    before = _tree(site)

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**clean, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    exe = str(venv / "bin" / "spheremap")
    version = _run([exe, "--version"], work, env, 60).strip()
    import spheremap

    assert version == f"spheremap {spheremap.__version__}"
    _run([exe, "render", "hdri_sphere", "--out", "x.exr"], work, env, 300)
    _run([exe, "render", "hdri_sphere", "--mitsuba", "--out", "r.exr"], work, env, 600)
    metrics = json.loads(_run([exe, "compare", "x.exr", "r.exr"], work, env, 300))
    assert metrics["test_nan"] == 0 and metrics["frame_rmse"] > 0  # two different renders
    _run([exe, "report", "--out", "rep"], work, env, 1800)
    page = (work / "rep" / "index.html").read_text(encoding="utf-8")
    assert "Error by source, per library scene" in page
    rows = json.loads((work / "rep" / "results.json").read_text())["rows"]
    assert [r["size"] for r in rows] == [64, 128, 256, 512, 1024]
    # The library's references were rendered into the user's cache, nothing into the package.
    cached = sorted(p.name for p in (tmp_path / "cache" / "spheremap" / "references").iterdir())
    assert "hdri_sphere.json" in cached and "parallax.var.exr" in cached
    after = {k: v for k, v in _tree(site).items() if "__pycache__" not in k}
    assert after == {k: v for k, v in before.items() if "__pycache__" not in k}
