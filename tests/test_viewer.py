"""The viewer: one self-contained HTML file that plays the run in a real (headless) Chromium."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from swarmpc.cli import main
from swarmpc.result import SimulationResult
from swarmpc.scenario import load_scenario
from swarmpc.simulation import Simulation
from swarmpc.viz.animation import frame_indices
from swarmpc.viz.viewer import DEFAULT_FPS, write_viewer

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 1 s Case 2 run folder (51 steps)."""
    scenario = load_scenario("case2").model_copy(update={"duration": 1.0})
    return Simulation(scenario).run().save(tmp_path_factory.mktemp("case2_view"))


def _page_data(text: str) -> dict:
    match = re.search(r'<script type="application/json" id="swarmpc-data">(.*?)</script>', text, re.S)
    assert match, "no data block"
    return json.loads(match.group(1))


def test_viewer_is_one_self_contained_file(run_dir):
    path = write_viewer(run_dir)
    assert path == run_dir / "viewer.html"
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc=", text)  # every script inlined
    assert not re.search(r"<link[^>]*href=\"(?!data:)", text)  # no stylesheet or icon fetched
    assert "THREE" in text and "swarmpcViewer" in text
    data = _page_data(text)
    result = SimulationResult.load(run_dir)
    assert data["n"] == result.n_agents
    assert data["nFrames"] == frame_indices(result.t, DEFAULT_FPS).size


def test_cli_view_honours_out(run_dir, tmp_path, capsys):
    out = tmp_path / "sub" / "v.html"
    assert main(["view", str(run_dir), "--out", str(out)]) == 0
    assert out.is_file() and str(out) in capsys.readouterr().out


def test_viewer_plays_in_headless_chromium(run_dir):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    executable = _chromium()
    if executable is None:
        pytest.skip("Chromium not found (apt-get install chromium); the viewer's browser test needs it")
    path = write_viewer(run_dir)
    result = SimulationResult.load(run_dir)
    frames = frame_indices(result.t, DEFAULT_FPS)

    errors: list[str] = []
    remote: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 760})
            page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
            page.on("pageerror", lambda exc: errors.append(str(exc)))

            def block(route):
                remote.append(route.request.url)
                route.abort()

            page.route(re.compile(r"^(https?|wss?)://"), block)
            page.goto(path.resolve().as_uri())
            page.wait_for_function("window.swarmpcViewer !== undefined", timeout=15000)

            start = np.array(page.evaluate("swarmpcViewer.positions()"))
            np.testing.assert_allclose(start, result.positions[0], atol=2e-3)

            last = frames.size - 1
            page.locator("#slider").fill(str(last))  # as a user dragging it to the end
            assert page.evaluate("swarmpcViewer.frame()") == last
            end = np.array(page.evaluate("swarmpcViewer.positions()"))
            np.testing.assert_allclose(end, result.positions[frames[last]], atol=2e-3)
            assert np.linalg.norm(end - start, axis=1).min() > 0.1  # every agent moved
            assert "1.00 s" in page.locator("#clock").inner_text()

            page.locator("#show-plans").uncheck()
            page.locator("#show-trails").uncheck()
            page.locator("#slider").fill("0")
            page.locator("#speed").select_option("2")
            page.locator("#play").click()
            page.wait_for_function("swarmpcViewer.frame() > 3", timeout=10000)
            # pause with the button; read the state before and after in one page task, since on a
            # loaded machine the 1 s run may have played to its end (then a click restarts it)
            was, now = page.evaluate(
                "() => { const was = swarmpcViewer.playing();"
                " document.querySelector('#play').click(); return [was, swarmpcViewer.playing()]; }"
            )
            assert now != was  # the button toggles
            if now:
                page.locator("#play").click()
            # paused (or, if the click landed after the run's end and restarted it, stopped at its end)
            page.wait_for_function("!swarmpcViewer.playing()", timeout=10000)
            shot = page.locator("#scene canvas").screenshot()
        finally:
            browser.close()
    assert errors == []
    assert remote == []  # opened with no network
    assert len(shot) > 10_000  # the WebGL canvas drew a scene
