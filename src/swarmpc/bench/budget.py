"""What "50 times faster than the ``slsqp`` mode" would allow per Case 1 step, against where the
time of a step goes now (issue 4: "where a target is out of reach, show the profile that says
why").

The budget: the ``slsqp`` run's wall time (same bench run) / 50, per step() call. The parts:
means (they add up; medians do not) of the RK4 controller split (:func:`.probe.controller_split`),
per Case 1 step, all agents together:

- **compiled** (no Python): inside the agent's one-call step, by its own clocks (the planes, the
  altitude MPC, the x-y MPC, of which DAQP's C code, and of that the x-y QP's set-up: DAQP's
  one-call API makes the QP into its least-distance problem and allocates its buffers on every
  call), and the inner loop (PID + RK4);
- **calling the compiled step**: the call as Python makes it, less its inside: numba's
  conversion of each argument and its type dispatch;
- **Python**: the agent's update around that call (the received plans stacked, the outcome and
  command objects, the reference), the messaging (plan message, publish, receive, delivery), and
  the simulator (sensing, recording, the rest of its step).

The "floor" is the compiled part alone: a step in which no Python ran at all.

This VM's speed moves between and within runs (up to 2x), so the instrumented split and the
``slsqp`` run may see different phases. The phase-robust reading is in shares: the step must
fall to (slsqp / DAQP-RK4, paired: the same steps window by window, :func:`.case1.paired_slsqp_run`)
/ 50 of what it is (``needed_fraction``); if the compiled parts stay as they are (their share of
the instrumented step), calls and Python must fall from their share to ``needed_fraction`` minus
the compiled share (``calls_and_python_cut_needed``: the fraction of them that would have to go).
"""

from __future__ import annotations

#: The target of issue 4: Case 1 end to end at least this many times faster than the slsqp mode.
TARGET_RATIO = 50.0


def _mean(split: dict, part: str) -> float:
    entry = split.get(part) or split["of_which"].get(part)
    return 0.0 if entry is None else float(entry["mean"])


def fifty_x_budget(case1: dict, split: dict, agents: int) -> dict:
    """µs per Case 1 step: the 50x budget and the parts of a step now (module docstring), from
    :func:`.case1.bench_case1`'s report and the RK4 :func:`.probe.controller_split` of the same run."""
    calls = case1["steps_full"] + 1  # step() calls
    budget = case1["slsqp"]["wall_s"] / TARGET_RATIO / calls * 1e6
    n = float(agents)
    m = {part: _mean(split, part) * n for part in (
        "qp_assembly", "solve", "messaging", "avoidance_rows", "compiled_step_altitude", "compiled_step_planar",
        "solve_in_daqp", "daqp_setup_planar", "compiled_call", "inner_loop", "simulator", "sensing", "recording")}
    inside = m["avoidance_rows"] + m["compiled_step_altitude"] + m["compiled_step_planar"]
    update = m["qp_assembly"] + m["solve"]  # the agents' update (controller_split: assembly = update - solve)
    parts = {
        "compiled_inside_agent_steps": inside,
        "of_which_daqp": m["solve_in_daqp"],
        "of_which_daqp_setup_planar": m["daqp_setup_planar"],
        "compiled_inner_loop": m["inner_loop"],
        "calling_the_compiled_step": max(m["compiled_call"] - inside, 0.0),
        "python_agent_update": max(update - m["compiled_call"], 0.0),
        "python_messaging": m["messaging"],
        "python_sensing": m["sensing"],
        "python_recording": m["recording"],
        "python_simulator_rest": max(m["simulator"] - m["sensing"] - m["recording"], 0.0),
    }
    floor = inside + m["inner_loop"]
    python = sum(v for k, v in parts.items() if k.startswith("python_"))
    measured = floor + parts["calling_the_compiled_step"] + python
    now = float(case1["rk4"]["step_ms"]["mean"]) * 1e3
    compiled_share = floor / measured if measured > 0 else 0.0
    paired = case1["slsqp"].get("over_daqp_rk4_paired")
    needed = paired / TARGET_RATIO if paired else (budget / now if now > 0 else float("inf"))
    rest_share = 1.0 - compiled_share
    cut = 1.0 - (needed - compiled_share) / rest_share if rest_share > 0 else 0.0
    return {
        "unit": "us per Case 1 step (all agents), means",
        "target_ratio": TARGET_RATIO,
        "budget": budget,
        "measured_step": measured,
        "rk4_step_mean_uninstrumented": now,
        "slsqp_over_rk4_paired": paired,
        "needed_fraction": needed,
        "compiled_share": compiled_share,
        "calls_and_python_cut_needed": max(cut, 0.0),
        "parts": parts,
        "floor_compiled_only": floor,
        "left_for_calls_and_python": budget - floor,
        "calls_and_python_now": parts["calling_the_compiled_step"] + python,
        "definition": "budget = slsqp wall / 50 / step() calls; parts from the rk4 controller split "
                      "(instrumented, net of the wrappers' cost); floor = the compiled parts alone",
    }


def format_budget(b: dict) -> list[str]:
    """The plain-text lines of :func:`fifty_x_budget`."""
    p = b["parts"]
    rows = (("compiled, inside the agents' one-call steps", p["compiled_inside_agent_steps"]),
            ("  of which DAQP's C code (2 QPs per agent)", p["of_which_daqp"]),
            ("    of which the x-y QP's set-up (QP to LDP)", p["of_which_daqp_setup_planar"]),
            ("compiled, inner loop (PID + RK4)", p["compiled_inner_loop"]),
            ("calling the compiled step (numba conversion)", p["calling_the_compiled_step"]),
            ("Python: agents' update around the call", p["python_agent_update"]),
            ("Python: messaging", p["python_messaging"]),
            ("Python: sensing", p["python_sensing"]),
            ("Python: recording", p["python_recording"]),
            ("Python: rest of the simulator's step", p["python_simulator_rest"]))
    lines = [f"\n{b['target_ratio']:g}x the slsqp mode: µs per Case 1 step (all agents, means, RK4 split)",
             f"  budget (slsqp wall / {b['target_ratio']:g} / steps)      {b['budget']:8.1f}",
             f"  a step now (sum of the parts below)          {b['measured_step']:8.1f}"
             f"   (uninstrumented runs: {b['rk4_step_mean_uninstrumented']:.1f})"]
    lines += [f"    {label:<44} {value:8.1f}" for label, value in rows]
    lines.append(f"  floor: the compiled parts alone              {b['floor_compiled_only']:8.1f}"
                 f"   leaves {b['left_for_calls_and_python']:.1f} for calls and Python (now "
                 f"{b['calls_and_python_now']:.1f})")
    paired = b.get("slsqp_over_rk4_paired")
    basis = f"slsqp/rk4 paired {paired:.1f} / {b['target_ratio']:g}" if paired else "budget / uninstrumented step"
    lines.append(f"  in shares: the step must fall to {b['needed_fraction']:.0%} of what it is ({basis}); the "
                 f"compiled parts are {b['compiled_share']:.0%} of it, so calls and Python would have to lose "
                 f"{b['calls_and_python_cut_needed']:.0%} of their time")
    return lines
