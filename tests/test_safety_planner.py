"""SafetyPlanner alone, driven by fixed input values and stepped by a Simulator.

Each test builds the planner on the finalized planar 3-DoF plant (the ``arm`` fixture), with an
``ActivePlan`` it executes itself, fixes every input port (measured state, obstacles, the
replanner's answer) of its own context and advances tick by tick. A periodic event due exactly
at the end of an AdvanceTo is handled only in the next call, so ticks are taken half a period
apart from the event times: tick k happens at t = k dt and ``Rig.tick()`` advances to
k dt + dt / 2. Every tick checks that ``planner_state`` holds no NaN or inf.

The pure mode transitions are tested in tests/test_mode_machine.py; here the system is: what it
evaluates, the numbers it feeds the machine (look-ahead and measured danger, rest), what it
commands and outputs. Every expected number comes from an independent ``DangerEvaluation``
(its own instance), the plan's own table or trajectory, or a hand computation: the evasive tick
as a per-joint loop written from section II.C, docs/algorithm.md ("The safety planner") and the
formulas in virtual_force.py's docstring, with M from plant.CalcMassMatrix.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial

from drake_safety.core.danger import DangerParams
from drake_safety.core.spheres import SphereSet
from drake_safety.core.virtual_force import VirtualForceParams
from drake_safety.danger_evaluation import DangerEvaluation, DangerReport
from drake_safety.planning.mode_machine import Counters, Mode, ModeParams, ModeState, Pending
from drake_safety.planning.problem import JointLimits, PlanAnswer, PlanStatus, ReplanRequest
from drake_safety.planning.task_plan import ActivePlan
from drake_safety.systems.safety_planner import (
    MAX_PLAN_S,
    PLAN_START_TOLERANCE_RAD,
    STATUS_FIELDS,
    SafetyPlanner,
)

DT = 1e-3
CAP = 4.5
# A narrow danger zone (D_max = 0.15 m) so each test's geometry decides exactly which links see
# a danger: farther than 0.15 m gives DI = 0.
PARAMS = DangerParams(d_min=0.1, d_max=0.15, v_min=-0.2, v_max=1.0, i_max=1.0, threshold=0.3)
FORCES = VirtualForceParams(km=5.0, damping=20.0, extra_damping=0.5, activation=0.3,
                            min_gradient=1e-3, max_acceleration=1000.0)
Q_LO = np.array([-math.pi, -2.6, -2.6])
Q_HI = np.array([math.pi, 2.6, 2.6])
V_LIM = np.array([2.0, 2.0, 2.0])
# Short times so the replan protocol runs in a few dozen ticks.
MODES = ModeParams(threshold=PARAMS.threshold, dt=DT, hold_time=0.02, blocked_time=1.0,
                   replan_timeout=0.03, backoff_initial=0.05, backoff_cap=0.2)
HOLD_TICKS = 20  # hold_time / dt
REST_SPEED = 0.02  # the SafetyPlanner default [rad/s]
NO_DISTANCE_M = 1e3  # min distance reported with no critical point (module docstring)


@pytest.fixture(scope="module")
def reference(arm):
    """An independent evaluation (own instance) for the expected numbers."""
    plant, spheres = arm
    return DangerEvaluation(plant, spheres, PARAMS, CAP)


def _obstacles(centres, radius=0.05, stamp=0.0, regions=None):
    c = np.atleast_2d(np.asarray(centres, float))
    n = c.shape[0]
    return SphereSet(c, np.full(n, radius), np.zeros((n, 3)), np.arange(n), stamp,
                     regions=regions)


FAR = _obstacles([[3.0, 0.0, 3.0]])  # nowhere near the arm: DI = 0 everywhere
# A sphere above link3's middle sphere (0.085 m at q = 0): DI 0.038 at rest at q = 0, 0.37 with
# the arm rising at 0.2 rad/s, 1.67 at rest with q3 = 0.2.
OBSTACLE_A = _obstacles([[1.1, 0.0, 0.2]])
SINGLE_STATE = np.array([0.0, 0.0, 0.0, 0.2, 0.2, 0.2])  # rising towards OBSTACLE_A
DANGER_AT_REST = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])  # DI 1.67 against OBSTACLE_A
SAFE_AT_REST = np.array([-0.3, 0.2, -0.4, 0.0, 0.0, 0.0])  # 0.35 m from OBSTACLE_A: DI 0


def _plan(rows, plan_id=0, t0=0.0) -> ActivePlan:
    """A plan given by its table: row k is [q; qdot] at t0 + k dt."""
    table = np.array(np.atleast_2d(rows), float)
    table.setflags(write=False)
    return ActivePlan(plan_id, t0, DT, table)


def _max_di(reference, x, obstacles) -> float:
    x = np.asarray(x, float)
    return reference.evaluate(x[:3], x[3:], obstacles).max_di


def _expected_summary(reference, x, obstacles, k):
    """[max DI, min distance, DI per obstacle id, region of its worst point] by a row scan."""
    x = np.asarray(x, float)
    r = reference.evaluate(x[:3], x[3:], obstacles)
    di = np.zeros(k)
    region = np.full(k, -1.0)
    for row in range(len(r)):
        i = int(r.obstacle[row])
        if r.di[row] > di[i]:
            di[i], region[i] = r.di[row], float(r.region[row])
    distance = min(float(r.distance.min()), NO_DISTANCE_M) if len(r) else NO_DISTANCE_M
    return r.max_di, distance, di, region


def _assert_summary(actual: dict, expected, rtol=1e-12):
    max_di, distance, di, region = expected
    assert actual["max_danger_index"][0] == pytest.approx(max_di, rel=rtol, abs=1e-15)
    assert actual["min_distance"][0] == pytest.approx(distance, rel=rtol, abs=1e-15)
    np.testing.assert_allclose(actual["obstacle_danger_index"], di, rtol=rtol, atol=1e-15)
    np.testing.assert_array_equal(actual["obstacle_region"], region)


EMPTY_SUMMARY = (0.0, NO_DISTANCE_M, np.zeros(1), np.full(1, -1.0))


class Rig:
    """A SafetyPlanner, its fixed inputs and a Simulator; ``tick(n)`` runs n control ticks."""

    def __init__(self, arm, *, measured, plan=None, obstacles=FAR, modes=MODES, forces=FORCES,
                 q_lower=Q_LO, q_upper=Q_HI, v_limit=V_LIM, **kwargs):
        plant, spheres = arm
        kwargs.setdefault("stale_timeout", 1e9)
        if kwargs["stale_timeout"] is None:  # the SafetyPlanner default
            del kwargs["stale_timeout"]
        self.planner = SafetyPlanner(
            DangerEvaluation(plant, spheres, PARAMS, CAP), forces, modes,
            _plan([measured]) if plan is None else plan, q_lower=q_lower, q_upper=q_upper,
            v_limit=v_limit, **kwargs)
        self.simulator = Simulator(self.planner)
        self.context = self.simulator.get_mutable_context()
        # before any request the replanner's answer is plan 0 (replanner.py)
        self.set(measured_state=measured, obstacles=obstacles,
                 answer=PlanAnswer(0, PlanStatus.OK))
        self.simulator.Initialize()
        self.ticks = 0

    def set(self, **values):
        for name, value in values.items():
            if name == "measured_state":
                value = np.asarray(value, float)
            self.planner.GetInputPort(name).FixValue(self.context, value)

    @property
    def next_tick_time(self) -> float:
        return self.ticks * DT

    @property
    def last_tick_time(self) -> float:
        return (self.ticks - 1) * DT

    def tick(self, n: int = 1):
        for _ in range(n):
            self.ticks += 1
            self.simulator.AdvanceTo((self.ticks - 0.5) * DT)
            assert np.isfinite(self.x).all(), f"NaN or inf in planner_state at tick {self.ticks}"
        return self

    @property
    def x(self):
        return np.array(self.planner.planner_state_output.Eval(self.context), copy=True)

    @property
    def parts(self) -> dict:
        return self.planner.split_state(self.x)

    @property
    def commanded(self):
        return self.parts["commanded_state"]

    @property
    def forces(self):
        return self.parts["virtual_forces"]

    @property
    def mode(self) -> Mode:
        return Mode(int(self.parts["mode"][0]))

    def status(self, name: str) -> float:
        return float(SafetyPlanner.status_field(self.parts["status"], name))

    @property
    def planned_state(self):
        return self.parts["planned_state"]

    @property
    def measured_summary(self) -> dict:
        return SafetyPlanner.split_summary(self.parts["measured_summary"])

    @property
    def planned_summary(self) -> dict:
        return SafetyPlanner.split_summary(self.parts["planned_summary"])

    @property
    def request(self) -> ReplanRequest:
        return self.planner.request_output.Eval(self.context)

    @property
    def report(self) -> DangerReport:
        return self.planner.commanded_report_output.Eval(self.context)

    @property
    def measured_report(self) -> DangerReport:
        return self.planner.measured_report_output.Eval(self.context)


def _plant_context(plant, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return context


def _integrate(q, v, qdd, q_lo=Q_LO, q_hi=Q_HI, v_lim=V_LIM):
    """v + qdd dt within the velocity limits, then q + (v + v') dt / 2 (the trapezoid: q + v dt
    + qdd dt^2 / 2 while no limit acts), clamped joint by joint. Far from the joint limits
    (every state here but the contact test's), the braking curves do not act."""
    n = q.shape[0]
    v_next = np.minimum(np.maximum(v + qdd * DT, -v_lim), v_lim)
    q_next = q + 0.5 * (v + v_next) * DT
    for j in range(n):
        if q_next[j] > q_hi[j]:
            q_next[j] = q_hi[j]
            v_next[j] = min(v_next[j], 0.0)
        elif q_next[j] < q_lo[j]:
            q_next[j] = q_lo[j]
            v_next[j] = max(v_next[j], 0.0)
    return q_next, v_next


def _hand_tick(reference: DangerEvaluation, x, obstacles, forces=FORCES, q_lo=Q_LO,
               q_hi=Q_HI, v_lim=V_LIM):
    """The expected evasive tick from state x, written out joint by joint (section II.C)."""
    x = np.asarray(x, float)
    q, v = x[:3], x[3:]
    report = reference.evaluate(q, v, obstacles)
    M = reference.plant.CalcMassMatrix(_plant_context(reference.plant, q))
    n = q.shape[0]
    F = np.zeros(n)
    cases = []
    for j in range(n):
        plus, minus = [], []
        for di, g in zip(report.di, report.distance_gradient[:, j], strict=True):
            if di <= forces.activation:
                continue
            if g > forces.min_gradient:
                plus.append(di)
            elif g < -forces.min_gradient:
                minus.append(di)
        if not plus and not minus:
            F[j] = -forces.damping * v[j]  # eq (10)
            cases.append(0)
        else:  # eq (7) with one side empty, eq (8) with both, plus the extra damping
            F[j] = forces.km * (max(plus, default=0.0) - max(minus, default=0.0)) \
                - forces.extra_damping * v[j]
            cases.append(2 if plus and minus else 1)
    qdd = np.array([min(max(F[j] / M[j, j], -forces.max_acceleration),
                        forces.max_acceleration) for j in range(n)])
    q_next, v_next = _integrate(q, v, qdd, q_lo, q_hi, v_lim)
    return np.concatenate([q_next, v_next]), F, cases, qdd, report


def _stop_tick(reference, x):
    """The controlled stop: eq (10) damping on every joint; the stop finishes (velocity 0)
    once a joint's speed is below 1e-4 rad/s."""
    x = np.asarray(x, float)
    q, v = x[:3], x[3:]
    M = reference.plant.CalcMassMatrix(_plant_context(reference.plant, q))
    F = -FORCES.damping * v
    qdd = np.clip(F / np.diag(M), -FORCES.max_acceleration, FORCES.max_acceleration)
    q_next, v_next = _integrate(q, v, qdd)
    v_next[np.abs(v_next) < 1e-4] = 0.0
    return np.concatenate([q_next, v_next]), F


def _clamp(x):
    x = np.asarray(x, float)
    return np.r_[np.clip(x[:3], Q_LO, Q_HI), np.clip(x[3:], -V_LIM, V_LIM)]


# ------------------------------------------------------------------------------ (a) nominal

# Three obstacles (ids 0, 1, 2; body regions 3, 7, 5): 0 above link3, 1 below link1, 2 far.
NOMINAL_OBSTACLES = _obstacles([[1.1, 0.0, 0.2], [0.25, 0.0, -0.22], [3.0, 0.0, 3.0]],
                               regions=[3, 7, 5])
# A plan whose rows differ a lot from tick to tick (link3 rising towards obstacle 0), all
# below DI_t; the measured state is elsewhere (link1 sinking towards obstacle 1).
NOMINAL_ROWS = np.array([[0.01, -0.01, 0.02 * k, 0.02, 0.0, 0.05] for k in range(5)])
NOMINAL_MEASURED = np.array([-0.08, 0.0, 0.1, -0.2, 0.0, 0.3])


def test_nominal_follows_the_plan_and_looks_one_step_ahead(arm, reference):
    k_obstacles = 3
    rows, obstacles = NOMINAL_ROWS, NOMINAL_OBSTACLES
    di_rows = [_max_di(reference, r, obstacles) for r in rows]
    assert max(di_rows) < PARAMS.threshold
    assert min(np.diff(di_rows)) > 0.005  # each next state is clearly more dangerous
    rig = Rig(arm, measured=NOMINAL_MEASURED, plan=_plan(rows), obstacles=obstacles,
              num_obstacles=k_obstacles)
    assert rig.x.shape == (sum(SafetyPlanner.state_layout(3, k_obstacles)),)
    measured = _expected_summary(reference, NOMINAL_MEASURED, obstacles, k_obstacles)
    assert measured[2][1] > 0.05 and measured[2][0] > 0  # both obstacles seen at measured
    np.testing.assert_array_equal(measured[3], [3, 7, -1])  # their regions; none far
    for k in range(len(rows) - 1):
        rig.tick()
        assert rig.mode == Mode.NOMINAL
        np.testing.assert_array_equal(rig.commanded, rows[k])
        np.testing.assert_array_equal(rig.planned_state, rows[k])
        np.testing.assert_array_equal(rig.forces, np.zeros(3))
        # the look-ahead: the DI at the plan's NEXT state, not at the current one
        expected = _expected_summary(reference, rows[k + 1], obstacles, k_obstacles)
        _assert_summary(rig.planned_summary, expected)
        now = _expected_summary(reference, rows[k], obstacles, k_obstacles)
        assert abs(expected[0] - now[0]) > 0.005
        assert expected[3][2] == -1 and expected[2][2] == 0  # the far obstacle: no region
        # the report acted on in NOMINAL is the look-ahead one, and so is the status max_di
        np.testing.assert_allclose(rig.report.di,
                                   reference.evaluate(rows[k + 1][:3], rows[k + 1][3:],
                                                      obstacles).di, rtol=1e-12)
        assert rig.status("max_di") == pytest.approx(expected[0], rel=1e-12)
        assert rig.report.time == pytest.approx(k * DT, abs=1e-12)
        assert rig.measured_report.time == pytest.approx(k * DT, abs=1e-12)
        # the measured summary: the DI at the measured state (neither commanded nor planned)
        _assert_summary(rig.measured_summary, measured)
        assert abs(measured[0] - expected[0]) > 0.01 and abs(measured[0] - now[0]) > 0.01
        np.testing.assert_allclose(rig.measured_report.di,
                                   reference.evaluate(NOMINAL_MEASURED[:3],
                                                      NOMINAL_MEASURED[3:], obstacles).di,
                                   rtol=1e-12)
        for name in STATUS_FIELDS:
            if name in ("world_clearance", "self_clearance"):  # no safety step: none computed
                assert rig.status(name) == NO_DISTANCE_M, name
            elif name not in ("max_di", "plan_id", "plan_complete"):
                assert rig.status(name) == 0, name
    assert rig.request.request_id == 0  # no request in NOMINAL
    # the measured summary follows the measured input (and nothing else) tick by tick
    moved = NOMINAL_MEASURED + np.r_[0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    rig.set(measured_state=moved)
    rig.tick()
    _assert_summary(rig.measured_summary,
                    _expected_summary(reference, moved, obstacles, k_obstacles))
    np.testing.assert_array_equal(rig.commanded, rows[-1])


def test_nominal_clamps_the_plan_to_the_limits(arm):
    rows = np.array([[0.0, 3.0, -2.9, 5.0, -0.5, 0.0], [0.1, -2.7, 0.0, 0.0, -2.5, 1.0]])
    rig = Rig(arm, measured=np.zeros(6), plan=_plan(rows))
    for k in range(2):
        rig.tick()
        assert rig.mode == Mode.NOMINAL
        np.testing.assert_array_equal(rig.commanded, _clamp(rows[k]))
        np.testing.assert_array_equal(rig.planned_state, rows[k])  # the plan as it is
    np.testing.assert_array_equal(rig.commanded, [0.1, -2.6, 0.0, 0.0, -2.0, 1.0])


def test_plan_complete_at_the_plans_end(arm):
    q0, q1, duration = np.array([0.1, 0.2, -0.1]), np.array([0.3, 0.0, 0.1]), 0.015
    trajectory = PiecewisePolynomial.CubicHermite([0.0, duration], np.c_[q0, q1],
                                                  np.zeros((3, 2)))
    rig = Rig(arm, measured=np.r_[q0, 0, 0, 0],
              plan=ActivePlan.sample(trajectory, 0, 0.0, DT))
    for k in range(25):
        rig.tick()
        t = k * DT
        assert rig.status("plan_complete") == (1.0 if t >= duration - 1e-9 else 0.0), t
        assert rig.status("plan_id") == 0
        tau = min(t, duration)
        np.testing.assert_allclose(rig.commanded[:3], trajectory.value(tau).ravel(),
                                   rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.commanded, np.r_[q1, 0, 0, 0], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- (b) trigger


def test_trigger_from_the_planned_next_state_alone(arm, reference):
    """Row 4 of the plan is in danger, the measured state is not: the trigger comes on tick 3,
    when row 4 is the plan's next state (one step ahead), and the command restarts from the
    measured state."""
    safe = [np.array([0.0, 0.0, -0.1 + 0.01 * k, 0.0, 0.0, 0.1]) for k in range(4)]
    rows = np.array(safe + [DANGER_AT_REST] * 3)
    assert all(_max_di(reference, r, OBSTACLE_A) < PARAMS.threshold for r in safe)
    assert _max_di(reference, rows[4], OBSTACLE_A) > PARAMS.threshold
    measured = np.array([-0.3, 0.2, -0.4, 0.3, -0.2, 0.1])  # moving, far from the obstacle
    assert _max_di(reference, measured, OBSTACLE_A) == 0.0
    rig = Rig(arm, measured=measured, plan=_plan(rows), obstacles=OBSTACLE_A)
    rig.tick(3)
    assert rig.mode == Mode.NOMINAL
    np.testing.assert_array_equal(rig.commanded, rows[2])
    rig.tick()  # t = 3 dt: next state = row 4
    assert rig.mode == Mode.EVASIVE
    assert rig.status("evasive_onsets") == 1
    _assert_summary(rig.planned_summary, _expected_summary(reference, rows[4], OBSTACLE_A, 1))
    _assert_summary(rig.measured_summary,
                    _expected_summary(reference, measured, OBSTACLE_A, 1))
    # seeded from the MEASURED state (not the plan), then one evasive step: damping only
    expected, F, cases, _, _ = _hand_tick(reference, measured, OBSTACLE_A)
    assert cases == [0, 0, 0]
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, F, rtol=1e-12)
    assert np.abs(rig.commanded[:3] - rows[3][:3]).max() > 0.3
    assert rig.report.time == pytest.approx(3 * DT, abs=1e-12)  # evaluated in this tick
    # the plan stays discarded: the safety trajectory goes on from the commanded state
    for _ in range(3):
        expected, F, _, _, _ = _hand_tick(reference, expected, OBSTACLE_A)
        rig.tick()
        assert rig.mode == Mode.EVASIVE and rig.status("evasive_onsets") == 1
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rig.forces, F, rtol=1e-12)
        _assert_summary(rig.planned_summary, EMPTY_SUMMARY)  # no look-ahead outside NOMINAL
        assert rig.report.time == pytest.approx(rig.last_tick_time, abs=1e-12)


def test_trigger_from_the_measured_state_alone(arm, reference):
    plan_state = SAFE_AT_REST + np.r_[0.0, 0.0, 0.0, 0.1, 0.1, 0.1]
    assert _max_di(reference, plan_state, OBSTACLE_A) == 0.0
    assert _max_di(reference, SINGLE_STATE, OBSTACLE_A) > PARAMS.threshold
    rig = Rig(arm, measured=SAFE_AT_REST, plan=_plan([plan_state]), obstacles=OBSTACLE_A)
    rig.tick(2)
    assert rig.mode == Mode.NOMINAL
    rig.set(measured_state=SINGLE_STATE)
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    assert rig.status("evasive_onsets") == 1
    _assert_summary(rig.measured_summary,
                    _expected_summary(reference, SINGLE_STATE, OBSTACLE_A, 1))
    assert rig.planned_summary["max_danger_index"][0] == 0.0
    # seeded from the measured state, then one evasive step: every joint pushed (eq 7)
    expected, F, cases, _, report = _hand_tick(reference, SINGLE_STATE, OBSTACLE_A)
    assert cases == [1, 1, 1]
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, F, rtol=1e-12)
    np.testing.assert_allclose(rig.report.di, report.di, rtol=1e-12)


