"""OpenBLAS thread limits (for SciPy's SLSQP, whose small BLAS calls spin-wait on busy cores)."""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from typing import Callable, Iterator

_OPENBLAS: list[tuple[str, Callable, Callable]] | None = None


def _openblas_libraries() -> list[tuple[str, Callable, Callable]]:
    """(path, get_num_threads, set_num_threads) of every OpenBLAS loaded in this process (NumPy's
    and SciPy's), found once through /proc/self/maps and called through ctypes (what threadpoolctl
    does; it is not a dependency here). Empty where that is not available."""
    global _OPENBLAS
    if _OPENBLAS is not None:
        return _OPENBLAS
    import scipy.linalg  # noqa: F401  (loads SciPy's OpenBLAS, so that it is found too)

    found: list[tuple[str, Callable, Callable]] = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
    except OSError:
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas", "openblas"):
            for suffix in ("", "64_"):
                get = getattr(lib, f"{name}_get_num_threads{suffix}", None)
                put = getattr(lib, f"{name}_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    found.append((path, get, put))
                    break
            else:
                continue
            break
    _OPENBLAS = found
    return found


@contextmanager
def blas_threads(n: int | None) -> Iterator[dict[str, int]]:
    """Limit every OpenBLAS loaded in this process to ``n`` threads (None: no change), restoring
    the previous counts after; yields {library: previous count}."""
    found = [] if n is None else _openblas_libraries()
    previous = {path: int(get()) for path, get, _ in found}
    try:
        for path, _, put in found:
            if previous[path] != n:
                put(n)
        yield previous
    finally:
        for path, _, put in found:
            if previous[path] != n:
                put(previous[path])
