"""Reachability value functions: the state grid, the sweeping solvers for TTR and TTC, lookups."""

from pipelines.reachability.grid import StateGrid
from pipelines.reachability.solvers import solve_ttc, solve_ttr
from pipelines.reachability.value_function import ValueFunction

__all__ = ["StateGrid", "ValueFunction", "solve_ttc", "solve_ttr"]
