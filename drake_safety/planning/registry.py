"""The planners a scenario can name (``replanner.planner``), by name.

``direct`` and ``rrt_connect`` are in planners.py, ``trajopt`` in trajopt.py (registered with
the RRT-Connect path as its first initial guess, the faster order: docs/planning.md).
"""

from __future__ import annotations

import functools

from drake_safety.planning.config import PLANNER_NAMES
from drake_safety.planning.planners import DirectPlanner, RrtConnectPlanner
from drake_safety.planning.trajopt import TrajOptPlanner

PLANNERS = {
    DirectPlanner.name: DirectPlanner,
    RrtConnectPlanner.name: RrtConnectPlanner,
    TrajOptPlanner.name: functools.partial(TrajOptPlanner, guesses=("rrt", "line")),
}

# planning/config.py validates replanner.planner against its names without importing this
# module (and the planners with it): the two lists must agree.
if set(PLANNERS) != set(PLANNER_NAMES) or len(PLANNERS) != len(PLANNER_NAMES):
    raise ImportError(f"planning/registry.py registers {sorted(PLANNERS)} but planning/config.py "
                      f"names {sorted(PLANNER_NAMES)}: update PLANNER_NAMES")