def test_danger_at_the_threshold_does_not_trigger(arm, reference):
    """DI exactly DI_t (both at the measured state and at the plan's next state) is no
    trigger: ``DI > DI_t`` discards the plan. The threshold is set to the DI of the state."""
    di = _max_di(reference, SINGLE_STATE, OBSTACLE_A)
    modes = ModeParams(threshold=di, dt=DT, hold_time=0.02)
    rig = Rig(arm, measured=SINGLE_STATE, plan=_plan([SINGLE_STATE]), obstacles=OBSTACLE_A,
              modes=modes)
    rig.tick(3)
    assert rig.mode == Mode.NOMINAL and rig.status("evasive_onsets") == 0
    assert rig.planned_summary["max_danger_index"][0] == di
    assert rig.measured_summary["max_danger_index"][0] == di


# -------------------------------------------------------------- (c) hand-checked evasive ticks

CASES = {
    # a sphere right above link1 (0.062 m): joint 1 pushed (eq 7); joints 2 and 3 do not move
    # link1 and links 2, 3 are beyond D_max: eq (10) damping of their velocities
    "damping": (np.array([0.0, 0.0, 0.0, 0.0, 0.5, -0.4]), _obstacles([[0.15, 0.0, 0.17]]),
                [1, 0, 0]),
    # a sphere above link3, the arm rising: every joint pushed down (eq 7, one direction)
    "single": (SINGLE_STATE, OBSTACLE_A, [1, 1, 1]),
    # spheres above (d = 0.040) and below (d = 0.045) link3: eq (8) on every joint
    "opposing": (np.array([0.0, 0.0, 0.0, 0.05, -0.05, 0.1]),
                 _obstacles([[1.0, 0.0, 0.155], [1.0, 0.0, -0.16]]), [2, 2, 2]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_evasive_ticks_match_the_hand_computation(arm, reference, name):
    measured, obstacles, expected_cases = CASES[name]
    assert _max_di(reference, measured, obstacles) > PARAMS.threshold
    plan = _plan([SAFE_AT_REST])
    rig = Rig(arm, measured=measured, plan=plan, obstacles=obstacles, num_obstacles=2)
    rig.tick()
    assert rig.mode == Mode.EVASIVE

    # tick 0: seeded with the measured state, one step of eqs (7), (8), (10)
    expected, F, cases, qdd, report = _hand_tick(reference, measured, obstacles)
    assert cases == expected_cases
    assert np.all(np.abs(qdd) < FORCES.max_acceleration)  # the hand case is not clamped
    np.testing.assert_allclose(rig.forces, F, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.report.di, report.di, rtol=1e-12)
    assert rig.status("max_di") == pytest.approx(report.max_di, rel=1e-12)
    if name == "damping":
        np.testing.assert_allclose(F[1:], -FORCES.damping * measured[4:], rtol=1e-12)
    elif name == "single":
        assert np.all(F < 0)
        np.testing.assert_allclose(F, -FORCES.km * report.max_di
                                   - FORCES.extra_damping * measured[3:], rtol=1e-12)
    else:
        assert np.all(F < 0)  # the nearer sphere above wins: pushed down
        assert (report.di > FORCES.activation).sum() == 2

    # ticks 1..3: the danger is evaluated at the planner's own commanded state (the measured
    # state input is unchanged and does not drive the step); the hand computation is chained
    for _ in range(3):
        expected, F, _, _, report = _hand_tick(reference, expected, obstacles)
        rig.tick()
        np.testing.assert_allclose(rig.forces, F, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rig.report.di, report.di, rtol=1e-12)
        # the measured summary stays the DI at the measured input
        _assert_summary(rig.measured_summary,
                        _expected_summary(reference, measured, obstacles, 2))


def test_evasion_lowers_the_danger_and_brings_the_arm_to_rest(arm, reference):
    """The arm rising at 0.2 rad/s towards the sphere, tracking the command perfectly: pushed
    until DI < DI_t, then eq (10) brings it to rest short of the sphere."""
    obstacles = OBSTACLE_A
    start = _max_di(reference, SINGLE_STATE, obstacles)
    rig = Rig(arm, measured=SINGLE_STATE, plan=_plan([SAFE_AT_REST]), obstacles=obstacles)
    closest = np.inf
    for _ in range(300):
        rig.tick()
        x = rig.commanded
        rig.set(measured_state=x)  # perfect tracking
        closest = min(closest, reference.evaluate(x[:3], x[3:], obstacles).min_distance)
    final = reference.evaluate(x[:3], x[3:], obstacles)
    assert final.max_di < PARAMS.threshold < start
    assert np.abs(x[3:]).max() < REST_SPEED
    assert closest > 0.05  # no contact: 0.085 m at the start
    assert rig.status("evasive_onsets") == 1
    assert rig.mode in (Mode.EVASIVE, Mode.HOLDING)


def test_commanded_state_respects_the_limits_in_contact(arm, reference):
    """An obstacle overlapping link3 (contact floor, DI ~ 1e4) pushes joint 3 up and joint 1
    down, each already within ``joint_limit_margin_rad`` (0.01 rad) of its limit: the braking
    curves allow them no further (limits are braking curves, not walls: no clamp, no jump),
    the speeds stay within the limits and the accelerations within max_acceleration."""
    th = 2.58
    start = np.array([0.8, 0.0]) + 0.2 * np.array([math.cos(th), math.sin(th)])
    centre = start + 0.05 * np.array([math.sin(th), -math.cos(th)])
    obstacles = _obstacles([[centre[0], 0.0, centre[1]]])
    measured = np.array([0.0, 0.0, th, 0.0, 0.0, 0.0])
    trigger = reference.evaluate(measured[:3], measured[3:], obstacles)
    assert trigger.min_distance < 0 and trigger.max_di > 1e3
    q_lo = np.array([-0.005, -2.6, -2.6])
    q_hi = np.array([math.pi, 2.6, 2.5805])
    v_lim = np.array([0.1, 0.1, 0.1])
    forces = VirtualForceParams(km=5.0, damping=20.0, extra_damping=0.5, activation=0.3,
                                min_gradient=1e-3, max_acceleration=200.0)
    rig = Rig(arm, measured=measured, plan=_plan([[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]]),
              obstacles=obstacles, forces=forces, q_lower=q_lo, q_upper=q_hi, v_limit=v_lim)
    history = [measured]
    for _ in range(60):
        rig.tick()
        x, F = rig.commanded, rig.forces
        assert np.all(x[:3] >= q_lo) and np.all(x[:3] <= q_hi)
        assert np.all(np.abs(x[3:]) <= v_lim)
        assert np.all(np.abs(F) <= forces.km * trigger.max_di * 10)
        assert not int(rig.status("step_flags")) & 8  # never clamped at a limit (CLAMPED)
        history.append(x)
    history = np.array(history)
    dv = np.abs(np.diff(history[:, 3:], axis=0))
    assert dv.max() <= forces.max_acceleration * DT * (1 + 1e-9)  # no velocity jump
    # pushed against the limits: no further than where it started, at rest
    assert history[:, 2].max() <= th + 1e-12 and history[:, 0].min() >= -1e-12
    assert history[-1, 5] == 0.0 and history[-1, 3] == 0.0
    assert int(rig.status("step_flags")) & 1  # the joint braking curves acted (JOINT_BRAKING)
    assert rig.report.min_distance < 0 and rig.status("max_di") > 1e3  # still in contact


def _below_link3_tip(q3, gap=0.09):
    """A sphere 0.09 m below link3's tip (q1 = q2 = 0), where it pushes q3 up."""
    tip = np.array([0.8, 0.0]) + 0.4 * np.array([math.cos(q3), math.sin(q3)])
    below = tip - gap * np.array([-math.sin(q3), math.cos(q3)])
    return _obstacles([[below[0], 0.0, below[1]]], radius=0.03)


def test_a_joint_chased_to_its_limit_brakes_along_the_curve_and_stops_short(arm, reference):
    """An obstacle that follows link3's tip from below (a person chasing the joint) pushes
    joint 3 from 2.0 rad towards its limit 2.3: its commanded speed never exceeds the braking
    curve sqrt(2 a (q_limit - margin - q)) (plus one tick's discretisation), it changes by at
    most a dt per tick, and it comes to rest within 1 mrad of q_limit - margin, never at the
    limit (no clamp)."""
    th = 2.0
    forces = VirtualForceParams(km=50.0, damping=20.0, extra_damping=0.5, activation=0.3,
                                min_gradient=1e-3, max_acceleration=20.0)
    q_hi = np.array([math.pi, 2.6, 2.3])
    margin = 0.01  # ClearanceParams().limit_margin_rad, the SafetyPlanner default
    measured = np.array([0.0, 0.0, th, 0.0, 0.0, 0.0])
    assert reference.evaluate(measured[:3], measured[3:], _below_link3_tip(th)).max_di > 0.3
    rig = Rig(arm, measured=measured, plan=_plan([measured]), obstacles=_below_link3_tip(th),
              forces=forces, q_upper=q_hi)
    a, dt = forces.max_acceleration, DT
    x_prev = measured
    peak = 0.0
    for _ in range(1500):
        rig.tick()
        x = rig.commanded
        rig.set(measured_state=x, obstacles=_below_link3_tip(x[2]))  # tracked, chased
        room = q_hi[2] - margin - x[2]
        assert room >= -a * dt * dt  # the last partial tick of a discrete stop: < a dt^2 / 8
        assert x[5] <= math.sqrt(2 * a * max(room, 0.0)) + a * dt + 1e-9
        assert abs(x[5] - x_prev[5]) <= a * dt * (1 + 1e-9)
        assert not int(rig.status("step_flags")) & 8  # never clamped (CLAMPED)
        peak = max(peak, x[5])
        x_prev = x
    assert peak > 0.5  # it went fast, then braked
    assert abs(x[5]) < 1e-6 and room < 1e-3
    assert rig.status("max_di") > 0.3  # still pushed: the curve, not the danger, stopped it


# --------------------------------------------------------------------------------- (d) faults

MOVING_ROWS = np.array([[0.2 + 0.001 * k, 0.3, -0.1, 0.5, -0.5, 0.3] for k in range(40)])


def test_nan_measured_state_is_a_fault_and_a_controlled_stop(arm, reference):
    rig = Rig(arm, measured=MOVING_ROWS[0], plan=_plan(MOVING_ROWS))
    rig.tick(3)
    assert rig.mode == Mode.NOMINAL
    bad = MOVING_ROWS[3].copy()
    bad[1] = np.nan
    rig.set(measured_state=bad)
    rig.tick()
    assert rig.mode == Mode.FAULT
    assert rig.status("faults") == 1 and rig.status("fault_active") == 1
    assert rig.status("fault_kind") == 4  # FAULT_INVALID_STATE only
    # one eq (10) step from the last command (the measured state is unusable)
    expected, F = _stop_tick(reference, MOVING_ROWS[2])
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, F, rtol=1e-12)
    _assert_summary(rig.measured_summary, EMPTY_SUMMARY)
    # a stop acts on no danger report; the NaN measured state has no critical point
    assert rig.status("max_di") == 0.0
    assert len(rig.report) == 0 and rig.report.max_di == 0.0
    assert len(rig.measured_report) == 0
    # the fault is counted once; the stop brings the command to rest, monotonically
    speeds = []
    for _ in range(10):
        rig.tick(100)
        speeds.append(np.abs(rig.commanded[3:]).max())
    assert rig.mode == Mode.FAULT and rig.status("faults") == 1
    assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
    np.testing.assert_array_equal(rig.commanded[3:], np.zeros(3))


def test_a_nan_measured_state_gives_an_invalid_measured_report(arm):
    rig = Rig(arm, measured=MOVING_ROWS[0], plan=_plan(MOVING_ROWS)).tick(3)
    rig.set(measured_state=np.r_[np.nan, MOVING_ROWS[0][1:]])
    rig.tick()
    assert rig.mode == Mode.FAULT
    report = rig.measured_report
    assert len(report) == 0
    assert report.problems and not report.valid
    assert report.time == pytest.approx(rig.last_tick_time, abs=1e-12)


def test_default_stale_timeout_is_50_ms(arm):
    rig = Rig(arm, measured=np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0]),
              obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=0.0), stale_timeout=None)
    rig.tick(51)  # ticks at 0 .. 0.050 s: the data is at most 50 ms old
    assert rig.mode == Mode.NOMINAL and rig.status("faults") == 0
    rig.tick()  # t = 0.051 s
    assert rig.mode == Mode.FAULT and rig.status("faults") == 1


