"""``swarmpc world`` and ``swarmpc agent``, and ``swarmpc run --transport zenoh`` (a world here and
one agent process per agent on 127.0.0.1).

Bad input (an endpoint that is not a locator, a second world on an endpoint, an agent id out of
range or already flying, an agent with another scenario) exits with code 2 and one line; a world
that ends before the run does makes its agents exit with code 1 and one line.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

EXIT_USAGE, EXIT_FAILED = 2, 1
#: how a spawned agent process starts: swarmpc's command line in a fresh interpreter
_AGENT_MAIN = "import sys; from swarmpc.cli import main; sys.exit(main(sys.argv[1:]))"


def add_parsers(sub) -> None:
    """The ``world`` and ``agent`` subcommands, on the subparsers of ``swarmpc``."""
    p = sub.add_parser("world", help="own the plant, clock, sensing and record; agents join over the network",
                       description="Waits for the scenario's N agents ('swarmpc agent') to join on ENDPOINT, runs "
                       "the scenario with them, writes the run folder. Lock-step (default): the same run as "
                       "'swarmpc run', byte for byte. --realtime: steps at wall-clock Ts, late commands missed.")
    p.add_argument("scenario", help="built-in name, TOML path, or - (standard input)")
    p.add_argument("--listen", required=True, metavar="ENDPOINT", help="Zenoh locator, e.g. tcp/0.0.0.0:7447")
    p.add_argument("--out", metavar="FOLDER", help="output folder (default: runs/NAME-DATE-TIME); it must be new "
                   "or empty unless --force")
    p.add_argument("--force", action="store_true", help="replace --out if it exists (once the run has finished)")
    p.add_argument("--realtime", action="store_true", help="advance at wall-clock Ts without waiting for agents")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--wait", type=float, default=None, metavar="SECONDS",
                   help="give up if the agents have not all joined by then (default: wait)")
    p.add_argument("--scouting", action="store_true", help="allow Zenoh multicast scouting (off by default)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("agent", help="run one agent's controller for a world ('swarmpc world')",
                       description="Joins the world at ENDPOINT as agent ID and runs its controller until the "
                       "world ends the run.")
    p.add_argument("scenario", help="the world's scenario: built-in name, TOML path, or - (standard input)")
    p.add_argument("--id", required=True, type=int, help="agent index, 0..N-1")
    p.add_argument("--connect", required=True, metavar="ENDPOINT", help="the world's locator, e.g. tcp/10.0.0.5:7447")
    p.add_argument("--wait", type=float, default=30.0, metavar="SECONDS",
                   help="how long to try to reach the world (default 30)")
    p.set_defaults(func=cmd_agent)


def _error(text: str, code: int = EXIT_USAGE) -> int:
    print(f"swarmpc: error: {text}", file=sys.stderr)
    return code


def _scenario(source: str):
    from ..scenario import load_scenario, loads_scenario

    if source == "-":
        return loads_scenario(sys.stdin.read(), "standard input")
    return load_scenario(source)


def _out(path: str | None, name: str, force: bool):
    """The checked output folder (a UsageError names the problem; nothing is written)."""
    from ..outputs import check_output_dir, default_dir

    return check_output_dir(path if path else default_dir(name), force)


def write_run(out: Path, result, fleet, plots: bool) -> None:
    """The run folder and ``messages.csv``, written inside ``out`` and then moved into place (a
    killed world leaves at most a hidden partial folder there)."""
    from ..outputs import write_dir_atomically
    from .world import messages_csv

    def write(folder: Path) -> None:
        result.save(folder)
        (folder / "messages.csv").write_text(messages_csv(fleet), encoding="utf-8", newline="")
        if plots:
            result.plot(folder)

    write_dir_atomically(out, write)


def fly_world(link, scenario, realtime: bool, progress: bool = False, plans: bool = True):
    """Run ``scenario`` with the agents joined to ``link``; (result with the network's record, fleet)."""
    from ..dynamics.vehicle import vehicle_of
    from ..simulation import Simulation
    from .world import NetworkFleet

    fleet = NetworkFleet(link, scenario, vehicle_of(scenario), scenario.simulation.solver.value, realtime)
    try:
        result = Simulation(scenario, fleet=fleet, plans=plans).run(progress=progress)
    finally:
        link.end()
    result.metrics["network"] = fleet.report()
    return result, fleet


def cmd_world(args: argparse.Namespace) -> int:
    from ..outputs import UsageError, WriteError
    from ..scenario import ScenarioError
    from .zenoh_transport import NetworkError, check_endpoint

    try:
        scenario = _scenario(args.scenario)
        check_endpoint(args.listen, "--listen")
        out = _out(args.out, scenario.name, args.force)
        if args.wait is not None and not args.wait > 0:
            raise ValueError(f"--wait {args.wait}: expected seconds > 0")
    except (ScenarioError, UsageError, ValueError) as exc:
        return _error(str(exc))
    from ..report import format_report
    from .link import WorldLink
    from .world import warm_up

    try:
        link = WorldLink(scenario, args.listen, args.realtime, scouting=args.scouting)
    except NetworkError as exc:
        return _error(str(exc))
    try:
        n = len(scenario.agents)
        print(f"world: {scenario.name}, waiting for {n} agents on {args.listen}", flush=True)
        if args.realtime:
            warm_up(scenario)  # (also the stand-ins' kernels, for agents lost mid-run)
        link.wait_for_agents(args.wait)
        print(f"world: {n} agents joined; {'real time' if args.realtime else 'lock-step'}", flush=True)
        result, fleet = fly_world(link, scenario, args.realtime, progress=not args.quiet)
    except NetworkError as exc:
        return _error(str(exc), EXIT_FAILED)
    finally:
        link.close()
    try:
        write_run(out, result, fleet, plots=not args.no_plots)
    except WriteError as exc:
        return _error(str(exc), EXIT_FAILED)
    print(format_report(result))
    print(f"\noutputs: {out}")
    return 0


def cmd_agent(args: argparse.Namespace) -> int:
    import signal

    from ..scenario import ScenarioError
    from .zenoh_transport import NetworkError, check_endpoint

    try:
        check_endpoint(args.connect, "--connect")
        scenario = _scenario(args.scenario)
        if not args.wait > 0:
            raise ValueError(f"--wait {args.wait}: expected seconds > 0")
    except (ScenarioError, ValueError) as exc:
        return _error(str(exc))
    from .agent import WorldGone, run_agent

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # end cleanly: the session is closed on the way out
    try:
        run_agent(scenario, args.id, args.connect, wait=args.wait, say=lambda text: print(text, flush=True))
    except ValueError as exc:
        return _error(f"agent {args.id}: {exc}")
    except (NetworkError, WorldGone) as exc:
        return _error(f"agent {args.id}: {exc}", EXIT_FAILED)
    return 0


def free_port() -> int:
    """A TCP port on 127.0.0.1 free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn_agents(scenario, endpoint: str, ids=None) -> list[subprocess.Popen]:
    """One ``swarmpc agent - --id I`` process per agent (the scenario on its standard input)."""
    from ..scenario.loader import scenario_to_toml

    text = scenario_to_toml(scenario).encode()
    procs = []
    for i in range(len(scenario.agents)) if ids is None else ids:
        proc = subprocess.Popen([sys.executable, "-c", _AGENT_MAIN, "agent", "-", "--id", str(i), "--connect",
                                 endpoint], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        proc.stdin.write(text)
        proc.stdin.close()
        procs.append(proc)
    return procs


def stop_processes(procs: list[subprocess.Popen], grace: float = 5.0) -> None:
    """Wait up to ``grace`` s for the processes to end, then kill those left (each by its pid)."""
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()


def run_over_zenoh(scenario, realtime: bool = False, progress: bool = False, exit_on_error: bool = True,
                   plans: bool = True):
    """A world in this process listening on a free port of 127.0.0.1, and N agent processes:
    (result, fleet). A NetworkError (e.g. an agent process failed to start) is one line and exit
    code 1 (``exit_on_error``), else raised."""
    from .zenoh_transport import NetworkError

    try:
        return _run_over_zenoh(scenario, realtime, progress, plans)
    except NetworkError as exc:
        if not exit_on_error:
            raise
        raise SystemExit(_error(str(exc), EXIT_FAILED)) from None


def _run_over_zenoh(scenario, realtime: bool, progress: bool, plans: bool):
    from .link import WorldLink
    from .zenoh_transport import NetworkError

    from .world import warm_up

    for attempt in range(3):  # the free port may be taken between looking and listening
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        try:
            link = WorldLink(scenario, endpoint, realtime)
            break
        except NetworkError:
            if attempt == 2:
                raise
    procs = []
    try:
        procs = spawn_agents(scenario, endpoint)
        if realtime:
            warm_up(scenario)  # while the agents start

        def abort():
            for i, proc in enumerate(procs):
                if proc.poll() is not None:
                    lines = proc.stderr.read().decode(errors="replace").strip().splitlines()
                    return f"agent process {i} exited ({proc.returncode}): {lines[-1] if lines else 'no message'}"
            return None

        link.wait_for_agents(timeout=300.0, abort=abort)
        result, fleet = fly_world(link, scenario, realtime, progress=progress, plans=plans)
    finally:
        link.close()
        stop_processes(procs)
    return result, fleet
