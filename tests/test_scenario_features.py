"""The scenario's feature keys: references, offsets, moving obstacles, wind, communication,
failures. Bad values exit 2 with one line naming the key; good ones load, round-trip, and the
built-in examples load (and the reference examples run)."""

from __future__ import annotations

import pytest

from swarmpc.cli import main
from swarmpc.scenario import ScenarioError, builtin_names, load_scenario, loads_scenario, scenario_to_toml
from swarmpc.scenario.schema import CommunicationConfig, FailureConfig, Turbulence, WindConfig

HEAD = 'name = "t"\nduration = 0.1\n'
REFERENCE = '[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\nvelocity = [0.0, 0.0, 0.0]\n'
AGENT = "[[agents]]\nstart = [0.0, 0.0, 0.0]\n"
AGENT2 = "[[agents]]\nstart = [2.0, 0.0, 0.0]\n"
BASE = HEAD + REFERENCE + AGENT
OBSTACLE = "[[obstacles]]\ncenter = [5.0, 5.0, -1.0]\nradius = 0.5\n"
HOVER = '[reference]\ntype = "hover"\nposition = [0.0, 0.0, -1.0]\n'
LEMNISCATE = '[reference]\ntype = "lemniscate"\ncenter = [0.0, 0.0, -2.0]\nsize = 2.0\nomega = 0.5\n'
WAYPOINTS = '[reference]\ntype = "waypoints"\npoints = [[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 1.0, -2.0]]\ntimes = [0.0, 1.0, 2.0]\n'


def with_reference(ref: str) -> str:
    return HEAD + ref + AGENT


