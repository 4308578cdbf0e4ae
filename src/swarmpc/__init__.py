"""swarmpc: distributed MPC of quadcopter swarms (Vavelidou, Protoulis, Alexandridis).

The names below are imported at their first use (PEP 562), so that ``import swarmpc.scenario``
and the command line's ``--help``, ``list`` or a bad scenario file do not pay for NumPy's,
SciPy's and numba's kernels (~0.7 s): ``swarmpc.Simulation`` is the class itself either way.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from .result import SimulationResult
    from .scenario import Scenario, ScenarioError, load_scenario
    from .simulation import Simulation, run

#: public name -> the module that defines it
_WHERE = {"SimulationResult": ".result", "Scenario": ".scenario", "ScenarioError": ".scenario",
          "load_scenario": ".scenario", "Simulation": ".simulation", "run": ".simulation"}

__all__ = ["Scenario", "ScenarioError", "Simulation", "SimulationResult", "load_scenario", "run"]
__version__ = "0.1.0"


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'swarmpc' has no attribute {name!r}")
    value = getattr(import_module(where, __name__), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
