"""The virtual-force joint planner of section II.C, eqs (7), (8) and (10) (pure NumPy).

Per joint j, with the critical points whose DI exceeds the activation level (DESIGN.md):

* each point's push direction is the sign of dd/dq_j = -u^T J_p[:, j] (moving q_j that way
  increases its distance); points with |dd/dq_j| below ``min_gradient`` are skipped (joint j
  does not move them: a point on a proximal link, or a point on the joint's axis);
* no point:           F_j = -B qdot_j                                   (10)
* one direction s:    F_j = s Km max DI                                 (7)
* both directions:    F_j = Km (max DI_+ - max DI_-)                    (8)

(eq 7 is eq 8 with the empty side at 0, which is how it is computed). The paper's sequential
"base joint first" sweep over joints considers, for joint j, every critical point distal to j;
that is exactly the set of points with a non-zero dd/dq_j, so all joints are computed at once.

Extension (allowed by DESIGN.md, "Weak spots"): ``extra_damping`` adds -B_x qdot_j to eqs (7)/(8).
When the same point is the worst on both sides of two joints, the motion that keeps it still is
otherwise undamped and drifts; a small B_x removes the drift without changing where the arm goes.

The new trajectory: qddot_j = F_j / M_jj, clamped to +-max_acceleration (section II.C, "a new
trajectory is then generated based on the desired acceleration").
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class VirtualForceParams:
    """Gains of eqs (7), (8), (10) and the limits of the safety trajectory.

    Attributes:
        km: Km [N m per unit DI], eqs (7), (8).
        damping: B [N m s/rad], eq (10).
        extra_damping: B_x [N m s/rad] added to eqs (7)/(8) (documented extension).
        activation: only critical points with DI above this act on the joints.
        min_gradient: |dd/dq_j| below this [m/rad] is "joint j does not move this point".
        max_acceleration: |qddot_j| limit [rad/s^2].
    """

    km: float
    damping: float
    extra_damping: float
    activation: float
    min_gradient: float
    max_acceleration: float

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"VirtualForceParams.{f.name} must be finite and >= 0, got {v}")
        for name in ("km", "min_gradient", "max_acceleration"):
            if getattr(self, name) <= 0:
                raise ValueError(f"VirtualForceParams.{name} must be > 0")


def joint_virtual_forces(di, distance_gradient, qdot, p: VirtualForceParams):
    """F (n,) per joint from the critical points' DI (M,) and dd/dq (M, n); qdot (n,).

    Returns (F, case) with case[j] = 0 (damping, eq 10), 1 (one direction, eq 7) or
    2 (opposing, eq 8).
    """
    di = np.asarray(di, float).reshape(-1)
    qdot = np.asarray(qdot, float).reshape(-1)
    G = np.asarray(distance_gradient, float).reshape(di.shape[0], qdot.shape[0])
    active = (di > p.activation)[:, None]
    plus = active & (G > p.min_gradient)
    minus = active & (G < -p.min_gradient)
    di_col = di[:, None]
    di_plus = np.where(plus, di_col, 0.0).max(axis=0, initial=0.0)
    di_minus = np.where(minus, di_col, 0.0).max(axis=0, initial=0.0)
    has_plus = plus.any(axis=0)
    has_minus = minus.any(axis=0)
    any_point = has_plus | has_minus
    f_push = p.km * (di_plus - di_minus) - p.extra_damping * qdot
    f_damp = -p.damping * qdot
    force = np.where(any_point, f_push, f_damp)
    case = np.where(has_plus & has_minus, 2, np.where(any_point, 1, 0))
    return force, case


def joint_accelerations(force, mass_matrix, max_acceleration: float):
    """qddot_j = F_j / M_jj, clamped (section II.C)."""
    m_jj = np.diag(np.asarray(mass_matrix, float))
    return np.clip(np.asarray(force, float) / m_jj, -max_acceleration, max_acceleration)


def integrate_commanded_state(q, qdot, qddot, dt, q_lower, q_upper, v_limit):
    """One step of the safety trajectory (DESIGN.md):
    q <- q + qdot dt + qddot dt^2 / 2, qdot <- qdot + qddot dt, clamped to the velocity limits
    and the position limits (velocity zeroed where a position limit is hit going outward)."""
    q_next = q + qdot * dt + 0.5 * qddot * dt * dt
    v_next = np.clip(qdot + qddot * dt, -v_limit, v_limit)
    low = q_next < q_lower
    high = q_next > q_upper
    q_next = np.clip(q_next, q_lower, q_upper)
    v_next = np.where((low & (v_next < 0)) | (high & (v_next > 0)), 0.0, v_next)
    return q_next, v_next
