"""SafetyPlanner: the paper's safety system (section II.C) as a discrete LeafSystem at 1 kHz.

Every control tick (DESIGN.md, "The algorithm as this project reads the paper"):

* NOMINAL: the planned state passes through. If the danger report at the planner's proposed
  next state or at the measured state has DI > DI_t, the plan is discarded: the commanded
  state [q_c; qdot_c] is seeded with the measured state and the mode becomes EVASIVE.
* EVASIVE: danger is evaluated at the commanded state (the same ``DangerEvaluation`` the
  DangerEvaluator wraps), the per-joint virtual forces of eqs (7), (8), (10) give
  qddot_j = F_j / M_jj, and the commanded state is integrated and clamped (virtual_force.py).
  Once every DI (commanded and measured) stays below DI_t with the arm at rest for
  ``hold_time_s``, a replan is requested; the planner answers with a plan whose id matches the
  request, and the mode returns to NOMINAL.
* HOLDING: evasive motion continues (the arm still evades if danger returns) but the goal is
  reported unreachable. Entered (a) when the danger-triggered replans since the task last
  completed reach ``max_replans``: evading again and again on the same obstacle never becomes
  a livelock; or (b) when the arm has been at rest for ``blocked_time_s`` with DI still above
  DI_t: the safety trajectory found the "safest" stable place but cannot clear the obstacles
  (paper Fig. 6). From (b) a calm hold leads to a replan while attempts remain. With attempts
  used up, only a scene with no obstacle within D_max of the arm for ``hold_time_s`` (a new
  situation) resets them and requests a replan.
* FAULT: NaN/inf in any input, an invalid SphereSet or a danger report with problems, or
  perception older than ``stale_timeout_s`` => a controlled stop (eq 10 damping on every joint
  at the commanded state) and a fault recorded. When valid, fresh data returns the mode goes
  to EVASIVE (HOLDING if the goal was already unreachable), from where the normal recovery
  (rest, hold, replan) resumes the task. A replan that only recovers from a fault that
  interrupted a plan does not count against ``max_replans``; a fault during an evasion or
  while holding gives no free replan (glitches must not bring the livelock back).

The attempt count is reset when the task planner reports its plan complete in NOMINAL.

Why integrate a commanded state rather than the measured one, and why points act only above
DI_t: see DESIGN.md (the literal readings diverge or never settle). Eq (10)'s qdot is the
commanded joint velocity, the one the safety trajectory integrates (the PID makes the measured
velocity follow it).

Nothing this system outputs is NaN or unbounded: the commanded state is clamped to the joint
limits and velocity limits, and the virtual forces are bounded by Km times the largest finite DI
(the contact floor keeps DI finite) and the acceleration limit.
"""

from __future__ import annotations

import enum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_safety.core.spheres import SphereSet
from drake_safety.core.virtual_force import (
    VirtualForceParams,
    integrate_commanded_state,
    joint_accelerations,
    joint_virtual_forces,
)
from drake_safety.danger_evaluation import DangerEvaluation, DangerReport


class Mode(enum.IntEnum):
    NOMINAL = 0
    EVASIVE = 1
    HOLDING = 2
    FAULT = 3


# Layout of the scalar part of the discrete state (after q_c, qdot_c, forces).
_SCALARS = (
    "mode", "hold_timer", "replan_requests", "evasive_onsets", "faults", "goal_unreachable",
    "max_di", "fault_active", "awaiting_plan", "attempts", "stuck_timer", "after_fault",
    "clear_timer",
)
_S = {name: k for k, name in enumerate(_SCALARS)}


