"""The ``swarmpc campaign`` command: run, resume (``--resume DIR``) and merge (``merge DIR... --out DIR``).

:func:`add_parser` adds the command to ``swarmpc``'s sub-commands; :func:`run` carries it out.
Bad input (an option's value, ``--backend``, ``--scheduler``, ``--shard``, a ``--resume`` folder
that is not a campaign, merging folders of other parameters or code, an ``--out`` that cannot be
written) exits with code 2 and one line naming the problem, before any trial runs and before
anything is written.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..commands.common import int_list as _int_list
from ..commands.common import number as _number
from ..commands.common import override_item as _override_item
from ..outputs import UsageError, default_dir
from .backends import BACKENDS, BackendError

EXIT_USAGE = 2
DEFAULT_AGENTS = "3,5,10,20"
DEFAULT_TRIALS = 50
GRID_OPTIONS = ("kind", "no_crossing_rule", "agents", "trials", "seed", "formulation", "duration", "turbulence",
                "wind_speed", "delay", "loss", "burst_length", "delay_jitter", "set", "shard", "out")


def _check_links(conditions) -> None:
    """The links' options, checked as the ``[communication]`` table checks them (one rule, one place)."""
    from pydantic import ValidationError

    from ..scenario.schema import CommunicationConfig

    try:
        CommunicationConfig(delay_steps=conditions.delay_steps, loss=conditions.loss,
                            burst_length=conditions.burst_length, delay_jitter_steps=conditions.delay_jitter_steps)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "links"
        raise UsageError(f"--loss / --burst-length / --delay-jitter ({where}): {err['msg']}") from None


def _shard(text: str | None) -> tuple[int, int]:
    if text is None:
        return (1, 1)
    k, slash, m = text.partition("/")
    try:
        shard = (int(k), int(m)) if slash else None
    except ValueError:
        shard = None
    if shard is None or not 1 <= shard[0] <= shard[1]:
        raise UsageError(f"--shard {text!r}: expected K/M with 1 <= K <= M, e.g. 3/8 (the 3rd of 8 slices)")
    return shard


def _workers(args) -> int:
    return _number(args.workers, "--workers", int, 1, os.cpu_count() or 1)


def _backend(args) -> tuple[str, str | None]:
    backend = args.backend or ("dask" if args.scheduler else "local")
    if backend not in BACKENDS:
        raise UsageError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    return backend, args.scheduler


