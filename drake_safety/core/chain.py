"""Forward kinematics and point Jacobians of a serial or tree arm, as compiled kernels.

The safety tick needs, at every evaluated state, the world position of every robot sphere and
the translational Jacobians of the critical spheres' centres. Drake computes both, one body
per Python call (``EvalBodyPoseInWorld``, ``CalcJacobianTranslationalVelocity``); at 1 kHz
the Python round trips, not the arithmetic, are the cost. These kernels do the same arithmetic
for a whole arm in one call from a ``ChainModel`` (arrays taken once from the plant by
``arm_kinematics.ArmKinematics``; tested against Drake's own results to 1e-12).

For link k (topological order: a parent comes before its children) with inboard joint
frames F (on the parent P) and M (on the link B):

    X_WB = X_WP X_PF X_FM(q) X_MB
    X_FM(q) = rotation by q about the axis (revolute), translation q along it (prismatic),
              identity (weld; a fixed X_FM is folded into X_PF)

and the translational velocity Jacobian of a point p fixed on link b, column of joint k
(an ancestor of b, or b's own joint):

    revolute:  a_W x (p_W - o_W)       prismatic: a_W       weld: 0

with a_W the axis and o_W the joint frame's origin, both in world. Pure numba; nothing here
imports Drake.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import types

from drake_safety.core.kernels import _compiled

#: Joint types of ``ChainModel.joint_type``.
WELD, REVOLUTE, PRISMATIC = 0, 1, 2

_F1 = types.Array(types.float64, 1, "C", readonly=True)
_F2 = types.Array(types.float64, 2, "C", readonly=True)
_F3 = types.Array(types.float64, 3, "C", readonly=True)
_I1 = types.Array(types.int64, 1, "C", readonly=True)
_B2 = types.Array(types.boolean, 2, "C", readonly=True)
_W3 = types.Array(types.float64, 3, "C")
_W2 = types.Array(types.float64, 2, "C")


@dataclasses.dataclass(frozen=True, eq=False)
class ChainModel:
    """The arrays the kernels read (L links, nv velocities).

    Attributes:
        parent: (L,) index of each link's parent link, -1 for the world.
        joint_type: (L,) WELD, REVOLUTE or PRISMATIC.
        axis: (L, 3) unit joint axis in F (= in M).
        X_PF: (L, 3, 4) [R | p] of F in the parent (in world for a root link).
        X_MB: (L, 3, 4) the link's frame in M.
        q_index: (L,) the joint's position (= velocity) index, -1 for a weld.
        ancestor: (L, L) ancestor[b, k]: link k's joint moves link b (k = b included).
        nv: number of velocities.
    """

    parent: np.ndarray
    joint_type: np.ndarray
    axis: np.ndarray
    X_PF: np.ndarray
    X_MB: np.ndarray
    q_index: np.ndarray
    ancestor: np.ndarray
    nv: int

    def __post_init__(self):
        for name, dtype in (("parent", np.int64), ("joint_type", np.int64),
                            ("axis", np.float64), ("X_PF", np.float64), ("X_MB", np.float64),
                            ("q_index", np.int64), ("ancestor", np.bool_)):
            a = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        n = self.parent.shape[0]
        if (self.axis.shape != (n, 3) or self.X_PF.shape != (n, 3, 4)
                or self.X_MB.shape != (n, 3, 4) or self.ancestor.shape != (n, n)):
            raise ValueError("ChainModel arrays do not fit one another")
        if (self.parent >= np.arange(n)).any():
            raise ValueError("ChainModel links must come after their parents")

    @property
    def num_links(self) -> int:
        return self.parent.shape[0]


@_compiled((_F1, _I1, _I1, _F2, _F3, _F3, _I1, _W3, _W2, _W2), nogil=True)
def link_poses(q, parent, joint_type, axis, X_PF, X_MB, q_index, X_WB, axis_W, origin_W):
    """X_WB (L, 3, 4) of every link at q, and each joint's axis and origin in world (L, 3)."""
    n = parent.shape[0]
    R = np.empty((3, 3))
    X_WF = np.empty((3, 4))
    for k in range(n):
        # X_WF = X_WP X_PF
        p = parent[k]
        for i in range(3):
            for j in range(4):
                if p < 0:
                    X_WF[i, j] = X_PF[k, i, j]
                else:
                    s = X_WB[p, i, 0] * X_PF[k, 0, j] + X_WB[p, i, 1] * X_PF[k, 1, j] \
                        + X_WB[p, i, 2] * X_PF[k, 2, j]
                    X_WF[i, j] = s + (X_WB[p, i, 3] if j == 3 else 0.0)
        ax, ay, az = axis[k, 0], axis[k, 1], axis[k, 2]
        for i in range(3):
            axis_W[k, i] = X_WF[i, 0] * ax + X_WF[i, 1] * ay + X_WF[i, 2] * az
            origin_W[k, i] = X_WF[i, 3]
        # X_FM(q), then X_WM = X_WF X_FM, kept in X_WF
        t = joint_type[k]
        if t == 1:  # revolute: Rodrigues' rotation about the unit axis
            th = q[q_index[k]]
            c, s = np.cos(th), np.sin(th)
            v = 1.0 - c
            R[0, 0] = c + ax * ax * v
            R[0, 1] = ax * ay * v - az * s
            R[0, 2] = ax * az * v + ay * s
            R[1, 0] = ay * ax * v + az * s
            R[1, 1] = c + ay * ay * v
            R[1, 2] = ay * az * v - ax * s
            R[2, 0] = az * ax * v - ay * s
            R[2, 1] = az * ay * v + ax * s
            R[2, 2] = c + az * az * v
            for i in range(3):
                r0, r1, r2 = X_WF[i, 0], X_WF[i, 1], X_WF[i, 2]
                X_WF[i, 0] = r0 * R[0, 0] + r1 * R[1, 0] + r2 * R[2, 0]
                X_WF[i, 1] = r0 * R[0, 1] + r1 * R[1, 1] + r2 * R[2, 1]
                X_WF[i, 2] = r0 * R[0, 2] + r1 * R[1, 2] + r2 * R[2, 2]
        elif t == 2:  # prismatic: along the axis (axis_W is R_WF axis)
            d = q[q_index[k]]
            for i in range(3):
                X_WF[i, 3] += d * axis_W[k, i]
        # X_WB = X_WM X_MB
        for i in range(3):
            for j in range(4):
                s = X_WF[i, 0] * X_MB[k, 0, j] + X_WF[i, 1] * X_MB[k, 1, j] \
                    + X_WF[i, 2] * X_MB[k, 2, j]
                X_WB[k, i, j] = s + (X_WF[i, 3] if j == 3 else 0.0)


