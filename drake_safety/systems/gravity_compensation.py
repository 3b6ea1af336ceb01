"""GravityCompensation: the feed-forward torque -tau_g(q) that holds the arm against gravity."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class GravityCompensation(LeafSystem):
    """Input port ``state`` ([q; qdot]); output port ``torque`` (-tau_g(q), one per actuator).

    tau_g is MultibodyPlant.CalcGravityGeneralizedForces; the arm's actuators act on its joints
    one to one, in velocity order (checked at construction). A non-finite state gives zero
    torque rather than NaN.
    """

    def __init__(self, plant):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()  # scratch: positions set on every call
        nq, nv = plant.num_positions(), plant.num_velocities()
        B = plant.MakeActuationMatrix()
        if B.shape != (nv, nv) or not np.allclose(B, np.eye(nv)):
            raise ValueError("GravityCompensation needs one actuator per joint, in joint order")
        self._nq = nq
        self.state_input = self.DeclareVectorInputPort("state", nq + nv)
        self.torque_output = self.DeclareVectorOutputPort("torque", nv, self._calc)

    @property
    def plant(self):
        """The (controller) plant whose gravity is compensated."""
        return self._plant

    def _calc(self, context, output: BasicVector):
        q = self.state_input.Eval(context)[: self._nq]
        if not np.isfinite(q).all():
            output.SetZero()
            return
        self._plant.SetPositions(self._context, q)
        output.SetFromVector(-self._plant.CalcGravityGeneralizedForces(self._context))