def test_a_plan_with_a_non_finite_state_is_a_fault_and_never_emitted(arm):
    """Row 1 of the (initial, unchecked) plan is NaN: on tick 0 it is the plan's next state,
    whose evaluation is invalid: a fault, the stop seeded at the measured state (at rest: it
    stays). Then the inputs are valid (the evasive logic evaluates the commanded state): back
    to EVASIVE. ``planner_state`` never holds NaN: the planned state keeps its last finite value
    (row 0) while the plan's state is NaN."""
    rows = np.array([SAFE_AT_REST + np.r_[0.0, 0.0, 0.1, 0.0, 0.0, 0.0], np.full(6, np.nan)])
    rig = Rig(arm, measured=SAFE_AT_REST, plan=_plan(rows), obstacles=OBSTACLE_A)
    rig.tick()  # Rig.tick checks that planner_state is finite
    assert rig.mode == Mode.FAULT
    assert rig.status("faults") == 1 and rig.status("fault_active") == 1
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)
    np.testing.assert_array_equal(rig.planned_state, rows[0])
    _assert_summary(rig.planned_summary, EMPTY_SUMMARY)
    for _ in range(5):
        rig.tick()
        assert rig.mode == Mode.EVASIVE
        assert rig.status("faults") == 1 and rig.status("fault_active") == 0
        assert rig.status("plan_complete") == 1
        np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)
        np.testing.assert_array_equal(rig.forces, np.zeros(3))
        np.testing.assert_array_equal(rig.planned_state, rows[0])


