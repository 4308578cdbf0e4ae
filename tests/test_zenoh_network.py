"""The world and its agents as separate processes over Zenoh, on 127.0.0.1.

Every process is a real one (``swarmpc world``, ``swarmpc agent``, ``swarmpc run --transport
zenoh``) on a free loopback port with multicast scouting off, ended by the test (by pid) however the
test ends. Zenoh is never opened in the test process itself (it is not fork-safe once running).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")

from swarmpc.scenario import load_scenario, parse_scenario, scenario_to_toml  # noqa: E402
from swarmpc.simulation import Simulation  # noqa: E402

pytestmark = pytest.mark.slow
MAIN = "import sys; from swarmpc.cli import main; sys.exit(main(sys.argv[1:]))"


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def procs():
    """Start swarmpc processes; all are ended (by pid) when the test ends."""
    started: list[subprocess.Popen] = []

    def start(*args, cwd=None) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-c", MAIN, *map(str, args)], cwd=cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.communicate()


def shortened(tmp_path: Path, name: str, duration: float) -> Path:
    data = load_scenario(name).model_dump(mode="json")
    data["duration"] = duration
    path = tmp_path / f"{name}.toml"
    path.write_text(scenario_to_toml(parse_scenario(data)), encoding="utf-8")
    return path


def wait_for_line(proc: subprocess.Popen, text: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if text in line:
            return
        if not line and proc.poll() is not None:
            raise AssertionError(f"exited ({proc.returncode}) before {text!r}: {proc.stderr.read()}")
    raise AssertionError(f"no {text!r} within {timeout} s")


def positions(run: Path, columns=slice(3, 6)) -> np.ndarray:
    """(K+1, N, 3) from trajectory.csv, with plain NumPy: positions (or the references, 15:18)."""
    table = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1)
    n = int(table[:, 2].max()) + 1
    return table[:, columns].reshape(-1, n, 3)


def min_separation(p: np.ndarray, pairs=None) -> float:
    n = p.shape[1]
    pairs = pairs or [(i, j) for i in range(n) for j in range(i + 1, n)]
    return min(float(np.linalg.norm(p[:, i] - p[:, j], axis=1).min()) for i, j in pairs)


def fly(procs, scenario: Path, out: Path, realtime: bool, kill: tuple[int, float] | None = None):
    """A world and one agent process per agent; ``kill`` = (agent, seconds after the start): SIGKILL it."""
    endpoint = free_endpoint()
    world = procs("world", scenario, "--listen", endpoint, "--out", out, "--no-plots", "--quiet",
                  *(["--realtime"] if realtime else []))
    wait_for_line(world, "waiting for")
    n = len(load_scenario(scenario).agents)
    agents = [procs("agent", scenario, "--id", i, "--connect", endpoint) for i in range(n)]
    wait_for_line(world, "agents joined")
    if kill is not None:
        time.sleep(kill[1])
        os.kill(agents[kill[0]].pid, signal.SIGKILL)
    out_text, err = world.communicate(timeout=240)
    assert world.returncode == 0, err
    codes = [a.wait(timeout=10) for a in agents]
    return json.loads((out / "metrics.json").read_text())["network"], codes


def test_lockstep_case2_over_zenoh_is_byte_identical_to_in_process(tmp_path, procs):
    inproc = tmp_path / "inprocess"
    Simulation(load_scenario("case2")).run().save(inproc)
    run = procs("run", "case2", "--transport", "zenoh", "--out", tmp_path / "zenoh", "--no-plots", "--quiet",
                cwd=tmp_path)
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    assert (tmp_path / "zenoh" / "trajectory.csv").read_bytes() == (inproc / "trajectory.csv").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inprocess", "zenoh"]  # nothing else written


def test_realtime_case1_with_three_agent_processes_keeps_separation(tmp_path, procs):
    scenario = shortened(tmp_path, "case1", 5.0)
    net, codes = fly(procs, scenario, tmp_path / "rt", realtime=True)
    assert codes == [0, 0, 0]
    assert net["mode"] == "realtime" and len(net["deadline_misses"]) == 3
    assert all(isinstance(m, int) and 0 <= m <= 251 for m in net["deadline_misses"])
    p = positions(tmp_path / "rt")
    assert p.shape == (251, 3, 3)
    assert min_separation(p) >= 2 * load_scenario(scenario).vehicle.radius
    rows = (tmp_path / "rt" / "messages.csv").read_text().splitlines()
    assert rows[0] == "receiver,sender,step,reported_at_step,delay_ms" and len(rows) > 100


def test_agent_killed_at_3s_is_held_and_avoided_and_the_run_completes(tmp_path, procs):
    scenario = shortened(tmp_path, "case1", 5.0)
    net, codes = fly(procs, scenario, tmp_path / "kill", realtime=True, kill=(1, 3.0))
    assert codes[0] == 0 and codes[2] == 0 and codes[1] == -signal.SIGKILL
    (lost,) = net["agents_lost"]
    assert lost["agent"] == 1 and 2.5 <= lost["time"] <= 4.5
    p = positions(tmp_path / "kill")
    assert p.shape[0] == 251  # the run completed
    assert min_separation(p, [(0, 1), (1, 2)]) >= 2 * load_scenario(scenario).vehicle.radius
    k = lost["step"]
    reference = positions(tmp_path / "kill", slice(15, 18))
    assert np.abs(reference[k:, 1] - p[k, 1]).max() < 1e-6  # from then on held where it was lost
    speed = np.linalg.norm(np.diff(p[:, 1], axis=0), axis=1) / 0.02
    assert speed[-10:].max() < speed[k - 10 : k].min()  # and slowing down to it


def test_world_killed_makes_agents_exit_within_2s(tmp_path, procs):
    endpoint = free_endpoint()
    world = procs("world", "case2", "--listen", endpoint, "--out", tmp_path / "out", "--no-plots", "--quiet")
    wait_for_line(world, "waiting for")
    agents = [procs("agent", "case2", "--id", i, "--connect", endpoint) for i in range(3)]
    wait_for_line(world, "agents joined")
    time.sleep(1.0)
    os.kill(world.pid, signal.SIGKILL)
    killed = time.monotonic()
    for agent in agents:
        agent.wait(timeout=10)
    assert time.monotonic() - killed < 2.5  # (2 s, plus the polling here)
    for agent in agents:
        err = agent.stderr.read().strip().splitlines()
        assert agent.returncode == 1 and len(err) == 1 and "world" in err[0], err
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_bad_endpoints_a_second_world_and_agent_ids_exit_2_with_one_line(tmp_path, procs):
    def refused(proc, words):
        _, err = proc.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and all(w in lines[0] for w in words), err

    refused(procs("world", "case2", "--listen", "localhost:7447", cwd=tmp_path), ["--listen", "locator"])
    refused(procs("agent", "case2", "--id", 0, "--connect", "127.0.0.1", cwd=tmp_path), ["--connect", "locator"])
    refused(procs("agent", "case2", "--id", 3, "--connect", "tcp/127.0.0.1:9", cwd=tmp_path), ["--id 3", "range"])
    endpoint = free_endpoint()
    world = procs("world", "case2", "--listen", endpoint, "--out", tmp_path / "out", cwd=tmp_path)
    wait_for_line(world, "waiting for")
    refused(procs("world", "case2", "--listen", endpoint, cwd=tmp_path), [endpoint, "in use"])
    first = procs("agent", "case2", "--id", 0, "--connect", endpoint, cwd=tmp_path)
    wait_for_line(first, "joined")
    refused(procs("agent", "case2", "--id", 0, "--connect", endpoint, cwd=tmp_path), ["agent 0", "already"])
    other = parse_scenario({**load_scenario("case2").model_dump(mode="json"), "duration": 2.0})
    path = tmp_path / "other.toml"
    path.write_text(scenario_to_toml(other), encoding="utf-8")
    refused(procs("agent", path, "--id", 1, "--connect", endpoint, cwd=tmp_path), ["scenario differs"])
    os.kill(world.pid, signal.SIGKILL)
    assert first.wait(timeout=10) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.toml"]  # nothing written outside --out