BAD = {
    # references
    "hover-missing-position": (with_reference('[reference]\ntype = "hover"\n'), ["reference.position", "missing"]),
    "hover-short-position": (with_reference(HOVER.replace("[0.0, 0.0, -1.0]", "[0.0, -1.0]")), ["reference.position"]),
    "hover-unknown-key": (with_reference(HOVER + "speed = 1.0\n"), ["reference.speed", "unknown key", "position"]),
    "lemniscate-zero-size": (with_reference(LEMNISCATE.replace("size = 2.0", "size = 0.0")),
                             ["reference.size", "greater than 0"]),
    "lemniscate-negative-size": (with_reference(LEMNISCATE.replace("size = 2.0", "size = -1.0")),
                                 ["reference.size", "greater than 0", "-1.0"]),
    "lemniscate-missing-omega": (with_reference(LEMNISCATE.replace("omega = 0.5\n", "")), ["reference.omega", "missing"]),
    "lemniscate-string-omega": (with_reference(LEMNISCATE.replace("omega = 0.5", 'omega = "fast"')),
                                ["reference.omega", "number"]),
    "lemniscate-2d-center": (with_reference(LEMNISCATE.replace("[0.0, 0.0, -2.0]", "[0.0, 0.0]")), ["reference.center"]),
    "waypoints-not-increasing": (with_reference(WAYPOINTS.replace("[0.0, 1.0, 2.0]", "[0.0, 2.0, 1.0]")),
                                 ["reference.times", "must be strictly increasing"]),
    "waypoints-equal-times": (with_reference(WAYPOINTS.replace("[0.0, 1.0, 2.0]", "[0.0, 1.0, 1.0]")),
                              ["reference.times", "must be strictly increasing"]),
    "waypoints-count-mismatch": (with_reference(WAYPOINTS.replace("[0.0, 1.0, 2.0]", "[0.0, 1.0]")),
                                 ["reference.times", "one time per point", "3 points, 2 times"]),
    "waypoints-one-point": (with_reference(
        '[reference]\ntype = "waypoints"\npoints = [[0.0, 0.0, -1.0]]\ntimes = [0.0]\n'),
        ["reference.points", "at least 2"]),
    "waypoints-2d-point": (with_reference(WAYPOINTS.replace("[1.0, 0.0, -1.0]", "[1.0, 0.0]")), ["reference.points[1]"]),
    "waypoints-nan-time": (with_reference(WAYPOINTS.replace("[0.0, 1.0, 2.0]", "[0.0, nan, 2.0]")), ["reference.times[1]"]),
    "waypoints-missing-times": (with_reference(WAYPOINTS.replace("times = [0.0, 1.0, 2.0]\n", "")),
                                ["reference.times", "missing"]),
    "waypoints-unknown-key": (with_reference(WAYPOINTS + "loop = true\n"), ["reference.loop", "unknown key", "points", "times"]),
    "bad-reference-type-lists-all": (with_reference(REFERENCE.replace('"line"', '"circle"')),
                                     ["reference", "'circle'", "hover", "lemniscate", "waypoints"]),
    # agents, obstacles
    "offset-short": (BASE + "offset = [1.0, 0.0]\n", ["agents[0].offset"]),
    "offset-string": (BASE + 'offset = "left"\n', ["agents[0].offset"]),
    "offset-nan": (BASE + "offset = [nan, 0.0, 0.0]\n", ["agents[0].offset[0]"]),
    "obstacle-velocity-short": (BASE + OBSTACLE + "velocity = [1.0]\n", ["obstacles[0].velocity"]),
    "obstacle-velocity-inf": (BASE + OBSTACLE + "velocity = [inf, 0.0, 0.0]\n", ["obstacles[0].velocity[0]"]),
    # wind
    "wind-unknown-turbulence": (BASE + '[wind]\nturbulence = "gusty"\n',
                                ["wind.turbulence", "'gusty'", "none", "light", "moderate", "severe"]),
    "wind-negative-drag": (BASE + "[wind]\ndrag = -0.1\n", ["wind.drag", "greater than or equal to 0"]),
    "wind-short-mean": (BASE + "[wind]\nmean = [1.0, 2.0]\n", ["wind.mean"]),
    "wind-string-mean": (BASE + '[wind]\nmean = [1.0, "2", 0.0]\n', ["wind.mean[1]", "number"]),
    "wind-negative-seed": (BASE + "[wind]\nseed = -1\n", ["wind.seed", "greater than or equal to 0"]),
    "wind-float-seed": (BASE + "[wind]\nseed = 1.5\n", ["wind.seed", "integer"]),
    "wind-unknown-key": (BASE + "[wind]\nspeed = 3.0\n", ["wind.speed", "unknown key", "turbulence", "drag"]),
    "wind-not-a-table": (BASE.replace('name = "t"', 'name = "t"\nwind = 3.0'), ["wind"]),
    # communication
    "comm-zero-range": (BASE + "[communication]\nrange = 0.0\n", ["communication.range", "greater than 0"]),
    "comm-negative-range": (BASE + "[communication]\nrange = -5.0\n", ["communication.range", "greater than 0"]),
    "comm-inf-range": (BASE + "[communication]\nrange = inf\n", ["communication.range"]),
    "comm-negative-delay": (BASE + "[communication]\ndelay_steps = -1\n",
                            ["communication.delay_steps", "greater than or equal to 0"]),
    "comm-float-delay": (BASE + "[communication]\ndelay_steps = 1.5\n", ["communication.delay_steps", "integer"]),
    "comm-loss-one": (BASE + "[communication]\nloss = 1.0\n", ["communication.loss", "less than 1"]),
    "comm-negative-loss": (BASE + "[communication]\nloss = -0.1\n", ["communication.loss", "greater than or equal to 0"]),
    "comm-string-loss": (BASE + '[communication]\nloss = "20%"\n', ["communication.loss", "number"]),
    "comm-negative-seed": (BASE + "[communication]\nseed = -3\n", ["communication.seed", "greater than or equal to 0"]),
    "comm-unknown-key": (BASE + "[communication]\nbandwidth = 1.0\n",
                         ["communication.bandwidth", "unknown key", "delay_steps", "loss", "range"]),
    # failures
    "failure-agent-out-of-range": (BASE + AGENT2 + "[[failures]]\nagent = 2\ntime = 1.0\n",
                                   ["failures[0].agent", "0..1"]),
    "failure-second-entry-out-of-range": (BASE + "[[failures]]\nagent = 0\ntime = 1.0\n[[failures]]\nagent = 5\ntime = 1.0\n",
                                          ["failures[1].agent", "0..0"]),
    "failure-negative-agent": (BASE + "[[failures]]\nagent = -1\ntime = 1.0\n",
                               ["failures[0].agent", "greater than or equal to 0"]),
    "failure-float-agent": (BASE + "[[failures]]\nagent = 0.5\ntime = 1.0\n", ["failures[0].agent", "integer"]),
    "failure-negative-time": (BASE + "[[failures]]\nagent = 0\ntime = -1.0\n",
                              ["failures[0].time", "greater than or equal to 0"]),
    "failure-missing-time": (BASE + "[[failures]]\nagent = 0\n", ["failures[0].time", "missing"]),
    "failure-missing-agent": (BASE + "[[failures]]\ntime = 1.0\n", ["failures[0].agent", "missing"]),
    "failure-duplicate-agent": (BASE + AGENT2 + "[[failures]]\nagent = 1\ntime = 1.0\n[[failures]]\nagent = 1\ntime = 2.0\n",
                                ["failures[1].agent", "failures[0]"]),
    "failure-unknown-key": (BASE + "[[failures]]\nagent = 0\ntime = 1.0\nmode = \"crash\"\n",
                            ["failures[0].mode", "unknown key", "agent", "time"]),
    "failures-not-a-list": (BASE.replace('name = "t"', 'name = "t"\nfailures = 3'), ["failures", "list"]),
}