def _stale(rig):
    return _obstacles([[3.0, 0.0, 3.0]], stamp=rig.next_tick_time - 0.5)


def _invalid(rig):
    return SphereSet([[1.0, 0.0, np.nan]], [0.05], [[0.0, 0.0, 0.0]], [0],
                     rig.next_tick_time, validate=False)


def _negative_radius(rig):
    return SphereSet([[1.0, 0.0, 0.3]], [-0.1], [[0.0, 0.0, 0.0]], [0], rig.next_tick_time,
                     validate=False)


@pytest.mark.parametrize("bad", [_stale, _invalid, _negative_radius])
def test_fault_from_nominal_stops_from_the_measured_state(arm, reference, bad):
    """The measured state lags the plan (it differs from the last command): the stop starts at
    the measured state (SEED_AND_STOP), not at the last planned command."""
    measured = np.array([0.15, 0.35, -0.05, 0.2, -0.1, 0.4])
    rig = Rig(arm, measured=measured, plan=_plan(MOVING_ROWS), stale_timeout=0.01)
    rig.tick(5)
    assert rig.mode == Mode.NOMINAL
    np.testing.assert_array_equal(rig.commanded, MOVING_ROWS[4])
    obstacles = bad(rig)
    rig.set(obstacles=obstacles)
    rig.tick()
    assert rig.mode == Mode.FAULT
    assert rig.status("faults") == 1 and rig.status("fault_active") == 1
    # fault_kind: 1 stale perception, 2 invalid perception; the stamp the tick used
    assert rig.status("fault_kind") == (1 if bad is _stale else 2)
    assert rig.status("perception_stamp") == obstacles.stamp
    expected, F = _stop_tick(reference, measured)
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, F, rtol=1e-12)
    from_command, _ = _stop_tick(reference, MOVING_ROWS[4])
    assert np.abs(expected - from_command).max() > 0.05
    # then the stop goes on from the commanded state; one fault, however long it lasts
    for _ in range(3):
        expected, F = _stop_tick(reference, expected)
        rig.tick()
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    rig.tick(20)
    assert rig.mode == Mode.FAULT and rig.status("faults") == 1


def test_stale_perception_is_a_fault_then_fresh_data_recovers(arm, reference):
    measured = np.array([0.2, 0.3, -0.1, 0.1, 0.0, -0.1])
    rig = Rig(arm, measured=measured, obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=0.0),
              stale_timeout=0.01)
    rig.tick(11)  # ticks at 0 .. 0.010 s: the data is at most 10 ms old
    assert rig.mode == Mode.NOMINAL and rig.status("faults") == 0
    assert rig.status("fault_kind") == 0
    rig.tick()  # t = 0.011 s: 11 ms > 10 ms
    assert rig.mode == Mode.FAULT
    assert rig.status("faults") == 1 and rig.status("fault_active") == 1
    expected, _ = _stop_tick(reference, measured)
    for _ in range(5):
        expected, _ = _stop_tick(reference, expected)
    rig.tick(5)
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    assert rig.mode == Mode.FAULT and rig.status("faults") == 1
    # fresh data: the fault clears and the arm goes on through the evasive logic (FAR: eq 10
    # damping from the commanded state)
    fresh = _obstacles([[3.0, 0.0, 3.0]], stamp=rig.next_tick_time)
    rig.set(obstacles=fresh)
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    assert rig.status("fault_active") == 0 and rig.status("faults") == 1
    expected, F, cases, _, _ = _hand_tick(reference, expected, fresh)
    assert cases == [0, 0, 0]
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    # a second episode is counted again
    rig.set(obstacles=_invalid(rig))
    rig.tick()
    assert rig.mode == Mode.FAULT and rig.status("faults") == 2


def test_recovery_from_a_nan_measured_state_with_no_obstacles(arm, reference):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, obstacles=SphereSet.empty()).tick()
    rig.set(measured_state=np.r_[np.nan, measured[1:]])
    rig.tick()
    assert rig.mode == Mode.FAULT
    rig.set(measured_state=measured)
    rig.tick()  # fault cleared -> EVASIVE: nothing to push against
    assert rig.mode == Mode.EVASIVE and rig.status("fault_active") == 0
    np.testing.assert_allclose(rig.commanded, measured, atol=1e-12)
    _assert_summary(rig.measured_summary, EMPTY_SUMMARY)


@pytest.mark.parametrize("bad", ["nan_velocity", "inf_position"])
def test_non_finite_measured_states_are_faults(arm, bad):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured).tick()
    value = (np.r_[measured[:4], np.nan, 0.0] if bad == "nan_velocity"
             else np.r_[np.inf, measured[1:]])
    rig.set(measured_state=value)
    rig.tick(3)
    assert rig.mode == Mode.FAULT and rig.status("faults") == 1


# -------------------------------------------------------------------- (e) the replan protocol


def _evade_from_the_plan(arm, **kwargs):
    """The plan (held at a state in danger) triggers on tick 0; the arm, at rest far from the
    obstacle, is seeded there and stays: calm from tick 1 on."""
    rig = Rig(arm, measured=SAFE_AT_REST, plan=_plan([DANGER_AT_REST]), obstacles=OBSTACLE_A,
              **kwargs)
    rig.tick()
    assert rig.mode == Mode.EVASIVE and rig.status("evasive_onsets") == 1
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)
    return rig


def _request_after_hold(rig, modes=MODES):
    """Ticks through hold_time of calm; returns the request made then."""
    for _ in range(HOLD_TICKS - 1):
        rig.tick()
        assert rig.request.request_id == 0 and rig.status("awaiting_plan") == 0
    rig.tick()
    request = rig.request
    assert request.request_id == 1
    assert rig.status("replan_requests") == 1 and rig.status("awaiting_plan") == 1
    return request


