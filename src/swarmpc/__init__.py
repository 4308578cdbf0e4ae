"""swarmpc: distributed MPC of quadcopter swarms (Vavelidou, Protoulis, Alexandridis)."""

from .result import SimulationResult
from .scenario import Scenario, ScenarioError, load_scenario
from .simulation import Simulation, run

__all__ = ["Scenario", "ScenarioError", "Simulation", "SimulationResult", "load_scenario", "run"]
__version__ = "0.1.0"
