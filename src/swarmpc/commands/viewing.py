"""``swarmpc animate`` and ``swarmpc view``: a run folder drawn, its output file checked first."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..outputs import UsageError, check_output_file


def run_dir(path: str) -> Path:
    run = Path(path)
    if not (run / "trajectory.csv").is_file() or not (run / "scenario.toml").is_file():
        raise UsageError(f"{run}: not a run folder; expected trajectory.csv and scenario.toml from 'swarmpc run'")
    return run


def cmd_animate(args: argparse.Namespace) -> int:
    run = run_dir(args.run_dir)
    out = check_output_file(args.out or run / f"animation.{args.format}", "--out", suffix=f".{args.format}")
    from ..viz.animation import animate_run

    path = animate_run(run, fmt=args.format, out=out, progress=not args.quiet)
    print(f"animation: {path}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    run = run_dir(args.run_dir)
    out = check_output_file(args.out or run / "viewer.html", "--out", suffix=".html")
    from ..viz.viewer import write_viewer

    path = write_viewer(run, out=out)
    print(f"viewer: {path}")
    return 0
