"""SafetyPlanner alone, driven by fixed input values and stepped by a Simulator.

Each test builds the planner on a finalized planar 3-DoF plant, fixes every input port of its
own context and advances tick by tick. A periodic event due exactly at the end of an AdvanceTo is
handled only in the next call, so ticks are taken half a period apart from the event times:
tick k happens at t = k dt and ``Rig.tick()`` advances to k dt + dt / 2.

Expected evasive steps are computed here by hand (a per-joint loop written from section II.C,
DESIGN.md and the formulas in virtual_force.py's docstring), with the report of an independent
DangerEvaluation at the planner's commanded state and M from plant.CalcMassMatrix.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_safety.core.danger import DangerParams
from drake_safety.core.spheres import SphereSet
from drake_safety.core.virtual_force import VirtualForceParams
from drake_safety.danger_evaluation import DangerEvaluation, DangerReport
from drake_safety.systems.safety_planner import Mode, SafetyPlanner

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

# status vector layout (SafetyPlanner docstring)
REPLANS, ONSETS, FAULTS, UNREACHABLE, MAX_DI, FAULT_ACTIVE = range(6)


@pytest.fixture(scope="module")
def reference(arm):
    """An independent evaluation (own instance) for the expected numbers."""
    plant, spheres = arm
    return DangerEvaluation(plant, spheres, PARAMS, CAP)


def _obstacles(centres, radius=0.05, stamp=0.0, velocities=None):
    c = np.atleast_2d(np.asarray(centres, float))
    n = c.shape[0]
    v = np.zeros((n, 3)) if velocities is None else np.atleast_2d(velocities)
    return SphereSet(c, np.full(n, radius), v, np.arange(n), stamp)


FAR = _obstacles([[3.0, 0.0, 3.0]])  # nowhere near the arm: DI = 0 everywhere


def _synthetic_report(di: float, n: int = 3) -> DangerReport:
    """One critical point with the given DI (only max_di matters to the trigger)."""
    one = np.ones(1)
    return DangerReport(0.0, np.array([2]), np.array([0]), np.zeros((1, 3)), np.zeros((1, 3)),
                        np.array([[0.0, 0.0, 1.0]]), 0.05 * one, 0.1 * one, one, one, one,
                        one, di * one, np.zeros((1, n)), ("link1", "link2", "link3"))


class Rig:
    """A SafetyPlanner, its fixed inputs and a Simulator; ``tick(n)`` runs n control ticks."""

    def __init__(self, arm, *, measured, planned=None, obstacles=FAR, planned_report=None,
                 measured_report=None, plan_id=0.0, forces=FORCES, q_lower=Q_LO, q_upper=Q_HI,
                 v_limit=V_LIM, **kwargs):
        plant, spheres = arm
        kwargs.setdefault("hold_time", 0.02)
        kwargs.setdefault("stale_timeout", 1e9)
        self.planner = SafetyPlanner(DangerEvaluation(plant, spheres, PARAMS, CAP), forces,
                                     threshold=PARAMS.threshold, q_lower=q_lower,
                                     q_upper=q_upper, v_limit=v_limit, control_period=DT,
                                     **kwargs)
        context = self.planner.CreateDefaultContext()
        self.simulator = Simulator(self.planner, context)
        self.context = self.simulator.get_mutable_context()
        empty = DangerReport.empty(3)
        self.set(measured_state=measured, planned_state=measured if planned is None else planned,
                 plan_id=plan_id, plan_complete=0.0, obstacles=obstacles,
                 planned_report=empty if planned_report is None else planned_report,
                 measured_report=empty if measured_report is None else measured_report)
        self.simulator.Initialize()
        self.ticks = 0

    def set(self, **values):
        for name, value in values.items():
            port = self.planner.GetInputPort(name)
            if name in ("plan_id", "plan_complete"):
                value = [float(value)]
            elif name.endswith("_state"):
                value = np.asarray(value, float)
            port.FixValue(self.context, value)

    @property
    def next_tick_time(self) -> float:
        return self.ticks * DT

    def tick(self, n: int = 1):
        self.ticks += n
        self.simulator.AdvanceTo((self.ticks - 0.5) * DT)
        return self

    def _out(self, port):
        return np.array(port.Eval(self.context), copy=True)

    @property
    def commanded(self):
        return self._out(self.planner.commanded_state_output)

    @property
    def mode(self) -> Mode:
        return Mode(int(self._out(self.planner.mode_output)[0]))

    @property
    def forces(self):
        return self._out(self.planner.virtual_forces_output)

    @property
    def replan_request(self) -> float:
        return float(self._out(self.planner.replan_request_output)[0])

    @property
    def status(self):
        return self._out(self.planner.status_output)

    @property
    def report(self) -> DangerReport:
        return self.planner.commanded_report_output.Eval(self.context)


def _hand_tick(reference: DangerEvaluation, q, v, obstacles, forces=FORCES, q_lo=Q_LO,
               q_hi=Q_HI, v_lim=V_LIM):
    """The expected evasive tick, written out joint by joint (section II.C, DESIGN.md)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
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
    q_next = q + v * DT + 0.5 * qdd * DT**2
    v_next = np.minimum(np.maximum(v + qdd * DT, -v_lim), v_lim)
    for j in range(n):
        if q_next[j] > q_hi[j]:
            q_next[j] = q_hi[j]
            v_next[j] = min(v_next[j], 0.0)
        elif q_next[j] < q_lo[j]:
            q_next[j] = q_lo[j]
            v_next[j] = max(v_next[j], 0.0)
    return np.concatenate([q_next, v_next]), F, cases, qdd, report


