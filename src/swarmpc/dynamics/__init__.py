"""Plant (eqs. 1-3), prediction models (7, 14, 15) and integrators."""

from .rigid_body import state_derivative, swarm_derivative
from .state import STATE_DIM, S
from .vehicle import TABLE_I, Vehicle

__all__ = ["STATE_DIM", "S", "TABLE_I", "Vehicle", "state_derivative", "swarm_derivative"]
