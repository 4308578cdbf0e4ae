"""The animation: GIF and MP4 files decode and hold the expected frames; helpers behave."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from swarmpc.cli import main
from swarmpc.result import SimulationResult
from swarmpc.scenario import load_scenario, parse_scenario
from swarmpc.simulation import Simulation
from swarmpc.viz.animation import (
    DEFAULT_SIZE,
    FrameRenderer,
    agent_colors,
    animate_run,
    frame_indices,
    obstacle_visibility,
    to_display,
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 1 s Case 2 run folder (51 steps)."""
    scenario = load_scenario("case2").model_copy(update={"duration": 1.0})
    return Simulation(scenario).run().save(tmp_path_factory.mktemp("case2_short"))


def test_gif_decodes_with_expected_frames(run_dir):
    path = animate_run(run_dir, fmt="gif", progress=False, fps=15)
    assert path == run_dir / "animation.gif"
    t = SimulationResult.load(run_dir).t
    expected = frame_indices(t, 15).size
    assert expected == 17  # dt = 0.02 s, a frame every 3 steps over 51 steps
    with Image.open(path) as gif:
        assert gif.n_frames == expected
        assert gif.size == DEFAULT_SIZE
        assert gif.info["duration"] == 60  # ms: 3 steps of 20 ms, in whole centiseconds
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"), dtype=float)
        gif.seek(expected - 1)
        last = np.asarray(gif.convert("RGB"), dtype=float)
    assert first.std() > 10  # a drawing, not a blank page
    assert np.abs(first - last).mean() > 0.1  # the agents (and the clock) moved


def test_mp4_is_h264_yuv420p_with_expected_frames(run_dir, tmp_path):
    import imageio.v3 as iio
    import imageio_ffmpeg

    out = tmp_path / "clip.mp4"
    path = animate_run(run_dir, fmt="mp4", out=out, progress=False, fps=20, speed=2.0)
    assert path == out
    meta = next(imageio_ffmpeg.read_frames(str(out)))
    assert meta["codec"] == "h264"
    assert meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(50, rel=0.01)  # 20 frames per simulated second, played 2x
    expected = frame_indices(SimulationResult.load(run_dir).t, 20).size
    frames = iio.imread(out, plugin="FFMPEG", index=None)  # decodes every frame
    assert frames.shape == (expected, DEFAULT_SIZE[1], DEFAULT_SIZE[0], 3)


def test_cli_animate_writes_default_file(run_dir, capsys):
    target = run_dir / "animation.gif"
    target.unlink(missing_ok=True)
    assert main(["animate", str(run_dir), "--quiet"]) == 0
    assert target.is_file() and "animation:" in capsys.readouterr().out


def test_bad_format_is_rejected(run_dir):
    with pytest.raises(ValueError, match="gif"):
        animate_run(run_dir, fmt="avi", progress=False)


def test_twenty_agents_render(tmp_path):
    """20 agents in a 5 x 4 grid, 1 m apart: a frame renders with 20 distinct colours."""
    data = load_scenario("case1").model_dump(mode="json")
    data["duration"] = 0.1
    data["agents"] = [{"start": [float(i), float(j), 0.0]} for i in range(5) for j in range(4)]
    result = Simulation(parse_scenario(data)).run()
    colors = agent_colors(20)
    assert len(set(colors)) == 20 and "#7f7f7f" not in colors  # grey is for obstacles
    renderer = FrameRenderer(result, size=(480, 360))
    try:
        frame = renderer.render(result.t.size - 1)
    finally:
        renderer.close()
    assert frame.shape == (360, 480, 3) and frame.dtype == np.uint8


def test_frame_indices_stride():
    t = np.arange(0, 501) * 0.02
    assert np.array_equal(frame_indices(t, 15), np.arange(0, 501, 3))
    assert np.array_equal(frame_indices(t, 100), np.arange(501))  # never finer than the steps
    with pytest.raises(ValueError):
        frame_indices(t, 0)


def test_obstacles_stay_shown_once_sensed():
    sensed = np.zeros((5, 2, 1), dtype=bool)
    sensed[2, 1, 0] = True  # agent 1 senses the obstacle at step 2 only
    shown, now = obstacle_visibility(sensed)
    assert shown[:, 0].tolist() == [False, False, True, True, True]
    assert now[:, 0].tolist() == [False, False, True, False, False]


def test_display_axes_are_east_north_up():
    assert to_display(np.array([1.0, 2.0, -3.0])).tolist() == [2.0, 1.0, 3.0]