def _plant_context(plant, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return context


# ----------------------------------------------------------------------------- (a) nominal


def test_nominal_passes_the_planned_state(arm):
    measured = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
    planned = np.array([0.15, 0.25, 0.2, 0.4, -0.3, 0.2])
    rig = Rig(arm, measured=measured, planned=planned)
    rig.tick(3)
    assert rig.mode == Mode.NOMINAL
    np.testing.assert_array_equal(rig.commanded, planned)
    np.testing.assert_array_equal(rig.forces, np.zeros(3))
    np.testing.assert_array_equal(rig.status, np.zeros(6))
    assert rig.replan_request == 0.0
    # the planned state moves on: the command follows it tick by tick
    planned2 = planned + 0.01
    rig.set(planned_state=planned2)
    rig.tick()
    np.testing.assert_array_equal(rig.commanded, planned2)


def test_nominal_clamps_a_planned_state_outside_the_limits(arm):
    planned = np.array([0.0, 3.0, -2.9, 5.0, -0.5, 0.0])
    rig = Rig(arm, measured=np.zeros(6), planned=planned).tick()
    np.testing.assert_array_equal(rig.commanded, [0.0, 2.6, -2.6, 2.0, -0.5, 0.0])


def test_danger_at_the_threshold_does_not_trigger(arm):
    rig = Rig(arm, measured=np.zeros(6), measured_report=_synthetic_report(PARAMS.threshold),
              planned_report=_synthetic_report(PARAMS.threshold)).tick(2)
    assert rig.mode == Mode.NOMINAL
    assert rig.status[ONSETS] == 0


# ----------------------------------------------------------------------------- (b) trigger

# A sphere 0.085 m above link3's middle sphere with the arm rising towards it: DI = 0.37 > 0.3.
SINGLE_OBSTACLE = _obstacles([[1.1, 0.0, 0.2]])
SINGLE_STATE = np.array([0.0, 0.0, 0.0, 0.2, 0.2, 0.2])


@pytest.mark.parametrize("which", ["planned_report", "measured_report"])
def test_trigger_from_either_report(arm, reference, which):
    report = reference.evaluate(SINGLE_STATE[:3], SINGLE_STATE[3:], SINGLE_OBSTACLE)
    assert report.max_di > PARAMS.threshold
    measured = np.array([0.05, -0.1, 0.2, 0.3, -0.2, 0.1])
    planned = np.array([0.6, 0.5, -0.4, 1.0, 1.0, 1.0])
    rig = Rig(arm, measured=measured, planned=planned, obstacles=FAR)
    rig.tick(2)
    assert rig.mode == Mode.NOMINAL
    rig.set(**{which: report})
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    assert rig.status[ONSETS] == 1
    # seeded with the measured state and integrated once (FAR: eq 10 damping on every joint)
    x = rig.commanded
    assert np.abs(x[:3] - (measured[:3] + measured[3:] * DT)).max() \
        <= 0.5 * FORCES.max_acceleration * DT**2 + 1e-15
    assert np.abs(x[:3] - planned[:3]).max() > 0.3
    expected, F, cases, _, _ = _hand_tick(reference, measured[:3], measured[3:], FAR)
    assert cases == [0, 0, 0]
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, -FORCES.damping * measured[3:], rtol=1e-12)
    # the danger is gone, but the plan stays discarded: still evasive, no second onset
    rig.set(**{which: DangerReport.empty(3)})
    rig.tick(3)
    assert rig.mode == Mode.EVASIVE
    assert rig.status[ONSETS] == 1


