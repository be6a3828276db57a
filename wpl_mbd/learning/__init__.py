"""The method itself: Adam waypoint optimiser, waypoint ILC, Algorithm 1, baselines.

Pure numpy, no I/O, no simulator. Driven path point by path point, so the same code runs
in simulation and on hardware. Positions in metres, forces in newtons.
"""

from .adam import AdamParams, AdamWaypointOptimiser
from .ilc import ilc_update
from .methods import METHOD_NAMES, IterationSummary, LearningParams, make_method
from .replanning import Decision, DecisionKind

__all__ = [
    "AdamParams",
    "AdamWaypointOptimiser",
    "Decision",
    "DecisionKind",
    "IterationSummary",
    "LearningParams",
    "METHOD_NAMES",
    "ilc_update",
    "make_method",
]