def test_calm_requests_a_replan_and_adopts_the_answer(arm, reference):
    rig = _evade_from_the_plan(arm)
    # the arm settles a little off the command (at rest): the request starts at the COMMANDED
    # configuration, the one the safety trajectory holds
    rig.set(measured_state=SAFE_AT_REST + np.r_[0.004, -0.003, 0.002, 0.0, 0.0, 0.0])
    request = _request_after_hold(rig)
    t_request = rig.last_tick_time
    assert t_request == pytest.approx(HOLD_TICKS * DT)
    assert request.time == pytest.approx(t_request)
    assert request.deadline == pytest.approx(t_request + MODES.replan_timeout)
    np.testing.assert_array_equal(request.q_start, rig.commanded[:3])
    np.testing.assert_array_equal(request.q_start, SAFE_AT_REST[:3])
    np.testing.assert_array_equal(request.obstacles.p_WC, OBSTACLE_A.p_WC)
    np.testing.assert_array_equal(request.obstacles.radii, OBSTACLE_A.radii)
    assert request.obstacles.stamp == OBSTACLE_A.stamp
    assert rig.mode == Mode.EVASIVE
    # the mode machine's state, as output and as read from the context
    modes = rig.planner.mode_state_output.Eval(rig.context)
    assert modes.mode == Mode.EVASIVE
    assert modes.pending == Pending(1, request.time, request.deadline)
    assert modes.counters == Counters(replan_requests=1, evasive_onsets=1)
    assert rig.planner.mode_state(rig.context) == modes
    # no answer yet (the answer input still carries plan 0): keep waiting, no new request
    rig.tick(5)
    assert rig.request.request_id == 1 and rig.mode == Mode.EVASIVE
    assert rig.status("awaiting_plan") == 1

    # the answer: a rest-to-rest move away from the obstacle
    q0, q1, duration = SAFE_AT_REST[:3], SAFE_AT_REST[:3] + [0.02, -0.015, 0.025], 0.03
    trajectory = PiecewisePolynomial.CubicHermite([0.0, duration], np.c_[q0, q1],
                                                  np.zeros((3, 2)))
    velocity = trajectory.derivative(1)
    assert np.abs(velocity.vector_values(np.linspace(0, duration, 31))).max() < V_LIM.min()
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick()
    t_adopt = rig.last_tick_time
    assert rig.mode == Mode.NOMINAL
    assert rig.status("plan_id") == 1 and rig.status("replans_executed") == 1
    assert rig.status("awaiting_plan") == 0 and rig.status("goal_unreachable") == 0
    assert rig.status("plan_complete") == 0
    np.testing.assert_allclose(rig.commanded, np.r_[q0, 0, 0, 0], rtol=0, atol=1e-12)
    # the commanded state follows the new trajectory from the adoption time
    for k in range(1, 36):
        rig.tick()
        tau = rig.last_tick_time - t_adopt
        assert tau == pytest.approx(k * DT)
        expected = np.r_[trajectory.value(min(tau, duration)).ravel(),
                         velocity.value(min(tau, duration)).ravel()]
        if tau >= duration - 1e-9:
            expected[3:] = 0.0  # at rest at the end
        assert rig.mode == Mode.NOMINAL
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rig.planned_state, expected, rtol=0, atol=1e-12)
        assert rig.status("plan_complete") == (1.0 if tau >= duration - 1e-9 else 0.0)
        # the look-ahead on the new plan: its state one tick later
        tau_next = min(tau + DT, duration)
        nxt = np.r_[trajectory.value(tau_next).ravel(),
                    velocity.value(tau_next).ravel() * (tau_next < duration - 1e-9)]
        assert rig.planned_summary["max_danger_index"][0] == pytest.approx(
            _max_di(reference, nxt, OBSTACLE_A), rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(rig.commanded, np.r_[q1, 0, 0, 0], rtol=0, atol=1e-12)
    assert rig.request.request_id == 1 and rig.status("replan_requests") == 1


def test_no_safe_path_holds_and_backs_off(arm):
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    rig.set(answer=PlanAnswer(1, PlanStatus.NO_SAFE_PATH, reason="blocked"))
    rig.tick()
    t_refused = rig.last_tick_time
    assert rig.mode == Mode.HOLDING
    assert rig.status("goal_unreachable") == 1 and rig.status("replans_rejected") == 1
    assert rig.status("awaiting_plan") == 0 and rig.status("replans_executed") == 0
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)  # still holding at rest
    # calm all along: the second request waits for the back-off, not only the hold time
    backoff_ticks = round(MODES.backoff_initial / DT)
    assert backoff_ticks > HOLD_TICKS
    for _ in range(backoff_ticks - 1):
        rig.tick()
        assert rig.request.request_id == 1, rig.last_tick_time
        assert rig.mode == Mode.HOLDING
    rig.tick()
    request = rig.request
    assert request.request_id == 2
    assert request.time == pytest.approx(t_refused + MODES.backoff_initial)
    assert request.deadline == pytest.approx(request.time + MODES.replan_timeout)
    assert rig.status("replan_requests") == 2 and rig.status("awaiting_plan") == 1
    assert rig.status("replans_rejected") == 1 and rig.status("goal_unreachable") == 1
    # the stale answer (id 1) is not taken for request 2
    rig.tick(3)
    assert rig.mode == Mode.HOLDING and rig.status("replans_rejected") == 1


@pytest.mark.parametrize("bad", ["missing", "two_joints", "nan", "nan_later", "elsewhere",
                                 "moving", "endless"])
def test_an_ok_answer_that_cannot_be_executed_is_refused(arm, bad):
    """An OK answer without a usable trajectory (none, the wrong number of joints, NaN, not
    starting at rest where the arm holds, endless) is taken as "no safe path": the arm holds
    and retries, the tick never raises."""
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    q0 = SAFE_AT_REST[:3]
    if bad == "missing":
        trajectory = None
    elif bad == "two_joints":
        trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[q0[:2], q0[:2]],
                                                      np.zeros((2, 2)))
    elif bad == "nan":
        trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[q0, q0 * np.nan],
                                                      np.zeros((3, 2)))
    elif bad == "nan_later":  # starts finite and at rest: only the table check refuses it
        trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1, 0.2],
                                                      np.c_[q0, q0, q0 * np.nan],
                                                      np.zeros((3, 3)))
    elif bad == "elsewhere":  # starts 0.05 rad from where the arm holds
        trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[q0 + 0.05, q0],
                                                      np.zeros((3, 2)))
    elif bad == "moving":  # starts where it holds, but at 0.5 rad/s
        trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[q0, q0 + 0.05],
                                                      np.c_[np.full(3, 0.5), np.zeros(3)])
    else:  # a second longer than any plan may be
        trajectory = PiecewisePolynomial.CubicHermite([0.0, MAX_PLAN_S + 1.0], np.c_[q0, q0],
                                                      np.zeros((3, 2)))
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick()
    assert rig.mode == Mode.HOLDING
    assert rig.status("replans_rejected") == 1 and rig.status("replans_executed") == 0
    assert rig.status("plan_id") == 0 and rig.status("goal_unreachable") == 1
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)


def test_unanswered_request_times_out(arm):
    rig = _evade_from_the_plan(arm)
    request = _request_after_hold(rig)
    deadline_ticks = round((request.deadline - rig.last_tick_time) / DT)
    for _ in range(deadline_ticks):  # up to and including the deadline: still waiting
        rig.tick()
        assert rig.status("replans_timed_out") == 0 and rig.mode == Mode.EVASIVE
        assert rig.status("awaiting_plan") == 1
    assert rig.last_tick_time == pytest.approx(request.deadline)
    rig.tick()  # the first tick after the deadline
    assert rig.status("replans_timed_out") == 1
    assert rig.mode == Mode.HOLDING and rig.status("goal_unreachable") == 1
    assert rig.status("awaiting_plan") == 0
    # a late OK answer for the timed-out request is not adopted
    trajectory = PiecewisePolynomial.CubicHermite(
        [0.0, 0.02], np.c_[SAFE_AT_REST[:3], SAFE_AT_REST[:3] + 0.01], np.zeros((3, 2)))
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick(5)
    assert rig.mode == Mode.HOLDING and rig.status("plan_id") == 0


def test_a_timed_out_answer_counts_as_timed_out(arm):
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    rig.set(answer=PlanAnswer(1, PlanStatus.TIMED_OUT, reason="planner budget"))
    rig.tick()
    assert rig.mode == Mode.HOLDING and rig.status("goal_unreachable") == 1
    assert rig.status("replans_timed_out") == 1 and rig.status("replans_rejected") == 0
    assert rig.status("awaiting_plan") == 0


@pytest.mark.parametrize("speed", [2 * REST_SPEED, REST_SPEED], ids=["twice", "exactly"])
def test_no_request_while_the_measured_arm_moves(arm, speed):
    """``at_rest`` needs the measured speed too, below the rest speed: the command holds still,
    the arm does not (at the rest speed exactly is not below it)."""
    rig = _evade_from_the_plan(arm)
    rig.set(measured_state=SAFE_AT_REST + np.r_[0, 0, 0, 0, 0, speed])
    rig.tick(3 * HOLD_TICKS)
    assert rig.request.request_id == 0 and rig.mode == Mode.EVASIVE
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)
    rig.set(measured_state=SAFE_AT_REST)
    _request_after_hold(rig)