# -------------------------------------------------------------- (c) hand-checked evasive ticks

CASES = {
    # a sphere right above link1 (0.062 m): joint 1 pushed (eq 7); joints 2 and 3 do not move
    # link1 and links 2, 3 are beyond D_max: eq (10) damping of their velocities
    "damping": (np.array([0.0, 0.0, 0.0, 0.0, 0.5, -0.4]), _obstacles([[0.15, 0.0, 0.17]]),
                [1, 0, 0]),
    # a sphere above link3, the arm rising: every joint pushed down (eq 7, one direction)
    "single": (SINGLE_STATE, SINGLE_OBSTACLE, [1, 1, 1]),
    # spheres above (d = 0.040) and below (d = 0.045) link3: eq (8) on every joint
    "opposing": (np.array([0.0, 0.0, 0.0, 0.05, -0.05, 0.1]),
                 _obstacles([[1.0, 0.0, 0.155], [1.0, 0.0, -0.16]]), [2, 2, 2]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_evasive_ticks_match_the_hand_computation(arm, reference, name):
    measured, obstacles, expected_cases = CASES[name]
    trigger = reference.evaluate(measured[:3], measured[3:], obstacles)
    assert trigger.max_di > PARAMS.threshold
    rig = Rig(arm, measured=measured, planned=measured + 0.1, obstacles=obstacles,
              measured_report=trigger)
    rig.tick()
    assert rig.mode == Mode.EVASIVE

    # tick 0: seeded with the measured state, one step of eqs (7), (8), (10)
    expected, F, cases, qdd, report = _hand_tick(reference, measured[:3], measured[3:],
                                                 obstacles)
    assert cases == expected_cases
    assert np.all(np.abs(qdd) < FORCES.max_acceleration)  # the hand case is not clamped
    np.testing.assert_allclose(rig.forces, F, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.report.di, report.di, rtol=1e-12)
    assert rig.status[MAX_DI] == pytest.approx(report.max_di, rel=1e-12)
    if name == "damping":
        np.testing.assert_allclose(F[1:], -FORCES.damping * measured[4:], rtol=1e-12)
    elif name == "single":
        assert np.all(F < 0)
        np.testing.assert_allclose(F, -FORCES.km * report.max_di
                                   - FORCES.extra_damping * measured[3:], rtol=1e-12)
    else:
        assert np.all(F < 0)  # the nearer sphere above wins: pushed down
        assert (report.di > FORCES.activation).sum() == 2

    # ticks 1 and 2: danger is now evaluated at the planner's own commanded state (the
    # measured state input is unchanged and no longer used)
    for _ in range(2):
        x_c = rig.commanded
        expected, F, _, _, report = _hand_tick(reference, x_c[:3], x_c[3:], obstacles)
        rig.tick()
        np.testing.assert_allclose(rig.forces, F, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rig.commanded, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rig.report.di, report.di, rtol=1e-12)


def test_evasion_lowers_the_danger_and_stops_the_arm(arm, reference):
    """The arm rising at 0.2 rad/s towards the sphere: pushed until DI < DI_t, then eq (10)
    brings it to rest short of the sphere (DESIGN.md: points act only above DI_t)."""
    measured, obstacles, _ = CASES["single"]
    rig = Rig(arm, measured=measured, obstacles=obstacles,
              measured_report=reference.evaluate(measured[:3], measured[3:], obstacles))
    closest = np.inf
    for _ in range(30):
        rig.tick(10)
        x = rig.commanded
        closest = min(closest, reference.evaluate(x[:3], x[3:], obstacles).min_distance)
    final = reference.evaluate(x[:3], x[3:], obstacles)
    assert final.max_di < PARAMS.threshold
    assert np.abs(x[3:]).max() < 0.02
    assert closest > 0.05  # no contact: 0.085 m at the start, 0.062 m at rest
    assert rig.mode == Mode.EVASIVE


# ------------------------------------------------------------------------------ (d) clamping


def test_commanded_state_respects_limits_in_contact(arm, reference):
    """An obstacle overlapping link3 (contact floor, DI ~ 1e4): the clamps hold."""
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
    rig = Rig(arm, measured=measured, obstacles=obstacles, measured_report=trigger,
              forces=forces, q_lower=q_lo, q_upper=q_hi, v_limit=v_lim)
    history = []
    for _ in range(60):
        rig.tick()
        x, F = rig.commanded, rig.forces
        assert np.isfinite(x).all() and np.isfinite(F).all()
        assert np.all(x[:3] >= q_lo) and np.all(x[:3] <= q_hi)
        assert np.all(np.abs(x[3:]) <= v_lim)
        assert np.isfinite(rig.status[MAX_DI])
        assert np.all(np.abs(F) <= forces.km * trigger.max_di * 10)
        history.append(x)
    history = np.array(history)
    assert np.abs(history[:, 3:]).max() == pytest.approx(0.1)  # the velocity clamp acted
    # joint 3 pushed to its upper limit and joint 1 to its lower limit; stopped there
    assert history[-1, 2] == q_hi[2] and history[-1, 5] == 0.0
    assert history[-1, 0] == q_lo[0] and history[-1, 3] == 0.0
    assert rig.report.min_distance < 0 and rig.status[MAX_DI] > 1e3  # still in contact


# --------------------------------------------------------------------------------- (e) faults


def _stop_tick(reference, q, v):
    M = reference.plant.CalcMassMatrix(_plant_context(reference.plant, q))
    qdd = np.clip(-FORCES.damping * v / np.diag(M), -FORCES.max_acceleration,
                  FORCES.max_acceleration)
    return q + v * DT + 0.5 * qdd * DT**2, v + qdd * DT


def test_nan_measured_state_is_a_fault_and_a_controlled_stop(arm, reference):
    planned = np.array([0.2, 0.3, -0.1, 0.5, -0.5, 0.3])
    rig = Rig(arm, measured=planned, planned=planned)
    rig.tick(2)
    assert rig.mode == Mode.NOMINAL
    bad = planned.copy()
    bad[1] = np.nan
    rig.set(measured_state=bad)
    rig.tick()
    assert rig.mode == Mode.FAULT
    status = rig.status
    assert status[FAULTS] == 1 and status[FAULT_ACTIVE] == 1
    x = rig.commanded
    assert np.isfinite(x).all() and np.isfinite(rig.forces).all()
    # one eq (10) step from the last command (the measured state is unusable)
    q1, v1 = _stop_tick(reference, planned[:3], planned[3:])
    np.testing.assert_allclose(x, np.concatenate([q1, v1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rig.forces, -FORCES.damping * planned[3:], rtol=1e-12)
    # the fault is counted once, the stop brings the command to rest
    speeds = []
    for _ in range(10):
        rig.tick(100)
        speeds.append(np.abs(rig.commanded[3:]).max())
        assert np.isfinite(rig.commanded).all()
    assert rig.mode == Mode.FAULT and rig.status[FAULTS] == 1
    assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
    np.testing.assert_array_equal(rig.commanded[3:], np.zeros(3))


def test_stale_perception_is_a_fault_then_fresh_data_recovers(arm):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=0.0),
              stale_timeout=0.01)
    rig.tick(11)  # ticks at 0 .. 0.010 s: the data is at most 10 ms old
    assert rig.mode == Mode.NOMINAL and rig.status[FAULTS] == 0
    rig.tick()  # t = 0.011 s: 11 ms > 10 ms
    assert rig.mode == Mode.FAULT
    assert rig.status[FAULTS] == 1 and rig.status[FAULT_ACTIVE] == 1
    rig.tick(5)
    assert rig.mode == Mode.FAULT and rig.status[FAULTS] == 1
    # fresh data: the fault clears; the task resumes through the evasive recovery path
    rig.set(obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=rig.next_tick_time))
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    assert rig.status[FAULT_ACTIVE] == 0 and rig.status[FAULTS] == 1
    np.testing.assert_allclose(rig.commanded, measured, atol=1e-12)


@pytest.mark.parametrize("bad", ["invalid_spheres", "nan_planned", "report_problem",
                                 "inf_measured_velocity"])
def test_other_faults(arm, bad):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured).tick()
    if bad == "invalid_spheres":
        rig.set(obstacles=SphereSet([[1.0, 0.0, np.nan]], [0.1], [[0.0, 0.0, 0.0]], [0], 0.0,
                                    validate=False))
    elif bad == "nan_planned":
        rig.set(planned_state=np.r_[measured[:5], np.nan])
    elif bad == "report_problem":
        rig.set(measured_report=DangerReport.empty(3, problems=("robot state contains NaN",)))
    else:
        rig.set(measured_state=np.r_[measured[:3], 0.0, np.inf, 0.0])
    rig.tick()
    assert rig.mode == Mode.FAULT
    assert rig.status[FAULTS] == 1 and rig.status[FAULT_ACTIVE] == 1
    assert np.isfinite(rig.commanded).all() and np.isfinite(rig.forces).all()
    assert np.isfinite(rig.status).all()


