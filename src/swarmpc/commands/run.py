"""``swarmpc run`` and ``swarmpc validate``: the scenario with the command line's changes,
checked (schema, output folder, memory) before anything runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..outputs import UsageError, check_output_dir, default_dir, write_dir_atomically
from ..scenario import Scenario, load_scenario, parse_scenario
from .common import number, override_item


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario of ``args.scenario`` with --preset, --solver, --integrator, --formulation,
    --set and --duration applied, validated like the file."""
    scenario = load_scenario(args.scenario)
    sets = [override_item(item) for item in getattr(args, "set", None) or []]
    duration = number(getattr(args, "duration", None), "--duration", float, 0.0, None)
    if duration is not None and duration <= 0.0:
        raise UsageError(f"--duration {args.duration}: expected seconds > 0")
    return override(scenario, solver=args.solver, integrator=args.integrator, formulation=args.formulation,
                    preset=args.preset, sets=sets, duration=duration)


def override(scenario: Scenario, *, solver: str | None = None, integrator: str | None = None,
             formulation: str | None = None, preset: str | None = None,
             sets: list[tuple[str, str, object]] = (), duration: float | None = None) -> Scenario:
    """``scenario`` with command-line changes applied (validated like the file): a preset (keys
    at the old preset's defaults take the new one's), solver, plant, avoidance formulation (its
    default tightening follows), (table, key, value) settings, duration."""
    from ..scenario.presets import change_preset

    if not (preset or solver or integrator or formulation or sets or duration):
        return scenario
    data = scenario.model_dump(mode="json")
    if preset:
        data = change_preset(data, preset)
        scenario = parse_scenario(data, "--preset")
    if solver:
        data["simulation"]["solver"] = solver
    if integrator:
        data["simulation"]["integrator"] = integrator
    if formulation:
        data["avoidance"] = scenario.avoidance.with_formulation(formulation)
    for table, key, value in sets:
        field = Scenario.model_fields.get(table)
        if field is None or table in ("name", "description", "preset", "duration", "dt"):
            tables = sorted(k for k, v in data.items() if isinstance(v, dict) or v is None)
            raise UsageError(f"--set {table}.{key}: no table [{table}]; expected one of: {', '.join(tables)}")
        section = data.get(table)
        if isinstance(section, list):
            raise UsageError(f"--set {table}.{key}: [[{table}]] is a list of tables; edit the file instead")
        if table == "avoidance" and key == "formulation" and isinstance(value, str):
            section = parse_scenario(data, "command line").avoidance.with_formulation(value)
        section = dict(section or {})
        section[key] = value
        data[table] = section
    if duration is not None:
        data["duration"] = duration
    return parse_scenario(data, "command line")


def check_resources(scenario: Scenario, plans: bool):
    """The run's estimate; a UsageError if it needs more memory than the limit."""
    from ..resources import estimate, human_bytes, memory_limit

    est, limit = estimate(scenario, plans=plans), memory_limit()
    if est.peak_bytes <= limit:
        return est
    hint = "shorten duration or fly fewer agents"
    if plans:
        less = estimate(scenario, plans=False)
        if less.peak_bytes <= limit:
            hint = f"add --no-plans (then ~{human_bytes(less.peak_bytes)}), or " + hint
    raise UsageError(f"{scenario.name}: the run would need ~{human_bytes(est.peak_bytes)} of memory "
                     f"({est.agents} agents x {est.steps + 1} steps: recording ~{human_bytes(est.recording_bytes)}, "
                     f"metrics at the end ~{human_bytes(est.metrics_bytes)}, the controllers' plan windows "
                     f"~{human_bytes(est.controller_bytes)}), more than the limit of "
                     f"{human_bytes(limit)} (half of this machine's memory); {hint}")


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def describe(scenario: Scenario, est, origin: str) -> str:
    """What ``swarmpc validate`` prints."""
    from ..checks import scenario_warnings
    from ..resources import human_bytes, human_seconds, memory_limit

    sc = scenario
    lines = [
        f"{origin}: valid scenario {sc.name!r}",
        f"  {_count(len(sc.agents), 'agent')}, {_count(len(sc.obstacles), 'obstacle')}; {sc.steps} steps of {sc.dt:g} s "
        f"({sc.duration:g} s); preset {sc.preset.value}, formulation {sc.avoidance.formulation.value}, "
        f"solver {sc.simulation.solver.value}, plant {sc.simulation.integrator.value}",
        f"  memory: recording ~{human_bytes(est.recording_bytes)}, metrics at the end ~"
        f"{human_bytes(est.metrics_bytes)} more, plan windows ~{human_bytes(est.controller_bytes)} "
        f"(limit {human_bytes(memory_limit())})",
        f"  wall time: ~{human_seconds(est.wall_time_s)} (rough estimate for a 2-core x86 machine)",
    ]
    lines += [f"  warning: {w}" for w in scenario_warnings(sc)]
    return "\n".join(lines)


def cmd_validate(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    est = check_resources(scenario, not args.no_plans)
    print(describe(scenario, est, str(args.scenario)))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    est = check_resources(scenario, not args.no_plans)
    out = check_output_dir(args.out if args.out else default_dir(scenario.name), args.force)
    if args.dry_run:
        print(describe(scenario, est, str(args.scenario)))
        print(f"  outputs would go to: {out}")
        return 0
    from ..report import format_report  # (after the checks: bad input is told without loading the simulator)
    from ..simulation import Simulation

    if getattr(args, "transport", "inprocess") == "zenoh":  # a world here, a process per agent (docs/network.md)
        from ..net.cli import run_over_zenoh

        result = run_over_zenoh(scenario, progress=not args.quiet, plans=not args.no_plans)[0]
    else:
        sim = Simulation(scenario, workers=args.workers, plans=not args.no_plans)
        try:
            result = sim.run(progress=not args.quiet)
        finally:
            sim.fleet.close()

    def write(folder: Path) -> None:
        result.save(folder)
        if not args.no_plots:
            result.plot(folder)
        if args.animate:
            from ..viz.animation import animate_run

            animate_run(folder, fmt="gif", progress=not args.quiet)

    write_dir_atomically(out, write)
    print(format_report(result))
    print(f"\noutputs: {out}")
    return 0