def test_the_request_waits_for_the_commanded_state_to_come_to_rest(arm, reference):
    """``at_rest`` needs the commanded speed too: seeded moving (joint 1 at 0.05 rad/s), the
    command decays by eq (10) while the measured arm stops at once; calm starts only at the
    tick after the command is below the rest speed. The adoption tick has no virtual forces and
    reports the danger at the commanded state it evaluated."""
    moving = SAFE_AT_REST + np.r_[0.0, 0.0, 0.0, 0.05, 0.0, 0.0]
    rig = Rig(arm, measured=moving, plan=_plan([DANGER_AT_REST]), obstacles=OBSTACLE_A)
    rig.tick()  # the trigger: seeded at the moving measured state, one step
    assert rig.mode == Mode.EVASIVE
    expected, _, cases, _, _ = _hand_tick(reference, moving, OBSTACLE_A)
    assert cases == [0, 0, 0]
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    rig.set(measured_state=SAFE_AT_REST)
    # the hand chain: the command after the trigger tick and each later one
    chain = [expected]
    while np.abs(chain[-1][3:]).max() >= REST_SPEED:
        chain.append(_hand_tick(reference, chain[-1], OBSTACLE_A)[0])
    m = len(chain) - 1  # chain[m]: the first command below the rest speed
    assert m > 2 * HOLD_TICKS  # the measured arm alone would have been calm long before
    # tick i (the trigger is tick 1) starts from chain[i - 2]: calm from tick m + 2 on
    request_tick = m + 2 + HOLD_TICKS - 1
    for i in range(2, request_tick + 1):
        expected, F, _, _, _ = _hand_tick(reference, expected, OBSTACLE_A)
        rig.tick()
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        assert rig.request.request_id == (1 if i == request_tick else 0), i
    assert F[0] < 0  # the command still moves: eq (10) acts on joint 1
    np.testing.assert_allclose(rig.forces, F, rtol=1e-9)
    q0 = rig.request.q_start
    np.testing.assert_allclose(q0, expected[:3], rtol=0, atol=1e-12)
    trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.02], np.c_[q0, q0 + 0.01],
                                                  np.zeros((3, 2)))
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick()
    assert rig.mode == Mode.NOMINAL and rig.status("plan_id") == 1
    np.testing.assert_array_equal(rig.forces, np.zeros(3))
    np.testing.assert_allclose(rig.commanded, np.r_[q0, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)
    evaluated = reference.evaluate(expected[:3], expected[3:], OBSTACLE_A)
    assert len(rig.report) == len(evaluated) > 0
    np.testing.assert_allclose(rig.report.distance, evaluated.distance, rtol=1e-9)
    assert rig.report.time == pytest.approx(rig.last_tick_time, abs=1e-12)
    assert rig.status("max_di") == pytest.approx(evaluated.max_di, abs=1e-15)


@pytest.mark.parametrize("above", [False, True], ids=["at-rest-speed", "ulp-above"])
def test_a_command_at_exactly_the_rest_speed_is_not_at_rest(arm, reference, above):
    """The measured arm is at rest in danger (the blocked case) while the command is pushed at
    its velocity limit (0.05 rad/s on some joint). With the rest speed equal to that limit the
    command is not below it: not at rest, the blocked clock does not run; with a rest speed one
    ulp above the limit it is at rest: HOLDING after blocked_time (20 ticks)."""
    v_lim = np.full(3, 0.05)
    rest_speed = np.nextafter(0.05, 1.0) if above else 0.05
    modes = dataclasses.replace(MODES, blocked_time=0.02)
    rig = Rig(arm, measured=DANGER_AT_REST, plan=_plan([DANGER_AT_REST]), obstacles=OBSTACLE_A,
              modes=modes, v_limit=v_lim, rest_speed=rest_speed)
    rig.tick()  # the trigger
    expected = _hand_tick(reference, DANGER_AT_REST, OBSTACLE_A, v_lim=v_lim)[0]
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    for i in range(2, 22):  # tick i starts from the command after tick i - 1
        assert np.abs(expected[3:]).max() == 0.05  # at the limit
        expected = _hand_tick(reference, expected, OBSTACLE_A, v_lim=v_lim)[0]
        rig.tick()
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        if i < 21 or not above:
            assert rig.mode == Mode.EVASIVE, i
    assert rig.mode == (Mode.HOLDING if above else Mode.EVASIVE)
    assert rig.status("goal_unreachable") == (1 if above else 0)


def test_danger_at_the_commanded_state_alone_cancels_the_request(arm, reference):
    """``acting_di`` takes the commanded state too: while a request is pending, a sphere appears
    next to the commanded configuration (at rest) while the measured arm, lagging elsewhere, is
    far from it: the request is cancelled and the command evades."""
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)
    lagging = np.array([0.5, -0.3, 0.6, 0.0, 0.0, 0.0])
    near = _obstacles([[1.0, 0.0, -0.1]])
    assert _max_di(reference, SAFE_AT_REST, near) > PARAMS.threshold
    assert _max_di(reference, lagging, near) == 0.0
    rig.set(measured_state=lagging, obstacles=near)
    rig.tick()
    assert rig.mode == Mode.EVASIVE and rig.status("awaiting_plan") == 0
    assert rig.status("replan_requests") == 1 and rig.status("replans_rejected") == 0
    assert rig.status("replans_timed_out") == 0
    expected, F, _, _, _ = _hand_tick(reference, SAFE_AT_REST, near)
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, F, rtol=1e-9)


def test_with_no_sphere_perceived_the_plan_runs_and_calm_asks(arm):
    """No sphere at all: no critical point, so no danger (DI 0): NOMINAL follows the plan; in
    EVASIVE (entered while a sphere was there) calm asks for a replan after hold_time."""
    rig = Rig(arm, measured=MOVING_ROWS[0], plan=_plan(MOVING_ROWS), obstacles=SphereSet.empty())
    for k in range(5):
        rig.tick()
        assert rig.mode == Mode.NOMINAL and rig.status("evasive_onsets") == 0
        np.testing.assert_array_equal(rig.commanded, MOVING_ROWS[k])
        _assert_summary(rig.planned_summary, EMPTY_SUMMARY)
    rig = _evade_from_the_plan(arm)
    rig.set(obstacles=SphereSet.empty())
    _request_after_hold(rig)
    assert rig.mode == Mode.EVASIVE


def test_danger_at_the_measured_state_keeps_evading_and_blocks(arm, reference):
    """``acting_di`` takes the measured state too: the commanded state is safe at rest but the
    measured one (at rest) is in danger, so no replan; at rest in danger for blocked_time the
    goal is reported unreachable (HOLDING)."""
    modes = ModeParams(threshold=PARAMS.threshold, dt=DT, hold_time=0.02, blocked_time=0.03,
                       replan_timeout=0.03, backoff_initial=0.05, backoff_cap=0.2)
    rig = _evade_from_the_plan(arm, modes=modes)
    assert _max_di(reference, DANGER_AT_REST, OBSTACLE_A) > PARAMS.threshold
    rig.set(measured_state=DANGER_AT_REST)
    blocked_ticks = round(modes.blocked_time / DT)
    rig.tick(blocked_ticks - 1)
    assert rig.mode == Mode.EVASIVE and rig.request.request_id == 0
    rig.tick()
    assert rig.mode == Mode.HOLDING and rig.status("goal_unreachable") == 1
    rig.tick(3 * HOLD_TICKS)
    assert rig.request.request_id == 0
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)  # nothing to push: at rest
    # the measured danger passes: a request after the hold time
    rig.set(measured_state=SAFE_AT_REST)
    _request_after_hold(rig)


def test_a_fault_drops_the_pending_request(arm):
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    rig.set(obstacles=_invalid(rig))
    rig.tick()
    assert rig.mode == Mode.FAULT and rig.status("awaiting_plan") == 0
    rig.set(obstacles=OBSTACLE_A)
    rig.tick()
    assert rig.mode == Mode.EVASIVE and rig.status("faults") == 1
    # an OK answer to the dropped request is not adopted
    trajectory = PiecewisePolynomial.CubicHermite(
        [0.0, 0.02], np.c_[SAFE_AT_REST[:3], SAFE_AT_REST[:3] + 0.01], np.zeros((3, 2)))
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick(5)
    assert rig.mode == Mode.EVASIVE and rig.status("plan_id") == 0


# ---------------------------------------------------------------------------- (f) disabled


def test_disabled_passes_the_plan_through_danger(arm, reference):
    rows = np.array([[0.0, 0.0, 0.1 + 0.01 * k, 0.2, 0.2, 0.2] for k in range(6)])
    assert all(_max_di(reference, r, OBSTACLE_A) > PARAMS.threshold for r in rows)
    assert _max_di(reference, SINGLE_STATE, OBSTACLE_A) > PARAMS.threshold
    rig = Rig(arm, measured=SINGLE_STATE, plan=_plan(rows), obstacles=OBSTACLE_A,
              enabled=False)
    for k in range(len(rows) - 1):
        rig.tick()
        assert rig.mode == Mode.NOMINAL
        np.testing.assert_array_equal(rig.commanded, rows[k])
        np.testing.assert_array_equal(rig.forces, np.zeros(3))
        assert rig.status("evasive_onsets") == 0 and rig.status("faults") == 0
        # the danger is still reported: at the measured state and at the plan's next state
        _assert_summary(rig.measured_summary,
                        _expected_summary(reference, SINGLE_STATE, OBSTACLE_A, 1))
        _assert_summary(rig.planned_summary,
                        _expected_summary(reference, rows[k + 1], OBSTACLE_A, 1))
        assert rig.status("max_di") == pytest.approx(_max_di(reference, rows[k + 1],
                                                             OBSTACLE_A), rel=1e-12)
    assert rig.request.request_id == 0


# ------------------------------------------------------------------------- (g) initialization


def test_initial_summaries_report_no_region(arm):
    rig = Rig(arm, measured=SAFE_AT_REST, num_obstacles=2)  # Initialize only, no tick
    for summary in (rig.measured_summary, rig.planned_summary):
        _assert_summary(summary, (0.0, NO_DISTANCE_M, np.zeros(2), np.full(2, -1.0)))


def test_reports_and_mode_state_before_the_first_tick(arm, reference):
    """Before any tick: both reports are empty (no critical point, valid, at t = 0, naming the
    arm's links) and the mode machine is in its initial state."""
    rig = Rig(arm, measured=SAFE_AT_REST, obstacles=OBSTACLE_A)
    for report in (rig.report, rig.measured_report):
        assert isinstance(report, DangerReport)
        assert len(report) == 0 and report.max_di == 0.0
        assert report.time == 0.0 and report.problems == ()
        assert report.link_names == tuple(reference.link_names) and len(report.link_names) == 3
        assert report.distance_gradient.shape == (0, 3)
    assert rig.planner.mode_state(rig.context) == ModeState()
    assert rig.planner.mode_state_output.Eval(rig.context) == ModeState()


