"""Talking to the GL worker (:mod:`spheremap.gl.worker`): started on first use, one per process,
reused, and restarted if it dies.

Nothing here runs at import: :func:`worker` starts the child the first time a GL function is
called. The child gets ``PYOPENGL_PLATFORM=egl``, ``LIBGL_ALWAYS_SOFTWARE=1`` and
``GALLIUM_DRIVER=llvmpipe`` in *its* environment (the caller's process is not changed), and
``PYTHONPATH`` led by the folder this package was imported from, so it runs this very
package. Its stderr (Mesa's warnings) goes to a temporary file, quoted when something fails.

Errors: :class:`GLUnavailable` when there is no usable GL (PyOpenGL missing, no libEGL, no
EGL driver, a worker that cannot start or crashes while creating the context), naming what to
install; ``ValueError`` for input GL refuses (a shader that does not compile); :class:`GLError`
for anything else the worker reports.
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import pickle
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO, Any

__all__ = ["PIP_ADVICE", "GLError", "GLUnavailable", "Worker", "gl_info", "shutdown", "worker"]

#: What to install for the GL reference renderer, on PyPI and in Debian.
PIP_ADVICE = "pip install 'spheremap[gl]' (PyOpenGL)"
APT_ADVICE = "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (Mesa's EGL and llvmpipe)"

#: The child's own environment on top of the caller's (see the module docs).
CHILD_ENV = {
    "PYOPENGL_PLATFORM": "egl",
    "LIBGL_ALWAYS_SOFTWARE": "1",
    "GALLIUM_DRIVER": "llvmpipe",
}


class GLUnavailable(RuntimeError):
    """No usable OpenGL here; the message names the package to install."""


class GLError(RuntimeError):
    """The GL worker failed at an operation (not for want of a driver)."""


def pyopengl_installed() -> bool:
    """Whether PyOpenGL can be found (without importing it)."""
    return importlib.util.find_spec("OpenGL") is not None


def _package_root() -> str:
    return str(Path(__file__).resolve().parents[2])


def _stderr_tail(f: IO[bytes], limit: int = 2000) -> str:
    try:
        f.seek(0)
        text = f.read().decode(errors="replace").strip()
    except (OSError, ValueError):
        return ""
    return text[-limit:]


class Worker:
    """One GL worker process. :meth:`call` sends a request and returns its result; the
    process starts with the first call and is ended by :meth:`close` (or when this process
    exits: the worker sees its input close)."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self._extra_env = dict(env or {})
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: IO[bytes] | None = None
        self._lock = threading.Lock()
        self.pid_owner = os.getpid()

    def _start(self) -> subprocess.Popen[bytes]:
        if not pyopengl_installed():
            raise GLUnavailable(f"the GL reference renderer needs PyOpenGL: {PIP_ADVICE}")
        env = dict(os.environ)
        env.update(CHILD_ENV)
        env.update(self._extra_env)
        path = env.get("PYTHONPATH")
        env["PYTHONPATH"] = _package_root() + (os.pathsep + path if path else "")
        self._stderr = tempfile.TemporaryFile()
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "spheremap.gl.worker"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                env=env,
                close_fds=True,
            )
        except OSError as e:
            raise GLUnavailable(f"cannot start the GL worker process: {e}") from e
        return proc

    def call(self, op: str, **kwargs: Any) -> Any:
        """Runs operation ``op`` of the worker (``op_<op>`` of its context) with ``kwargs``."""
        with self._lock:
            if self._proc is None or self._proc.poll() is not None:
                self._proc = self._start()
            proc = self._proc
            assert proc.stdin is not None and proc.stdout is not None
            try:
                pickle.dump((op, kwargs), proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                proc.stdin.flush()
                status, payload = pickle.load(proc.stdout)
            except (BrokenPipeError, EOFError, pickle.UnpicklingError, OSError) as e:
                code = proc.wait()
                self._proc = None
                tail = _stderr_tail(self._stderr) if self._stderr is not None else ""
                raise GLUnavailable(
                    f"the GL worker process ended (exit status {code}) during {op!r} "
                    f"({type(e).__name__}); its stderr:\n{tail}\n"
                    f"If OpenGL is missing: {APT_ADVICE}; {PIP_ADVICE}"
                ) from None
        if status == "ok":
            return payload
        if status == "unavailable":
            raise GLUnavailable(payload)
        if status == "value":
            raise ValueError(payload)
        raise GLError(payload)

    def close(self) -> None:
        """Ends the worker process (a later :meth:`call` starts a new one)."""
        with self._lock:
            proc, self._proc = self._proc, None
            if proc is not None:
                if proc.stdin is not None:
                    proc.stdin.close()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                if proc.stdout is not None:
                    proc.stdout.close()
            if self._stderr is not None:
                self._stderr.close()
                self._stderr = None


_shared: Worker | None = None
_shared_lock = threading.Lock()


def worker() -> Worker:
    """This process's GL worker, created on first use (a forked child gets its own)."""
    global _shared
    with _shared_lock:
        if _shared is None or _shared.pid_owner != os.getpid():
            _shared = Worker()
            atexit.register(_shared.close)
        return _shared


def shutdown() -> None:
    """Ends this process's GL worker, if one runs (the next GL call starts a fresh one)."""
    global _shared
    with _shared_lock:
        w, _shared = _shared, None
    if w is not None and w.pid_owner == os.getpid():
        w.close()


def gl_info() -> dict[str, Any]:
    """The GL the reference renders with: version, renderer (``llvmpipe ...``), vendor, GLSL
    version, profile, largest anisotropy (0: none) and texture size."""
    return dict(worker().call("info"))
