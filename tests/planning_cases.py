"""Shared cases of the planner tests (test_replanner.py, test_trajopt.py): the planar arm's
limits, the Fig. 5 situation after the evasion, and the independent checks of a plan."""

from __future__ import annotations

import math

import numpy as np

from drake_safety.core.spheres import SphereSet
from drake_safety.planning.problem import JointLimits

CAP = 4.5
LIMITS = JointLimits(np.array([-math.pi, -2.6, -2.6]), np.array([math.pi, 2.6, 2.6]),
                     np.full(3, 0.5), np.full(3, 2.0))
GOAL = np.array([math.pi / 2, 0.0, 0.0])
#: Where planar_clear's arm holds after its evasion, below the upper obstacle.
HOLD = np.array([0.562, 0.111, -0.243])


def spheres(centres, radius=0.2, velocities=None, stamp=0.0) -> SphereSet:
    c = np.atleast_2d(np.asarray(centres, float))
    v = np.zeros_like(c) if velocities is None else np.atleast_2d(np.asarray(velocities, float))
    return SphereSet(c, np.full(len(c), radius), v, np.arange(len(c)), stamp)


FIG5 = spheres([[0.9, 0.0, 1.0], [0.8, 0.0, -0.1]])  # upper (static), lower (risen)
FAR = spheres([[5.0, 0.0, 5.0]])


def dense_max_di(judge, trajectory, t_start, obstacles, step=1e-3) -> float:
    """Max DI of ``trajectory`` started at t_start, every ``step`` (and at its end), at its
    own (q, qdot), against the obstacles moved on by hand at their velocity (p + v h)."""
    worst = 0.0
    t0, t1 = trajectory.start_time(), trajectory.end_time()
    for t in np.r_[np.arange(t0, t1, step), t1]:
        o = obstacles
        if o.v_WC.any():
            h = t_start + (t - t0) - o.stamp
            o = o.moved(o.p_WC + h * o.v_WC, o.v_WC, t_start + (t - t0))
        report = judge.evaluate(trajectory.value(t).ravel(),
                                trajectory.EvalDerivative(t, 1).ravel(), o)
        assert report.valid
        worst = max(worst, report.max_di)
    return worst


def assert_within_limits(trajectory, limits, q_start, q_goal) -> None:
    """Within the joint, velocity and acceleration limits (3,001 samples), from q_start to
    q_goal, at rest at both ends."""
    ts = np.linspace(trajectory.start_time(), trajectory.end_time(), 3001)
    q = trajectory.vector_values(ts).T
    v = trajectory.derivative(1).vector_values(ts).T
    a = trajectory.derivative(2).vector_values(ts).T
    assert (q >= limits.q_lower - 1e-9).all() and (q <= limits.q_upper + 1e-9).all()
    assert (np.abs(v) <= limits.v_limit * (1 + 1e-6)).all()
    assert (np.abs(a) <= limits.a_limit * (1 + 1e-6)).all()
    np.testing.assert_allclose(q[0], q_start, atol=1e-9)
    np.testing.assert_allclose(q[-1], q_goal, atol=1e-9)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-9)
