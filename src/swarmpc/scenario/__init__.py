"""Scenario files: schema, loading, built-in cases."""

from .loader import ScenarioError, builtin_names, load_scenario, loads_scenario, parse_scenario, scenario_to_toml
from .schema import Formulation, IntegratorKind, Scenario, SolverKind

__all__ = [
    "Formulation",
    "IntegratorKind",
    "Scenario",
    "ScenarioError",
    "SolverKind",
    "builtin_names",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "scenario_to_toml",
]
