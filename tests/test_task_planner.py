"""TaskPlanner: the waypoint spline, the one-period look-ahead, and replanning on request."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_safety.systems.task_planner import TaskPlanner

DT = 1e-3
TIMES = [0.0, 1.0, 3.0]
WAYPOINTS = [[0.0, 0.0, 0.0], [0.5, -0.3, 0.2], [1.2, 0.4, -0.6]]
GOAL = np.array(WAYPOINTS[-1])


class Rig:
    """A TaskPlanner with fixed inputs, stepped by a Simulator (ticks at k dt, queries between)."""

    def __init__(self, planner: TaskPlanner, measured=None, request=0.0):
        measured = np.zeros(6) if measured is None else measured
        self.planner = planner
        self.simulator = Simulator(planner, planner.CreateDefaultContext())
        self.context = self.simulator.get_mutable_context()
        self.set(measured=measured, request=request)
        self.simulator.Initialize()

    def set(self, measured=None, request=None):
        if measured is not None:
            self.planner.measured_state_input.FixValue(self.context, np.asarray(measured, float))
        if request is not None:
            self.planner.replan_request_input.FixValue(self.context, [float(request)])

    def advance(self, t):
        self.simulator.AdvanceTo(t)

    def at(self, t, port="planned_state"):
        """The output at time t for the current plan (a clone of the context, time changed)."""
        context = self.context.Clone()
        context.SetTime(t)
        return np.array(self.planner.GetOutputPort(port).Eval(context), copy=True)

    @property
    def plan_id(self) -> float:
        return float(self.planner.plan_id_output.Eval(self.context)[0])


@pytest.fixture
def rig():
    return Rig(TaskPlanner(TIMES, WAYPOINTS, control_period=DT, replan_speed=0.5,
                           min_duration=1.0))


def test_initial_plan_passes_the_waypoints_at_rest_at_the_ends(rig):
    assert rig.plan_id == 0
    np.testing.assert_allclose(rig.at(0.0), np.r_[WAYPOINTS[0], 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rig.at(1.0)[:3], WAYPOINTS[1], atol=1e-12)
    np.testing.assert_allclose(rig.at(3.0), np.r_[WAYPOINTS[2], 0, 0, 0], atol=1e-12)
    # the spline itself has zero end velocities (not only the hold after the end)
    np.testing.assert_allclose(rig.at(1e-9)[3:], 0.0, atol=1e-6)
    np.testing.assert_allclose(rig.at(3.0 - 1e-9)[3:], 0.0, atol=1e-6)
    # before the start and after the end: held at rest
    np.testing.assert_allclose(rig.at(5.0), np.r_[GOAL, 0, 0, 0], atol=1e-12)
    # it moves in between
    assert np.abs(rig.at(2.0)[3:]).max() > 0.1


def test_planned_velocity_is_the_derivative_of_the_position(rig):
    h = 1e-5
    for t in (0.3, 1.0, 1.7, 2.6):
        fd = (rig.at(t + h)[:3] - rig.at(t - h)[:3]) / (2 * h)
        np.testing.assert_allclose(rig.at(t)[3:], fd, atol=1e-6)


def test_velocity_is_continuous_through_the_middle_waypoint(rig):
    np.testing.assert_allclose(rig.at(1.0 - 1e-7)[3:], rig.at(1.0 + 1e-7)[3:], atol=1e-5)


@pytest.mark.parametrize("t", [0.0, 0.5, 1.0, 2.2, 2.9995, 3.0, 4.0])
def test_planned_next_state_is_one_period_ahead(rig, t):
    np.testing.assert_allclose(rig.at(t, "planned_next_state"), rig.at(t + DT), atol=1e-14)
    # and it differs from now while the plan moves (one period at the plan's speed)
    if 0.0 < t < 3.0 - DT:
        now, ahead = rig.at(t), rig.at(t, "planned_next_state")
        np.testing.assert_allclose(ahead[:3], now[:3] + now[3:] * DT, atol=1e-5)


def test_two_waypoints_rest_to_rest():
    planner = TaskPlanner([0.0, 2.0], [[0.0, 0.0, 0.0], [1.0, -0.5, 0.25]], control_period=DT)
    rig = Rig(planner)
    np.testing.assert_allclose(rig.at(0.0), np.zeros(6), atol=1e-12)
    np.testing.assert_allclose(rig.at(2.0), [1.0, -0.5, 0.25, 0, 0, 0], atol=1e-12)
    # the cubic's peak speed is 1.5 x the mean, at the middle
    np.testing.assert_allclose(rig.at(1.0), [0.5, -0.25, 0.125, 0.75, -0.375, 0.1875],
                               atol=1e-12)


def test_one_waypoint_holds():
    rig = Rig(TaskPlanner([0.0], [[0.3, -0.2, 0.4]], control_period=DT))
    for t in (0.0, 0.7, 5.0):
        np.testing.assert_allclose(rig.at(t), [0.3, -0.2, 0.4, 0, 0, 0], atol=1e-12)


def test_replan_from_the_measured_configuration_to_the_goal(rig):
    rig.advance(0.5 + DT / 2)  # ticks up to t = 0.5
    assert rig.plan_id == 0
    q = np.array([0.2, 0.9, -0.4])
    rig.set(measured=np.r_[q, 0.0, 0.0, 0.0], request=1.0)
    rig.advance(0.501 + DT / 2)  # the tick at t0 = 0.501 replans
    assert rig.plan_id == 1
    t0 = 0.501
    # duration: max |goal - q| / replan_speed * 1.5 = 1.0 / 0.5 * 1.5 = 3.0 s (> min_duration)
    duration = 1.5 * np.abs(GOAL - q).max() / 0.5
    assert duration == pytest.approx(3.0)
    np.testing.assert_allclose(rig.at(t0), np.r_[q, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rig.at(t0 + duration), np.r_[GOAL, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rig.at(t0 + duration - 1e-9)[3:], 0.0, atol=1e-6)
    np.testing.assert_allclose(rig.at(t0 + 1e-9)[3:], 0.0, atol=1e-6)
    # it really ends then (not earlier): not yet at the goal shortly before
    assert np.abs(rig.at(t0 + duration - 0.1)[:3] - GOAL).max() > 1e-3
    # the peak joint speed is replan_speed (the joint with the largest move, at the middle)
    mid = rig.at(t0 + duration / 2)
    assert np.abs(mid[3:]).max() == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(mid[:3], (q + GOAL) / 2, atol=1e-12)
    # the same request again is not a new plan
    rig.advance(0.6)
    assert rig.plan_id == 1
    np.testing.assert_allclose(rig.at(t0), np.r_[q, 0, 0, 0], atol=1e-12)


def test_short_replan_lasts_min_duration():
    planner = TaskPlanner(TIMES, WAYPOINTS, control_period=DT, replan_speed=0.5,
                          min_duration=1.0)
    rig = Rig(planner)
    q = GOAL - np.array([0.1, 0.0, -0.05])  # 1.5 * 0.1 / 0.5 = 0.3 s < 1.0 s
    rig.set(measured=np.r_[q, 0, 0, 0], request=1.0)
    rig.advance(DT / 2)  # the tick at t = 0
    assert rig.plan_id == 1
    np.testing.assert_allclose(rig.at(0.0)[:3], q, atol=1e-12)
    np.testing.assert_allclose(rig.at(1.0), np.r_[GOAL, 0, 0, 0], atol=1e-12)
    assert np.abs(rig.at(0.9)[:3] - GOAL).max() > 1e-4
    assert rig.at(0.5)[3] == pytest.approx(1.5 * 0.1 / 1.0)


def test_nan_replan_request_is_ignored(rig):
    rig.set(measured=np.r_[0.2, 0.9, -0.4, 0, 0, 0], request=np.nan)
    rig.advance(0.05)
    assert rig.plan_id == 0
    np.testing.assert_allclose(rig.at(0.0), np.zeros(6), atol=1e-12)  # the initial plan


def test_replan_with_nan_measured_state_is_ignored(rig):
    rig.set(measured=np.r_[np.nan, 0.9, -0.4, 0, 0, 0], request=1.0)
    rig.advance(0.05)
    assert rig.plan_id == 0
    # once the state is valid again the request is served
    rig.set(measured=np.r_[0.2, 0.9, -0.4, 0, 0, 0])
    rig.advance(0.06)
    assert rig.plan_id == 1


def test_second_request_replans_again(rig):
    rig.set(measured=np.r_[0.2, 0.9, -0.4, 0, 0, 0], request=1.0)
    rig.advance(0.0105)  # ticks 0 .. 0.010
    assert rig.plan_id == 1
    q2 = np.array([-0.3, 0.1, 0.0])
    rig.set(measured=np.r_[q2, 0, 0, 0], request=2.0)
    rig.advance(0.02 + DT / 2)  # ticks through t = 0.02
    assert rig.plan_id == 2
    # the second plan starts where the arm was at its tick (t = 0.011)
    np.testing.assert_allclose(rig.at(0.011), np.r_[q2, 0, 0, 0], atol=1e-12)


def test_goal_and_constructor_checks():
    planner = TaskPlanner(TIMES, WAYPOINTS)
    np.testing.assert_array_equal(planner.goal, GOAL)
    assert planner.initial_plan.plan_id == 0
    with pytest.raises(ValueError, match="one time per waypoint"):
        TaskPlanner([0.0, 1.0], WAYPOINTS)
    with pytest.raises(ValueError, match="replan_speed"):
        TaskPlanner(TIMES, WAYPOINTS, replan_speed=0.0)
