"""Suite-wide policy.

- In CI (``CI`` set) nothing may be skipped: ``.ci/run`` installs every dependency, so a skip
  there means a missing install step, and it is turned into a failure. On a user's machine a
  skip is allowed, and reported loudly at the end of the run.
- On failure, tests that compare images write them under ``test-failures/<test id>/`` as
  EXR (a test registers them in ``request.node.user_properties`` as ``("images", {...})``),
  and the report names the folder.
- Property tests (hypothesis) run under a profile: ``default`` draws 300 new examples per
  property each run; ``ci`` the same number from a fixed seed, so that CI's gate is
  reproducible; ``explore`` (``make explore``) 20 000. ``HYPOTHESIS_PROFILE`` picks one.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

#: pytester runs the plugin of spheremap.testing in an outside project (tests/test_harness.py).
pytest_plugins = ["pytester"]

IN_CI = bool(os.environ.get("CI"))
FAILURES = Path(__file__).resolve().parent.parent / "test-failures"

# deadline=None: the first call of a property may build caches; timing is not what is tested.
_BASE = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("default", max_examples=300, **_BASE)
settings.register_profile("ci", max_examples=300, derandomize=True, database=None, **_BASE)
settings.register_profile("explore", max_examples=20_000, **_BASE)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if IN_CI else "default"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when == "call" and report.failed:
        _write_failure_images(item, report)
    if IN_CI and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped in CI, where nothing may be skipped: {reason}"


def _write_failure_images(item, report) -> None:
    """Writes the images a test registered as ``("images", {name: array})`` in its
    ``user_properties`` to its failure folder, and names the folder in the report."""
    images = dict(item.user_properties).get("images")
    if not images:
        return
    import spheremap as sm

    folder = FAILURES / re.sub(r"[^A-Za-z0-9_.-]+", "_", item.nodeid)
    folder.mkdir(parents=True, exist_ok=True)
    import numpy as np

    for name, img in images.items():
        img = np.asarray(img, dtype=np.float32)
        if img.ndim == 2:  # a scalar error map: grey, as write_exr writes RGB
            img = np.repeat(img[..., None], 3, axis=-1)
        sm.write_exr(folder / name, img)
    report.sections.append(("images of the failed comparison", f"written to {folder}"))


def pytest_terminal_summary(terminalreporter):
    skipped = terminalreporter.stats.get("skipped", [])
    if skipped and not IN_CI:
        terminalreporter.write_sep(
            "!",
            f"{len(skipped)} test(s) SKIPPED for a missing dependency; CI fails on these",
            red=True,
            bold=True,
        )