def _start(args) -> tuple[list[dict], Path]:
    from .engine import resume_campaign, run_campaign
    from .generator import FORMULATIONS, Conditions
    from .kinds import GOAL_KINDS, KIND_DURATION, KINDS

    workers, (backend, scheduler) = _workers(args), _backend(args)
    if args.resume is not None:
        given = [f"--{name.replace('_', '-')}" for name in GRID_OPTIONS if getattr(args, name) not in (None, False)]
        given += ["--force"] if args.force else []
        if given:
            raise UsageError(f"--resume takes the campaign's parameters from its campaign.json; drop {given[0]}")
        out = Path(args.resume)
        return resume_campaign(out, workers=workers, progress=not args.quiet, backend=backend,
                               scheduler=scheduler), out
    kind = "follow" if args.kind is None else args.kind
    if kind not in KINDS:
        raise UsageError(f"--kind {kind!r}: expected one of {', '.join(KINDS)}")
    if args.no_crossing_rule and kind not in GOAL_KINDS:
        raise UsageError(f"--no-crossing-rule: only with --kind {' or '.join(GOAL_KINDS)} "
                         f"({kind} trials do not use the crossing rule)")
    agents = _int_list(DEFAULT_AGENTS if args.agents is None else args.agents, "--agents", 1, 1000)
    trials = _number(args.trials, "--trials", int, 1, DEFAULT_TRIALS)
    seed = _number(args.seed, "--seed", int, 0, 0)
    text = ",".join(FORMULATIONS) if args.formulation is None else args.formulation
    forms = list(dict.fromkeys(f.strip() for f in text.split(",") if f.strip()))
    if not forms or any(f not in FORMULATIONS for f in forms):
        raise UsageError(f"--formulation {text!r}: expected a comma-separated subset of {', '.join(FORMULATIONS)}")
    duration = _number(args.duration, "--duration", float, 0.0, KIND_DURATION[kind])
    if not 0.0 < duration <= 3600.0:
        raise UsageError(f"--duration {args.duration}: expected seconds in (0, 3600]")
    levels = ("none", "light", "moderate", "severe")
    turbulence = "none" if args.turbulence is None else args.turbulence
    if turbulence not in levels:
        raise UsageError(f"--turbulence {turbulence!r}: expected one of {', '.join(levels)}")
    conditions = Conditions(
        turbulence=turbulence,
        wind_speed=_number(args.wind_speed, "--wind-speed", float, 0.0, 0.0),
        delay_steps=_number(args.delay, "--delay", int, 0, 0),
        loss=_number(args.loss, "--loss", float, 0.0, 0.0),
        burst_length=_number(args.burst_length, "--burst-length", float, 1.0, 1.0),
        delay_jitter_steps=_number(args.delay_jitter, "--delay-jitter", int, 0, 0),
    )
    if not conditions.loss < 1.0 or conditions.wind_speed > 30.0:
        raise UsageError("--loss must be in [0, 1) and --wind-speed in [0, 30] m/s")
    _check_links(conditions)
    overrides = tuple(_override_item(item) for item in args.set or ())
    shard = _shard(args.shard)
    out = Path(args.out)
    return run_campaign(out, agents, trials, seed, forms, duration=duration, workers=workers,
                        progress=not args.quiet, conditions=conditions, overrides=overrides, backend=backend,
                        scheduler=scheduler, shard=shard, force=args.force, kind=kind,
                        crossing_rule=kind in GOAL_KINDS and not args.no_crossing_rule), out


def _merge(args) -> tuple[list[dict], Path]:
    from .engine import merge_campaigns

    if not args.out:
        raise UsageError("merge: --out DIR is required (the folder of the merged campaign)")
    return merge_campaigns([Path(d) for d in args.dirs], Path(args.out)), Path(args.out)


