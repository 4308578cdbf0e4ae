"""Write one self-contained ``viewer.html`` for a run folder: an interactive 3D replay in a browser.

The page shows the agents (spheres of radius r_ag in per-agent colours, with shadows on the
ground), their trails and predicted horizons, the reference path and point, and the obstacles from
the step they are first sensed; it has play/pause, a time slider, a speed choice, toggles for
predictions and trails, an orbiting camera, and per-agent curves of the distance to the reference
and to the nearest other agent with a cursor at the current time (click or drag a chart to seek).

Why three.js: it is the most widely used and actively maintained WebGL library (monthly releases,
MIT licence), it draws true spheres, lines and points fast enough for hundreds of agents, and its
OrbitControls give the camera orbit for free. Bundled with OrbitControls into one classic script
(``assets/three.bundle.min.js``, ~0.75 MB, rebuilt by ``assets/build-three.sh``) it inlines into
the page, so the file opens with no network. plotly.js would have given the charts for free but
weighs ~4.8 MB, draws markers in pixels rather than spheres in metres, and is slow to restyle many
traces per frame; the two charts here are a few dozen lines of canvas code instead.

The page's script is ``assets/viewer.js``; its data are the run's arrays taken at about ``fps``
frames per simulated second (:func:`~swarmpc.viz.animation.frame_indices`), converted to three.js
axes (X east, Y up, Z south) and packed as base64 int16 (sub-millimetre steps for scenes up to
~60 m across). ``window.swarmpcViewer`` exposes the state for tests.
"""

from __future__ import annotations

import base64
import html
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np

from ..result import SimulationResult
from .animation import (
    agent_colors, agent_curves, distinct_references, frame_indices, obstacle_visibility, scene_box, to_display,
)

DEFAULT_FPS = 25.0


def to_three(points: np.ndarray) -> np.ndarray:
    """NED points (..., 3) to three.js world axes (X east, Y up, Z south)."""
    enu = to_display(points)
    return np.stack([enu[..., 0], enu[..., 2], -enu[..., 1]], axis=-1)


def pack_float(values: np.ndarray) -> dict:
    """Quantise to little-endian int16 (value = offset + scale * q), base64-encoded.

    The range is that of the finite values; others are drawn at its ends (NaN at the offset).
    """
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
    offset, scale = (lo + hi) / 2, max((hi - lo) / 65532, 1e-9)
    q = np.clip(np.round((np.nan_to_num(values, nan=offset, posinf=hi, neginf=lo) - offset) / scale), -32767, 32767).astype("<i2")
    return {"shape": list(values.shape), "offset": offset, "scale": scale, "b64": base64.b64encode(q.tobytes()).decode()}


def pack_u8(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=np.uint8)
    return {"shape": list(values.shape), "b64": base64.b64encode(values.tobytes()).decode()}


def viewer_data(result: SimulationResult, fps: float = DEFAULT_FPS) -> dict:
    """The page's data: the run's arrays at the chosen frames, in three.js axes, packed."""
    frames = frame_indices(result.t, fps)
    radius = result.scenario.vehicle.radius
    refs = distinct_references(result.reference)
    shown, sensing = obstacle_visibility(result.sensed)
    dist_ref, nearest = agent_curves(result)
    pos = to_three(result.positions[frames])
    ref = to_three(result.reference[frames][:, refs])
    centers = to_three(result.obstacle_centers[frames])
    box = scene_box(result)  # (east, north, up) -> three.js (X, Y, Z) = (east, up, -north)
    bounds = {"min": [box[0, 0], box[2, 0], -box[1, 1]], "max": [box[0, 1], box[2, 1], -box[1, 0]]}
    sc = result.scenario
    return {
        "name": sc.name,
        "description": sc.description,
        "n": result.n_agents,
        "nFrames": int(frames.size),
        "frameDt": float(result.t[frames[1]] - result.t[frames[0]]) if frames.size > 1 else 1.0,
        "t": [round(float(v), 4) for v in result.t[frames]],
        "radius": radius,
        "sepThreshold": 2.0 * radius,
        "colors": agent_colors(result.n_agents),
        "horizon": int(result.plans.shape[2]),
        "pos": pack_float(pos),
        "plans": pack_float(to_three(result.plans[frames])),
        "nRef": len(refs),
        "ref": pack_float(ref),
        "obstacles": {
            "radii": [float(r) for r in result.obstacle_radii],
            "centers": pack_float(centers),
            "flags": pack_u8(shown[frames] * 1 + sensing[frames] * 2),
        },
        "curves": {
            "ref": pack_float(dist_ref[frames]),
            "sep": pack_float(nearest[frames]) if result.n_agents > 1 else None,
        },
        "bounds": {key: [float(v) for v in value] for key, value in bounds.items()},
    }


def _asset(name: str) -> str:
    return resources.files("swarmpc.viz").joinpath("assets", name).read_text(encoding="utf-8")


def _inline_script(text: str) -> str:
    """Make text safe inside <script>...</script> (no early end tag)."""
    return text.replace("</script", "<\\/script").replace("<!--", "<\\!--")


def render_viewer(result: SimulationResult, fps: float = DEFAULT_FPS) -> str:
    """The complete HTML page for a result."""
    parts = {
        "TITLE": html.escape(f"swarmpc viewer: {result.scenario.name}"),
        "DATA": _inline_script(json.dumps(viewer_data(result, fps), separators=(",", ":"))),
        "THREE": _inline_script(_asset("three.bundle.min.js")),
        "VIEWER": _inline_script(_asset("viewer.js")),
    }
    # One pass over the template: inserted text is never scanned for placeholders.
    return re.sub(r"\{\{(\w+)\}\}", lambda m: parts[m.group(1)], _asset("viewer.html"))


def write_viewer(run_dir: str | Path, out: str | Path | None = None, fps: float = DEFAULT_FPS) -> Path:
    """Write the viewer for the run folder ``run_dir`` to ``out`` (default RUN_DIR/viewer.html)."""
    run = Path(run_dir)
    path = Path(out) if out is not None else run / "viewer.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_viewer(SimulationResult.load(run), fps), encoding="utf-8")
    return path
