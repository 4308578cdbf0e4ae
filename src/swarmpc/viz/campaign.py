"""The campaign's figure, summary.png, from the summary rows of :mod:`swarmpc.campaign.summary`."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_summary(summary: list[dict], path: Path, diameter: float) -> Path:
    """summary.png: success rate and worst min separation vs N, one line per formulation."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax_s, ax_d = fig.subplots(1, 2)
    for form in dict.fromkeys(s["formulation"] for s in summary):
        g = [s for s in summary if s["formulation"] == form]
        n = [s["agents"] for s in g]
        ax_s.plot(n, [100 * s["success_rate"] for s in g], "o-", label=form)
        ax_d.plot(n, [np.nan if s["min_separation"] is None else s["min_separation"] for s in g], "o-", label=form)
    sizes = sorted({s["agents"] for s in summary})
    for ax in (ax_s, ax_d):
        ax.set_xticks(sizes)  # swarm sizes are whole numbers: ticks at the sizes flown
    ax_d.axhline(diameter, color="tab:red", ls=":", lw=1.2, label=f"2 r_ag = {diameter:.2f} m")
    ax_s.set(xlabel="agents N", ylabel="success rate, %", ylim=(-5, 105), title="success rate")
    ax_d.set(xlabel="agents N", ylabel="m", title="worst min separation over trials")
    for ax in (ax_s, ax_d):
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    return path
