"""ClearanceMonitor: ground-truth distance from the robot's spheres to each true obstacle.

Not part of the control path: it reads the true (not perceived) obstacle spheres, to judge a
run (summary.json's ``min_distance_m`` and ``collision``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_safety.core.spheres import SphereSet, pairwise_distances
from drake_safety.danger_evaluation import DangerEvaluation

#: Reported for an obstacle with no spheres at the current time [m].
FAR_AWAY_M = 1e3


class ClearanceMonitor(LeafSystem):
    """Input ports ``state`` ([q; qdot]) and ``true_spheres`` (SphereSet); output ``distances``
    (one per obstacle id 0..num_obstacles-1): min over robot spheres and the obstacle's spheres
    of |c_r - c_h| - r_r - r_h [m] (negative: overlap)."""

    def __init__(self, evaluation: DangerEvaluation, num_obstacles: int):
        super().__init__()
        self._evaluation = evaluation
        self._k = int(num_obstacles)
        nx = evaluation.nq + evaluation.nv
        self.state_input = self.DeclareVectorInputPort("state", nx)
        self.true_spheres_input = self.DeclareAbstractInputPort(
            "true_spheres", AbstractValue.Make(SphereSet.empty()))
        self.distances_output = self.DeclareVectorOutputPort(
            "distances", max(self._k, 1), self._calc)

    @property
    def evaluation(self) -> DangerEvaluation:
        """The ground-truth (world plant) evaluation whose sphere centres this system uses."""
        return self._evaluation

    def _calc(self, context, output: BasicVector):
        out = np.full(max(self._k, 1), FAR_AWAY_M)
        spheres = self.true_spheres_input.Eval(context)
        q = self.state_input.Eval(context)[: self._evaluation.nq]
        if len(spheres) and np.isfinite(q).all():
            p_WR = self._evaluation.robot_sphere_centres(q)
            d = pairwise_distances(p_WR, self._evaluation.spheres.radii, spheres.p_WC,
                                   spheres.radii).min(axis=0)
            ids = spheres.obstacle_ids
            keep = (ids >= 0) & (ids < self._k)
            np.minimum.at(out, ids[keep], d[keep])
        output.SetFromVector(out)
