"""swarmpc: distributed MPC of quadcopter swarms (Vavelidou, Protoulis, Alexandridis).

The names below are imported at their first use (PEP 562), so that ``import swarmpc.scenario``
and the command line's ``--help``, ``list`` or a bad scenario file do not pay for NumPy's,
SciPy's and numba's kernels (~0.7 s): ``swarmpc.Simulation`` is the class itself either way.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from .control.agent import AgentCommand as Command
    from .controller import ContractError, Controller
    from .coordination.messages import PlanMessage
    from .coordination.sensing import SensedAgents, SensedObstacle
    from .coordination.transport import InProcessTransport, LinkModelTransport, Transport
    from .dynamics.integrators import PlantInputs
    from .dynamics.plant import Plant, RK4Plant
    from .dynamics.rk45_plant import RK45Plant
    from .dynamics.vehicle import Vehicle, vehicle_of
    from .observation import Observation
    from .recorder import Recorder
    from .result import SimulationResult
    from .scenario import Scenario, ScenarioError, load_scenario
    from .simulation import Simulation, run
    from .world import World

#: public name -> (the module that defines it, its name there)
_WHERE = {
    "Scenario": (".scenario", "Scenario"), "ScenarioError": (".scenario", "ScenarioError"),
    "load_scenario": (".scenario", "load_scenario"),
    "Simulation": (".simulation", "Simulation"), "run": (".simulation", "run"),
    "SimulationResult": (".result", "SimulationResult"), "Recorder": (".recorder", "Recorder"),
    "Controller": (".controller", "Controller"), "ContractError": (".controller", "ContractError"),
    "Command": (".control.agent", "AgentCommand"), "Observation": (".observation", "Observation"),
    "SensedObstacle": (".coordination.sensing", "SensedObstacle"),
    "SensedAgents": (".coordination.sensing", "SensedAgents"),
    "PlanMessage": (".coordination.messages", "PlanMessage"),
    "Transport": (".coordination.transport", "Transport"),
    "InProcessTransport": (".coordination.transport", "InProcessTransport"),
    "LinkModelTransport": (".coordination.transport", "LinkModelTransport"),
    "Plant": (".dynamics.plant", "Plant"), "PlantInputs": (".dynamics.integrators", "PlantInputs"),
    "RK4Plant": (".dynamics.plant", "RK4Plant"), "RK45Plant": (".dynamics.rk45_plant", "RK45Plant"),
    "Vehicle": (".dynamics.vehicle", "Vehicle"), "vehicle_of": (".dynamics.vehicle", "vehicle_of"),
    "World": (".world", "World"),
}

__all__ = sorted(_WHERE)
__version__ = "0.1.0"


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'swarmpc' has no attribute {name!r}")
    module, attribute = where
    value = getattr(import_module(module, __name__), attribute)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