def run_cli(tmp_path, text: str, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--no-plots", "--quiet"])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err, out


@pytest.mark.parametrize("text,needles", list(BAD.values()), ids=list(BAD))
def test_bad_feature_key_exits_2_with_one_line_naming_it(tmp_path, capsys, text, needles):
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert rc == 2
    assert "Traceback" not in err
    assert err.startswith("swarmpc: error: ") and err.count("\n") == 1, repr(err)
    assert "bad.toml" in err
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert out_text == "" and not out_dir.exists()


@pytest.mark.parametrize("text,needles", list(BAD.values()), ids=list(BAD))
def test_bad_feature_key_raises_scenario_error(text, needles):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "mine.toml")
    assert all(needle in str(info.value) for needle in needles), str(info.value)


FULL = (
    HEAD + WAYPOINTS + AGENT + "offset = [0.5, -0.5, 0.0]\n" + AGENT2 + OBSTACLE + "velocity = [0.0, -1, 0.0]\n"
    + '[wind]\nmean = [1, 2.5, 0.0]\nturbulence = "severe"\ndrag = 0.2\nseed = 9\n'
    + "[communication]\nrange = 50\ndelay_steps = 2\nloss = 0.25\nseed = 4\n"
    + "[[failures]]\nagent = 1\ntime = 0.05\n"
)


def test_good_feature_keys_load_and_round_trip():
    sc = loads_scenario(FULL)
    assert sc.agents[0].offset == (0.5, -0.5, 0.0) and sc.agents[1].offset == (0.0, 0.0, 0.0)
    assert sc.obstacles[0].velocity == (0.0, -1.0, 0.0)
    assert sc.wind == WindConfig(mean=(1.0, 2.5, 0.0), turbulence=Turbulence.SEVERE, drag=0.2, seed=9)
    assert sc.communication == CommunicationConfig(range=50.0, delay_steps=2, loss=0.25, seed=4)
    assert sc.failures == [FailureConfig(agent=1, time=0.05)]
    again = loads_scenario(scenario_to_toml(sc))
    assert again == sc and scenario_to_toml(again) == scenario_to_toml(sc)


def test_defaults_of_feature_keys():
    sc = loads_scenario(BASE + OBSTACLE + "[wind]\n[communication]\n")
    assert sc.agents[0].offset == (0.0, 0.0, 0.0) and sc.obstacles[0].velocity == (0.0, 0.0, 0.0)
    assert sc.wind == WindConfig(mean=(0.0, 0.0, 0.0), turbulence=Turbulence.NONE, drag=0.1, seed=0)
    assert sc.communication == CommunicationConfig(range=1e9, delay_steps=0, loss=0.0, seed=0)
    plain = loads_scenario(BASE)
    assert plain.wind is None and plain.communication is None and plain.failures == []
    assert "wind" not in scenario_to_toml(plain) and "communication" not in scenario_to_toml(plain)
    assert loads_scenario(scenario_to_toml(plain)) == plain


NEW_BUILTINS = ["hover", "lemniscate", "waypoints", "wind", "lossy_comms", "moving_obstacle", "agent_failure"]


def test_every_builtin_loads_with_a_one_line_description():
    names = builtin_names()
    assert set(NEW_BUILTINS) <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.description and "\n" not in sc.description
        assert loads_scenario(scenario_to_toml(sc)) == sc


def test_builtins_exercise_the_feature_keys():
    assert load_scenario("hover").reference.type == "hover"
    assert load_scenario("lemniscate").reference.type == "lemniscate"
    assert load_scenario("waypoints").reference.type == "waypoints"
    assert load_scenario("wind").wind.turbulence is not Turbulence.NONE
    comm = load_scenario("lossy_comms").communication
    assert comm.loss > 0 and comm.delay_steps > 0 and comm.range < 1e9
    assert any(o.velocity != (0.0, 0.0, 0.0) for o in load_scenario("moving_obstacle").obstacles)
    assert load_scenario("agent_failure").failures


@pytest.mark.parametrize("name", ["hover", "lemniscate", "waypoints"])
def test_reference_builtins_run(tmp_path, capsys, name):
    """The new reference types already run end to end (shortened here to keep the suite fast)."""
    import tomllib

    from swarmpc.scenario.loader import builtin_text

    data = tomllib.loads(builtin_text(name))
    data["duration"] = 1.5
    import tomli_w

    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--no-plots", "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert (out / "trajectory.csv").is_file()