def test_fault_then_recovery_with_valid_data(arm):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured).tick()
    bad = SphereSet([[1.0, 0.0, 0.3]], [-0.1], [[0.0, 0.0, 0.0]], [0], 0.0, validate=False)
    rig.set(obstacles=bad)
    rig.tick(3)
    assert rig.mode == Mode.FAULT
    rig.set(obstacles=FAR)
    rig.tick()
    assert rig.mode != Mode.FAULT and rig.status[FAULT_ACTIVE] == 0
    # a second fault episode is counted again
    rig.set(obstacles=bad)
    rig.tick()
    assert rig.mode == Mode.FAULT and rig.status[FAULTS] == 2


def test_recovery_from_fault_with_no_obstacles(arm):
    # regression: zero critical points used to crash joint_virtual_forces (reshape(0, -1))
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, obstacles=SphereSet.empty()).tick()
    rig.set(measured_state=np.r_[np.nan, measured[1:]])
    rig.tick()
    assert rig.mode == Mode.FAULT
    rig.set(measured_state=measured)
    rig.tick()  # fault cleared -> EVASIVE: eq (10) damping, nothing to push against
    assert rig.mode == Mode.EVASIVE
    np.testing.assert_allclose(rig.commanded, measured, atol=1e-12)


def test_obstacle_vanishing_during_evasion_damps(arm, reference):
    # regression: the person leaving the perceived scene used to crash the evasive step
    measured, obstacles, _ = CASES["single"]
    rig = Rig(arm, measured=measured, obstacles=obstacles,
              measured_report=reference.evaluate(measured[:3], measured[3:], obstacles))
    rig.tick()
    x = rig.commanded
    rig.set(obstacles=SphereSet.empty(), measured_report=DangerReport.empty(3))
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    np.testing.assert_allclose(rig.forces, -FORCES.damping * x[3:], rtol=1e-12)


