"""The semantic mutants of ``make mutate``: deliberate bugs of the kinds a wrong controller has, in
the dynamics, the MPCs, the avoidance rows, the metrics and the audit.

Each mutant is one or more exact text replacements in one file (each ``old`` must occur exactly
once) and the tests that should catch it: a small subset, so that a mutant of a compiled kernel
(which pays the numba compile in the mutated copy) stays within a few minutes. The golden-value
pins (``GOLDEN``) are always deselected: a mutant counts as caught only when a test that checks
a property fails (an invariant, a constraint met at every step, agreement with an independent
solver or computation). ``equivalent`` says why a mutant that survives cannot be caught.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Tests that compare figures with stored values: never counted as catching a mutant.
GOLDEN = ("test_table_v_figures_are_pinned", "test_figures_unchanged_by_the_speed_work")


@dataclass(frozen=True)
class Mutant:
    name: str
    kind: str  # what it breaks, in words
    path: str  # relative to the repository root
    edits: tuple[tuple[str, str], ...]  # (old, new), each old exactly once in the file
    tests: tuple[str, ...]  # pytest node ids or files, relative to the repository root
    equivalent: str = ""  # when it cannot be caught: why
    options: tuple[str, ...] = field(default=())  # extra pytest arguments (e.g. -k)


DYNAMICS_TESTS = ("tests/test_dynamics.py", "tests/test_compiled_plant.py::test_compiled_derivative_equals_numpy",
                  "tests/test_mpc.py::test_single_agent_moves_towards_the_reference")
SAFETY_TESTS = ("tests/test_safety.py", "tests/test_between_samples.py", "tests/test_guarantee.py")
METRIC_TESTS = ("tests/test_separation_independent.py", "tests/test_guarantee.py")

MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        "roll-sign", "roll set-point with the paper's printed sign, phi_d = +asin(u_y)",
        "src/swarmpc/kernels/setpoints.py",
        (("phi = math.asin(_clip1(sp * u_x - cp * u_y))", "phi = math.asin(_clip1(sp * u_x + cp * u_y))"),),
        ("tests/test_mpc.py::test_single_agent_moves_towards_the_reference", "tests/test_between_samples.py"),
    ),
    Mutant(
        "gravity-numpy-plant", "gravity upwards in the NumPy plant (the RK45 plant's and the reference's)",
        "src/swarmpc/dynamics/rigid_body.py",
        (("force_i[:, 2] = veh.mass * veh.gravity", "force_i[:, 2] = -veh.mass * veh.gravity"),),
        DYNAMICS_TESTS,
    ),
    Mutant(
        "gravity-compiled-plant", "no gravity in the compiled plant (the RK4 plant and the fused inner loop)",
        "src/swarmpc/kernels/plant.py",
        (("fx, fy, fz = 0.0, 0.0, mass * gravity", "fx, fy, fz = 0.0, 0.0, 0.0 * mass * gravity"),),
        ("tests/test_dynamics.py", "tests/test_between_samples.py"),
    ),
    Mutant(
        "radius-halved", "the separating planes keep r_ag / 2 instead of r_ag from the plane",
        "src/swarmpc/kernels/planes.py",
        (("        extra = ri\n", "        extra = 0.5 * ri\n"),),
        SAFETY_TESTS,
    ),
    Mutant(
        "tightening-removed", "no constraint tightening, eps(h) = 0",
        "src/swarmpc/coordination/avoidance.py",
        (("return self.margin + self.growth * np.minimum(steps, self.growth_steps)",
          "return 0.0 * (self.margin + self.growth * np.minimum(steps, self.growth_steps))"),),
        SAFETY_TESTS,
    ),
    Mutant(
        "xy-swapped", "the x-y MPC gets the measured position and velocity with x and y swapped",
        "src/swarmpc/kernels/cascade.py",
        (("args = (state[_P0:_P0 + 2], vel[0:2], u_prev,", "args = (state[_P0:_P0 + 2][::-1], vel[0:2][::-1], u_prev,"),),
        ("tests/test_mpc.py::test_single_agent_moves_towards_the_reference", "tests/test_safety.py"),
    ),
    Mutant(
        "input-bound-doubled", "the x-y MPC's input rows and clip at twice the input bound",
        "src/swarmpc/kernels/planar_rows.py",
        (("lower[row] = min(-bound, u + reach[i]) - u", "lower[row] = min(-2.0 * bound, u + reach[i]) - u"),
         ("upper[row] = max(bound, u - reach[i]) - u", "upper[row] = max(2.0 * bound, u - reach[i]) - u"),
         ("lim = max(bound, abs(ux), abs(uy))", "lim = max(2.0 * bound, abs(ux), abs(uy))")),
        ("tests/test_closed_loop.py", "tests/test_builtins_behaviour.py::test_every_built_in_is_safe_at_and_between_steps"),
    ),
    Mutant(
        "neighbour-plan-off-by-one", "the separating planes take the neighbour's plan one step off",
        "src/swarmpc/kernels/planes.py",
        (("ox, oy, oz = _plan_point(plans, start[a], length[a], shift + first + h + 1)",
          "ox, oy, oz = _plan_point(plans, start[a], length[a], shift + first + h)"),),
        SAFETY_TESTS,
    ),
    Mutant(
        "separation-wrong-axes", "min_separation_per_step reduced over the wrong axes",
        "src/swarmpc/metrics.py",
        (("return pair_distances(positions).min(axis=(1, 2))", "return pair_distances(positions).min(axis=(0, 2))"),),
        METRIC_TESTS,
    ),
    Mutant(
        "separation-l1", "pair distances with the L1 norm (overstates separation)",
        "src/swarmpc/metrics.py",
        (("dist = np.linalg.norm(diff, axis=-1)", "dist = np.abs(diff).sum(axis=-1)"),),
        METRIC_TESTS,
    ),
    Mutant(
        "clearance-without-radius", "obstacle clearance without the agent's radius",
        "src/swarmpc/metrics.py",
        (("return (dist - radii[None, None, :] - agent_radius).min(axis=(1, 2))",
          "return (dist - radii[None, None, :]).min(axis=(1, 2))"),),
        METRIC_TESTS,
    ),
    Mutant(
        "audit-plane-offset-untightened", "the audit rebuilds the rows without eps(h)",
        "src/swarmpc/guarantee.py",
        (("+ radius + tightening(result, h)", "+ radius"),),
        ("tests/test_guarantee.py",),
    ),
    Mutant(
        "audit-same-plane-by-steps", "the audit's same-plane check compares step numbers only",
        "src/swarmpc/guarantee.py",
        (("    same &= np.linalg.norm(n_i + n_j, axis=1) <= PLANE_TOL\n"
          "    same &= np.abs(np.einsum(\"ij,ij->i\", n_i, m_i - m_j)) <= PLANE_TOL\n",
          "    same &= ps[k, i, j] == ps[k, j, i]\n"),),
        ("tests/test_guarantee.py",),
    ),
    Mutant(
        "audit-tracking-ignored", "the audit's tracking condition (C) always holds",
        "src/swarmpc/guarantee.py",
        (("tracked = ~(err > eps2 + TOL)", "tracked = ~(err > 1e9)"),),
        ("tests/test_guarantee.py",),
    ),
    Mutant(
        "planar-velocity-error-sign", "the x-y MPC's velocity error e_v = v + v_ref",
        "src/swarmpc/kernels/planar_rows.py",
        (("err_v[i] = free_v[i, ax] - ref_v[i, ax]", "err_v[i] = free_v[i, ax] + ref_v[i, ax]"),),
        ("tests/test_mpc.py::test_planar_unconstrained_equals_least_squares_per_axis",
         "tests/test_builtins_behaviour.py"),
    ),
)
