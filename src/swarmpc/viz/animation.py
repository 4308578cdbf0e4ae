"""Render a run folder as an animated GIF (Pillow) or MP4 (imageio-ffmpeg, H.264 in yuv420p).

Each frame shows, in a fixed 3D view with equal axis scales (east, north, altitude = -z of NED):
the agents as shaded spheres of radius r_ag in per-agent colours with their shadows on the
ground, their trails and their predicted horizons (the plan made at that step), the reference
path and the current reference point, the obstacles from the step they are first sensed (more
opaque while some agent senses them; drawn where their centres are at that step), a clock and the
smallest separation so far.

Frames are taken every ``stride`` control steps so that about ``fps`` frames cover one simulated
second (:func:`frame_indices`); playback runs at ``fps * speed``. The axes are drawn once and only
the moving artists per frame: Case 1 (38 s, 629 frames at the default 15 fps) renders in ~15 s.

The helpers at the top (colours, frame choice, NED to display axes, obstacle visibility, the
per-agent curves) are shared with :mod:`swarmpc.viz.viewer`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..metrics import pair_distances
from ..result import SimulationResult

DEFAULT_FPS = 15.0
DEFAULT_SIZE = (960, 720)  # pixels; multiples of 16 so that H.264 needs no resizing
OBSTACLE_COLOR = "#7f7f7f"
REFERENCE_COLOR = "#222222"


# -- shared with the viewer -----------------------------------------------------------------
def agent_colors(n: int) -> list[str]:
    """n distinct colours as '#rrggbb': tab10, its light tab20 partners, tab20b (no greys: those
    are the obstacles'), then a hue wheel for larger swarms."""
    from matplotlib import colormaps
    from matplotlib.colors import hsv_to_rgb, to_hex

    grey = {7, 14, 15}
    table = [to_hex(colormaps["tab10"](i)) for i in range(10) if i != 7]
    table += [to_hex(colormaps["tab20"](i)) for i in range(1, 20, 2) if i not in grey]
    table += [to_hex(colormaps["tab20b"](i)) for i in (*range(0, 20, 2), *range(1, 20, 2))]
    if n <= len(table):
        return table[:n]
    return [to_hex(hsv_to_rgb((i / n, 0.75, 0.85))) for i in range(n)]


def step_of(t: np.ndarray) -> float:
    """The control step dt of recorded times t (1 s for a single sample)."""
    return float(t[1] - t[0]) if t.size > 1 else 1.0


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Steps k to show: every ``stride`` steps, stride = round(1 / (fps * dt)) (at least 1)."""
    if fps <= 0:
        raise ValueError(f"fps must be positive (got {fps})")
    dt = step_of(t)
    stride = max(1, int(round(1.0 / (fps * dt))))
    return np.arange(0, t.size, stride)


def to_display(points: np.ndarray) -> np.ndarray:
    """NED (x north, y east, z down) to right-handed display axes (east, north, up), last axis."""
    points = np.asarray(points, dtype=float)
    return np.stack([points[..., 1], points[..., 0], -points[..., 2]], axis=-1)


def obstacle_visibility(sensed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """From sensed (K+1, N, M): (shown, sensing_now), both (K+1, M) bool.

    An obstacle is shown from the first step any agent senses it; sensing_now says some agent
    senses it at that step.
    """
    now = sensed.any(axis=1)
    return np.logical_or.accumulate(now, axis=0), now


def agent_curves(result: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """(distance to reference, distance to the nearest other agent), both (K+1, N) m.

    The second is +inf for a single agent.
    """
    dist_ref = np.linalg.norm(result.positions - result.reference, axis=2)
    nearest = pair_distances(result.positions).min(axis=2)
    return dist_ref, nearest


def distinct_references(reference: np.ndarray) -> list[int]:
    """Agents whose reference paths differ from every earlier agent's (one if they all share it)."""
    keep: list[int] = []
    for i in range(reference.shape[1]):
        if not any(np.allclose(reference[:, i], reference[:, j]) for j in keep):
            keep.append(i)
    return keep


# -- drawing --------------------------------------------------------------------------------
def _unit_sphere(n_lon: int = 18, n_lat: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Quads (F, 4, 3) of a unit sphere and a Lambert shade (F,) in [0.45, 1] for a fixed light."""
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon + 1)
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)
    lo, la = np.meshgrid(lon, lat, indexing="ij")
    grid = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=-1)
    quads = np.stack([grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]], axis=2).reshape(-1, 4, 3)
    normal = quads.mean(axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    light = np.array([-0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    return quads, 0.45 + 0.55 * np.clip(normal @ light, 0.0, 1.0)


def scene_box(result: SimulationResult) -> np.ndarray:
    """(3, 2) [min, max] in display axes (east, north, up) of the agents' spheres, the references
    and the obstacles that are ever shown."""
    r = result.scenario.vehicle.radius
    pos = to_display(result.positions).reshape(-1, 3)
    pts = [pos - r, pos + r, to_display(result.reference).reshape(-1, 3)]
    shown = obstacle_visibility(result.sensed)[0].any(axis=0)
    for m in np.flatnonzero(shown):
        centers = to_display(result.obstacle_centers[:, m])
        pts += [centers - result.obstacle_radii[m], centers + result.obstacle_radii[m]]
    pts = np.concatenate(pts)
    return np.stack([pts.min(axis=0), pts.max(axis=0)], axis=1)


def _limits(result: SimulationResult) -> np.ndarray:
    """(3, 2) axis limits: :func:`scene_box` padded, each axis at least 35 % of the longest.

    The floor is not padded (nor lowered by that rule) so that it stays near the ground.
    """
    box = scene_box(result)
    lo, hi = box[:, 0].copy(), box[:, 1].copy()
    pad = 0.05 * (hi - lo).max() + result.scenario.vehicle.radius
    lo[:2], hi = lo[:2] - pad, hi + pad
    span = max(float((hi - lo).max()), 1e-6)
    grow = np.maximum(0.35 * span - (hi - lo), 0.0)
    lo[:2], hi[:2] = lo[:2] - grow[:2] / 2, hi[:2] + grow[:2] / 2
    hi[2] += grow[2]
    return np.stack([lo, hi], axis=1)


class FrameRenderer:
    """A matplotlib figure for one run; :meth:`render` draws step k and returns RGB (H, W, 3) uint8."""

    def __init__(self, result: SimulationResult, size: tuple[int, int] = DEFAULT_SIZE,
                 trail_seconds: float | None = None, dpi: int = 100):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import to_rgb
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.result = result
        self.n = result.n_agents
        self.radius = result.scenario.vehicle.radius
        self.shown, self.sensing = obstacle_visibility(result.sensed)
        self.pos = to_display(result.positions)
        self.ref = to_display(result.reference)
        self.plans = to_display(result.plans)
        self.obstacles = to_display(result.obstacle_centers)
        dt = step_of(result.t)
        self.trail_steps = None if trail_seconds is None else max(1, int(round(trail_seconds / dt)))
        self.colors = agent_colors(self.n)
        self.rgb = np.array([to_rgb(c) for c in self.colors])
        self.obstacle_rgb = np.array(to_rgb(OBSTACLE_COLOR))
        self.quads, self.shade = _unit_sphere()
        self.sep = agent_curves(result)[1].min(axis=1)
        self.min_sep = np.minimum.accumulate(self.sep)

        self.fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.subplots_adjust(left=-0.04, right=1.0, bottom=-0.02, top=1.0)
        ax = self.ax = self.fig.add_subplot(projection="3d", computed_zorder=False)
        lim = _limits(result)
        ax.set(xlim=lim[0], ylim=lim[1], zlim=lim[2])
        ax.set_box_aspect(lim[:, 1] - lim[:, 0], zoom=1.12)
        ax.set_xlabel("east  y (m)")
        ax.set_ylabel("north  x (m)")
        ax.set_zlabel("altitude  -z (m)")
        ax.view_init(elev=24, azim=-62)
        self.ground = lim[2, 0]

        self.refs = distinct_references(result.reference)
        for i in self.refs:
            ax.plot(*self.ref[:, i].T, color=REFERENCE_COLOR, lw=1.0, ls=(0, (4, 3)), alpha=0.6)
        self.ref_now = ax.plot([], [], [], ls="", marker="P", ms=9, color=REFERENCE_COLOR, zorder=5)[0]
        self.shadows = ax.plot([], [], [], ls="", marker="o", ms=6, color="0.55", alpha=0.5)[0]
        self.trails = [ax.plot([], [], [], color=c, lw=1.3, alpha=0.85, zorder=2)[0] for c in self.colors]
        self.horizons = [ax.plot([], [], [], color=c, lw=2.4, ls=(0, (1, 1)), zorder=4)[0] for c in self.colors]
        self.spheres = Poly3DCollection([], linewidths=0.25, zorder=3)
        ax.add_collection3d(self.spheres)
        self.clock = self.fig.text(0.02, 0.96, "", fontsize=16, weight="bold", family="monospace", va="center")
        self.status = self.fig.text(0.02, 0.915, "", fontsize=11, va="center")
        self._legend()
        # The view never moves: draw axes, panes, legend and reference path once, then per frame
        # only the moving artists over a copy of that background (about three times as fast).
        self.moving = [self.shadows, *self.trails, self.spheres, *self.horizons, self.ref_now]
        for artist in (*self.moving, self.clock, self.status):
            artist.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def _legend(self) -> None:
        from matplotlib.lines import Line2D

        sc = self.result.scenario
        handles = [
            Line2D([], [], ls="", marker="o", ms=10, color=self.colors[0], label=f"agent (r = {self.radius:g} m)"),
            Line2D([], [], color="0.3", lw=1.3, label="trail"),
            Line2D([], [], color="0.3", lw=2.4, ls=(0, (1, 1)), label="predicted horizon"),
            Line2D([], [], color=REFERENCE_COLOR, lw=1.0, ls=(0, (4, 3)), marker="P", label="reference"),
        ]
        if self.result.obstacle_radii.size:
            handles.append(Line2D([], [], ls="", marker="o", ms=10, color=OBSTACLE_COLOR, alpha=0.6,
                                  label=f"obstacle (shown once sensed, d = {sc.avoidance.detection_range:g} m)"))
        self.fig.legend(handles=handles, loc="upper right", fontsize=9, frameon=False, bbox_to_anchor=(0.995, 0.935))
        self.fig.text(0.98, 0.96, f"{sc.name}: {self.n} agents", fontsize=13, ha="right", va="center")

    def _sphere_faces(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """All sphere quads (F, 4, 3) at step k and their RGBA colours (F, 4)."""
        quads, colors = [], []
        alpha_agent = np.ones((self.shade.size, 1))
        for i in range(self.n):
            quads.append(self.pos[k, i] + self.radius * self.quads)
            colors.append(np.hstack([self.rgb[i] * self.shade[:, None], alpha_agent]))
        for m in np.flatnonzero(self.shown[k]):
            quads.append(self.obstacles[k, m] + self.result.obstacle_radii[m] * self.quads)
            alpha = 0.55 if self.sensing[k, m] else 0.3
            colors.append(np.hstack([self.obstacle_rgb * self.shade[:, None], np.full((self.shade.size, 1), alpha)]))
        return np.concatenate(quads), np.concatenate(colors)

    def render(self, k: int) -> np.ndarray:
        """Draw step k; returns the frame as RGB (H, W, 3) uint8."""
        start = 0 if self.trail_steps is None else max(0, k - self.trail_steps)
        for i in range(self.n):
            self.trails[i].set_data_3d(*self.pos[start : k + 1, i].T)
            self.horizons[i].set_data_3d(*self.plans[k, i].T)
        self.ref_now.set_data_3d(*self.ref[k, self.refs].T)
        self.shadows.set_data_3d(self.pos[k, :, 0], self.pos[k, :, 1], np.full(self.n, self.ground))
        quads, colors = self._sphere_faces(k)
        self.spheres.set_verts(quads)
        self.spheres.set_facecolor(colors)
        self.spheres.set_edgecolor(colors)
        t, t_end = self.result.t[k], self.result.t[-1]
        self.clock.set_text(f"t = {t:.1f} s / {t_end:.1f} s")
        if self.n > 1:
            self.status.set_text(f"closest pair {self.sep[k]:.2f} m, smallest so far {self.min_sep[k]:.2f} m "
                                 f"(2 r_ag = {2 * self.radius:g} m)")
            self.status.set_color("#c00000" if self.sep[k] < 2 * self.radius else "black")
        self.canvas.restore_region(self.background)
        self.spheres.do_3d_projection()  # depth-sorts the faces (Axes3D.draw would do it)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        self.fig.draw_artist(self.clock)
        self.fig.draw_artist(self.status)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.fig.clear()


# -- writing --------------------------------------------------------------------------------
class _GifSink:
    """Collect frames, map them onto one palette (no flicker, small file), save with Pillow."""

    def __init__(self, path: Path, fps: float, palette_frames: list[np.ndarray]):
        from PIL import Image

        self.path = path
        self.duration_ms = 10 * max(1, round(100.0 / fps))  # GIF delays are whole centiseconds
        mosaic = Image.fromarray(np.concatenate(palette_frames, axis=0))
        self.palette = mosaic.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        self.frames: list = []

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        self.frames.append(Image.fromarray(frame).quantize(palette=self.palette, dither=Image.Dither.NONE))

    def close(self) -> None:
        if not self.frames:
            return
        first, *rest = self.frames
        first.save(self.path, save_all=True, append_images=rest, duration=self.duration_ms, loop=0,
                   optimize=False, disposal=1)


class _Mp4Sink:
    """Stream frames to ffmpeg (the binary imageio-ffmpeg ships): H.264, yuv420p."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        import imageio_ffmpeg

        self.writer = imageio_ffmpeg.write_frames(str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                                  quality=7, macro_block_size=16, ffmpeg_log_level="error")
        self.writer.send(None)

    def add(self, frame: np.ndarray) -> None:
        self.writer.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        self.writer.close()


def animate_run(run_dir: str | Path, fmt: str = "gif", out: str | Path | None = None, progress: bool = True,
                fps: float = DEFAULT_FPS, speed: float = 1.0, size: tuple[int, int] = DEFAULT_SIZE,
                trail_seconds: float | None = None) -> Path:
    """Render the run folder ``run_dir`` to ``out`` (default RUN_DIR/animation.FMT); returns the path.

    fmt: "gif" or "mp4". fps: frames per simulated second (rounded to a whole number of control
    steps per frame). speed: playback speed-up (1 = real time). size: (width, height) pixels.
    trail_seconds: how much of each agent's path to draw behind it (None = all of it).
    """
    from tqdm import tqdm

    fmt = fmt.lower()
    if fmt not in ("gif", "mp4"):
        raise ValueError(f"fmt must be 'gif' or 'mp4' (got {fmt!r})")
    if speed <= 0:
        raise ValueError(f"speed must be positive (got {speed})")
    run = Path(run_dir)
    path = Path(out) if out is not None else run / f"animation.{fmt}"
    path.parent.mkdir(parents=True, exist_ok=True)
    result = SimulationResult.load(run)
    frames = frame_indices(result.t, fps)
    play_fps = speed / (step_of(result.t) * (frames[1] - frames[0])) if frames.size > 1 else fps * speed

    renderer = FrameRenderer(result, size=size, trail_seconds=trail_seconds)
    try:
        if fmt == "gif":
            picks = sorted({int(frames[0]), int(frames[frames.size // 2]), int(frames[-1])})
            sink = _GifSink(path, play_fps, [renderer.render(k) for k in picks])
        else:
            sink = _Mp4Sink(path, play_fps, renderer.canvas.get_width_height())
        try:
            for k in tqdm(frames, desc=f"animate {path.name}", unit="frame", disable=not progress):
                sink.add(renderer.render(int(k)))
        finally:
            sink.close()
    finally:
        renderer.close()
    return path
