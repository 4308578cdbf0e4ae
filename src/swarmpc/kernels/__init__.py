"""swarmpc's compiled code: the one package that imports numba.

Everything here is arithmetic on arrays and scalars (the plant's RK4, the attitude PID, the QPs'
assembly, DAQP's C entry point, the avoidance rows, the agent's one-call step) plus the thin
Python that owns their buffers. Everything outside this package is plain Python over named data
and calls in through these modules.

Compile every kernel with :func:`jit` (numba's ``njit`` with ``cache=True``). numba keys a
function's cache on its own file only, so a kernel that calls a kernel in another file would keep
running the old callee's machine code after the callee changes. :func:`jit` therefore keeps the
caches in a folder named after a hash of every source file of this package: an edit to any
kernel is seen by every caller at its next run (they compile again, once).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numba
from numba import config

_HERE = Path(__file__).resolve().parent


def sources_digest() -> str:
    """A hash of this package's sources (every ``*.py`` file, by name and content)."""
    h = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_folder(digest: str) -> Path:
    """Beside the sources when they can be written to (the usual editable install), else in the
    user's cache folder; folders of older sources beside it are removed."""
    for root in (_HERE / "__pycache__", Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "swarmpc",
                 Path(tempfile.gettempdir()) / "swarmpc-kernels"):
        try:
            root.mkdir(parents=True, exist_ok=True)
            probe = tempfile.NamedTemporaryFile(dir=root, prefix=".probe-")
            probe.close()
        except OSError:
            continue
        for old in root.glob("numba-*"):
            if old.name != f"numba-{digest}":
                shutil.rmtree(old, ignore_errors=True)
        return root / f"numba-{digest}"
    raise OSError("no writable folder for the compiled kernels' cache")


CACHE_DIR = _cache_folder(sources_digest())


@contextmanager
def _caching_here():
    """numba reads its cache folder when a function is decorated: point it here for that moment."""
    saved = config.CACHE_DIR
    config.CACHE_DIR = str(CACHE_DIR)
    try:
        yield
    finally:
        config.CACHE_DIR = saved


def jit(function=None, **options):
    """``numba.njit(cache=True, **options)``, cached in :data:`CACHE_DIR`; as ``@jit`` or
    ``@jit(inline="always")``."""

    def compile_(fn):
        with _caching_here():
            return numba.njit(cache=True, **options)(fn)

    return compile_(function) if function is not None else compile_
