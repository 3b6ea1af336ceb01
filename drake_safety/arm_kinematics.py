"""ArmKinematics: an arm's kinematic tree taken once from its MultibodyPlant, for the kernels.

``ArmKinematics.FromPlant(plant, bodies)`` reads, for every body on the way from the world to
the given bodies, its inboard joint (revolute, prismatic or weld: frames F and M, the axis, the
position index) into a ``core.chain.ChainModel``. The compiled kernels of ``core/chain.py``
then give every sphere centre and the critical points' Jacobians in one call each, the same
numbers as Drake's ``EvalBodyPoseInWorld`` and ``CalcJacobianTranslationalVelocity`` (tested
to 1e-12), without a Python round trip per body.

Arms with other joints (ball, universal, planar, a floating base...) are refused with
``UnsupportedArmError``; ``DangerEvaluation`` then keeps using Drake's per-body calls.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import (
    BodyIndex,
    JointIndex,
    PrismaticJoint,
    RevoluteJoint,
    WeldJoint,
)

from drake_safety.core import chain


class UnsupportedArmError(ValueError):
    """The arm has a joint the compiled kinematics do not model."""


def _X34(X) -> np.ndarray:
    return np.asarray(X.GetAsMatrix34(), float)


class ArmKinematics:
    """The compiled forward kinematics of the bodies carrying spheres (and their ancestors).

    Attributes:
        model: the ChainModel.
        link_of_body: for each of the given bodies, its link index in the model.
    """

    def __init__(self, model: chain.ChainModel, link_of_body: np.ndarray, nq: int):
        self.model = model
        self.link_of_body = np.ascontiguousarray(link_of_body, np.int64)
        self.nq = int(nq)
        n = model.num_links
        self._X_WB = np.zeros((n, 3, 4))
        self._axis_W = np.zeros((n, 3))
        self._origin_W = np.zeros((n, 3))

    @staticmethod
    def FromPlant(plant, bodies) -> ArmKinematics:
        """Raises UnsupportedArmError for a joint other than revolute, prismatic or weld, or a
        plant whose positions are not its velocities."""
        if plant.num_positions() != plant.num_velocities():
            raise UnsupportedArmError("positions and velocities differ (a quaternion joint)")
        inboard = {}
        for i in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(i))
            child = int(joint.child_body().index())
            if child in inboard:
                raise UnsupportedArmError(
                    f"body {joint.child_body().name()!r} is the child of two joints (a "
                    "reversed joint or a kinematic loop)")
            inboard[child] = joint
        world = int(plant.world_body().index())
        order = []  # body indices, parents first

        def visit(body_index):
            if body_index == world or body_index in order:
                return
            joint = inboard.get(body_index)
            if joint is None:
                raise UnsupportedArmError(
                    f"body {plant.get_body(BodyIndex(body_index)).name()!r} has no inboard joint "
                    "(a free body)")
            visit(int(joint.parent_body().index()))
            order.append(body_index)

        for b in bodies:
            if int(b.index()) == world:
                raise UnsupportedArmError("the world body carries no robot spheres")
            visit(int(b.index()))
        link = {b: k for k, b in enumerate(order)}
        n = len(order)
        parent = np.full(n, -1)
        joint_type = np.zeros(n, np.int64)
        axis = np.zeros((n, 3))
        X_PF = np.zeros((n, 3, 4))
        X_MB = np.zeros((n, 3, 4))
        q_index = np.full(n, -1)
        for k, b in enumerate(order):
            joint = inboard[b]
            p = int(joint.parent_body().index())
            parent[k] = link.get(p, -1)
            # X_PF: F in P (a frame of P, at its fixed pose); for a root, P is the world
            X_PF[k] = _X34(joint.frame_on_parent().GetFixedPoseInBodyFrame())
            X_MB[k] = _X34(joint.frame_on_child().GetFixedPoseInBodyFrame().inverse())
            if isinstance(joint, RevoluteJoint):
                joint_type[k], axis[k] = chain.REVOLUTE, joint.revolute_axis()
                q_index[k] = joint.position_start()
            elif isinstance(joint, PrismaticJoint):
                joint_type[k], axis[k] = chain.PRISMATIC, joint.translation_axis()
                q_index[k] = joint.position_start()
            elif isinstance(joint, WeldJoint):
                joint_type[k] = chain.WELD
                X_FM = np.vstack([_X34(joint.X_FM()), [0.0, 0.0, 0.0, 1.0]])
                X_PF[k] = (np.vstack([X_PF[k], [0.0, 0.0, 0.0, 1.0]]) @ X_FM)[:3]
            else:
                raise UnsupportedArmError(
                    f"joint {joint.name()!r} is a {type(joint).__name__}: only revolute, "
                    "prismatic and weld joints are modelled")
            if p != world and p not in link:
                raise UnsupportedArmError("a parent body is missing from the chain")
            if joint_type[k] != chain.WELD and joint.num_positions() != 1:
                raise UnsupportedArmError(f"joint {joint.name()!r} has several positions")
        ancestor = np.zeros((n, n), bool)
        for k in range(n):
            j = k
            while j >= 0:
                ancestor[k, j] = True
                j = parent[j]
        model = chain.ChainModel(parent, joint_type, axis, X_PF, X_MB, q_index, ancestor,
                                 plant.num_velocities())
        return ArmKinematics(model, [link[int(b.index())] for b in bodies],
                             plant.num_positions())

    def update(self, q) -> None:
        """Link poses and joint axes at configuration q (kept for the calls below)."""
        m = self.model
        chain.link_poses(q, m.parent, m.joint_type, m.axis, m.X_PF, m.X_MB, m.q_index,
                         self._X_WB, self._axis_W, self._origin_W)

    def link_poses(self) -> np.ndarray:
        """(L, 3, 4) X_WB of every link at the last ``update``."""
        return self._X_WB

    def points_in_world(self, body_of_point, p_BP, out) -> np.ndarray:
        """World positions of points fixed on the given bodies (indices into the bodies given
        to FromPlant), at the last ``update``; written into ``out`` (P, 3)."""
        chain.points_in_world(self._X_WB, self.link_of_body[body_of_point], p_BP, out)
        return out

    def jacobians(self, body_of_point, p_WP, out) -> np.ndarray:
        """Translational velocity Jacobians (P, 3, nv) of points p_WP fixed on the given
        bodies, at the last ``update``; written into ``out``."""
        m = self.model
        chain.point_jacobians(p_WP, self.link_of_body[body_of_point], m.ancestor,
                              m.joint_type, m.q_index, self._axis_W, self._origin_W, out)
        return out
