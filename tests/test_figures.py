"""The six figures of swarmpc.viz.figures are drawn, saved as real PNGs, and survive a save/load."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from swarmpc import Simulation, SimulationResult, load_scenario
from swarmpc.viz.figures import FIGURE_NAMES, plot_result

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def result() -> SimulationResult:
    """A short real run of case 2 (3 agents, 1 obstacle)."""
    sc = load_scenario("case2").model_copy(update={"duration": 1.0})
    return Simulation(sc).run()


def _assert_pngs(out: Path) -> None:
    for name in FIGURE_NAMES:
        path = out / name
        assert path.is_file(), name
        assert path.read_bytes()[:8] == PNG_MAGIC, name
        assert path.stat().st_size > 20_000, name
        img = imread(path)
        assert img.ndim == 3 and min(img.shape[:2]) > 300, name
        assert float(img[..., :3].var()) > 1e-3, f"{name} looks blank"


def test_plot_saves_six_pngs(result: SimulationResult, tmp_path: Path) -> None:
    figs = result.plot(tmp_path)
    assert len(figs) == 6 and all(isinstance(f, Figure) for f in figs)
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(FIGURE_NAMES)
    _assert_pngs(tmp_path)


def test_plot_after_save_and_load(result: SimulationResult, tmp_path: Path) -> None:
    loaded = SimulationResult.load(result.save(tmp_path / "run"))
    figs = loaded.plot(tmp_path / "figs")
    assert len(figs) == 6
    _assert_pngs(tmp_path / "figs")


def test_plot_without_out_dir_returns_figures(result: SimulationResult) -> None:
    figs = plot_result(result, None)
    assert len(figs) == 6
    assert all(f.axes for f in figs)


def test_many_agents_use_colourbar_key(result: SimulationResult, tmp_path: Path) -> None:
    """12 agents (copies of the 3, shifted apart) are keyed by a colourbar, not a 12-entry legend."""
    reps = 4
    offsets = np.repeat(np.arange(reps) * 5.0, result.n_agents)

    def widen(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a] * reps, axis=1)

    states = widen(result.states)
    states[:, :, 0] += offsets
    big = dataclasses.replace(
        result, states=states, reference=widen(result.reference), thrust=widen(result.thrust),
        virtual=widen(result.virtual), setpoint=widen(result.setpoint), plans=widen(result.plans),
        sensed=widen(result.sensed),
    )
    figs = plot_result(big, tmp_path)
    assert big.n_agents == 12
    _assert_pngs(tmp_path)
    for fig in figs:
        assert any(ax.get_ylabel() == "agent" for ax in fig.axes), "no agent colourbar"
        for legend in fig.legends:
            assert not any(t.get_text().startswith("agent ") for t in legend.get_texts())
