"""The MPC expert: waypoint grid, splines, LQR tracking, trajectory costs."""

from pipelines.planning.costs import HeuristicCost, ReachabilityCost
from pipelines.planning.expert import Expert, Plan
from pipelines.planning.lqr import tracking_gains
from pipelines.planning.splines import CandidateSet, SplineLibrary, build_candidates, spline_plan
from pipelines.planning.waypoints import WaypointGrid

__all__ = [
    "CandidateSet",
    "Expert",
    "HeuristicCost",
    "Plan",
    "ReachabilityCost",
    "SplineLibrary",
    "WaypointGrid",
    "build_candidates",
    "spline_plan",
    "tracking_gains",
]
