"""Scenario loading, the paper's built-in cases, and how the CLI reports bad input.

Every bad scenario must give exit code 2, exactly one line on stderr that names the offending key
and what was expected, no traceback, nothing on stdout and no output folder.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from swarmpc.cli import main
from swarmpc.reference import Reference
from swarmpc.scenario import (
    Scenario,
    ScenarioError,
    builtin_names,
    load_scenario,
    loads_scenario,
    scenario_to_toml,
)

HEAD = 'name = "t"\nduration = 0.1\n'
REFERENCE = '[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\nvelocity = [0.0, 0.0, 0.0]\n'
AGENT = "[[agents]]\nstart = [0.0, 0.0, 0.0]\n"
BASE = HEAD + REFERENCE + AGENT


def run_cli(tmp_path, text: str | None, capsys, name="bad.toml", raw: bytes | None = None, source=None):
    """Write the scenario and run ``swarmpc run`` on it; returns (rc, stdout, stderr, out folder)."""
    out = tmp_path / "out"
    if source is None:
        path = tmp_path / name
        if raw is not None:
            path.write_bytes(raw)
        else:
            path.write_text(text, encoding="utf-8")
        source = str(path)
    rc = main(["run", source, "--out", str(out), "--no-plots", "--quiet"])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err, out


def assert_one_line_error(rc, out_text, err, out_dir, *needles):
    assert rc == 2
    assert "Traceback" not in err
    assert err.startswith("swarmpc: error: ")
    assert err.endswith("\n") and err.count("\n") == 1, f"not one line: {err!r}"
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert out_text == ""
    assert not out_dir.exists()


BAD = {
    # id: (scenario text, substrings the message must contain)
    "malformed-toml": (HEAD + "dt = \n" + REFERENCE + AGENT, ["not valid TOML", "line 3"]),
    "malformed-table": (BASE + "[vehicle\nmass = 1\n", ["not valid TOML"]),
    "duplicate-key": (HEAD + "duration = 0.2\n" + REFERENCE + AGENT, ["not valid TOML"]),
    "unknown-top-level-key": ('colour = "red"\n' + BASE, ["colour", "unknown key"]),
    "unknown-nested-key": (BASE + "[vehicle]\nmas = 1\n", ["vehicle.mas", "unknown key"]),
    "unknown-reference-key": (BASE.replace('type = "line"', 'type = "line"\nspeed = 1.0'),
                              ["reference.speed", "unknown key"]),
    "unknown-agent-key": (BASE + "yaw = 0.5\n", ["agents[0].yaw", "unknown key"]),
    "unknown-table": (BASE + "[wind]\nspeed = 3.0\n", ["wind", "unknown key"]),
    "negative-radius": (BASE + "[vehicle]\nradius = -0.3\n", ["vehicle.radius", "greater than 0", "-0.3"]),
    "zero-dt": (HEAD + "dt = 0\n" + REFERENCE + AGENT, ["dt", "greater than 0"]),
    "huge-dt": (HEAD + "dt = 2.0\n" + REFERENCE + AGENT, ["dt", "less than or equal to 1"]),
    "negative-duration": (BASE.replace("duration = 0.1", "duration = -1.0"), ["duration", "greater than 0"]),
    "zero-mass": (BASE + "[vehicle]\nmass = 0.0\n", ["vehicle.mass", "greater than 0"]),
    "negative-inertia": (BASE + "[vehicle]\ninertia = [8e-3, -8e-3, 14.2e-3]\n",
                         ["vehicle.inertia[1]", "greater than 0"]),
    "input-bound-over-1": (BASE + "[planar_mpc]\ninput_bound = 1.5\n", ["planar_mpc.input_bound", "less than 1"]),
    "horizon-order": (BASE + "[altitude_mpc]\nprediction_horizon = 10\ncontrol_horizon = 20\n",
                      ["altitude_mpc", "control_horizon", "prediction_horizon"]),
    "negative-relinearizations": (BASE + "[avoidance]\nrelinearizations = -1\n",
                                  ["avoidance.relinearizations", "greater than or equal to 0"]),
    "wrong-type-number": (BASE.replace("duration = 0.1", 'duration = "long"'), ["duration", "number", "'long'"]),
    "wrong-type-int": (BASE + "[planar_mpc]\ncontrol_horizon = 2.5\n", ["planar_mpc.control_horizon", "integer"]),
    "wrong-type-string": (BASE.replace('name = "t"', "name = 3"), ["name", "string"]),
    "wrong-type-vector": (BASE.replace("start = [0.0, 0.0, 0.0]", 'start = "origin"'), ["agents[0].start"]),
    "short-vector": (BASE.replace("start = [0.0, 0.0, 0.0]", "start = [0.0, 0.0]"), ["agents[0].start"]),
    "agents-not-a-list": (HEAD + "agents = 3\n" + REFERENCE, ["agents", "list"]),
    "missing-duration": (BASE.replace("duration = 0.1\n", ""), ["duration", "missing"]),
    "missing-name": (BASE.replace('name = "t"\n', ""), ["name", "missing"]),
    "missing-reference": (HEAD + AGENT, ["reference", "missing"]),
    "missing-agents": (HEAD + REFERENCE, ["agents", "missing"]),
    "missing-reference-velocity": (BASE.replace("velocity = [0.0, 0.0, 0.0]\n", ""),
                                   ["reference.velocity", "missing"]),
    "missing-obstacle-radius": (BASE + "[[obstacles]]\ncenter = [5.0, 5.0, 5.0]\n",
                                ["obstacles[0].radius", "missing"]),
    "empty-agents": (HEAD + "agents = []\n" + REFERENCE, ["agents", "at least 1"]),
    "bad-reference-type": (BASE.replace('type = "line"', 'type = "circle"'), ["reference", "'circle'", "line", "spiral"]),
    "reference-without-type": (BASE.replace('type = "line"\n', ""), ["reference", "type"]),
    "bad-solver": (BASE + '[simulation]\nsolver = "osqp"\n', ["simulation.solver", "daqp", "slsqp", "'osqp'"]),
    "zero-workers": (BASE + "[simulation]\nworkers = 0\n", ["simulation.workers", "greater than or equal to 1"]),
    "bad-formulation": (BASE + '[avoidance]\nformulation = "magic"\n', ["avoidance.formulation", "paper", "safe"]),
    "agents-inside-each-other": (BASE + "[[agents]]\nstart = [0.3, 0.0, 0.0]\n",
                                 ["agents[1].start", "0.300", "agents[0].start", "0.600"]),
    "agents-inside-each-other-3d": (BASE + "[[agents]]\nstart = [2.0, 0.0, 0.0]\n[[agents]]\nstart = [0.2, 0.2, 0.2]\n",
                                    ["agents[2].start", "agents[0].start", "0.600"]),
    "agent-inside-obstacle": (BASE + "[[obstacles]]\ncenter = [0.5, 0.0, 0.0]\nradius = 1.0\n",
                              ["agents[0].start", "obstacles[0]", "1.300"]),
    "agent-touching-obstacle-shell": (BASE + "[[obstacles]]\ncenter = [1.2, 0.0, 0.0]\nradius = 1.0\n",
                                      ["agents[0].start", "obstacles[0]", "1.300"]),
    "dt-longer-than-duration": (BASE.replace("duration = 0.1", "duration = 0.5\ndt = 1.0"),
                                ["dt = 1.0 s is longer than duration = 0.5 s"]),
    "duration-not-a-multiple-of-dt": (BASE.replace("duration = 0.1", "duration = 0.13"),
                                      ["duration = 0.13 s is not a whole number of steps", "0.12", "0.14"]),
    "name-escaping-runs": (BASE.replace('name = "t"', 'name = "../../escaped"'), ["name", "../../escaped", "letters"]),
    "name-with-slash": (BASE.replace('name = "t"', 'name = "a/b"'), ["name", "a/b"]),
    "name-too-long": (BASE.replace('name = "t"', f'name = "{"x" * 300}"'), ["name", "1-64"]),
    "name-empty": (BASE.replace('name = "t"', 'name = ""'), ["name", "1-64"]),
}


@pytest.mark.parametrize("text,needles", list(BAD.values()), ids=list(BAD))
def test_bad_scenario_exits_2_with_one_line(tmp_path, capsys, text, needles):
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert_one_line_error(rc, out_text, err, out_dir, *needles)
    assert "bad.toml" in err  # the file is named too


@pytest.mark.parametrize("text,needles", list(BAD.values()), ids=list(BAD))
def test_bad_scenario_raises_scenario_error(text, needles):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "mine.toml")
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith("mine.toml: ") and "\n" not in message
    for needle in needles:
        assert needle in message


def test_several_problems_are_still_one_line(tmp_path, capsys):
    text = BASE.replace("duration = 0.1", "duration = -1.0") + "[vehicle]\nradius = -0.3\nmas = 2\n"
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert_one_line_error(rc, out_text, err, out_dir, "more problem")


def test_nonexistent_file(tmp_path, capsys):
    rc, out_text, err, out_dir = run_cli(tmp_path, None, capsys, source=str(tmp_path / "nope.toml"))
    assert_one_line_error(rc, out_text, err, out_dir, "nope.toml", "no such file", "case1", "case2")


def test_unknown_builtin_name(tmp_path, capsys):
    rc, out_text, err, out_dir = run_cli(tmp_path, None, capsys, source="case9")
    assert_one_line_error(rc, out_text, err, out_dir, "case9", "not a built-in", "case1", "case2")


def test_folder_instead_of_file(tmp_path, capsys):
    folder = tmp_path / "somewhere"
    folder.mkdir()
    rc, out_text, err, out_dir = run_cli(tmp_path, None, capsys, source=str(folder))
    assert_one_line_error(rc, out_text, err, out_dir, "somewhere", "is a folder", "expected")


def test_file_that_is_not_utf8_names_the_line(tmp_path, capsys):
    raw = BASE.encode() + b"description = \"\xff\xfe\"\n"
    rc, out_text, err, out_dir = run_cli(tmp_path, None, capsys, raw=raw)
    assert_one_line_error(rc, out_text, err, out_dir, "bad.toml", f"line {BASE.count(chr(10)) + 1}", "0xff", "UTF-8")


def test_a_utf8_byte_order_mark_is_accepted():
    assert loads_scenario("\ufeff" + BASE) == loads_scenario(BASE)


def test_byte_order_mark_in_a_file_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert load_scenario(path) == loads_scenario(BASE)


def test_a_scenario_file_over_the_size_limit_is_refused_unread(tmp_path, capsys):
    from swarmpc.scenario.loader import MAX_FILE_BYTES

    text = BASE + "#" * (MAX_FILE_BYTES + 1) + "\n"
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert_one_line_error(rc, out_text, err, out_dir, "bad.toml", "MB", "at most 10 MB")


def test_durations_that_are_multiples_of_dt_within_rounding_load():
    sc = loads_scenario(BASE.replace("duration = 0.1", "duration = 37.7"))
    assert sc.steps == 1885
    assert loads_scenario(BASE.replace("duration = 0.1", "duration = 0.02")).steps == 1  # dt == duration


def test_out_path_that_is_a_file(tmp_path, capsys):
    scenario = tmp_path / "ok.toml"
    scenario.write_text(BASE, encoding="utf-8")
    blocker = tmp_path / "out"
    blocker.write_text("keep me", encoding="utf-8")
    rc = main(["run", str(scenario), "--out", str(blocker), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "--out" in err and "Traceback" not in err
    assert blocker.read_text(encoding="utf-8") == "keep me"


def test_good_scenario_runs_and_writes_the_run_folder(tmp_path, capsys):
    scenario = tmp_path / "ok.toml"
    scenario.write_text(BASE, encoding="utf-8")
    out = tmp_path / "out"
    rc = main(["run", str(scenario), "--out", str(out), "--no-plots", "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0
    assert "Traceback" not in captured.err
    assert str(out) in captured.out
    for name in ("scenario.toml", "trajectory.csv", "metrics.json"):
        assert (out / name).is_file()
    assert load_scenario(out / "scenario.toml") == loads_scenario(BASE)
    assert not list(out.glob(".partial-*")) and not list(tmp_path.glob(".*"))  # no temporary folder left


# -- problems the schema does not catch yet -------------------------------------------------
NON_FINITE = {
    "nan-agent-start": BASE.replace("start = [0.0, 0.0, 0.0]", "start = [nan, 0.0, 0.0]"),
    "inf-reference-velocity": BASE.replace("velocity = [0.0, 0.0, 0.0]", "velocity = [inf, 0.0, 0.0]"),
    "nan-obstacle-center": BASE + "[[obstacles]]\ncenter = [nan, 5.0, 5.0]\nradius = 1.0\n",
}


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("text", list(NON_FINITE.values()), ids=list(NON_FINITE))
def test_non_finite_numbers_are_rejected(tmp_path, capsys, text):
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert_one_line_error(rc, out_text, err, out_dir)


def test_negative_pid_gain_is_rejected(tmp_path, capsys):
    rc, out_text, err, out_dir = run_cli(tmp_path, BASE + "[attitude]\nkp = [-7.2, 7.2, 12.78]\n", capsys)
    assert_one_line_error(rc, out_text, err, out_dir, "attitude.kp")


@pytest.mark.parametrize(
    "text",
    [BASE.replace("duration = 0.1", 'duration = "0.1"'), BASE + '[altitude_mpc]\nterminal_constraints = "yes"\n'],
    ids=["string-for-number", "string-for-bool"],
)
def test_strings_are_not_coerced(tmp_path, capsys, text):
    rc, out_text, err, out_dir = run_cli(tmp_path, text, capsys)
    assert_one_line_error(rc, out_text, err, out_dir)


def test_unknown_key_message_says_what_was_expected(tmp_path, capsys):
    rc, out_text, err, out_dir = run_cli(tmp_path, BASE + "[vehicle]\nmas = 1\n", capsys)
    assert_one_line_error(rc, out_text, err, out_dir, "vehicle.mas", "mass")


# -- the paper's cases ------------------------------------------------------------------------
def as_paper(sc: Scenario) -> Scenario:
    """The scenario under preset "paper" (the paper as published)."""
    from swarmpc.scenario import parse_scenario
    from swarmpc.scenario.presets import change_preset

    return parse_scenario(change_preset(sc.model_dump(mode="json"), "paper"))


def test_safe_preset_changes_only_its_documented_keys():
    safe, paper = load_scenario("case1"), as_paper(load_scenario("case1"))
    assert safe.preset.value == "safe" and paper.preset.value == "paper"
    assert (safe.planar_mpc.delta_bound, safe.planar_mpc.attitude_lag) == (0.016, 0.05)
    assert safe.altitude_mpc.thrust_min == pytest.approx(0.5 * 9.81)
    assert (safe.planar_mpc.max_speed, paper.planar_mpc.max_speed) == (3.5, None)
    assert safe.avoidance.formulation.value == "safe" and paper.avoidance.formulation.value == "paper"
    changed = {
        (table, key)
        for table in ("avoidance", "planar_mpc", "altitude_mpc", "attitude", "vehicle", "simulation")
        for key, value in getattr(safe, table).model_dump().items()
        if getattr(paper, table).model_dump()[key] != value
    }
    assert changed == {
        ("avoidance", "formulation"), ("avoidance", "margin"), ("avoidance", "margin_growth"),
        ("planar_mpc", "delta_bound"), ("planar_mpc", "attitude_lag"), ("planar_mpc", "max_speed"),
        ("altitude_mpc", "thrust_min"), ("altitude_mpc", "terminal_constraints"),
    }


def check_paper_tables(sc: Scenario) -> None:
    v = sc.vehicle  # Table I
    assert (v.mass, v.arm_length, v.radius, v.gravity) == (1.0, 0.24, 0.3, 9.81)
    assert v.inertia == pytest.approx((8e-3, 8e-3, 14.2e-3))
    a, p = sc.altitude_mpc, sc.planar_mpc
    assert (a.control_horizon, a.prediction_horizon) == (3, 40)  # Table II
    assert (p.control_horizon, p.prediction_horizon) == (6, 40)
    assert (a.q_position, a.q_velocity, a.r) == (2.0, 0.05, 0.01)  # Table III
    assert (p.q_position, p.q_velocity, p.r) == (1.5, 0.5, 0.01)
    assert (a.delta_bound, a.thrust_bound) == (5.0, 20.0)  # Table IV
    assert (p.delta_bound, p.input_bound) == (0.05, 0.2)
    assert a.terminal_constraints  # (10g)-(10h)
    assert sc.dt == 0.02  # "500 timesteps k (or 10 s)"


def test_case1_is_the_papers_case_1():
    sc = as_paper(load_scenario("case1"))
    check_paper_tables(sc)
    assert [a.start for a in sc.agents] == [(-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    assert sc.obstacles == []
    assert sc.duration == pytest.approx(3 * 2 * math.pi / 0.5, abs=0.05)  # three periods
    t = np.linspace(0.0, 37.7, 50)
    ref = Reference(sc.reference)
    expected = np.column_stack((5 * np.cos(0.5 * t), 5 * np.sin(0.5 * t), -1 - 0.1 * t))
    np.testing.assert_allclose(ref.position(t), expected, atol=1e-12)
    vel = np.column_stack((-2.5 * np.sin(0.5 * t), 2.5 * np.cos(0.5 * t), np.full(t.size, -0.1)))
    np.testing.assert_allclose(ref.velocity(t), vel, atol=1e-12)


def test_case2_is_the_papers_case_2():
    sc = as_paper(load_scenario("case2"))
    check_paper_tables(sc)
    assert [a.start for a in sc.agents] == [(2.0, 2.0, 0.0), (2.0, 3.0, 0.0), (2.0, 1.0, 0.0)]
    assert len(sc.obstacles) == 1
    assert sc.obstacles[0].center == (9.5, 5.5, -2.3) and sc.obstacles[0].radius == 1.0
    assert sc.avoidance.detection_range == 3.0
    assert sc.duration == 10.0 and sc.steps == 500
    t = np.linspace(0.0, 10.0, 21)
    expected = np.column_stack((2 + 1.5 * t, 2 + 0.7 * t, -2 - 0.1 * t))
    np.testing.assert_allclose(Reference(sc.reference).position(t), expected, atol=1e-12)
    np.testing.assert_allclose(Reference(sc.reference).velocity(t), np.tile([1.5, 0.7, -0.1], (21, 1)), atol=0)


def test_builtin_names_and_path_loading(tmp_path):
    assert {"case1", "case2"} <= set(builtin_names())
    path = tmp_path / "c.toml"
    path.write_text(scenario_to_toml(load_scenario("case2")), encoding="utf-8")
    assert load_scenario(path) == load_scenario("case2")
    assert load_scenario(str(path)) == load_scenario("case2")


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_round_trip_through_toml(name):
    sc = load_scenario(name)
    text = scenario_to_toml(sc)
    again = loads_scenario(text)
    assert again == sc
    assert scenario_to_toml(again) == text
    data = tomllib.loads(text)  # every default is written out
    for table in ("vehicle", "reference", "avoidance", "altitude_mpc", "planar_mpc", "attitude", "simulation"):
        assert table in data
    assert data["altitude_mpc"]["terminal_constraints"] is (sc.preset.value == "paper")
    assert data["planar_mpc"]["input_bound"] == 0.2
    assert data["vehicle"]["inertia"] == pytest.approx([8e-3, 8e-3, 14.2e-3])


def test_round_trip_of_a_customised_scenario():
    text = BASE + (
        "[[obstacles]]\ncenter = [5.0, 5.0, -1.0]\nradius = 0.5\n"
        '[simulation]\nintegrator = "rk4"\nsolver = "slsqp"\n'
        '[avoidance]\nformulation = "paper"\nmargin = 0.03\n'
        "[planar_mpc]\nr = 0.1\n"
    )
    sc = loads_scenario(text)
    again = loads_scenario(scenario_to_toml(sc))
    assert again == sc
    assert again.simulation.integrator.value == "rk4" and again.simulation.solver.value == "slsqp"
    assert again.avoidance.formulation.value == "paper" and again.avoidance.margin == 0.03
    assert again.planar_mpc.r == 0.1 and again.planar_mpc.q_position == 1.5


def test_formulation_override_moves_default_tightening():
    """--formulation paper must run the published rows: no tightening left over from "safe"."""
    from swarmpc.commands.run import override
    from swarmpc.scenario.loader import builtin_text

    paper = override(load_scenario("case1"), formulation="paper")
    assert (paper.avoidance.margin, paper.avoidance.margin_growth) == (0.0, 0.0)
    back = override(paper, formulation="safe")
    assert back.avoidance.margin > 0 and back.avoidance.margin_growth > 0
    custom = loads_scenario(builtin_text("case1") + "\n[avoidance]\nmargin = 0.05\nmargin_growth = 0.001\n")
    kept = override(custom, formulation="paper")
    assert (kept.avoidance.margin, kept.avoidance.margin_growth) == (0.05, 0.001)


def test_the_command_line_tells_bad_input_without_loading_the_simulator(tmp_path):
    """``swarmpc list``, ``validate``, ``--help`` and a bad scenario import neither SciPy nor numba (the package's
    names are imported at first use); the names are the real objects once used."""
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text(HEAD + "bogus = 1\n" + REFERENCE + AGENT, encoding="utf-8")
    code = (
        "import sys, swarmpc\n"
        "from swarmpc.cli import main\n"
        "assert main(['list']) == 0\n"
        "assert main(['validate', 'case2']) == 0\n"
        f"assert main(['run', {str(bad)!r}, '--out', {str(tmp_path / 'out')!r}]) == 2\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'numba', 'matplotlib'))\n"
        "assert not heavy, heavy[:5]\n"
        "from swarmpc.simulation import Simulation\n"
        "assert swarmpc.Simulation is Simulation and 'Simulation' in dir(swarmpc)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "bogus" in done.stderr and not (tmp_path / "out").exists()
