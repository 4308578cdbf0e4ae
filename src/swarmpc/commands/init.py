"""``swarmpc init FILE [--from BUILTIN]``: a commented scenario file to start from."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..outputs import UsageError, check_output_file
from ..scenario import builtin_names, loads_scenario
from ..scenario.loader import builtin_text

DEFAULT_FROM = "case2"

OPTIONAL_TABLES = '''
# ---------------------------------------------------------------------------------------------
# Optional tables: uncomment to use. Every key, its unit and default: docs/scenarios.md.
# Check the file without running it: swarmpc validate FILE

# preset = "safe"            # top level: "safe" (default) or "paper" (the paper as published)

# [[obstacles]]              # a sphere, unknown to the agents until within detection_range
# center = [9.5, 5.5, -2.3]  # m, NED (z is down: -2.3 is 2.3 m up), at t = 0
# radius = 1.0               # m
# velocity = [0.0, 0.0, 0.0] # m/s, constant

# [wind]                     # acts on the plant only; the controllers do not know it
# mean = [2.0, 0.0, 0.0]     # m/s
# turbulence = "moderate"    # "none" | "light" | "moderate" | "severe" (Dryden)
# drag = 0.1                 # N s/m

# [communication]            # imperfect links (default: ideal)
# range = 6.0                # m
# delay_steps = 1            # plans arrive this many control steps late
# loss = 0.2                 # probability a message is lost
# burst_length = 1.0         # mean loss burst, messages (1: independent losses)
# delay_jitter_steps = 0     # extra delay, up to this many steps, per message

# [[failures]]               # an agent goes silent and holds its position
# agent = 1                  # 0-based index into [[agents]]
# time = 3.0                 # s

# [simulation]
# integrator = "rk4"         # "rk45" (default, faithful) | "rk4" (fast)
# solver = "daqp"            # "daqp" (default) | "slsqp"
'''


def name_for(path: Path) -> str:
    """A valid scenario name from a file name: its stem, other characters replaced by '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem)[:64] or "scenario"
    return name if name[0].isalnum() else ("s" + name)[:64]


def template(builtin: str, name: str) -> str:
    """The built-in's file with a new head, name and description, then the optional tables."""
    lines = builtin_text(builtin).splitlines()
    first = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    body = lines[first:]  # without the built-in's head comment
    out = [f"# Scenario {name}, started from the built-in {builtin!r} (swarmpc init).",
           "# Run it: swarmpc run FILE. Units are SI; the frame is NED (x north, y east, z down)."]
    for line in body:
        if line.startswith("name ="):
            line = f"name = {name!r}".replace("'", '"')
        elif line.startswith("description ="):
            line = f'description = "started from {builtin}"'
        out.append(line)
    return "\n".join(out).rstrip() + "\n" + OPTIONAL_TABLES


def cmd_init(args: argparse.Namespace) -> int:
    source = args.source or DEFAULT_FROM
    if source not in builtin_names():
        raise UsageError(f"--from {source!r}: not a built-in scenario; expected one of: {', '.join(builtin_names())}")
    path = check_output_file(args.file, "FILE", suffix=".toml")
    if path.exists() and not args.force:
        raise UsageError(f"{path}: exists; choose another file name or add --force to replace it")
    text = template(source, name_for(path))
    loads_scenario(text, f"template from {source}")  # what is written must load
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    print(f"scenario: {path} (from {source}); check it with 'swarmpc validate {path}', "
          f"run it with 'swarmpc run {path}'")
    return 0
