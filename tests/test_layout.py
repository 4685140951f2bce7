"""The architecture as the tree shows it, checked: the package's imports (what import-linter
cannot see), its declared dependencies, its single version, its freedom from process-wide side
effects at import, and the README's Layout section against the files that exist."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import spheremap

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "python" / "spheremap"
#: Import name -> distribution name, for the third-party modules the package may import.
DISTRIBUTION = {
    "numpy": "numpy",
    "matplotlib": "matplotlib",
    "mitsuba": "mitsuba",
    "drjit": "drjit",
    "OpenImageIO": "openimageio",
    "flip_evaluator": "flip-evaluator",
    "skimage": "scikit-image",
    "tqdm": "tqdm",
    "dask": "dask",
    "distributed": "distributed",
    "moderngl": "moderngl",
    "OpenGL": "pyopengl",
    "pytest": "pytest",
}


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _imports(path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every import statement in ``path`` (function-level included),
    and of ``importlib.import_module("x")`` calls with a literal name."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[int, str, list[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module, [a.name for a in node.names]))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            out.append((node.lineno, node.args[0].value, []))
    return out


def test_the_package_imports_its_root_only_for_the_core():
    """import-linter reads ``from spheremap import _core`` as an import of the root package
    (the compiled core is invisible to it) and so ignores imports of the root; this is the
    check that stands in: the root is imported for ``_core`` and ``__version__`` only, so no
    module reaches another layer through the root's re-exports."""
    bad = []
    for path in _modules():
        if path.parent == PACKAGE and path.name in ("__init__.py", "__main__.py"):
            continue
        for line, module, names in _imports(path):
            if module != "spheremap":
                continue
            submodules = {
                n for n in names if (PACKAGE / n).is_dir() or (PACKAGE / f"{n}.py").exists()
            }
            if not names or set(names) - submodules - {"_core", "__version__"}:
                bad.append(f"{path.relative_to(REPO)}:{line}: from spheremap import {names}")
    assert not bad, "\n".join(bad)


def test_the_checker_above_catches_an_import_through_the_root(tmp_path):
    """The AST check sees both spellings of an import through the root."""
    p = tmp_path / "m.py"
    p.write_text("import spheremap as sm\nfrom spheremap import EnvMap\n")
    assert [(m, n) for _, m, n in _imports(p)] == [("spheremap", []), ("spheremap", ["EnvMap"])]


def test_every_third_party_import_is_declared():
    with open(REPO / "pyproject.toml", "rb") as f:
        project = tomllib.load(f)["project"]
    declared = {re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0].lower() for d in project["dependencies"]}
    for deps in project["optional-dependencies"].values():
        declared |= {re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0].lower() for d in deps}
    stdlib = set(sys.stdlib_module_names)
    undeclared = []
    for path in _modules():
        for line, module, _ in _imports(path):
            top = module.split(".")[0]
            if top in stdlib or top in ("spheremap", "__future__"):
                continue
            dist = DISTRIBUTION.get(top)
            if dist is None or dist.lower() not in declared:
                undeclared.append(f"{path.relative_to(REPO)}:{line}: {module} ({dist})")
    assert not undeclared, "imports no [project] dependency or extra declares:\n" + "\n".join(
        undeclared
    )


def test_the_version_has_one_source():
    with open(REPO / "Cargo.toml", "rb") as f:
        cargo = tomllib.load(f)["package"]["version"]
    with open(REPO / "pyproject.toml", "rb") as f:
        project = tomllib.load(f)["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert spheremap.__version__ == cargo == importlib.metadata.version("spheremap")


def test_importing_the_package_imports_no_optional_dependency_and_sets_no_backend():
    code = (
        "import sys, spheremap, spheremap.scene, spheremap.study, spheremap.report, "
        "spheremap.cli, spheremap.gl, spheremap.testing\n"
        "heavy = ['mitsuba', 'drjit', 'matplotlib', 'OpenImageIO', 'flip_evaluator', "
        "'skimage', 'dask', 'distributed', 'tqdm', 'moderngl', 'OpenGL']\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]", out.stdout


def test_drawing_never_switches_the_matplotlib_backend():
    """No module calls ``matplotlib.use`` or imports pyplot (global state of the user's
    session); a figure drawn by the report leaves a non-Agg backend as it was."""
    for path in _modules():
        text = path.read_text(encoding="utf-8")
        assert "matplotlib.use(" not in text, path
        assert not any(m.startswith("matplotlib.pyplot") for _, m, _ in _imports(path)), path
    code = (
        "import matplotlib\n"
        "matplotlib.use('svg')\n"
        "from spheremap.report import figures\n"
        "import tempfile, pathlib\n"
        "d = pathlib.Path(tempfile.mkdtemp())\n"
        "figures.plot_error_by_source([{'scene': 's', 'source': 'a', 'error': 1.0}], d / 'x.png')\n"
        "print(matplotlib.get_backend(), (d / 'x.png').read_bytes()[:4])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "svg b'\\x89PNG'", out.stdout


# --- the README's Layout section -------------------------------------------------------------


def _layout_section() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(r"^## Layout\n(.*?)(?=^## |\Z)", text, re.MULTILINE | re.DOTALL)
    assert m, "README.md has no '## Layout' section"
    return m.group(1)


def _tree_names() -> dict[str, set[str]]:
    """File and folder names under src/ and python/spheremap/ that the Layout section names."""
    rust = {p.relative_to(REPO / "src").as_posix() for p in (REPO / "src").rglob("*.rs")}
    py = {
        p.relative_to(PACKAGE).as_posix()
        for p in PACKAGE.rglob("*.py")
        if "__pycache__" not in p.parts
    }
    return {"src": rust, "python": py}


@pytest.mark.parametrize("side", ["src", "python"])
def test_the_readme_layout_names_every_file_of_the_tree(side: str):
    """Every source file of the core (``src/``) and of the package appears in the Layout
    section, by its path relative to its root (``envmap/param/sphere_gl.rs``,
    ``scene/model.py``) or, for a folder's ``mod.rs``/``__init__.py``, by the folder."""
    layout = _layout_section()
    missing = []
    for name in sorted(_tree_names()[side]):
        folder, _, base = name.rpartition("/")
        if base in ("mod.rs", "__init__.py", "lib.rs", "__main__.py"):
            if folder and f"{folder.rpartition('/')[2]}/" not in layout:
                missing.append(name)
            continue
        if f"`{name}`" not in layout and f"`{base}`" not in layout:
            missing.append(name)
    assert not missing, f"files the README's Layout section does not name: {missing}"


def test_the_readme_layout_names_no_file_that_does_not_exist():
    layout = _layout_section()
    tree = _tree_names()
    bases = {n.rpartition("/")[2] for side in tree.values() for n in side}
    paths = {n for side in tree.values() for n in side}
    ghosts = [
        n
        for n in re.findall(r"`([A-Za-z0-9_/]+\.(?:rs|py))`", layout)
        if n not in paths and n not in bases and not (REPO / n).exists()
    ]
    assert not ghosts, f"the Layout section names files that do not exist: {ghosts}"
