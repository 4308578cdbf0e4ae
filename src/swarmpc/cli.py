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

from .campaign import cli as campaign_cli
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

    campaign_cli.add_parser(sub)  # swarmpc campaign [merge]: swarmpc/campaign/cli.py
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