class SafetyPlanner(LeafSystem):
    """The virtual-force, joint-space, one-step-ahead safety planner.

    Input ports:
        measured_state: [q; qdot] of the arm (2n).
        planned_state: the task planner's [q; qdot] at the current time (2n).
        plan_id: the id of the plan the task planner is executing (1).
        plan_complete: 1 once the task planner's current plan has run to its end (1).
        planned_report: DangerReport at the planner's proposed next state (abstract).
        measured_report: DangerReport at the measured state (abstract).
        obstacles: the perceived SphereSet (abstract).

    Output ports:
        commanded_state: [q_c; qdot_c] for the PID (2n).
        mode: Mode as a number (1).
        virtual_forces: F_j of eqs (7), (8), (10) of the last evasive tick, 0 otherwise (n).
        replan_request: count of replans requested (1); the task planner replans when it
            exceeds its plan id.
        status: [replan_requests, evasive_onsets, faults, goal_unreachable, max_di,
            fault_active] (6); max_di is the largest DI the planner acted on this tick (at the
            planned next state in NOMINAL, at the commanded state otherwise, 0 in FAULT).
        commanded_report: DangerReport at the commanded state (abstract, for visualisation).
    """

    def __init__(self, evaluation: DangerEvaluation, forces: VirtualForceParams, *,
                 threshold: float, q_lower, q_upper, v_limit, control_period: float = 1e-3,
                 hold_time: float = 0.5, rest_speed: float = 0.02, max_replans: int = 3,
                 stale_timeout: float = 0.05, blocked_time: float = 2.0,
                 enabled: bool = True):
        super().__init__()
        n = evaluation.nv
        self._n = n
        self._evaluation = evaluation
        self._forces = forces
        self._threshold = float(threshold)
        self._q_lower = np.asarray(q_lower, float)
        self._q_upper = np.asarray(q_upper, float)
        self._v_limit = np.asarray(v_limit, float)
        for name, a in (("q_lower", self._q_lower), ("q_upper", self._q_upper),
                        ("v_limit", self._v_limit)):
            if a.shape != (n,):
                raise ValueError(f"SafetyPlanner {name} must have {n} entries, got {a.shape}")
        if not (np.isfinite(self._v_limit).all() and (self._v_limit > 0).all()):
            raise ValueError("SafetyPlanner v_limit must be finite and > 0")
        if not (self._q_lower <= self._q_upper).all():
            raise ValueError("SafetyPlanner q_lower must be <= q_upper")
        if not (control_period > 0 and hold_time >= 0 and rest_speed > 0 and stale_timeout > 0
                and max_replans >= 0 and blocked_time > 0):
            raise ValueError("SafetyPlanner timing parameters must be positive")
        self._dt = float(control_period)
        self._hold_time = float(hold_time)
        self._rest_speed = float(rest_speed)
        self._max_replans = int(max_replans)
        self._stale_timeout = float(stale_timeout)
        self._blocked_time = float(blocked_time)
        self._d_max = evaluation.params.d_max
        self._enabled = bool(enabled)

        empty = DangerReport.empty(n)
        self.measured_state_input = self.DeclareVectorInputPort("measured_state", 2 * n)
        self.planned_state_input = self.DeclareVectorInputPort("planned_state", 2 * n)
        self.plan_id_input = self.DeclareVectorInputPort("plan_id", 1)
        self.plan_complete_input = self.DeclareVectorInputPort("plan_complete", 1)
        self.planned_report_input = self.DeclareAbstractInputPort(
            "planned_report", AbstractValue.Make(empty))
        self.measured_report_input = self.DeclareAbstractInputPort(
            "measured_report", AbstractValue.Make(empty))
        self.obstacles_input = self.DeclareAbstractInputPort(
            "obstacles", AbstractValue.Make(SphereSet.empty()))

        self._xs = self.DeclareDiscreteState(3 * n + len(_SCALARS))
        self._report_index = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._dt, 0.0, self._update)

        def slice_port(name, start, size):
            def calc(context, output: BasicVector):
                output.SetFromVector(context.get_discrete_state(self._xs).value()[
                    start:start + size])
            return self.DeclareVectorOutputPort(
                name, size, calc, prerequisites_of_calc={self.xd_ticket()})

        self.commanded_state_output = slice_port("commanded_state", 0, 2 * n)
        self.virtual_forces_output = slice_port("virtual_forces", 2 * n, n)
        base = 3 * n
        self.mode_output = slice_port("mode", base + _S["mode"], 1)
        self.replan_request_output = slice_port("replan_request", base + _S["replan_requests"], 1)

        def calc_status(context, output: BasicVector):
            output.SetFromVector(self.status_from_state(
                context.get_discrete_state(self._xs).value()))

        self.status_output = self.DeclareVectorOutputPort(
            "status", 6, calc_status, prerequisites_of_calc={self.xd_ticket()})
        self.commanded_report_output = self.DeclareStateOutputPort(
            "commanded_report", self._report_index)
        # The whole discrete state, evaluated in C++ (no Python call): the diagram splits it
        # with a Demultiplexer for the PID and the loggers (see state_layout).
        self.planner_state_output = self.DeclareStateOutputPort("planner_state", self._xs)

    @staticmethod
    def state_layout(n: int) -> tuple[int, ...]:
        """Sizes of the pieces of ``planner_state``: commanded [q_c; qdot_c] (2n), virtual
        forces (n), mode (1), the other scalars (mode is the first scalar)."""
        return (2 * n, n, 1, len(_SCALARS) - 1)

    @staticmethod
    def status_from_state(x) -> np.ndarray:
        """The ``status`` vector (see the class docstring) of one ``planner_state`` (2n + n +
        scalars) or of a (T, ...) log of them."""
        s = np.asarray(x, float)[..., -len(_SCALARS):]
        return np.stack([s[..., _S[k]] for k in ("replan_requests", "evasive_onsets", "faults",
                                                  "goal_unreachable", "max_di",
                                                  "fault_active")], axis=-1)

    # ------------------------------------------------------------------------------ helpers

    @property
    def num_joints(self) -> int:
        return self._n

    def _initialize(self, context, state):
        x_m = self.measured_state_input.Eval(context)
        x = np.zeros(3 * self._n + len(_SCALARS))
        if np.isfinite(x_m).all():
            x[: 2 * self._n] = self._clamp_state(x_m)
        state.get_mutable_discrete_state(self._xs).SetFromVector(x)

    def _clamp_state(self, x):
        n = self._n
        q = np.clip(x[:n], self._q_lower, self._q_upper)
        v = np.clip(x[n:2 * n], -self._v_limit, self._v_limit)
        return np.concatenate([q, v])

    def _fault_reasons(self, t, x_m, x_p, plan_id, obstacles, reports) -> list[str]:
        reasons = []
        if not np.isfinite(x_m).all():
            reasons.append("measured state is not finite")
        if not np.isfinite(x_p).all():
            reasons.append("planned state is not finite")
        if not np.isfinite(plan_id):
            reasons.append("plan id is not finite")
        reasons += obstacles.problems()
        for r in reports:
            reasons += list(r.problems)
        if t - obstacles.stamp > self._stale_timeout + 1e-9:
            reasons.append(f"perception is stale ({t - obstacles.stamp:.3f} s old)")
        return reasons

    def _evasive_step(self, t, q_c, v_c, obstacles):
        """One tick of the safety trajectory from the commanded state."""
        report, M = self._evaluation.evaluate(q_c, v_c, obstacles, t, with_mass_matrix=True)
        force, _ = joint_virtual_forces(report.di, report.distance_gradient, v_c, self._forces)
        qdd = joint_accelerations(force, M, self._forces.max_acceleration)
        q_next, v_next = integrate_commanded_state(q_c, v_c, qdd, self._dt, self._q_lower,
                                                   self._q_upper, self._v_limit)
        return q_next, v_next, force, report

    def _stop_step(self, q_c, v_c):
        """Controlled stop: eq (10) damping on every joint."""
        M = self._evaluation.mass_matrix(q_c)
        qdd = joint_accelerations(-self._forces.damping * v_c, M, self._forces.max_acceleration)
        q_next, v_next = integrate_commanded_state(q_c, v_c, qdd, self._dt, self._q_lower,
                                                   self._q_upper, self._v_limit)
        # Damping alone decays exponentially; finish the stop once it is negligible.
        v_next = np.where(np.abs(v_next) < 1e-4, 0.0, v_next)
        return q_next, v_next, -self._forces.damping * v_c

    # ------------------------------------------------------------------------------- update

    def _update(self, context, state):
        n = self._n
        t = context.get_time()
        x = context.get_discrete_state(self._xs).value().copy()
        s = x[3 * n:]
        q_c, v_c = x[:n], x[n:2 * n]
        mode = Mode(int(s[_S["mode"]]))

        x_m = self.measured_state_input.Eval(context)
        x_p = self.planned_state_input.Eval(context)
        plan_id = float(self.plan_id_input.Eval(context)[0])
        plan_complete = float(self.plan_complete_input.Eval(context)[0]) > 0.5
        planned_report = self.planned_report_input.Eval(context)
        measured_report = self.measured_report_input.Eval(context)
        obstacles = self.obstacles_input.Eval(context)
        report = None  # the danger the planner acted on this tick
        force = np.zeros(n)

        if not self._enabled:
            if np.isfinite(x_p).all():
                q_c, v_c = x_p[:n], x_p[n:]
            x[:2 * n] = self._clamp_state(np.concatenate([q_c, v_c]))
            s[_S["max_di"]] = max(planned_report.max_di, measured_report.max_di)
            self._store(state, t, x, force, report)
            return

        reasons = self._fault_reasons(t, x_m, x_p, plan_id, obstacles,
                                      (planned_report, measured_report))
        if reasons:
            if mode != Mode.FAULT:
                s[_S["faults"]] += 1
                # The replan after this fault is free only if the fault interrupted a plan
                # (or a pending request); a fault during an evasion keeps counting attempts.
                s[_S["after_fault"]] = float(mode == Mode.NOMINAL or s[_S["awaiting_plan"]] > 0)
                if mode == Mode.NOMINAL and np.isfinite(x_m).all():
                    q_c, v_c = np.split(self._clamp_state(x_m), 2)
            mode = Mode.FAULT
            s[_S["fault_active"]] = 1.0
            s[_S["hold_timer"]] = s[_S["stuck_timer"]] = 0.0
            s[_S["awaiting_plan"]] = 0.0  # re-request after recovery, from where it stopped
            q_c, v_c, force = self._stop_step(q_c, v_c)
        else:
            s[_S["fault_active"]] = 0.0
            if mode == Mode.FAULT:
                mode = Mode.HOLDING if s[_S["goal_unreachable"]] else Mode.EVASIVE
            if mode == Mode.NOMINAL and max(planned_report.max_di,
                                            measured_report.max_di) > self._threshold:
                mode = Mode.EVASIVE
                s[_S["evasive_onsets"]] += 1
                s[_S["hold_timer"]] = s[_S["stuck_timer"]] = 0.0
                q_c, v_c = np.split(self._clamp_state(x_m), 2)
            if mode == Mode.NOMINAL:
                if plan_complete:
                    s[_S["attempts"]] = 0.0
                q_c, v_c = np.split(self._clamp_state(x_p), 2)
                report = planned_report
            else:
                q_c, v_c, force, report = self._evasive_step(t, q_c, v_c, obstacles)
                mode = self._recovery(s, mode, report, measured_report, v_c, x_m[n:], plan_id)
        s[_S["mode"]] = mode
        s[_S["max_di"]] = 0.0 if report is None else report.max_di
        x[:n], x[n:2 * n] = q_c, v_c
        self._store(state, t, x, force, report)

    def _request_replan(self, s, counts: bool):
        s[_S["replan_requests"]] += 1
        s[_S["awaiting_plan"]] = 1.0
        if counts:
            s[_S["attempts"]] += 1
        s[_S["hold_timer"]] = s[_S["stuck_timer"]] = s[_S["after_fault"]] = 0.0
        s[_S["clear_timer"]] = 0.0

    def _recovery(self, s, mode, report, measured_report, v_c, v_m, plan_id) -> Mode:
        """Hold-then-replan logic of EVASIVE and HOLDING (updates the scalars s in place)."""
        if s[_S["awaiting_plan"]]:
            if plan_id >= s[_S["replan_requests"]]:  # the planner answered
                s[_S["awaiting_plan"]] = 0.0
                s[_S["goal_unreachable"]] = 0.0
                return Mode.NOMINAL
            return mode
        max_di = max(report.max_di, measured_report.max_di)
        if max_di > self._threshold:
            s[_S["after_fault"]] = 0.0  # danger again: this is an evasion, not a recovery
        at_rest = (np.abs(v_c).max() < self._rest_speed
                   and np.abs(v_m).max() < self._rest_speed)
        calm = at_rest and max_di <= self._threshold
        dt = self._dt
        s[_S["hold_timer"]] = s[_S["hold_timer"]] + dt if calm else 0.0
        s[_S["stuck_timer"]] = s[_S["stuck_timer"]] + dt if (at_rest and not calm) else 0.0
        held = s[_S["hold_timer"]] >= self._hold_time - 1e-12
        recovering = bool(s[_S["after_fault"]])
        attempts_left = recovering or s[_S["attempts"]] < self._max_replans

        if held and attempts_left:
            self._request_replan(s, counts=not recovering)
            return mode  # EVASIVE or HOLDING until the planner answers with the new plan
        if mode == Mode.EVASIVE:
            if s[_S["stuck_timer"]] >= self._blocked_time - 1e-12:
                s[_S["goal_unreachable"]] = 1.0  # blocked: the safest place is not safe
                s[_S["stuck_timer"]] = 0.0
                return Mode.HOLDING
            if held:  # calm, but the attempts are used up
                s[_S["goal_unreachable"]] = 1.0
                s[_S["hold_timer"]] = 0.0
                return Mode.HOLDING
            return mode
        # HOLDING with the attempts used up: only a scene clear of obstacles (nothing within
        # D_max) for the hold time, a new situation, resets them.
        clear = calm and self._nothing_within_d_max(report, measured_report)
        s[_S["clear_timer"]] = s[_S["clear_timer"]] + dt if clear else 0.0
        if s[_S["clear_timer"]] >= self._hold_time - 1e-12:
            s[_S["attempts"]] = 0.0
            self._request_replan(s, counts=False)
        return mode

    def _nothing_within_d_max(self, *reports) -> bool:
        return all(r.distance.size == 0 or r.distance.min() > self._d_max for r in reports)

    def _store(self, state, t, x, force, report):
        n = self._n
        if report is None:
            report = DangerReport.empty(n, t, self._evaluation.link_names)
        x[2 * n:3 * n] = force
        if not np.isfinite(x).all():  # defensive, unreachable by design: never emit NaN
            previous = state.get_discrete_state(self._xs).value()
            q_prev = previous[:n] if np.isfinite(previous[:n]).all() else np.zeros(n)
            x[:n] = np.where(np.isfinite(x[:n]), x[:n], q_prev)  # hold where it was
            x[n:3 * n] = np.where(np.isfinite(x[n:3 * n]), x[n:3 * n], 0.0)
            x[3 * n:] = np.nan_to_num(x[3 * n:])
        state.get_mutable_discrete_state(self._xs).SetFromVector(x)
        state.get_mutable_abstract_state(self._report_index).set_value(report)
