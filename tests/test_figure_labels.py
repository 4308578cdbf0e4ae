"""What the figures say: bounds as the scenario sets them, the clearance that matters in view,
agents numbered from 0 (as in trajectory.csv), whole swarm sizes on the campaign figure."""

from __future__ import annotations

import pytest

from swarmpc import Simulation, load_scenario
from swarmpc.viz.figures import agent_colors, fig_inputs, fig_separation


@pytest.fixture(scope="module")
def result():
    sc = load_scenario("case2").model_copy(update={"duration": 1.0})
    return Simulation(sc).run()


def legend_texts(fig) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_inputs_figure_draws_the_thrust_floor_and_labels_both_bounds(result):
    fig = fig_inputs(result, agent_colors(result.n_agents))
    sc = result.scenario
    texts = legend_texts(fig)
    assert f"bounds [{sc.altitude_mpc.thrust_lower:.3g}, {sc.altitude_mpc.thrust_bound:g}] N" in texts
    assert "bounds ±0.2" in texts
    thrust_axis = fig.axes[0]
    levels = {round(line.get_ydata()[0], 6) for line in thrust_axis.lines if len(set(line.get_ydata())) == 1}
    assert round(sc.altitude_mpc.thrust_lower, 6) in levels and round(sc.altitude_mpc.thrust_bound, 6) in levels


def test_agents_are_numbered_from_0(result):
    texts = legend_texts(fig_inputs(result, agent_colors(result.n_agents)))
    assert "agent 0" in texts and f"agent {result.n_agents}" not in texts


def test_clearance_view_shows_the_closest_approach(result):
    fig = fig_separation(result, agent_colors(result.n_agents))
    lo, hi = fig.axes[1].get_ylim()
    closest = result.metrics["min_obstacle_clearance"]
    assert lo < min(closest, 0.0) and hi <= max(closest, 0.0) + 1.0 + 1e-9
    assert any("closest" in t.get_text() for t in fig.axes[1].texts)


def test_campaign_figure_ticks_are_the_swarm_sizes(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from swarmpc.viz.campaign import plot_summary

    drawn = []
    save = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (drawn.append(self), save(self, *a, **k)))
    rows = [{"formulation": f, "agents": n, "success_rate": 1.0, "min_separation": 0.7}
            for f in ("paper", "safe") for n in (3, 5)]
    assert plot_summary(rows, tmp_path / "summary.png", 0.6).is_file()
    for ax in drawn[0].axes:
        assert list(ax.get_xticks()) == [3, 5]
