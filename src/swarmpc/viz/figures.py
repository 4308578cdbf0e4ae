"""Static figures of a run: the paper's Figs. 2-6 and diagnostics (separation, angles, inputs).

Only the object-oriented matplotlib API is used (``Figure`` + ``FigureCanvasAgg``): no pyplot
state, no windows, safe in headless runs and threads. Each agent keeps one colour in every
figure. Positions are NED (z down); the 3D view plots altitude as -z.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from ..dynamics.state import ANG, POS, S
from ..result import SimulationResult

FIGURE_NAMES: tuple[str, ...] = (
    "fig2_3d.png", "fig3_xyz.png", "fig4_xy.png", "separation.png", "angles.png", "inputs.png",
)
DPI = 120
LEGEND_MAX_AGENTS = 10  #: above this, agents are keyed by a colourbar instead of a legend
SAFE_RADIUS_INSTANTS = 5  #: how many instants fig4 draws the safe-radius discs at
OBSTACLE_COLOR = "c"
BOUND_STYLE = dict(color="tab:red", ls=":", lw=1.2)
REF_STYLE = dict(ls="--", lw=1.2)


# -- small helpers -----------------------------------------------------------------------
def agent_colors(n: int) -> list[tuple[float, float, float, float]]:
    """One colour per agent: tab10 up to 10 agents, tab20 up to 20, then a sampled turbo map."""
    if n <= 10:
        return [colormaps["tab10"](i) for i in range(n)]
    if n <= 20:
        return [colormaps["tab20"](i) for i in range(n)]
    return [colormaps["turbo"](v) for v in np.linspace(0.05, 0.95, n)]


def _figure(title: str, size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=12)
    return fig


def _panels(fig: Figure, rows: int) -> list[Axes]:
    """Stacked time panels sharing the time axis, gridded, bottom one labelled."""
    axes = list(np.atleast_1d(fig.subplots(rows, 1, sharex=True)))
    for ax in axes:
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("t [s]")
    return axes


def _key(fig: Figure, axes: Sequence[Axes], colors: list, extra: Sequence[Line2D] = ()) -> None:
    """Agent key outside the axes: a legend for few agents, a discrete colourbar for many."""
    n = len(colors)
    handles = list(extra)
    if n <= LEGEND_MAX_AGENTS:
        handles = [Line2D([], [], color=c, lw=2, label=f"agent {i}") for i, c in enumerate(colors)] + handles
    else:
        mappable = ScalarMappable(BoundaryNorm(np.arange(n + 1) - 0.5, n), ListedColormap(colors))
        bar = fig.colorbar(mappable, ax=list(axes), label="agent", aspect=40)
        bar.set_ticks(np.arange(0, n, max(1, n // 10)))
    if handles:
        fig.legend(handles=handles, loc="outside right upper", fontsize=8)


def _style(label: str, **kw) -> Line2D:
    """A legend-only line (grey unless a colour is given)."""
    return Line2D([], [], label=label, **{"color": "0.3", **kw})


def _series(ax: Axes, t: np.ndarray, values: np.ndarray, colors: list, **kw) -> None:
    """One line per agent; values (K+1, N)."""
    for i, c in enumerate(colors):
        ax.plot(t, values[:, i], color=c, **kw)


def _references(result: SimulationResult, colors: list) -> list[tuple[np.ndarray, object]]:
    """(reference (K+1, 3), colour) pairs: one black line if all agents share it, else one per agent."""
    ref = result.reference
    if np.allclose(ref, ref[:, :1]):
        return [(ref[:, 0], "k")]
    return [(ref[:, i], c) for i, c in enumerate(colors)]


def _bounds(ax: Axes, data: np.ndarray, bound: float, unit: str, lower: float | None = None) -> Line2D:
    """Draw the bounds [lower, bound] (default lower = -bound); keep the view on the data,
    widened only to bounds that lie near it."""
    lower = -bound if lower is None else lower
    lo, hi = float(np.nanmin(data)), float(np.nanmax(data))
    span = max(hi - lo, 1e-6)
    for b in (lower, bound):
        ax.axhline(b, **BOUND_STYLE)
        if lo - span <= b <= hi + span:
            lo, hi = min(lo, b), max(hi, b)
    pad = 0.05 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)
    text = f"±{bound:g}" if lower == -bound else f"[{lower:.3g}, {bound:g}]"
    return _style(f"bounds {text} {unit}".rstrip(), **BOUND_STYLE)


def _pairwise(positions: np.ndarray) -> np.ndarray:
    """Distance of each agent to its nearest neighbour, (K+1, N); inf for a lone agent."""
    d = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
    n = positions.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min(axis=2)


def _clearance(result: SimulationResult) -> np.ndarray:
    """Surface clearance |p - c| - r_obs - r_ag to the nearest obstacle, (K+1, N)."""
    p, c = result.states[:, :, POS], result.obstacle_centers
    gap = np.linalg.norm(p[:, :, None, :] - c[:, None, :, :], axis=-1) - result.obstacle_radii
    return gap.min(axis=2) - result.scenario.vehicle.radius


def _instants(result: SimulationResult, count: int) -> list[int]:
    """Evenly spread steps, plus the step of closest obstacle approach when there are obstacles."""
    steps = result.t.size
    ks = set(np.linspace(0, steps - 1, count).round().astype(int).tolist())
    if result.obstacle_radii.size:
        ks.add(int(np.argmin(_clearance(result).min(axis=1))))
    return sorted(ks)


def _title(result: SimulationResult, what: str) -> str:
    return f"{result.scenario.name}: {what} (N = {result.n_agents})"


# -- figures -----------------------------------------------------------------------------
def fig_3d(result: SimulationResult, colors: list) -> Figure:
    """Paper Figs. 2 / 5: 3D paths, reference, obstacle spheres, start markers; altitude = -z."""
    fig = _figure(_title(result, "3D trajectories"), (9, 7))
    ax = fig.add_subplot(projection="3d")
    pos = result.states[:, :, POS]
    for i, c in enumerate(colors):
        ax.plot(pos[:, i, 0], pos[:, i, 1], -pos[:, i, 2], color=c, lw=1.5)
        ax.scatter(*pos[0, i, :2], -pos[0, i, 2], color=c, marker="o", s=30, edgecolor="k")
    for ref, c in _references(result, colors):
        ax.plot(ref[:, 0], ref[:, 1], -ref[:, 2], color=c, **REF_STYLE)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 30), np.linspace(0, np.pi, 16))
    for centre, r in zip(result.obstacle_centers[0], result.obstacle_radii):
        ax.plot_surface(centre[0] + r * np.cos(u) * np.sin(v), centre[1] + r * np.sin(u) * np.sin(v),
                        -(centre[2] + r * np.cos(v)), color=OBSTACLE_COLOR, alpha=0.3, linewidth=0)
    pts = np.vstack([pos.reshape(-1, 3), result.reference.reshape(-1, 3)])
    if result.obstacle_radii.size:
        c0, r0 = result.obstacle_centers[0], result.obstacle_radii[:, None]
        pts = np.vstack([pts, c0 - r0, c0 + r0])
    pts[:, 2] *= -1
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 0.3 * (hi - lo).max())  # equal scale, thin axes padded
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
    ax.set_box_aspect(tuple(span))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("altitude -z [m]")
    extra = [_style("reference", color="k", **REF_STYLE), _style("start", marker="o", ls="none")]
    if result.obstacle_radii.size:
        extra.append(_style("obstacle", color=OBSTACLE_COLOR, lw=6, alpha=0.5))
    _key(fig, [ax], colors, extra)
    return fig


def fig_xyz(result: SimulationResult, colors: list) -> Figure:
    """Paper Figs. 3 / 6: x(t), y(t), z(t) per agent, references dashed."""
    fig = _figure(_title(result, "position vs. reference"), (10, 8))
    axes = _panels(fig, 3)
    labels = ("x [m]", "y [m]", "z [m] (NED, down +)")
    for j, (ax, label) in enumerate(zip(axes, labels)):
        _series(ax, result.t, result.states[:, :, S.X + j], colors, lw=1.5)
        for ref, c in _references(result, colors):
            ax.plot(result.t, ref[:, j], color=c, **REF_STYLE)
        ax.set_ylabel(label)
    _key(fig, axes, colors, [_style("reference", color="k", **REF_STYLE)])
    return fig


def fig_xy(result: SimulationResult, colors: list) -> Figure:
    """Paper Fig. 4: x-y paths, obstacles as cyan circles, safe-radius discs at a few instants."""
    fig = _figure(_title(result, "x-y plane"), (9, 7.5))
    ax = fig.add_subplot()
    pos, r_ag = result.states[:, :, POS], result.scenario.vehicle.radius
    for i, c in enumerate(colors):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=c, lw=1.5)
        ax.plot(*pos[0, i, :2], "o", color=c, mec="k")
    for ref, c in _references(result, colors):
        ax.plot(ref[:, 0], ref[:, 1], color=c, **REF_STYLE)
    d_thres = result.scenario.avoidance.detection_range
    for centre, r in zip(result.obstacle_centers[0], result.obstacle_radii):
        ax.add_patch(Circle(centre[:2], r, fc=OBSTACLE_COLOR, ec="darkcyan", alpha=0.5, lw=1.5))
        ax.add_patch(Circle(centre[:2], d_thres, fill=False, ec="darkcyan", ls=":", lw=1))
    for k in _instants(result, SAFE_RADIUS_INSTANTS):
        for i, c in enumerate(colors):
            ax.add_patch(Circle(pos[k, i, :2], r_ag, fc=c, ec=c, alpha=0.25))
        ax.annotate(f"t={result.t[k]:.1f}s", pos[k, :, :2].mean(axis=0), xytext=(0, 12),
                    textcoords="offset points", fontsize=7, ha="center", color="0.2")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.4)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    extra = [_style("reference", color="k", **REF_STYLE), _style("start", marker="o", ls="none"),
             _style(f"safe radius r_ag = {r_ag:g} m", marker="o", ls="none", alpha=0.4, ms=10)]
    if result.obstacle_radii.size:
        extra += [_style("obstacle", color=OBSTACLE_COLOR, lw=6, alpha=0.5),
                  _style(f"detection range {d_thres:g} m", color="darkcyan", ls=":")]
    _key(fig, [ax], colors, extra)
    return fig


def fig_separation(result: SimulationResult, colors: list) -> Figure:
    """Nearest-neighbour distance vs 2 r_ag and (with obstacles) obstacle clearance vs 0."""
    has_obs = bool(result.obstacle_radii.size)
    fig = _figure(_title(result, "separation"), (10, 6.5 if has_obs else 4))
    axes = _panels(fig, 2 if has_obs else 1)
    r_ag, t = result.scenario.vehicle.radius, result.t
    nearest = _pairwise(result.states[:, :, POS])
    ax = axes[0]
    if result.n_agents > 1:
        _series(ax, t, nearest, colors, lw=0.8, alpha=0.6)
        ax.plot(t, nearest.min(axis=1), color="k", lw=1.8)
    else:
        ax.text(0.5, 0.5, "single agent: no pairs", transform=ax.transAxes, ha="center")
    ax.axhline(2 * r_ag, **BOUND_STYLE)
    ax.set_ylabel("centre distance [m]")
    ax.set_title("nearest-neighbour distance (thin: per agent, black: swarm minimum)", fontsize=9)
    extra = [_style("minimum", color="k", lw=1.8)] if result.n_agents > 1 else []
    extra.append(_style(f"2 r_ag = {2 * r_ag:g} m", **BOUND_STYLE))
    if has_obs:
        clear = _clearance(result)
        _series(axes[1], t, clear, colors, lw=1.2)
        axes[1].axhline(0.0, **BOUND_STYLE)
        k, i = np.unravel_index(int(np.argmin(clear)), clear.shape)
        closest = float(clear[k, i])
        axes[1].plot([t[k]], [closest], "kv", ms=6)
        axes[1].annotate(f"closest {closest:.3f} m (agent {i}, t = {t[k]:.2f} s)", (t[k], closest),
                         textcoords="offset points", xytext=(8, 8), fontsize=8)
        # the approach is what matters: the view ends 1 m above the closest clearance
        axes[1].set_ylim(min(closest, 0.0) - 0.1, max(closest, 0.0) + 1.0)
        axes[1].set_ylabel("clearance [m]")
        axes[1].set_title("obstacle clearance |p - c| - r_obs - r_ag (nearest obstacle; view: the closest 1 m)",
                          fontsize=9)
    _key(fig, axes, colors, extra)
    return fig


def fig_angles(result: SimulationResult, colors: list) -> Figure:
    """Commanded (dashed) vs actual (solid) roll and pitch per agent, degrees."""
    fig = _figure(_title(result, "attitude: commanded vs actual"), (10, 6.5))
    axes = _panels(fig, 2)
    for ax, (name, s) in zip(axes, (("roll φ", S.PHI), ("pitch θ", S.THETA))):
        _series(ax, result.t, np.degrees(result.states[:, :, s]), colors, lw=1.3)
        _series(ax, result.t, np.degrees(result.setpoint[:, :, s - ANG.start]), colors, ls="--", lw=1)
        ax.set_ylabel(f"{name} [deg]")
    _key(fig, axes, colors, [_style("actual"), _style("commanded", ls="--")])
    return fig


def fig_inputs(result: SimulationResult, colors: list) -> Figure:
    """Thrust f_t and virtual inputs u_x, u_y per agent, with their bounds (Table IV)."""
    fig = _figure(_title(result, "MPC inputs"), (10, 8))
    axes = _panels(fig, 3)
    sc = result.scenario
    series = (("thrust f_t [N]", result.thrust, sc.altitude_mpc.thrust_bound, "N", sc.altitude_mpc.thrust_lower),
              ("u_x [-]", result.virtual[:, :, 0], sc.planar_mpc.input_bound, "", None),
              ("u_y [-]", result.virtual[:, :, 1], sc.planar_mpc.input_bound, "", None))
    bound_keys = []
    for ax, (label, data, bound, unit, lower) in zip(axes, series):
        _series(ax, result.t, data, colors, lw=1.2)
        bound_keys.append(_bounds(ax, data, bound, unit, lower))
        ax.set_ylabel(label)
    _key(fig, axes, colors, bound_keys[:2])
    return fig


FIGURES = (fig_3d, fig_xyz, fig_xy, fig_separation, fig_angles, fig_inputs)


def plot_result(result: SimulationResult, out_dir: str | Path | None = None) -> list[Figure]:
    """Draw the six figures (order and file names: FIGURE_NAMES); with out_dir, save PNGs there.

    The figures are not registered with pyplot, so nothing global holds them: they are freed
    once the caller drops the returned list.
    """
    colors = agent_colors(result.n_agents)
    figs = [make(result, colors) for make in FIGURES]
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for fig, name in zip(figs, FIGURE_NAMES):
            fig.savefig(out / name, dpi=DPI)
    return figs