def test_initial_command_without_a_measured_state_is_within_the_limits(arm):
    q_lower = np.array([0.1, -2.6, -2.6])
    plan_state = np.array([0.5, 0.3, 0.2, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=np.full(6, np.nan), plan=_plan([plan_state]), q_lower=q_lower)
    x = rig.commanded  # after Initialize, before the first tick
    assert np.all(x[:3] >= q_lower) and np.all(x[:3] <= Q_HI)


def test_initial_state(arm):
    """Before the first tick: commanded = the measured state (clamped), planned = the plan's
    first state, mode NOMINAL, status zero."""
    measured = np.array([0.1, 2.9, -0.2, 0.0, 3.0, 0.0])
    rig = Rig(arm, measured=measured, plan=_plan(MOVING_ROWS))
    np.testing.assert_array_equal(rig.commanded, _clamp(measured))
    np.testing.assert_array_equal(rig.planned_state, MOVING_ROWS[0])
    assert rig.mode == Mode.NOMINAL
    np.testing.assert_array_equal(rig.parts["status"], np.zeros(len(STATUS_FIELDS)))
    assert rig.request.request_id == 0


# --------------------------------------------------------------------------- (h) validation


def _build(arm, **overrides):
    plant, spheres = arm
    kwargs = dict(q_lower=Q_LO, q_upper=Q_HI, v_limit=V_LIM)
    plan = overrides.pop("plan", _plan([np.zeros(6)]))
    kwargs.update(overrides)
    return SafetyPlanner(DangerEvaluation(plant, spheres, PARAMS, CAP), FORCES, MODES, plan,
                         **kwargs)


@pytest.mark.parametrize("overrides, match", [
    (dict(q_lower=Q_LO[:2]), "^SafetyPlanner q_lower must have 3 entries"),
    (dict(q_upper=np.r_[Q_HI, 1.0]), "^SafetyPlanner q_upper must have 3 entries"),
    (dict(v_limit=[1.0, 1.0]), "^SafetyPlanner v_limit must have 3 entries"),
    (dict(v_limit=[1.0, 0.0, 1.0]), "^SafetyPlanner v_limit must be finite and > 0$"),
    (dict(v_limit=[1.0, -1.0, 1.0]), "^SafetyPlanner v_limit must be finite and > 0$"),
    (dict(v_limit=[1.0, np.inf, 1.0]), "^SafetyPlanner v_limit must be finite and > 0$"),
    (dict(q_lower=Q_HI, q_upper=Q_LO), "^SafetyPlanner q_lower must be <= q_upper$"),
    (dict(rest_speed=0.0), "^SafetyPlanner rest_speed and stale_timeout must be > 0$"),
    (dict(stale_timeout=-1.0), "^SafetyPlanner rest_speed and stale_timeout must be > 0$"),
    (dict(stale_timeout=0.0), "^SafetyPlanner rest_speed and stale_timeout must be > 0$"),
    (dict(plan=_plan([np.zeros(4)])), "^SafetyPlanner initial plan must have 6 columns$"),
    (dict(plan=_plan([np.zeros(7), np.zeros(7)])),
     "^SafetyPlanner initial plan must have 6 columns$"),
])
def test_constructor_validation(arm, overrides, match):
    with pytest.raises(ValueError, match=match):
        _build(arm, **overrides)


def test_a_safety_step_with_other_limits_is_refused(arm):
    """The step the planner calls must keep within the planner's own limits."""
    from drake_safety.bodies.fixed_bodies import FixedBodies
    from drake_safety.safety_step import ClearanceParams, SafetyStep

    plant, spheres = arm
    evaluation = DangerEvaluation(plant, spheres, PARAMS, CAP)
    other = SafetyStep(evaluation, FORCES, ClearanceParams(), FixedBodies.empty(),
                       q_lower=Q_LO, q_upper=Q_HI, v_limit=V_LIM / 2, dt=DT)
    with pytest.raises(ValueError, match="limits must be the planner's"):
        SafetyPlanner(evaluation, FORCES, MODES, _plan([SAFE_AT_REST]), q_lower=Q_LO,
                      q_upper=Q_HI, v_limit=V_LIM, step=other)


def test_constructor_accepts_valid_arguments(arm):
    planner = _build(arm, num_obstacles=2)
    assert planner.num_joints == 3
    assert planner.planner_state_output.size() == sum(SafetyPlanner.state_layout(3, 2))


def test_a_locked_joint_is_accepted_and_held(arm):
    """q_lower == q_upper (joint 1 locked at 0.1): valid; the command holds it there."""
    q_lower, q_upper = np.r_[0.1, Q_LO[1:]], np.r_[0.1, Q_HI[1:]]
    rows = np.array([[0.3, 0.2, -0.1, 0.5, 0.0, 0.0], [-0.2, 0.2, -0.1, -0.5, 0.0, 0.0]])
    rig = Rig(arm, measured=rows[0], plan=_plan(rows), q_lower=q_lower, q_upper=q_upper)
    for k in range(2):
        rig.tick()
        assert rig.mode == Mode.NOMINAL
        np.testing.assert_array_equal(rig.commanded, np.r_[0.1, rows[k][1:]])


def test_ports_have_the_documented_names_and_values(arm):
    planner = _build(arm)
    inputs = {"measured_state": planner.measured_state_input, "obstacles": planner.obstacles_input,
              "answer": planner.answer_input}
    for name, port in inputs.items():
        assert planner.GetInputPort(name).get_index() == port.get_index(), name
    assert planner.measured_state_input.size() == 6
    obstacles = planner.obstacles_input.Allocate().get_value()
    assert isinstance(obstacles, SphereSet) and len(obstacles) == 0
    answer = planner.answer_input.Allocate().get_value()  # the answer before any request
    assert isinstance(answer, PlanAnswer)
    assert answer.request_id == 0 and answer.status == PlanStatus.OK
    outputs = {"planner_state": planner.planner_state_output,
               "request": planner.request_output,
               "commanded_report": planner.commanded_report_output,
               "measured_report": planner.measured_report_output,
               "mode_state": planner.mode_state_output}
    assert planner.num_output_ports() == len(outputs)
    for name, port in outputs.items():
        assert planner.GetOutputPort(name).get_index() == port.get_index(), name
    request = planner.request_output.Allocate().get_value()
    assert isinstance(request, ReplanRequest) and request.request_id == 0
    np.testing.assert_array_equal(request.q_start, np.zeros(3))
    for port in (planner.commanded_report_output, planner.measured_report_output):
        report = port.Allocate().get_value()
        assert isinstance(report, DangerReport) and len(report) == 0
    assert planner.mode_state_output.Allocate().get_value() == ModeState()
    # every output is the state's (discrete or abstract): no algebraic loop through the planner
    assert not planner.HasAnyDirectFeedthrough()


# ------------------------------------------------------------------------------- (i) layout


def test_state_layout_by_hand():
    """commanded (2n) | forces (n) | mode (1) | status (20) | planned (2n) | two summaries
    (2 + 2K each) | commanded acceleration (n); K defaults to 1 and is at least 1."""
    assert len(STATUS_FIELDS) == 20
    assert STATUS_FIELDS[-8:] == ("fault_kind", "perception_stamp", "world_clearance",
                                  "self_clearance", "step_flags", "shortcut_requests",
                                  "shortcuts_adopted", "shortcuts_refused")
    assert SafetyPlanner.state_layout(3) == (6, 3, 1, 20, 6, 4, 4, 3)
    assert SafetyPlanner.state_layout(3, 0) == (6, 3, 1, 20, 6, 4, 4, 3)
    assert SafetyPlanner.state_layout(2, 3) == (4, 2, 1, 20, 4, 8, 8, 2)


def test_split_state_and_split_summary_by_hand(arm):
    planner = _build(arm, num_obstacles=2)
    x = np.arange(51.0)  # 6 + 3 + 1 + 20 + 6 + 6 + 6 + 3
    parts = planner.split_state(x)
    assert list(parts) == list(SafetyPlanner.LAYOUT_NAMES)
    np.testing.assert_array_equal(parts["commanded_state"], np.arange(0, 6))
    np.testing.assert_array_equal(parts["virtual_forces"], np.arange(6, 9))
    np.testing.assert_array_equal(parts["mode"], [9])
    np.testing.assert_array_equal(parts["status"], np.arange(10, 30))
    np.testing.assert_array_equal(parts["planned_state"], np.arange(30, 36))
    np.testing.assert_array_equal(parts["measured_summary"], np.arange(36, 42))
    np.testing.assert_array_equal(parts["planned_summary"], np.arange(42, 48))
    np.testing.assert_array_equal(parts["commanded_acceleration"], np.arange(48, 51))
    assert SafetyPlanner.status_field(parts["status"], "plan_id") == 20
    assert SafetyPlanner.status_field(parts["status"], "perception_stamp") == 23
    assert SafetyPlanner.status_field(parts["status"], "step_flags") == 26
    assert SafetyPlanner.status_field(parts["status"], "shortcuts_refused") == 29
    # a summary with K = 3: [max DI, min distance, DI per obstacle, region per obstacle]
    summary = SafetyPlanner.split_summary([0.9, 0.12, 0.9, 0.0, 0.4, 3, -1, 7])
    np.testing.assert_array_equal(summary["max_danger_index"], [0.9])
    np.testing.assert_array_equal(summary["min_distance"], [0.12])
    np.testing.assert_array_equal(summary["obstacle_danger_index"], [0.9, 0.0, 0.4])
    np.testing.assert_array_equal(summary["obstacle_region"], [3, -1, 7])
    log = SafetyPlanner.split_summary(np.array([[0.5, 0.2, 0.5, 2], [0.0, 1e3, 0.0, -1]]))
    np.testing.assert_array_equal(log["max_danger_index"], [[0.5], [0.0]])
    np.testing.assert_array_equal(log["min_distance"], [[0.2], [1e3]])
    np.testing.assert_array_equal(log["obstacle_region"], [[2], [-1]])


def test_max_abs_of_a_small_vector():
    from drake_safety.systems.safety_planner import _max_abs

    assert _max_abs(np.array([0.1, -0.7, 0.3])) == 0.7
    assert _max_abs(np.array([0.1, 0.9, -0.3])) == 0.9
    assert _max_abs(np.array([-0.2])) == 0.2
    assert _max_abs(np.zeros(0)) == 0.0


# ------------------------------------------ issue #15: the plan-start check, joint by joint
# An answered plan must start at rest where the arm holds: within PLAN_START_TOLERANCE_RAD of
# the commanded configuration in EVERY joint, and below the rest speed in every joint. The
# "elsewhere" and "moving" cases above move all joints at once, so a check that looks at one
# joint only, or at a mean, passed them; here one joint at a time is off, either way.


def _start_off_in_one_joint(q0, joint, sign, kind):
    """A rest-to-rest plan back to q0 that starts off in ``joint`` only: 2x the tolerance away
    (kind "position"), or at rest where the arm holds but moving at 2x the rest speed
    (kind "velocity")."""
    start, v_start = q0.copy(), np.zeros(3)
    if kind == "position":
        start[joint] += sign * 2 * PLAN_START_TOLERANCE_RAD
    else:
        v_start[joint] = sign * 2 * REST_SPEED
    return PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[start, q0],
                                            np.c_[v_start, np.zeros(3)])