@_compiled((_F3, _I1, _F2, _W2), nogil=True)
def points_in_world(X_WB, link_of_point, p_BP, p_WP):
    """p_WP[i] = R_WB p_BP[i] + p_WB for the link of each point."""
    for i in range(p_BP.shape[0]):
        b = link_of_point[i]
        for r in range(3):
            p_WP[i, r] = X_WB[b, r, 0] * p_BP[i, 0] + X_WB[b, r, 1] * p_BP[i, 1] \
                + X_WB[b, r, 2] * p_BP[i, 2] + X_WB[b, r, 3]


@_compiled((_F2, _I1, _B2, _I1, _I1, _F2, _F2, _W3), nogil=True)
def point_jacobians(p_WP, link_of_point, ancestor, joint_type, q_index, axis_W, origin_W, J):
    """J (M, 3, nv): the translational velocity Jacobian of each point p_WP (fixed on its
    link) with respect to the joint velocities; zero columns for joints that do not move it."""
    n = joint_type.shape[0]
    for m in range(p_WP.shape[0]):
        for r in range(3):
            for c in range(J.shape[2]):
                J[m, r, c] = 0.0
        b = link_of_point[m]
        for k in range(n):
            if not ancestor[b, k]:
                continue
            t = joint_type[k]
            c = q_index[k]
            if t == 1:
                dx = p_WP[m, 0] - origin_W[k, 0]
                dy = p_WP[m, 1] - origin_W[k, 1]
                dz = p_WP[m, 2] - origin_W[k, 2]
                a0, a1, a2 = axis_W[k, 0], axis_W[k, 1], axis_W[k, 2]
                J[m, 0, c] += a1 * dz - a2 * dy
                J[m, 1, c] += a2 * dx - a0 * dz
                J[m, 2, c] += a0 * dy - a1 * dx
            elif t == 2:
                J[m, 0, c] += axis_W[k, 0]
                J[m, 1, c] += axis_W[k, 1]
                J[m, 2, c] += axis_W[k, 2]
