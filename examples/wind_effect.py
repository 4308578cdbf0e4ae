"""Wind visibly degrades tracking, and the MPC recovers: the `wind` built-in's lead agent alone
(so that the formation does not mask the effect) with and without the [wind] table; one figure
of the distance to the reference over time, and the metrics side by side.

    .venv/bin/python examples/wind_effect.py [--out runs/wind_effect.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarmpc import Simulation, load_scenario
from swarmpc.scenario import parse_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/wind_effect.png", help="the figure, PNG (default: runs/wind_effect.png)")
    args = parser.parse_args()
    out = Path(args.out)
    if out.is_dir() or (out.parent.exists() and not out.parent.is_dir()):
        parser.error(f"--out {out}: expected a file path in a folder")
    windy_sc = load_scenario("wind")
    data = windy_sc.model_dump(mode="json")
    data["agents"] = data["agents"][:1]
    windy_sc = parse_scenario(data)
    calm_data = dict(data, wind=None)
    runs = {"calm": Simulation(parse_scenario(calm_data)).run(), "wind": Simulation(windy_sc).run()}
    fig = Figure(figsize=(9, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for (label, res), colour in zip(runs.items(), ("tab:blue", "tab:red")):
        dist = np.linalg.norm(res.positions - res.reference, axis=2)
        ax.plot(res.t, dist[:, 0], color=colour, label=label)
        m = res.metrics
        print(f"{label:5s} mse x {m['mse']['x']:.3f} y {m['mse']['y']:.3f} z {m['mse']['z']:.3f}  "
              f"mean dist {np.mean(m['mean_distance']):.3f} m  late mean dist "
              f"{dist[dist.shape[0] // 2:].mean():.3f} m")
    w = windy_sc.wind
    ax.set_title(f"wind scenario: mean {list(w.mean)} m/s, {w.turbulence.value} Dryden turbulence, drag {w.drag} N s/m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to reference [m]")
    ax.grid(True, alpha=0.4)
    ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"figure: {out}")


if __name__ == "__main__":
    main()
