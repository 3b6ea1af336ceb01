"""TaskPlanner: the nominal task trajectory, and replanning to the goal when asked.

The planner the paper's safety system sits behind (section II: "the proposed next configuration
of the robot provided by the trajectory planner"). Its plan lives in abstract state:

* at start, a cubic spline with zero end velocities through the task waypoints;
* when ``replan_request`` exceeds the current plan id, a new plan from the measured
  configuration (the arm is at rest then) to the goal: a cubic with zero end velocities lasting
  max(|q_goal - q|) / replan_speed * 1.5 (at least ``min_duration``). The 1.5 keeps the peak
  joint speed (1.5x the mean for this cubic) at ``replan_speed``.

Outputs depend only on time and the plan, never on the inputs directly (no algebraic loop).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial


@dataclasses.dataclass(frozen=True)
class Plan:
    """A joint trajectory and its id (0 = the initial task plan, k = the k-th replan)."""

    trajectory: PiecewisePolynomial
    plan_id: int = 0

    def __deepcopy__(self, memo):
        return self  # immutable: a replan makes a new Plan


def _rest_to_rest(times, waypoints) -> PiecewisePolynomial:
    times = np.asarray(times, float)
    Q = np.asarray(waypoints, float).T  # (n, K)
    if Q.shape[1] == 1:
        return PiecewisePolynomial.ZeroOrderHold([times[0], times[0] + 1.0],
                                                 np.hstack([Q, Q]))
    zero = np.zeros(Q.shape[0])
    if Q.shape[1] == 2:
        return PiecewisePolynomial.CubicHermite(times, Q, np.zeros_like(Q))
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, Q, zero, zero)


def _state_at(traj: PiecewisePolynomial, t: float) -> np.ndarray:
    t = float(np.clip(t, traj.start_time(), traj.end_time()))
    q = traj.value(t).ravel()
    if t >= traj.end_time():
        return np.concatenate([q, np.zeros_like(q)])
    return np.concatenate([q, traj.EvalDerivative(t, 1).ravel()])


class TaskPlanner(LeafSystem):
    """Input ports: ``measured_state`` (2n), ``replan_request`` (1).
    Output ports: ``planned_state`` ([q; qdot] now, 2n), ``planned_next_state`` ([q; qdot] one
    control period ahead: what the safety system checks), ``plan_id`` (1), ``plan_complete``
    (1 once the current plan has run to its end, else 0)."""

    def __init__(self, times, waypoints, *, control_period: float = 1e-3,
                 replan_speed: float = 0.5, min_duration: float = 1.0):
        super().__init__()
        waypoints = np.atleast_2d(np.asarray(waypoints, float))
        n = waypoints.shape[1]
        if len(times) != waypoints.shape[0]:
            raise ValueError("TaskPlanner needs one time per waypoint")
        if not replan_speed > 0:
            raise ValueError("TaskPlanner replan_speed must be > 0")
        self._n = n
        self._dt = float(control_period)
        self._goal = waypoints[-1].copy()
        self._replan_speed = float(replan_speed)
        self._min_duration = float(min_duration)
        self._initial = Plan(_rest_to_rest(times, waypoints), 0)

        self.measured_state_input = self.DeclareVectorInputPort("measured_state", 2 * n)
        self.replan_request_input = self.DeclareVectorInputPort("replan_request", 1)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(self._initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._dt, 0.0, self._update)
        deps = {self.abstract_state_ticket(self._plan_index), self.time_ticket()}
        self.planned_state_output = self.DeclareVectorOutputPort(
            "planned_state", 2 * n, self._calc_now, prerequisites_of_calc=deps)
        self.planned_next_state_output = self.DeclareVectorOutputPort(
            "planned_next_state", 2 * n, self._calc_next, prerequisites_of_calc=deps)
        self.plan_id_output = self.DeclareVectorOutputPort(
            "plan_id", 1, self._calc_id,
            prerequisites_of_calc={self.abstract_state_ticket(self._plan_index)})
        self.plan_complete_output = self.DeclareVectorOutputPort(
            "plan_complete", 1, self._calc_complete, prerequisites_of_calc=deps)

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    @property
    def initial_plan(self) -> Plan:
        return self._initial

    def replan(self, t: float, q: np.ndarray, plan_id: int) -> Plan:
        """The rest-to-rest plan from q at time t to the goal."""
        distance = float(np.abs(self._goal - q).max())
        duration = max(self._min_duration, 1.5 * distance / self._replan_speed)
        return Plan(_rest_to_rest([t, t + duration], [q, self._goal]), plan_id)

    def _update(self, context, state):
        plan: Plan = context.get_abstract_state(self._plan_index).get_value()
        request = self.replan_request_input.Eval(context)[0]
        if np.isfinite(request) and request > plan.plan_id:
            x = self.measured_state_input.Eval(context)
            q = x[: self._n]
            if np.isfinite(q).all():
                state.get_mutable_abstract_state(self._plan_index).set_value(
                    self.replan(context.get_time(), q, int(request)))

    def _plan(self, context) -> Plan:
        return context.get_abstract_state(self._plan_index).get_value()

    def _calc_now(self, context, output: BasicVector):
        output.SetFromVector(_state_at(self._plan(context).trajectory, context.get_time()))

    def _calc_next(self, context, output: BasicVector):
        output.SetFromVector(_state_at(self._plan(context).trajectory,
                                       context.get_time() + self._dt))

    def _calc_id(self, context, output: BasicVector):
        output.SetAtIndex(0, self._plan(context).plan_id)

    def _calc_complete(self, context, output: BasicVector):
        done = context.get_time() >= self._plan(context).trajectory.end_time()
        output.SetAtIndex(0, 1.0 if done else 0.0)
