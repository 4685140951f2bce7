"""Suite-wide policy.

- In CI (``CI`` set) nothing may be skipped: ``.ci/run`` installs every dependency, so a skip
  there means a missing install step, and it is turned into a failure. On a user's machine a
  skip is allowed, and reported loudly at the end of the run.
- On failure, tests that compare images write them under ``test-failures/`` (see
  :func:`failure_dir`) and name the folder in the assertion message.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

IN_CI = bool(os.environ.get("CI"))
FAILURES = Path(__file__).resolve().parent.parent / "test-failures"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if IN_CI and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped in CI, where nothing may be skipped: {reason}"


def pytest_terminal_summary(terminalreporter):
    skipped = terminalreporter.stats.get("skipped", [])
    if skipped and not IN_CI:
        terminalreporter.write_sep(
            "!",
            f"{len(skipped)} test(s) SKIPPED for a missing dependency; CI fails on these",
            red=True,
            bold=True,
        )


@pytest.fixture
def failure_dir(request) -> Path:
    """A per-test folder for images written when a comparison fails (created on demand)."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid)
    return FAILURES / name
