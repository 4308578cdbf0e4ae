"""Warnings about runs that are valid but probably not what was meant.

:func:`scenario_warnings` needs only the scenario (``swarmpc validate`` prints them);
:func:`run_warnings` adds what only the run shows. ``swarmpc run`` prints them after the run
and they are stored in ``metrics.json`` under ``warnings`` (one sentence each).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .scenario import Scenario

if TYPE_CHECKING:
    from .result import SimulationResult

#: Share of first-attempt solver failures above which a run is flagged.
SOLVER_FAILURE_SHARE = 0.03
#: Dryden turbulence sigma, m/s (0.1 W20, W20 = 15 / 30 / 45 knots).
_TURBULENCE_SIGMA = {"none": 0.0, "light": 0.772, "moderate": 1.543, "severe": 2.315}


def scenario_warnings(scenario: Scenario) -> list[str]:
    """What the scenario alone shows: thrust bounds against the weight, failures after the end,
    a wind stronger than the vehicle can push back."""
    out: list[str] = []
    v, alt = scenario.vehicle, scenario.altitude_mpc
    weight = v.mass * v.gravity
    if alt.thrust_bound < weight:
        out.append(f"altitude_mpc.thrust_bound = {alt.thrust_bound:g} N is below the weight m g = {weight:.3g} N: "
                   "the agents cannot hover and will fall")
    if alt.thrust_min is not None and alt.thrust_min > weight:
        out.append(f"altitude_mpc.thrust_min = {alt.thrust_min:g} N is above the weight m g = {weight:.3g} N: "
                   "the agents cannot descend")
    for f, failure in enumerate(scenario.failures):
        if failure.time > scenario.duration:
            out.append(f"failures[{f}]: agent {failure.agent} fails at {failure.time:g} s, after the run ends "
                       f"at {scenario.duration:g} s: it never fails")
    wind = scenario.wind
    if wind is not None and wind.drag > 0:
        sigma = 3.0 * _TURBULENCE_SIGMA[wind.turbulence.value]
        horizontal = math.hypot(wind.mean[0], wind.mean[1]) + sigma
        push = wind.drag * horizontal
        lateral = scenario.planar_mpc.input_bound * weight  # at hover thrust, at the tilt bound
        if push > lateral:
            out.append(f"wind: {horizontal:.3g} m/s horizontally (mean + 3 sigma of turbulence) pushes with "
                       f"{push:.3g} N (drag {wind.drag:g} N s/m), more than the {lateral:.3g} N the vehicle can "
                       f"push back at |u| <= {scenario.planar_mpc.input_bound:g}: the agents will be blown away")
        vertical = wind.drag * (abs(wind.mean[2]) + sigma)
        reserve = min(alt.thrust_bound - weight, weight - alt.thrust_lower)
        if reserve > 0 and vertical > reserve:
            out.append(f"wind: the vertical wind pushes with {vertical:.3g} N, more than the thrust reserve of "
                       f"{reserve:.3g} N: the agents cannot hold their altitude")
    return out


def run_warnings(result: "SimulationResult") -> list[str]:
    """:func:`scenario_warnings` plus what the run shows: solver failures above a few percent."""
    import numpy as np

    out = scenario_warnings(result.scenario)
    log = result.solver
    # planar: any first attempt that failed; altitude: failed or held (an infeasible first attempt
    # with terminal constraints is solved softly by design, and is not counted)
    altitude_bad = (log.altitude_status == 2) | (log.altitude_fallback == 2)
    for name, bad in (("planar", log.planar_status != 0), ("altitude", altitude_bad)):
        solves = int(bad.size)
        failed = int(np.count_nonzero(bad))
        if solves and failed > SOLVER_FAILURE_SHARE * solves:
            out.append(f"solver: {failed} of {solves} {name} MPC solves ({100.0 * failed / solves:.1f} %) failed "
                       f"(more than {100 * SOLVER_FAILURE_SHARE:.0f} %); the agents flew fallback inputs then")
    return out