# ------------------------------------------------------------------------------ (f) recovery

HOLD_TICKS = 20  # hold_time 0.02 s at 1 kHz


def _evade_once(rig):
    """Trigger with a synthetic measured report at rest, then let the danger pass."""
    rig.set(measured_report=_synthetic_report(5.0))
    rig.tick()
    assert rig.mode == Mode.EVASIVE
    rig.set(measured_report=DangerReport.empty(3))


def test_recovery_replan_handshake(arm):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    planned = np.array([0.25, 0.35, -0.05, 0.1, 0.1, 0.1])
    rig = Rig(arm, measured=measured, planned=planned, plan_id=0)
    _evade_once(rig)
    np.testing.assert_allclose(rig.commanded, measured, atol=1e-15)  # at rest, held
    rig.tick(HOLD_TICKS - 1)
    assert rig.replan_request == 0 and rig.mode == Mode.EVASIVE
    rig.tick()  # hold_time of calm at rest: the request
    assert rig.replan_request == 1
    assert rig.status[REPLANS] == 1
    assert rig.mode == Mode.EVASIVE
    # no answer from the planner: keep holding, no further request
    rig.tick(3 * HOLD_TICKS)
    assert rig.replan_request == 1 and rig.mode == Mode.EVASIVE
    np.testing.assert_allclose(rig.commanded, measured, atol=1e-15)
    # the planner answers with plan 1: back to NOMINAL, then the new plan is followed
    rig.set(plan_id=1)
    rig.tick()
    assert rig.mode == Mode.NOMINAL
    rig.tick()
    np.testing.assert_array_equal(rig.commanded, planned)
    assert rig.replan_request == 1