def run(args: argparse.Namespace) -> int:
    """Carry out ``swarmpc campaign`` (or ``campaign merge``); the exit code."""
    from ..scenario import ScenarioError
    from .store import StoreError
    from .summary import format_table

    if args.action is None and args.resume is None and args.out is None:
        args.out = str(default_dir("campaign"))
    try:
        summary, out = _merge(args) if args.action == "merge" else _start(args)
    except (UsageError, BackendError, StoreError, ScenarioError) as exc:
        print(f"swarmpc: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        folder = args.out if args.action == "merge" else (args.resume or args.out)
        hint = "" if args.action == "merge" else f"; continue with: swarmpc campaign --resume {folder}"
        print(f"swarmpc: interrupted: the finished trials are in {folder}/trials.csv{hint}", file=sys.stderr)
        return 130
    print(format_table(summary))
    if (out / "failures").is_dir():
        print(f"failed trials' scenarios (re-run with 'swarmpc run FILE'): {out / 'failures'}")
    print(f"\noutputs: {out}")
    return 0


DESCRIPTION = (
    "Random but reproducible trials (seeded from SEED, N, trial; both formulations fly the same trials), run in "
    "parallel worker processes or on a Dask cluster. A trial succeeds if no two centres come closer than 2 r_ag, "
    "no agent comes closer than r_ag + r_obs to an obstacle centre, at any step, and the mean distance to the "
    "reference over the last third of the run is below 1 m + 1.4 r_ag sqrt(N) (1.73 / 1.94 / 2.33 / 2.88 m for "
    "N = 3 / 5 / 10 / 20). With --kind swap or transitions each agent flies to its own goal instead: success is "
    "no separation or obstacle violation and every agent within 0.3 m of its goal at the end; the arrival time is "
    "when all are, and stay, within 0.3 m. Writes trials.csv (each trial as it finishes), summary.csv, "
    "summary.png, campaign.json, and failures/*.toml (re-run with 'swarmpc run'). A killed campaign continues with --resume DIR; shard "
    "folders (--shard K/M) are joined with 'swarmpc campaign merge DIR... --out DIR'. See docs/campaigns.md.")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``campaign`` (and its ``merge``) to ``swarmpc``'s sub-command parsers."""
    p = subparsers.add_parser(
        "campaign", help="fly many random reproducible scenarios per formulation and N; trials.csv, summary",
        description=DESCRIPTION)
    p.add_argument("--kind", default=None, help="what the agents do: follow (default: one shared moving reference "
                   "past obstacles), swap (a circle of N agents, each to the antipodal point) or transitions "
                   "(random starts to random goals, >= 1 m apart)")
    p.add_argument("--no-crossing-rule", action="store_true", default=False,
                   help="swap, transitions: fly the safe formulation without [avoidance] crossing_rule "
                   "(on by default for these kinds)")
    p.add_argument("--agents", default=None, help=f"swarm sizes N, comma-separated (default {DEFAULT_AGENTS})")
    p.add_argument("--trials", default=None, help=f"trials per N (default {DEFAULT_TRIALS})")
    p.add_argument("--seed", default=None, help="campaign seed (default 0)")
    p.add_argument("--formulation", default=None, help="comma-separated: paper, safe (default both)")
    p.add_argument("--duration", default=None, help="simulated seconds per trial (default 12 for follow, "
                   "30 for swap and transitions)")
    p.add_argument("--workers", default=None, help="worker processes (default: os.cpu_count()); with "
                   "--backend dask and no --scheduler, the LocalCluster's workers")
    p.add_argument("--backend", default=None, help="where trials run: local (default: processes on this "
                   "machine) or dask (a Dask cluster: --scheduler, or a LocalCluster on 127.0.0.1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (implies --backend dask)")
    p.add_argument("--shard", default=None, metavar="K/M",
                   help="run only the K-th of M disjoint slices of the trials (e.g. a job array's task)")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the campaign in DIR: run the trials its trials.csv lacks, then the summary")
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--force", action="store_true", help="empty --out first if it exists and is not empty "
                   "(a campaign in it is lost: to continue one, use --resume)")
    p.add_argument("--turbulence", default=None, help="Dryden turbulence in every trial: none (default), "
                   "light, moderate, severe")
    p.add_argument("--wind-speed", default=None, help="mean horizontal wind, m/s, direction drawn per trial")
    p.add_argument("--delay", default=None, help="plans arrive this many control steps late (default 0)")
    p.add_argument("--loss", default=None, help="probability a plan message is lost (default 0)")
    p.add_argument("--burst-length", default=None, metavar="B",
                   help="mean length of a loss burst, messages (default 1: independent losses; "
                   "B > 1: Gilbert-Elliott bursts)")
    p.add_argument("--delay-jitter", default=None, metavar="J",
                   help="each plan up to J control steps later still, uniform per message (default 0)")
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE",
                   help="set a scenario key in every trial (repeatable), e.g. planar_mpc.thrust_compensation=true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    actions = p.add_subparsers(dest="action", metavar="merge", required=False,
                               help="'merge DIR... --out DIR' joins shard folders into one campaign")
    m = actions.add_parser("merge", help="join shard folders of one campaign into one campaign folder",
                           description="Join the folders of a campaign's shards (same parameters, same code) "
                           "into one campaign folder with every trial once, and write its summary.")
    m.add_argument("dirs", nargs="+", metavar="DIR", help="shard folders")
    m.add_argument("--out", help="the merged campaign's folder (new or empty)")
    p.set_defaults(func=run, action=None)
    return p
