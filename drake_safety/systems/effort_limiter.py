"""EffortLimiter: sums torque commands and saturates them to the actuators' effort limits."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class EffortLimiter(LeafSystem):
    """Input ports ``feedback`` and ``feedforward`` (n each); output ``effort`` (n) =
    clip(feedback + feedforward, -limit, limit). Non-finite entries become 0 (and are counted
    in ``saturated``), so the plant never receives NaN or an unbounded torque.

    Output ``saturated`` (n): 1 where the sum was clipped or non-finite.
    """

    def __init__(self, effort_limits):
        super().__init__()
        self._limits = np.asarray(effort_limits, float)
        if not (np.isfinite(self._limits).all() and (self._limits > 0).all()):
            raise ValueError(f"effort limits must be finite and > 0, got {self._limits}")
        n = self._limits.shape[0]
        self.feedback_input = self.DeclareVectorInputPort("feedback", n)
        self.feedforward_input = self.DeclareVectorInputPort("feedforward", n)
        self.effort_output = self.DeclareVectorOutputPort("effort", n, self._calc)
        self.saturated_output = self.DeclareVectorOutputPort("saturated", n, self._calc_sat)

    def _sum(self, context):
        return self.feedback_input.Eval(context) + self.feedforward_input.Eval(context)

    def _calc(self, context, output: BasicVector):
        u = self._sum(context)
        u = np.where(np.isfinite(u), u, 0.0)
        output.SetFromVector(np.clip(u, -self._limits, self._limits))

    def _calc_sat(self, context, output: BasicVector):
        u = self._sum(context)
        output.SetFromVector((~np.isfinite(u) | (np.abs(np.nan_to_num(u)) > self._limits))
                             .astype(float))
