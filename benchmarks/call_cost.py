"""What a call into compiled (numba) code costs from Python, by kind of argument.

    .venv/bin/python benchmarks/call_cost.py

Prints ns per call (fastest of 5 rounds of 20 000) for a function of one array, of a tuple of 30
arrays (writable, then read-only), of a tuple of 30 floats, and of the tuple of 30 arrays through
the compiled entry point (no type dispatch); then for results: a function returning nothing, 14
floats, 14 new arrays, 14 views of one array; and 14 arrays made and dropped inside the call:
the figures behind packing the MPCs' constants and buffers (control/packed.py, the scratch
buffers of control/compiled_mpc.py) and the one-call agent step writing its vectors into one
output buffer (control/cascade.py).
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


@njit
def _nothing(n):
    return 0


@njit
def _floats(n):
    return (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0)


@njit
def _arrays(n):
    return (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
            np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n))


@njit
def _views(n):
    a = np.empty(14 * n)
    return (a[0:n], a[n:2 * n], a[2 * n:3 * n], a[3 * n:4 * n], a[4 * n:5 * n], a[5 * n:6 * n], a[6 * n:7 * n],
            a[7 * n:8 * n], a[8 * n:9 * n], a[9 * n:10 * n], a[10 * n:11 * n], a[11 * n:12 * n], a[12 * n:13 * n],
            a[13 * n:14 * n])


@njit
def _made_inside(n):
    total = 0.0
    for i in range(14):
        a = np.empty(n)
        a[0] = i
        total += a[0]
    return total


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
        ("returning nothing", _nothing, 5),
        ("returning 14 floats", _floats, 5),
        ("returning 14 new arrays", _arrays, 5),
        ("returning 14 views of one array", _views, 5),
        ("14 arrays made and dropped inside", _made_inside, 5),
    ]
    for label, fn, arg in rows:
        print(f"{label}: {_ns(fn, arg):.0f} ns")


if __name__ == "__main__":
    main()
