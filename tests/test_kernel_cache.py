"""Compiled code cannot go stale: an edit to a kernel is seen by a kernel in another file that
calls it, at the next run (the caches live in a folder keyed on every kernel source)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import swarmpc

SRC = Path(swarmpc.__file__).resolve().parent

#: free fall for one control step through the inner loop (kernels/inner_loop.py), which calls the
#: RK4 of kernels/plant.py: prints w, the body z velocity after 0.02 s (g 0.02 = 0.1962 m/s)
PROGRAM = """
import numpy as np
from swarmpc.dynamics.vehicle import TABLE_I
from swarmpc.kernels.inner_loop import pid_rk4_substeps
from swarmpc.kernels.plant import plant_arrays
s = np.zeros((1, 12)); z3 = np.zeros((1, 3))
pid_rk4_substeps(s, np.zeros(1), z3, z3.copy(), z3, z3, z3, 0.004, 0.5, 2.0, 5, *plant_arrays(TABLE_I),
                 np.zeros((0, 3)), False)
print(repr(float(s[0, 8])))
"""


def _run(root: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": ""}
    out = subprocess.run([sys.executable, "-c", PROGRAM], env=env, capture_output=True, text=True, timeout=600,
                         cwd=root)
    assert out.returncode == 0, out.stderr
    return float(out.stdout.strip().splitlines()[-1])


def test_an_edited_callee_is_seen_by_its_cached_caller(tmp_path):
    copy = tmp_path / "swarmpc"
    shutil.copytree(SRC, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert abs(_run(tmp_path) - 9.81 * 0.02) < 1e-9  # compiled and cached
    plant = copy / "kernels" / "plant.py"
    text = plant.read_text()
    line = "fx, fy, fz = 0.0, 0.0, mass * gravity"
    assert text.count(line) == 1
    plant.write_text(text.replace(line, line + " * 2.0"))  # gravity doubled in the callee's file only
    assert abs(_run(tmp_path) - 2 * 9.81 * 0.02) < 1e-9