def test_no_replan_while_the_arm_moves(arm):
    measured = np.array([0.2, 0.3, -0.1, 0.05, 0.0, 0.0])  # 0.05 rad/s > rest_speed
    rig = Rig(arm, measured=measured)
    _evade_once(rig)
    rig.tick(5 * HOLD_TICKS)
    assert rig.replan_request == 0 and rig.mode == Mode.EVASIVE
    # it stops: the hold time starts counting then
    rig.set(measured_state=np.r_[measured[:3], 0.0, 0.0, 0.0])
    rig.tick(HOLD_TICKS + 5)
    assert rig.replan_request == 1


def test_no_replan_while_danger_persists(arm):
    rig = Rig(arm, measured=np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0]))
    _evade_once(rig)
    rig.set(measured_report=_synthetic_report(0.31))
    rig.tick(3 * HOLD_TICKS)
    assert rig.replan_request == 0


# ------------------------------------------------------------------------- (g) livelock bound


def test_livelock_bound_holds_and_reports_the_goal_unreachable(arm, reference):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, max_replans=1)
    _evade_once(rig)
    rig.tick(HOLD_TICKS)
    assert rig.replan_request == 1
    rig.set(plan_id=1)
    rig.tick()
    assert rig.mode == Mode.NOMINAL
    # the same obstacle again
    _evade_once(rig)
    assert rig.status[ONSETS] == 2
    rig.tick(HOLD_TICKS)
    assert rig.mode == Mode.HOLDING
    status = rig.status
    assert status[UNREACHABLE] == 1
    assert status[REPLANS] == 1 and rig.replan_request == 1  # no further request
    # An obstacle still within D_max (but calm, DI < DI_t): it keeps holding, no request.
    x = rig.commanded
    tip = reference.robot_sphere_centres(x[:3])[-1]
    lingering = _obstacles([tip + [0.0, 0.0, 0.065 + 0.05 + 0.12]])
    report = reference.evaluate(x[:3], np.zeros(3), lingering)
    assert report.min_distance < PARAMS.d_max and report.max_di < PARAMS.threshold
    rig.set(obstacles=lingering, measured_report=report)
    rig.tick(3 * HOLD_TICKS)
    assert rig.mode == Mode.HOLDING and rig.replan_request == 1
    # while holding it still evades when danger returns (here: a sphere right above link1)
    x = rig.commanded
    rot = np.array([math.cos(x[0]), math.sin(x[0])])
    p = 0.15 * rot + np.array([-math.sin(x[0]), math.cos(x[0])]) * 0.17
    near = _obstacles([[p[0], 0.0, p[1]]])
    assert reference.evaluate(x[:3], x[3:], near).max_di > PARAMS.threshold
    rig.set(obstacles=near)
    rig.tick()
    assert rig.mode == Mode.HOLDING
    assert rig.forces[0] < -1.0  # eq (7) pushes joint 1 down, away from the sphere


def test_holding_resets_when_the_obstacles_leave(arm):
    """With the attempts used up, only a scene with nothing within D_max (a new situation)
    brings a replan; a finished task also resets the attempts."""
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, max_replans=0)
    _evade_once(rig)
    rig.tick(HOLD_TICKS)
    assert rig.mode == Mode.HOLDING and rig.status[UNREACHABLE] == 1
    assert rig.replan_request == 0
    # FAR is nothing within D_max: after one more hold time, a replan (attempts reset).
    rig.tick(HOLD_TICKS + 2)
    assert rig.replan_request == 1
    rig.set(plan_id=1)
    rig.tick()
    assert rig.mode == Mode.NOMINAL and rig.status[UNREACHABLE] == 0


