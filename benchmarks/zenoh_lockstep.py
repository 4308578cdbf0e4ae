"""Agents as processes over Zenoh: lock-step overhead per swarm step (N = 3, 10, 30) against the
same swarm in one process, and real-time deadline misses (N = 3, 10), on this machine.

    .venv/bin/python benchmarks/zenoh_lockstep.py [--steps 250] [--lockstep 3,10,30] [--realtime 3,10] [--json FILE]

What it runs and reports: swarmpc.bench.network. Run it on an otherwise idle machine: with fewer
cores than processes the agents share the cores, and the figures include that.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from swarmpc.bench.network import bench_network, format_network


def _ns(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=250, help="control steps per run (default 250: 5 s)")
    parser.add_argument("--lockstep", type=_ns, default=(3, 10, 30), help="swarm sizes, lock-step")
    parser.add_argument("--realtime", type=_ns, default=(3, 10), help="swarm sizes, real time")
    parser.add_argument("--json", help="also write the report as JSON")
    args = parser.parse_args()
    report = bench_network(args.lockstep, args.realtime, args.steps,
                           log=lambda text: print(text, file=sys.stderr, flush=True))
    print(format_network(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
