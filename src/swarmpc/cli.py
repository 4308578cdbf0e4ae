"""Command line: ``swarmpc run | list | animate | view | campaign | bench``.

Bad input (a malformed scenario, an unknown key, a value out of range, agents starting inside
each other, a missing run folder) exits with code 2 and one line naming what was expected.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from .scenario import ScenarioError, builtin_names, load_scenario

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: exit code 2, message only."""


def _override(
    scenario, solver: str | None, integrator: str | None, formulation: str | None, preset: str | None = None
):
    """The scenario with command-line overrides applied (validated like the file)."""
    from .scenario import parse_scenario
    from .scenario.presets import change_preset

    data = scenario.model_dump(mode="json")
    if preset:
        data = change_preset(data, preset)
        scenario = parse_scenario(data, "command line")
    if solver:
        data["simulation"]["solver"] = solver
    if integrator:
        data["simulation"]["integrator"] = integrator
    if formulation:
        data["avoidance"] = scenario.avoidance.with_formulation(formulation)
    return parse_scenario(data, "command line")


def _default_out(name: str) -> Path:
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _write_atomically(out: Path, write) -> None:
    """Write a run folder via a temporary sibling so that a failure leaves nothing half-written."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        write(tmp)
        out.mkdir(parents=True, exist_ok=True)
        for item in tmp.iterdir():
            target = out / item.name
            if target.exists():
                target.unlink()
            item.replace(target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def cmd_run(args: argparse.Namespace) -> int:
    scenario = _override(
        load_scenario(args.scenario), args.solver, args.integrator, args.formulation, args.preset
    )
    out = Path(args.out) if args.out else _default_out(scenario.name)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; expected a folder path")
    from .report import format_report  # (after the checks: bad input is told without loading the simulator)
    from .simulation import Simulation

    if args.transport == "zenoh":  # a world here, one process per agent over Zenoh on 127.0.0.1
        from .net.cli import run_over_zenoh

        result = run_over_zenoh(scenario, progress=not args.quiet)[0]
    else:
        sim = Simulation(scenario, workers=args.workers)
        try:
            result = sim.run(progress=not args.quiet)
        finally:
            sim.fleet.close()

    def write(folder: Path) -> None:
        result.save(folder)
        if not args.no_plots:
            result.plot(folder)
        if args.animate:
            from .viz.animation import animate_run

            animate_run(folder, fmt="gif", progress=not args.quiet)

    _write_atomically(out, write)
    print(format_report(result))
    print(f"\noutputs: {out}")
    return 0


def cmd_list(_args: argparse.Namespace) -> int:
    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {load_scenario(name).description}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import json

    from .bench import BenchConfig, format_report, run_bench

    target = Path(args.json) if args.json else None
    if target is not None and target.is_dir():
        raise UsageError(f"--json {target}: is a folder; expected a file path")
    cfg = BenchConfig.quick_config() if args.quick else BenchConfig()
    if args.repeats is not None:
        cfg = replace(cfg, repeats=args.repeats)
    if args.slsqp_steps is not None:
        cfg = replace(cfg, slsqp_steps=args.slsqp_steps)
    report = run_bench(cfg)
    print(format_report(report))
    if target is not None:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        print(f"\njson: {target}")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 1")
    return value


def _run_dir(path: str) -> Path:
    run = Path(path)
    if not (run / "trajectory.csv").is_file() or not (run / "scenario.toml").is_file():
        raise UsageError(f"{run}: not a run folder; expected trajectory.csv and scenario.toml from 'swarmpc run'")
    return run


def cmd_animate(args: argparse.Namespace) -> int:
    from .viz.animation import animate_run

    path = animate_run(_run_dir(args.run_dir), fmt=args.format, out=args.out, progress=not args.quiet)
    print(f"animation: {path}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from .viz.viewer import write_viewer

    path = write_viewer(_run_dir(args.run_dir), out=args.out)
    print(f"viewer: {path}")
    return 0


def _int_list(text: str, option: str, low: int, high: int) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(not low <= v <= high for v in values):
        raise UsageError(f"{option} {text!r}: expected comma-separated integers in [{low}, {high}], e.g. 3,5,10,20")
    return list(dict.fromkeys(values))


def _number(text: str | None, option: str, kind, low, default):
    """A number option parsed here (not by argparse) so that a bad value is one UsageError line."""
    if text is None:
        return default
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not value >= low or value != value:
        raise UsageError(f"{option} {text!r}: expected {'an integer' if kind is int else 'a number'} >= {low}")
    return value


def _override_item(item: str) -> tuple[str, str, object]:
    """'table.key=value' (value in TOML syntax) -> (table, key, value)."""
    import tomllib

    head, sep, value = item.partition("=")
    table, dot, key = head.strip().partition(".")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"] if sep and dot and key else None
    except tomllib.TOMLDecodeError:
        parsed = None
    if parsed is None:
        raise UsageError(f"--set {item!r}: expected TABLE.KEY=VALUE with a TOML value, e.g. planar_mpc.r=1.0")
    return table, key, parsed


def cmd_campaign(args: argparse.Namespace) -> int:
    import os

    from .campaign import DEFAULT_DURATION, FORMULATIONS, Conditions, format_table, run_campaign

    agents = _int_list(args.agents, "--agents", 1, 1000)
    trials = _number(args.trials, "--trials", int, 1, 50)
    seed = _number(args.seed, "--seed", int, 0, 0)
    forms = list(dict.fromkeys(f.strip() for f in args.formulation.split(",") if f.strip()))
    if not forms or any(f not in FORMULATIONS for f in forms):
        raise UsageError(f"--formulation {args.formulation!r}: expected a comma-separated subset of "
                         f"{', '.join(FORMULATIONS)}")
    duration = _number(args.duration, "--duration", float, 0.0, DEFAULT_DURATION)
    if not 0.0 < duration <= 3600.0:
        raise UsageError(f"--duration {args.duration}: expected seconds in (0, 3600]")
    workers = _number(args.workers, "--workers", int, 1, os.cpu_count() or 1)
    out = Path(args.out) if args.out else _default_out("campaign")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; expected a folder path")
    levels = ("none", "light", "moderate", "severe")
    if args.turbulence not in levels:
        raise UsageError(f"--turbulence {args.turbulence!r}: expected one of {', '.join(levels)}")
    conditions = Conditions(
        turbulence=args.turbulence,
        wind_speed=_number(args.wind_speed, "--wind-speed", float, 0.0, 0.0),
        delay_steps=_number(args.delay, "--delay", int, 0, 0),
        loss=_number(args.loss, "--loss", float, 0.0, 0.0),
    )
    if not conditions.loss < 1.0 or conditions.wind_speed > 30.0:
        raise UsageError("--loss must be in [0, 1) and --wind-speed in [0, 30] m/s")
    overrides = tuple(_override_item(item) for item in args.set)
    summary = run_campaign(out, agents, trials, seed, forms, duration=duration, workers=workers,
                           progress=not args.quiet, conditions=conditions, overrides=overrides)
    print(format_table(summary))
    failures = out / "failures"
    if failures.is_dir():
        print(f"failed trials' scenarios (re-run with 'swarmpc run FILE'): {failures}")
    print(f"\noutputs: {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarmpc", description="Distributed MPC for quadcopter swarms")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a scenario (built-in name or TOML path)")
    p.add_argument("scenario")
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--solver", choices=["daqp", "slsqp"])
    p.add_argument("--integrator", choices=["rk45", "rk4"])
    p.add_argument("--formulation", choices=["paper", "safe"], help="avoidance constraints only")
    p.add_argument("--preset", choices=["paper", "safe"],
                   help="paper: the paper as published; safe: swarmpc's defaults (see README)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=_positive_int,
                   help="processes for the agents' controllers (default: [simulation] workers, 1); same results")
    p.add_argument("--transport", choices=["inprocess", "zenoh"], default="inprocess",
                   help="zenoh: each agent's controller in its own process, over Zenoh on 127.0.0.1; same results")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("list", help="list the built-in scenarios")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("bench", help="measure speed here: Case 1 end to end, controller split, plant, scaling")
    p.add_argument("--json", metavar="FILE", help="also write the full report as JSON")
    p.add_argument("--quick", action="store_true", help="a few seconds: short runs, N = 3 and 10 only")
    p.add_argument("--repeats", type=_positive_int, help="Case 1 runs per plant (default 3; 1 with --quick)")
    p.add_argument("--slsqp-steps", type=_positive_int,
                   help="stop the slsqp run after this many steps and extrapolate (default: the whole run)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("animate", help="render a run folder as GIF or MP4")
    p.add_argument("run_dir")
    p.add_argument("--format", choices=["gif", "mp4"], default="gif")
    p.add_argument("--out", help="output file (default: RUN_DIR/animation.FORMAT)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("view", help="write a self-contained interactive viewer.html for a run folder")
    p.add_argument("run_dir")
    p.add_argument("--out", help="output file (default: RUN_DIR/viewer.html)")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "campaign", help="fly many random reproducible scenarios per formulation and N; trials.csv, summary",
        description="Random but reproducible trials (seeded from SEED, N, trial; both formulations fly the "
        "same trials), run in parallel worker processes. A trial succeeds if no two centres come closer "
        "than 2 r_ag, no agent comes closer than r_ag + r_obs to an obstacle centre, at any step, and the "
        "mean distance to the reference over the last third of the run is below 1 m + 1.4 r_ag sqrt(N) "
        "(1.73 / 1.94 / 2.33 / 2.88 m for N = 3 / 5 / 10 / 20). Writes trials.csv, summary.csv, "
        "summary.png, campaign.json, and failures/*.toml (re-run with 'swarmpc run').")
    p.add_argument("--agents", default="3,5,10,20", help="swarm sizes N, comma-separated (default 3,5,10,20)")
    p.add_argument("--trials", default=None, help="trials per N (default 50)")
    p.add_argument("--seed", default=None, help="campaign seed (default 0)")
    p.add_argument("--formulation", default="paper,safe", help="comma-separated: paper, safe (default both)")
    p.add_argument("--duration", default=None, help="simulated seconds per trial (default 12)")
    p.add_argument("--workers", default=None, help="worker processes (default: os.cpu_count())")
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--turbulence", default="none", help="Dryden turbulence in every trial: none (default), "
                   "light, moderate, severe")
    p.add_argument("--wind-speed", default=None, help="mean horizontal wind, m/s, direction drawn per trial")
    p.add_argument("--delay", default=None, help="plans arrive this many control steps late (default 0)")
    p.add_argument("--loss", default=None, help="probability a plan message is lost (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="set a scenario key in every trial (repeatable), e.g. planar_mpc.thrust_compensation=true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign)

    from .net.cli import add_parsers  # world, agent

    add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # At exit, the interpreter's last collection would walk every object numba, SciPy and a run
    # made (~0.2 s); frozen, they are left to the OS (refcounted objects and finalisers as before)
    atexit.unregister(gc.freeze)  # (once per process, however often main runs)
    atexit.register(gc.freeze)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, UsageError) as exc:
        print(f"swarmpc: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("swarmpc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
