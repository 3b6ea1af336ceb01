"""A person's scripted motions compiled to a joint trajectory (``person_motion``'s
``JointTrajectory`` over the 12 coordinates [x, y, ψ, c, arm_left(4), arm_right(4)]) and the
hand-target IK (``person_motion.two_link_ik``) they use; see ``drake_safety.bodies.person``.
"""

from __future__ import annotations

import math

import numpy as np

from drake_safety.bodies.person_config import _ARM_ACTIONS, _channels
from drake_safety.bodies.person_motion import (
    JointTrajectory,
    arm_angles,
    two_link_ik,
)

#: Largest elbow flexion of the IK [rad] (unverified; typical range of motion 145-150°).
MAX_ELBOW_FLEXION = math.radians(150.0)
#: The IK puts the elbow towards this side of the shoulder → target line (P frame, y scaled by
#: the side: +1 left, -1 right): down and a little outwards, like a relaxed arm.
ELBOW_HINT = np.array([0.0, 0.4, -1.0])
#: A walk without ``face_deg`` turns the heading to the walking direction in its first
#: min(WALK_TURN_MAX_S, duration * WALK_TURN_FRACTION) seconds.
WALK_TURN_MAX_S = 0.5
WALK_TURN_FRACTION = 0.25


class _PersonMotionCompiler:
    """``PersonModel``'s motion compilation (a mixin: needs the skeleton's lengths and
    ``config``)."""

    def _compile_motions(self) -> JointTrajectory:
        """The motions as segments of the 12 coordinates [x, y, ψ, c, arm_left(4), arm_right(4)]."""
        cfg = self.config
        q0 = np.zeros(12)
        q0[0:2] = cfg.position
        q0[2] = math.radians(cfg.heading_deg)
        order = sorted(range(len(cfg.motions)), key=lambda k: cfg.motions[k].start)
        base = q0[0:4].copy()
        base_segments = []
        for k in order:
            m = cfg.motions[k]
            rho = m.ramp_s / m.duration if m.profile == "constant" else 0.0
            if m.action in ("walk", "step_back"):
                psi = base[2]
                if m.action == "walk":
                    delta = np.asarray(m.to, dtype=float) - base[0:2]
                else:
                    delta = -m.distance * np.array([math.cos(psi), math.sin(psi)])
                d = float(np.hypot(*delta))
                steps = max(1, round(d / self.step_length)) if d > 0.05 * self.step_length \
                    else 0
                end = (base[0] + delta[0], base[1] + delta[1], base[3] + steps)
                base_segments.append(((0, 1, 3), m.start, m.duration, end, rho))
                if m.action == "walk":
                    if m.face_deg is not None:
                        psi_end = _nearest(math.radians(m.face_deg), psi)
                        base_segments.append(((2,), m.start, m.duration, (psi_end,), 0.0))
                    elif d > 1e-6:
                        psi_end = _nearest(math.atan2(delta[1], delta[0]), psi)
                        turn = min(WALK_TURN_MAX_S, WALK_TURN_FRACTION * m.duration)
                        if abs(psi_end - psi) > 1e-12:
                            base_segments.append(((2,), m.start, turn, (psi_end,), 0.0))
                    else:
                        psi_end = psi
                    base[2] = psi_end
                base[0], base[1], base[3] = end
            elif m.action == "turn":
                base[2] = _nearest(math.radians(m.face_deg), base[2])
                base_segments.append(((2,), m.start, m.duration, (base[2],), rho))
        base_traj = JointTrajectory(q0[0:4], base_segments)

        arms = {"left": q0[4:8].copy(), "right": q0[8:12].copy()}
        first = {"left": 4, "right": 8}
        arm_segments = []
        for k in order:
            m = cfg.motions[k]
            if m.action not in _ARM_ACTIONS:
                continue
            rho = m.ramp_s / m.duration if m.profile == "constant" else 0.0
            t_end = m.start + m.duration
            qb, _ = base_traj(t_end)
            for side in _channels(m):
                prev = arms[side]
                if m.action == "lower_hands":
                    q_arm = np.array([_nearest(0.0, prev[0]), 0.0, prev[2], 0.0])
                else:
                    q_arm = self._arm_ik(side, m.target, qb, prev)
                arms[side] = q_arm
                c = first[side]
                arm_segments.append((tuple(range(c, c + 4)), m.start, m.duration, q_arm, rho))
        return JointTrajectory(q0, base_segments + arm_segments)

    def _arm_ik(self, side, target_W, q_base, previous) -> np.ndarray:
        """Arm coordinates putting the hand centre at the world point (or stretched to it),
        for the base pose q_base = [x, y, ψ, c]."""
        x, y, psi = q_base[0], q_base[1], q_base[2]
        c, s = math.cos(psi), math.sin(psi)
        d_W = np.asarray(target_W, dtype=float) - np.array([x, y, 0.0])
        p_PT = np.array([c * d_W[0] + s * d_W[1], -s * d_W[0] + c * d_W[1], d_W[2]])
        sign = 1.0 if side == "left" else -1.0
        hint = ELBOW_HINT * np.array([1.0, sign, 1.0])
        u, w, _ = two_link_ik(p_PT - self.p_P_shoulder[side], self.l_upper_arm, self.l_reach,
                              hint, MAX_ELBOW_FLEXION)
        return arm_angles(u, w, previous)


def _nearest(angle: float, reference: float) -> float:
    """angle + 2πk closest to reference (the short way round)."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))
