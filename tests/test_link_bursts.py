"""Bursty loss (Gilbert-Elliott) and delay jitter in the link model."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.coordination.messages import PlanMessage
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.scenario import ScenarioError, load_scenario, parse_scenario
from swarmpc.scenario.schema import CommunicationConfig


def _message(sender: int, step: int) -> PlanMessage:
    return PlanMessage(sender, step, 0.02 * step, np.zeros((3, 3)) + sender, np.zeros(3), 0.3)


def _two_agents(rounds: int, **config) -> tuple[np.ndarray, list[int]]:
    """Agent 0 publishes every round; returns whether agent 1 got each message (by step) and the
    step agent 1 holds from agent 0 after each round."""
    t = LinkModelTransport(2, CommunicationConfig(**config))
    got = np.zeros(rounds, dtype=bool)
    held = []
    for k in range(rounds):
        t.publish(_message(0, k))
        t.end_step()
        msg = t.receive(1).get(0)
        held.append(-1 if msg is None else msg.step)
        if msg is not None:
            got[msg.step] = True
    return got, held


def _bursts(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate(([0], lost.astype(int), [0])))
    return np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]


def test_independent_losses_by_default():
    got, _ = _two_agents(20000, loss=0.2, seed=4)
    lost = ~got
    assert lost.mean() == pytest.approx(0.2, abs=0.01)
    # independent: after a loss the next is lost with the same probability
    assert lost[1:][lost[:-1]].mean() == pytest.approx(0.2, abs=0.02)


@pytest.mark.parametrize("burst", [3.0, 5.0])
def test_bursts_have_the_asked_mean_length_and_loss(burst):
    got, _ = _two_agents(40000, loss=0.2, burst_length=burst, seed=2)
    lost = ~got
    assert lost.mean() == pytest.approx(0.2, abs=0.02)
    assert _bursts(lost).mean() == pytest.approx(burst, rel=0.1)
    assert lost[1:][lost[:-1]].mean() == pytest.approx(1 - 1 / burst, abs=0.03)


def test_jitter_delays_within_bounds_and_in_order():
    t = LinkModelTransport(2, CommunicationConfig(delay_steps=1, delay_jitter_steps=3, seed=9))
    arrival: dict[int, int] = {}
    held = -1
    for k in range(400):
        t.publish(_message(0, k))
        t.end_step()
        msg = t.receive(1).get(0)
        if msg is not None:
            assert msg.step >= held  # a link delivers in step order
            held = msg.step
            arrival.setdefault(msg.step, k)
    late = np.array([arrival[s] - s for s in sorted(arrival)])
    assert late.min() >= 1 and late.max() <= 4  # arrives after delay_steps .. delay_steps + J rounds
    assert len(set(late.tolist())) > 1  # the delays vary
    assert t.max_delay_steps == 4


def test_a_seed_gives_the_same_bursts():
    a, _ = _two_agents(500, loss=0.3, burst_length=4.0, seed=11)
    b, _ = _two_agents(500, loss=0.3, burst_length=4.0, seed=11)
    c, _ = _two_agents(500, loss=0.3, burst_length=4.0, seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("table,needle", [
    ("burst_length = 0.5", "burst_length"),
    ("delay_jitter_steps = -1", "delay_jitter_steps"),
    ("delay_jitter_steps = 1.5", "delay_jitter_steps"),
    ("loss = 0.9\nburst_length = 2.0", "burst_length"),
])
def test_bad_link_settings_are_refused(table, needle):
    data = load_scenario("lossy_comms").model_dump(mode="json")
    text = dict(line.split(" = ") for line in table.split("\n"))
    for key, value in text.items():
        data["communication"][key] = float(value) if "." in value else int(value)
    with pytest.raises(ScenarioError, match=needle):
        parse_scenario(data, "test")


def test_campaign_flies_bursty_jittered_links(tmp_path):
    """``--burst-length`` and ``--delay-jitter`` reach every trial's [communication] table."""
    from swarmpc.campaign.generator import Conditions
    from swarmpc.cli import main

    out = tmp_path / "c"
    assert main(["campaign", "--agents", "3", "--trials", "1", "--duration", "0.4", "--formulation", "safe",
                 "--loss", "0.2", "--burst-length", "5", "--delay", "1", "--delay-jitter", "2", "--workers", "1",
                 "--quiet", "--out", str(out)]) == 0
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 2
    conditions = Conditions(loss=0.2, burst_length=5.0, delay_steps=1, delay_jitter_steps=2)
    assert conditions.tables(0, 3, 0)["communication"]["burst_length"] == 5.0


@pytest.mark.parametrize("args,needle", [
    (["--loss", "0.9", "--burst-length", "2"], "--burst-length"),
    (["--delay-jitter", "-1"], "--delay-jitter"),
    (["--burst-length", "0.5"], "--burst-length"),
])
def test_campaign_refuses_bad_link_options(args, needle, tmp_path, capsys):
    from swarmpc.cli import main

    out = tmp_path / "c"
    assert main(["campaign", "--agents", "3", "--trials", "1", "--quiet", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1 and not out.exists()