def test_fault_recovery_does_not_use_up_the_replans(arm):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, max_replans=1, stale_timeout=0.005)
    for k in range(3):  # three perception dropouts in a row, each followed by recovery
        rig.set(obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=rig.next_tick_time - 0.01))
        rig.tick(2)
        assert rig.mode == Mode.FAULT
        for _ in range(HOLD_TICKS + 5):
            rig.set(obstacles=_obstacles([[3.0, 0.0, 3.0]], stamp=rig.next_tick_time))
            rig.tick()
        assert rig.replan_request == k + 1
        rig.set(plan_id=k + 1)
        rig.tick()
        assert rig.mode == Mode.NOMINAL
    assert rig.status[FAULTS] == 3 and rig.status[UNREACHABLE] == 0


# ---------------------------------------------------------------------------- (h) disabled


def test_disabled_passes_the_plan_through_danger(arm, reference):
    measured, obstacles, _ = CASES["single"]
    planned = measured + np.r_[0.05, 0.05, 0.05, 0.0, 0.0, 0.0]
    report = reference.evaluate(measured[:3], measured[3:], obstacles)
    rig = Rig(arm, measured=measured, planned=planned, obstacles=obstacles,
              measured_report=report, planned_report=report, enabled=False)
    rig.tick(5)
    assert rig.mode == Mode.NOMINAL
    np.testing.assert_array_equal(rig.commanded, planned)
    np.testing.assert_array_equal(rig.forces, np.zeros(3))
    status = rig.status
    assert status[ONSETS] == 0 and status[FAULTS] == 0
    assert status[MAX_DI] == pytest.approx(report.max_di)  # still reported


def _lingering(rig, reference):
    """An obstacle within D_max of the arm's tip but calm (DI < DI_t at rest)."""
    x = rig.commanded
    tip = reference.robot_sphere_centres(x[:3])[-1]
    obstacles = _obstacles([tip + [0.0, 0.0, 0.065 + 0.05 + 0.12]], stamp=rig.next_tick_time)
    report = reference.evaluate(x[:3], np.zeros(3), obstacles)
    assert report.min_distance < PARAMS.d_max and report.max_di < PARAMS.threshold
    return obstacles, report


def test_faults_while_holding_give_no_free_replan(arm, reference):
    """Sensor glitches must not bring back the livelock that max_replans prevents."""
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, max_replans=0, stale_timeout=0.005)
    _evade_once(rig)
    for _ in range(HOLD_TICKS + 2):  # fresh perception every tick
        obstacles, report = _lingering(rig, reference)
        rig.set(obstacles=obstacles, measured_report=report)
        rig.tick()
    assert rig.mode == Mode.HOLDING and rig.replan_request == 0
    for _ in range(3):
        obstacles, report = _lingering(rig, reference)
        stale = SphereSet(obstacles.p_WC, obstacles.radii, obstacles.v_WC,
                          obstacles.obstacle_ids, rig.next_tick_time - 0.01)
        rig.set(obstacles=stale)
        rig.tick(2)
        assert rig.mode == Mode.FAULT
        for _ in range(3 * HOLD_TICKS):
            obstacles, report = _lingering(rig, reference)
            rig.set(obstacles=obstacles, measured_report=report)
            rig.tick()
        assert rig.mode == Mode.HOLDING
    assert rig.replan_request == 0 and rig.status[FAULTS] == 3


def test_holding_needs_a_clear_scene_for_the_whole_hold_time(arm, reference):
    measured = np.array([0.2, 0.3, -0.1, 0.0, 0.0, 0.0])
    rig = Rig(arm, measured=measured, max_replans=0)
    _evade_once(rig)
    obstacles, report = _lingering(rig, reference)
    rig.set(obstacles=obstacles, measured_report=report)
    rig.tick(5 * HOLD_TICKS)
    assert rig.mode == Mode.HOLDING and rig.replan_request == 0
    rig.set(obstacles=FAR, measured_report=DangerReport.empty(3))
    rig.tick(1)  # one clear tick is not a cleared scene
    rig.set(obstacles=obstacles, measured_report=report)
    rig.tick(1)
    assert rig.replan_request == 0
    rig.set(obstacles=FAR, measured_report=DangerReport.empty(3))
    rig.tick(HOLD_TICKS - 2)
    assert rig.replan_request == 0
    rig.tick(3)
    assert rig.replan_request == 1
