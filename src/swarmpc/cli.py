"""Command line: ``swarmpc run | validate | init | list | animate | view | campaign | bench``.

Bad input (a malformed scenario, an unknown key, a value out of range, agents starting inside
each other, a missing run folder, an output path that cannot be used, a run too big for this
machine) exits with code 2 and one line naming what was expected, before any long work and
without writing anything. The commands live in :mod:`swarmpc.commands`; this module builds the
parser and dispatches.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from . import __version__
from .campaign import cli as campaign_cli
from .commands.common import EXIT_USAGE
from .commands.common import positive_int as _positive_int
from .commands.init import cmd_init
from .commands.run import cmd_run, cmd_validate
from .commands.viewing import cmd_animate, cmd_view
from .outputs import UsageError, WriteError
from .scenario import ScenarioError, builtin_names, load_scenario

__all__ = ["EXIT_USAGE", "UsageError", "build_parser", "main"]


def cmd_list(_args: argparse.Namespace) -> int:
    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {load_scenario(name).description}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import json

    from .bench import BenchConfig, format_report, run_bench

    from .outputs import check_output_file

    target = check_output_file(args.json, "--json") if args.json else None
    cfg = BenchConfig.quick_config() if args.quick else BenchConfig()
    if args.repeats is not None:
        cfg = replace(cfg, repeats=args.repeats)
    if args.paper_steps is not None:
        cfg = replace(cfg, paper_steps=args.paper_steps)
    report = run_bench(cfg)
    text = format_report(report)
    if args.network:  # agents as processes over Zenoh (the extra swarmpc[zenoh])
        from .bench.network import bench_network, format_network

        quick = dict(lockstep_ns=(3,), realtime_ns=(3,), steps=40) if args.quick else {}
        report["network"] = bench_network(**quick, log=lambda msg: print(msg, file=sys.stderr, flush=True))
        text += "\n\n" + format_network(report["network"])
    print(text)
    if target is not None:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        print(f"\njson: {target}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2) like every other bad input."""

    def error(self, message: str):  # noqa: D102
        self.exit(EXIT_USAGE, f"swarmpc: error: {message} (see '{self.prog} --help')\n")


def _scenario_options(p: argparse.ArgumentParser) -> None:
    """The options that change the scenario before it runs (run, validate)."""
    names = ", ".join(builtin_names())
    p.add_argument("scenario", metavar="SCENARIO",
                   help=f"a built-in scenario ({names}) or a path to a scenario .toml file (swarmpc init makes one)")
    p.add_argument("--preset", choices=["paper", "safe"],
                   help="paper: the paper as published; safe: swarmpc's defaults (docs/design.md)")
    p.add_argument("--formulation", choices=["paper", "safe"],
                   help="the avoidance constraints only: the paper's eqs. 20-21, or swarmpc's separating planes")
    p.add_argument("--solver", choices=["daqp", "slsqp"],
                   help="daqp: convex QPs (default); slsqp: SciPy SLSQP, the paper's SQP family (slow)")
    p.add_argument("--integrator", choices=["rk45", "rk4"],
                   help="plant integration: rk45 (faithful, default) or rk4 (fast)")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="set a scenario key (repeatable; VALUE in TOML syntax), e.g. --set planar_mpc.r=0.02 "
                   "--set wind.mean=[2.0,0.0,0.0]")
    p.add_argument("--duration", metavar="SECONDS", help="simulated time, s (a multiple of dt)")
    p.add_argument("--no-plans", action="store_true",
                   help="record less: each plan's first 3 rows only and no plan pairs (long or large runs; "
                   "the viewer and animation then draw only 2 steps of each predicted horizon)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarmpc", description="Distributed MPC for quadcopter swarms: run scenarios, "
                     "check them, draw the runs, fly campaigns of random trials.")
    parser.add_argument("--version", action="version", version=f"swarmpc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("run", help="run a scenario and write its run folder",
                       description="Run a scenario to the end, print its figures and write a run folder "
                       "(scenario.toml, trajectory.csv, metrics.json, extras.npz, PNG figures; docs/outputs.md).",
                       epilog=f"built-in scenarios: {', '.join(builtin_names())} (swarmpc list describes them)")
    _scenario_options(p)
    p.add_argument("--out", metavar="FOLDER", help="output folder (default: runs/NAME-DATE-TIME); it must be new "
                   "or empty unless --force")
    p.add_argument("--force", action="store_true", help="replace --out if it exists (once the run has finished)")
    p.add_argument("--dry-run", action="store_true", help="check everything and print the estimate (as "
                   "swarmpc validate), run nothing")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help="processes for the agents' controllers (default: [simulation] workers, 1); same results")
    p.add_argument("--transport", choices=["inprocess", "zenoh"], default="inprocess",
                   help="zenoh: each agent's controller in its own process, over Zenoh on 127.0.0.1 "
                   "(docs/network.md); same results")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("validate", help="check a scenario without running it: steps, memory, wall time",
                       description="Check a scenario (with the same changes run would make) and print its "
                       "steps, the estimated memory of the recording and a rough wall time. Exit 2 if it "
                       "cannot run.")
    _scenario_options(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("init", help="write a commented scenario file to start from",
                       description="Write a scenario file to edit: a built-in's tables, renamed after FILE, "
                       "followed by the optional tables commented out.")
    p.add_argument("file", metavar="FILE", help="the scenario file to write (.toml)")
    p.add_argument("--from", dest="source", metavar="BUILTIN",
                   help=f"the built-in to start from (default case2): {', '.join(builtin_names())}")
    p.add_argument("--force", action="store_true", help="replace FILE if it exists")
    p.set_defaults(func=cmd_init)

    p = sub.add_parser("list", help="list the built-in scenarios")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("animate", help="render a run folder as GIF or MP4")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a folder written by swarmpc run")
    p.add_argument("--format", choices=["gif", "mp4"], default="gif", help="gif (default) or mp4")
    p.add_argument("--out", metavar="FILE", help="output file (default: RUN_DIR/animation.FORMAT); overwritten")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("view", help="write a self-contained interactive viewer.html for a run folder")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a folder written by swarmpc run")
    p.add_argument("--out", metavar="FILE", help="output file (default: RUN_DIR/viewer.html); overwritten")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("bench", help="measure speed here: Case 1 end to end, controller split, plant, scaling")
    p.add_argument("--json", metavar="FILE", help="also write the full report as JSON")
    p.add_argument("--quick", action="store_true", help="a few seconds: short runs, N = 3 and 10 only")
    p.add_argument("--repeats", type=_positive_int, metavar="N", help="Case 1 runs per plant (default 3; 1 with --quick)")
    p.add_argument("--network", action="store_true",
                   help="also agents as processes over Zenoh: lock-step overhead (N = 3, 10, 30) and real-time "
                   "deadline misses (N = 3, 10); needs swarmpc[zenoh]")
    p.add_argument("--paper-steps", type=_positive_int, metavar="N",
                   help="stop the run of the paper's method as published after N steps and extrapolate "
                   "(default: the whole run)")
    p.set_defaults(func=cmd_bench)

    campaign_cli.add_parser(sub)  # swarmpc campaign [merge]: swarmpc/campaign/cli.py

    from .net.cli import add_parsers  # world, agent (docs/network.md)

    add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return args.func(args)
    except (ScenarioError, UsageError) as exc:
        print(f"swarmpc: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except WriteError as exc:
        print(f"swarmpc: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("swarmpc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output went to a pipe that closed (| head)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
