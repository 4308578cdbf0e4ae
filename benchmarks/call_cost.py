"""What a call into compiled (numba) code costs from Python, by kind of argument.

    .venv/bin/python benchmarks/call_cost.py

Prints ns per call (fastest of 5 rounds of 20 000) for a function of one array, of a tuple of 30
arrays (writable, then read-only), of a tuple of 30 floats, and of the tuple of 30 arrays through
the compiled entry point (no type dispatch): the figures behind packing the MPCs' constants
(control/packed.py) and the one-call agent step (control/cascade.py).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit
def _first(x):
    return x[0]


@njit
def _first_of_first(t):
    return t[0][0]


def _ns(fn, arg, calls: int = 20_000) -> float:
    fn(arg)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn(arg)
        best = min(best, (time.perf_counter() - t0) / calls * 1e9)
    return best


def main() -> None:
    arrays = tuple(np.zeros(5) for _ in range(30))
    read_only = tuple(np.zeros(5) for _ in range(30))
    for a in read_only:
        a.setflags(write=False)
    floats = tuple(float(i) for i in range(30))
    _first_of_first(arrays)
    entry = next(iter(_first_of_first.overloads.values())).entry_point
    rows = [
        ("one array", _first, np.zeros(5)),
        ("tuple of 30 arrays", _first_of_first, arrays),
        ("tuple of 30 read-only arrays", _first_of_first, read_only),
        ("tuple of 30 floats", _first, floats),
        ("tuple of 30 arrays, compiled entry point", entry, arrays),
    ]
    for label, fn, arg in rows:
        print(f"{label}: {_ns(fn, arg):.0f} ns")


if __name__ == "__main__":
    main()
