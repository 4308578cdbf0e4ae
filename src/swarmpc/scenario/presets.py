"""Presets: one key that sets the defaults of several tables at once.

``preset = "paper"`` is the paper as published (Table IV bounds, its prediction model, the
avoidance rows of eqs. 20-21). ``preset = "safe"`` (the default) is what swarmpc recommends: the
safe avoidance formulation, a prediction model that knows the attitude loop's lag, a tighter
bound on the virtual-input moves (smooth commanded angles: |Δu| <= 0.016 keeps the commanded tilt
within ~0.96 deg per step at |u| = 0.2)
and a thrust floor of half the hover thrust (so that the x-y model's gain -Ts f_t/m, i.e. the
lateral authority, never collapses). Any key set in the file wins over its preset's default.
"""

from __future__ import annotations

from enum import Enum


class Preset(str, Enum):
    PAPER = "paper"
    SAFE = "safe"


#: Thrust floor of the safe preset, as a fraction of the hover thrust m g.
SAFE_THRUST_FLOOR = 0.5

#: Horizontal speed bound of the safe preset, m/s: bounds the braking distance, so an obstacle
#: sensed at d_thres >= r_obs + r_ag + v^2 / (2 a_b) + v t_r can always be avoided (docs/safety.md).
SAFE_MAX_SPEED = 3.5

#: (table, key) -> default per preset. ``thrust_min`` of "safe" is filled from the vehicle.
PRESET_DEFAULTS: dict[Preset, dict[tuple[str, str], object]] = {
    Preset.PAPER: {
        ("avoidance", "formulation"): "paper",
        ("planar_mpc", "delta_bound"): 0.05,
        ("planar_mpc", "attitude_lag"): 0.0,
        ("planar_mpc", "max_speed"): None,
        ("altitude_mpc", "thrust_min"): None,
        ("altitude_mpc", "terminal_constraints"): True,
    },
    Preset.SAFE: {
        ("avoidance", "formulation"): "safe",
        ("planar_mpc", "delta_bound"): 0.016,
        ("planar_mpc", "attitude_lag"): 0.05,
        ("planar_mpc", "max_speed"): SAFE_MAX_SPEED,
        ("altitude_mpc", "thrust_min"): "floor",
        # (10g)-(10h) as hard equalities on a 0.8 s horizon switch on abruptly when they turn
        # feasible while a climb is braked: the thrust falls to its floor within three steps and
        # the lateral authority with it (the N = 20 campaign's last separation failures)
        ("altitude_mpc", "terminal_constraints"): False,
    },
}


def preset_defaults(preset: str, data: dict) -> dict[tuple[str, str], object]:
    """The defaults of ``preset`` with vehicle-dependent values resolved for this scenario data."""
    table = dict(PRESET_DEFAULTS[Preset(preset)])
    for key, value in table.items():
        if value == "floor":
            vehicle = data.get("vehicle") or {}
            table[key] = SAFE_THRUST_FLOOR * float(vehicle.get("mass", 1.0)) * float(vehicle.get("gravity", 9.81))
    return table


def apply_preset(data: dict) -> dict:
    """Scenario data with the preset's defaults filled in wherever the file leaves a key out."""
    if not isinstance(data, dict):
        return data
    preset = data.get("preset", Preset.SAFE.value)
    if preset not in {p.value for p in Preset}:
        return data  # the field validator reports it
    out = dict(data)
    for (table, key), value in preset_defaults(preset, data).items():
        section = out.get(table, {})
        if not isinstance(section, dict):
            continue
        if key not in section:
            section = dict(section)
            section[key] = value
            out[table] = section
    return out


def change_preset(data: dict, new: str) -> dict:
    """Scenario data (every default filled in) moved to preset ``new``: keys still at the old
    preset's defaults take the new one's; keys that differ were chosen and are kept."""
    old = data.get("preset", Preset.SAFE.value)
    old_defaults = preset_defaults(old, data)
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for (table, key), value in old_defaults.items():
        section = out.get(table)
        if isinstance(section, dict) and section.get(key, value) == value:
            section.pop(key, None)
    avoidance = out.get("avoidance")
    if isinstance(avoidance, dict) and "formulation" not in avoidance:
        avoidance.pop("margin", None)  # tightening follows the formulation's defaults
        avoidance.pop("margin_growth", None)
    out["preset"] = new
    return apply_preset(out)