@pytest.mark.parametrize("kind", ["position", "velocity"])
@pytest.mark.parametrize("sign", [1, -1], ids=["plus", "minus"])
@pytest.mark.parametrize("joint", [0, 1, 2])
def test_a_plan_starting_off_in_one_joint_only_is_refused(arm, joint, sign, kind):
    rig = _evade_from_the_plan(arm)
    request = _request_after_hold(rig)
    q0 = SAFE_AT_REST[:3]
    np.testing.assert_array_equal(request.q_start, q0)
    trajectory = _start_off_in_one_joint(q0, joint, sign, kind)
    answer = PlanAnswer(1, PlanStatus.OK, trajectory)
    # the answer as the planner sees it: "no safe path", with the reason
    checked, plan = rig.planner._checked(answer, rig.next_tick_time, q0)
    assert plan is None
    assert (checked.request_id, checked.status) == (1, PlanStatus.NO_SAFE_PATH)
    assert checked.trajectory is None
    assert checked.reason == "the plan does not start at rest where the arm holds"
    # and as the system acts on it: refused, holding where it was
    rig.set(answer=answer)
    rig.tick()
    assert rig.mode == Mode.HOLDING and rig.status("goal_unreachable") == 1
    assert rig.status("replans_rejected") == 1 and rig.status("replans_executed") == 0
    assert rig.status("replans_timed_out") == 0
    assert rig.status("plan_id") == 0 and rig.status("awaiting_plan") == 0
    np.testing.assert_array_equal(rig.commanded, SAFE_AT_REST)


def test_a_plan_within_the_tolerances_in_every_joint_is_adopted(arm):
    """The tolerances are per joint (the largest |q_start - q_c| and |qdot_start| over the
    joints): 0.9x the position tolerance and 0.9x the rest speed in every joint at once,
    mixed signs, is accepted (the Euclidean norm, 1.56x, or the sum, 2.7x, is not the
    measure) and the command jumps to the plan's start."""
    rig = _evade_from_the_plan(arm)
    _request_after_hold(rig)
    q0 = SAFE_AT_REST[:3]
    signs = np.array([1.0, -1.0, 1.0])
    start = q0 + 0.9 * PLAN_START_TOLERANCE_RAD * signs
    v_start = -0.9 * REST_SPEED * signs
    trajectory = PiecewisePolynomial.CubicHermite([0.0, 0.1], np.c_[start, q0],
                                                  np.c_[v_start, np.zeros(3)])
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, trajectory))
    rig.tick()
    assert rig.mode == Mode.NOMINAL
    assert rig.status("plan_id") == 1 and rig.status("replans_executed") == 1
    assert rig.status("replans_rejected") == 0 and rig.status("goal_unreachable") == 0
    np.testing.assert_allclose(rig.commanded, np.r_[start, v_start], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ the way back: shortcuts

#: Shortcuts on: a look 10 ms after a plan is adopted, switch 5 ms after the request, gain 10 ms.
MODES_SHORTCUT = dataclasses.replace(MODES, shortcut_period=0.01, shortcut_lead=0.005,
                                     shortcut_gain=0.01)
PLAN_LIMITS = JointLimits(Q_LO, Q_HI, np.full(3, 0.5), np.full(3, 2.0))
#: The detour the replanner answered: a slow rest-to-rest cubic of 0.1 rad in q1 over 1 s
#: (the direct move's lower bound is 2 sqrt(0.1 / 2) = 0.45 s).
DETOUR_END = SAFE_AT_REST[:3] + [0.1, 0.0, 0.0]
DETOUR = PiecewisePolynomial.CubicHermite([0.0, 1.0], np.c_[SAFE_AT_REST[:3], DETOUR_END],
                                          np.zeros((3, 2)))


#: OBSTACLE_A moved 0.1 m up: a scene change of 0.1 m (> scene_change_m, 0.05 by default).
OBSTACLE_A_MOVED = _obstacles([[1.1, 0.0, 0.3]])


def _on_the_detour(arm, moved=OBSTACLE_A_MOVED, **kwargs):
    """The arm evades, asks, and adopts DETOUR as plan 1; then the obstacle moves to ``moved``.
    Returns (rig, adoption time)."""
    rig = _evade_from_the_plan(arm, modes=MODES_SHORTCUT, shortcut_limits=PLAN_LIMITS,
                               **kwargs)
    _request_after_hold(rig)
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, DETOUR))
    rig.tick()
    assert rig.mode == Mode.NOMINAL and rig.status("plan_id") == 1
    rig.set(obstacles=moved)
    return rig, rig.last_tick_time


def _detour_state(tau):
    return np.r_[DETOUR.value(tau).ravel(), DETOUR.EvalDerivative(tau, 1).ravel()]


def _shortcut_request(rig, t_adopt):
    """Ticks to the first shortcut look (a shortcut_period after the adoption); returns the
    request and its tick's time."""
    for _ in range(9):
        rig.tick()
        assert rig.request.request_id == 1
    rig.tick()
    t = rig.last_tick_time
    assert t - t_adopt == pytest.approx(0.01)
    request = rig.request
    assert request.request_id == 2
    return request, t


def test_a_detour_asks_for_a_shortcut_from_its_state_ahead_and_switches_to_it(arm):
    rig, t_adopt = _on_the_detour(arm)
    request, t = _shortcut_request(rig, t_adopt)
    # from the running plan's own state (position and velocity) at the switch time
    t_switch = t + 0.005
    assert request.time == pytest.approx(t)
    assert request.start_time == pytest.approx(t_switch) == request.deadline
    x_switch = _detour_state(t_switch - t_adopt)
    np.testing.assert_allclose(request.q_start, x_switch[:3], atol=1e-12)
    np.testing.assert_allclose(request.v_start, x_switch[3:], atol=1e-12)
    assert np.abs(request.v_start).max() > 0.005  # it is moving there
    assert request.end_before == pytest.approx(t_adopt + 1.0 - 0.01)
    assert rig.status("replan_requests") == 1  # a shortcut is no rest request
    modes = rig.planner.mode_state(rig.context)
    assert modes.counters.shortcut_requests == 1 and modes.mode == Mode.NOMINAL

    # the shortcut: a cubic from that state to the goal in 0.3 s, answered before the switch
    shortcut = PiecewisePolynomial.CubicHermite(
        [0.0, 0.3], np.c_[x_switch[:3], DETOUR_END], np.c_[x_switch[3:], np.zeros(3)])
    rig.set(answer=PlanAnswer(2, PlanStatus.OK, shortcut))
    rig.tick()
    assert rig.status("plan_id") == 2
    assert rig.planner.mode_state(rig.context).counters.shortcuts_adopted == 1
    for _ in range(320):  # the detour until the switch, the shortcut from it on
        rig.tick()
        now = rig.last_tick_time
        if now < t_switch - 1e-9:
            expected = _detour_state(now - t_adopt)
        else:
            tau = min(now - t_switch, 0.3)
            expected = np.r_[shortcut.value(tau).ravel(),
                             shortcut.EvalDerivative(tau, 1).ravel() * (tau < 0.3 - 1e-9)]
        np.testing.assert_allclose(rig.commanded, expected, atol=1e-9)
        assert rig.mode == Mode.NOMINAL
    np.testing.assert_allclose(rig.commanded, np.r_[DETOUR_END, 0, 0, 0], atol=1e-12)
    assert rig.status("plan_complete") == 1


@pytest.mark.parametrize("fault", ["velocity", "position", "not-earlier", "late"])
def test_a_shortcut_that_does_not_fit_is_refused_and_the_detour_runs_on(arm, fault):
    """Refused: a start off the running plan's state at the switch (1 mrad/s in one joint's
    velocity, or 1 mrad in one joint's position), an end no earlier than the plan's less the
    gain, or an answer first seen after the switch time."""
    rig, t_adopt = _on_the_detour(arm)
    request, t = _shortcut_request(rig, t_adopt)
    t_switch = request.start_time
    x = _detour_state(t_switch - t_adopt)
    q0, v0 = x[:3].copy(), x[3:].copy()
    duration = 0.3
    if fault == "velocity":
        v0[2] += 1e-3
    elif fault == "position":
        q0[1] += 1e-3
    elif fault == "not-earlier":
        duration = request.end_before - t_switch
    shortcut = PiecewisePolynomial.CubicHermite([0.0, duration], np.c_[q0, DETOUR_END],
                                                np.c_[v0, np.zeros(3)])
    if fault == "late":
        rig.tick(5)  # up to the switch time itself, no answer yet: the answer comes 1 ms late
        assert rig.last_tick_time == pytest.approx(t_switch)
    rig.set(answer=PlanAnswer(2, PlanStatus.OK, shortcut))
    rig.tick()
    modes = rig.planner.mode_state(rig.context)
    assert rig.status("plan_id") == 1 and modes.plan_id == 1
    assert modes.counters.shortcuts_refused == 1 and modes.counters.shortcuts_adopted == 0
    assert rig.mode == Mode.NOMINAL and rig.status("goal_unreachable") == 0
    for _ in range(20):
        rig.tick()
        np.testing.assert_allclose(rig.commanded, _detour_state(rig.last_tick_time - t_adopt),
                                   atol=1e-9)


def test_without_shortcut_limits_a_detour_asks_for_nothing(arm):
    rig = _evade_from_the_plan(arm, modes=MODES_SHORTCUT)
    _request_after_hold(rig)
    rig.set(answer=PlanAnswer(1, PlanStatus.OK, DETOUR))
    rig.tick(40)
    assert rig.request.request_id == 1 and rig.status("plan_id") == 1


def _moving(obstacles, speed):
    return obstacles.moved(obstacles.p_WC, np.tile([speed, 0.0, 0.0], (len(obstacles), 1)),
                           obstacles.stamp)


@pytest.mark.parametrize("moved, tolerance, asks", [
    (OBSTACLE_A, 0.05, False), (OBSTACLE_A_MOVED, 0.05, True), (OBSTACLE_A_MOVED, 0.1, False),
    (OBSTACLE_A_MOVED, 0.099, True), (_moving(OBSTACLE_A_MOVED, 0.1), 0.05, True),
    (_moving(OBSTACLE_A_MOVED, 0.1001), 0.05, False)],
    ids=["unchanged", "moved", "moved-by-the-tolerance", "moved-above-the-tolerance",
         "moving-at-the-settled-speed", "still-moving"])
def test_a_shortcut_is_asked_for_only_when_the_scene_has_changed_and_settled(
        arm, moved, tolerance, asks):
    """The look 10 ms after the adoption: against the obstacles of the last request unchanged
    (or moved by no more than scene_change_m) the planner would find the same detour; an
    obstacle still moving faster than settled_speed (0.1 m/s by default) may yet stop where the
    plan meets it. Then nothing is asked, and the next look is a shortcut_period later."""
    rig, t_adopt = _on_the_detour(arm, moved=moved, scene_change_m=tolerance)
    rig.tick(10)
    modes = rig.planner.mode_state(rig.context)
    assert (rig.request.request_id == 2) == asks
    assert modes.counters.shortcut_requests == int(asks)
    if not asks:
        assert modes.shortcut_at == pytest.approx(t_adopt + 0.02)
