"""SafetyPlanner: the paper's safety system (section II.C) as one discrete LeafSystem at 1 kHz.

Each control tick it

1. evaluates the danger (eqs 1-6, ``DangerEvaluation``) at the measured state and, by mode,
   at the plan's next state (NOMINAL: the paper's one-step-ahead trigger) or at the commanded
   state (EVASIVE, HOLDING: the state the safety trajectory integrates);
2. runs the mode machine (planning/mode_machine.py: NOMINAL, EVASIVE, HOLDING, FAULT; the
   replan request and its answer, the timeout and the back-off);
3. acts: follows the plan; or one step of the safety trajectory (per-joint virtual forces of
   eqs 7, 8, 10 with the world's and the arm's own repulsion, qddot_j = F_j / M_jj, within
   the braking curves of the joint limits and of every approach to a fixed body or to the arm
   itself, and the Cartesian speed cap: ``SafetyStep``, safety_step.py); or a controlled stop
   (eq 10 damping on every joint, within the same bounds); or adopts an answered plan; or,
   while a replanned plan runs, takes an answered shortcut over from its switch time (the
   running plan's own state there, position and velocity, is where the shortcut starts: C1).

It executes the plan itself (a table sampled at the control period, planning/task_plan.py), so
the tick has no separate task-planner system; replans come from the ``Replanner`` system
through the ``request`` / ``answer`` ports, off the tick.

State: the mode machine's frozen ``ModeState``, the ``ActivePlan``, the last request and the
reports are abstract state; every number the PID and the loggers read is one discrete vector
(``planner_state``, evaluated in C++ with no Python call), laid out by ``state_layout``:

    commanded [q_c; qdot_c] (2n) | virtual forces (n) | mode (1) | status (STATUS_FIELDS) |
    planned [q; qdot] now (2n) | measured summary (2 + 2K) | planned summary (2 + 2K) |
    commanded acceleration (n)

where a summary is [max DI, min distance (1e3 m with none), DI per obstacle id (K), body region
of that obstacle's worst point (K, -1 while its DI is 0)], taken at the measured state and at
the plan's next state (the latter only in NOMINAL; zeros and 1e3 m otherwise). The commanded
acceleration is the feedforward's qddot (the controller plant's inverse dynamics): the plan's
over the next control period, or what the safety step did to the commanded velocity.

Why integrate a commanded state rather than the measured one, and why points act only above
DI_t: see docs/algorithm.md (the literal readings diverge or never settle). Eq (10)'s qdot is
the commanded joint velocity (the PID makes the measured velocity follow it).

Nothing this system outputs is NaN or unbounded: the commanded state is clamped to the joint
limits and velocity limits, the virtual forces are bounded by Km times the largest finite DI
(the contact floor keeps DI finite) and the acceleration limit, and a NaN input is a fault.
"""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_safety.bodies.fixed_bodies import FixedBodies
from drake_safety.core import clearance_kernels
from drake_safety.core.spheres import SphereSet
from drake_safety.core.virtual_force import VirtualForceParams
from drake_safety.danger_evaluation import (
    DangerEvaluation,
    DangerReport,
    SplitDangerSummary,
    WriteDangerSummary,
)
from drake_safety.planning import mode_machine
from drake_safety.planning.mode_machine import Action, Mode, ModeParams, ModeState, Tick
from drake_safety.planning.problem import JointLimits, PlanAnswer, PlanStatus, ReplanRequest
from drake_safety.planning.scene import scene_change_m, scene_settled
from drake_safety.planning.task_plan import ActivePlan
from drake_safety.planning.timing import min_time_to_goal
from drake_safety.safety_step import ClearanceParams, SafetyStep
from drake_safety.systems.replanner import NoRequest

#: The status block of ``planner_state`` (and the ``status`` output), in order.
STATUS_FIELDS = (
    "replan_requests", "evasive_onsets", "faults", "goal_unreachable", "max_di",
    "fault_active", "replans_executed", "replans_rejected", "replans_timed_out",
    "awaiting_plan", "plan_id", "plan_complete", "fault_kind", "perception_stamp",
    "world_clearance", "self_clearance", "step_flags", "shortcut_requests",
    "shortcuts_adopted", "shortcuts_refused",
)
#: ``fault_kind`` bits: why this tick is a fault (0: it is not).
FAULT_STALE_PERCEPTION, FAULT_INVALID_PERCEPTION, FAULT_INVALID_STATE = 1, 2, 4
FAULT_ARM_STATUS = 8
#: The ``fault_kind`` bits by name, for summaries.
FAULT_KIND_NAMES = {FAULT_STALE_PERCEPTION: "stale perception",
                    FAULT_INVALID_PERCEPTION: "invalid perception",
                    FAULT_INVALID_STATE: "invalid robot state or plan",
                    FAULT_ARM_STATUS: "arm status stale or invalid"}
_STATUS = {name: k for k, name in enumerate(STATUS_FIELDS)}
#: An answered plan must start within this of the commanded configuration [rad] (the arm
#: holds at rest while it waits: it moves far less) ...
PLAN_START_TOLERANCE_RAD = 0.01
#: ... and last at most this long [s] (the table is sampled at the control period).
MAX_PLAN_S = 600.0
#: A shortcut must start within this of the running plan's state at its switch time, in
#: position [rad] and velocity [rad/s]: it takes over without a jump.
SHORTCUT_START_TOLERANCE = 1e-6
_STOPPED = ("controlled stop: no danger evaluated to act on",)
#: The step info of a tick without a safety step: no clearance computed, no flag.
_NO_STEP = np.array([clearance_kernels.NO_CLEARANCE_M, clearance_kernels.NO_CLEARANCE_M, 0.0,
                     0.0])


def _max_abs(a) -> float:
    """max |a_i| of a small finite vector (0 when empty), in scalar Python: a NumPy
    reduction costs more than the arithmetic at this size."""
    values = a.tolist()
    return max(max(values), -min(values)) if values else 0.0


class PlannerMemory(typing.NamedTuple):
    """The planner's abstract state: the mode machine's state, the plan being executed, the
    last replan request, and this tick's reports (at the state acted on, at the measured
    state). Immutable (a NamedTuple: made every tick, it costs a tuple)."""

    modes: ModeState
    plan: ActivePlan
    request: ReplanRequest
    commanded_report: DangerReport
    measured_report: DangerReport

    def __deepcopy__(self, memo):
        return self  # immutable: a tick makes a new one


class SafetyPlanner(LeafSystem):
    """The virtual-force, joint-space, one-step-ahead safety planner, with the plan it guards.

    Input ports:
        measured_state: [q; qdot] of the arm (2n).
        obstacles: the perceived SphereSet (abstract).
        answer: the replanner's PlanAnswer (abstract; read only while a request is pending).

    Output ports:
        planner_state: the discrete vector of the module docstring (C++, no Python call).
        request: the last ReplanRequest (abstract).
        commanded_report, measured_report: DangerReports of this tick (abstract).
        mode_state: the mode machine's ModeState (abstract).
    """

    def __init__(self, evaluation: DangerEvaluation, forces: VirtualForceParams,
                 modes: ModeParams, initial_plan: ActivePlan, *, q_lower, q_upper, v_limit,
                 num_obstacles: int = 1, rest_speed: float = 0.02,
                 stale_timeout: float = 0.05, enabled: bool = True,
                 step: SafetyStep | None = None,
                 shortcut_limits: JointLimits | None = None,
                 scene_change_m: float = 0.05, settled_speed: float = 0.1):
        super().__init__()
        n = evaluation.nv
        self._n = n
        self._evaluation = evaluation
        self._forces = forces
        self._modes = modes
        self._threshold = modes.threshold
        self._dt = modes.dt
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
        if not (rest_speed > 0 and stale_timeout > 0):
            raise ValueError("SafetyPlanner rest_speed and stale_timeout must be > 0")
        if initial_plan.table.shape[1] != 2 * n:
            raise ValueError(f"SafetyPlanner initial plan must have {2 * n} columns")
        if shortcut_limits is not None and shortcut_limits.v_limit.shape != (n,):
            raise ValueError(f"SafetyPlanner shortcut_limits must have {n} joints")
        #: the replanned paths' limits: the direct bound of the shortcut look (None: no look)
        self._shortcut_limits = shortcut_limits
        if not (math.isfinite(scene_change_m) and scene_change_m >= 0
                and math.isfinite(settled_speed) and settled_speed >= 0):
            raise ValueError(f"SafetyPlanner scene_change_m and settled_speed must be finite "
                             f"and >= 0, got {scene_change_m}, {settled_speed}")
        #: a shortcut look asks only if the scene moved more than this since the last
        #: request, and every perceived sphere is now slower than settled_speed
        self._scene_change_m = float(scene_change_m)
        self._settled_speed = float(settled_speed)
        self._v_lower = -self._v_limit
        #: The bounded step of the safety trajectory and of a controlled stop (default: the
        #: default clearance terms, no fixed body; MakeSafetySimulation passes the scenario's).
        self._step = step if step is not None else SafetyStep(
            evaluation, forces, ClearanceParams(), FixedBodies.empty(), q_lower=self._q_lower,
            q_upper=self._q_upper, v_limit=self._v_limit, dt=self._dt)
        if not all(np.array_equal(a, b) for a, b in zip(
                self._step.limits, (self._q_lower, self._q_upper, self._v_limit), strict=True)):
            raise ValueError("SafetyPlanner step: its joint and velocity limits must be the "
                             "planner's")
        self._no_forces = np.zeros(n)  # the forces of a tick that follows a plan
        self._no_forces.setflags(write=False)
        self._rest_speed = float(rest_speed)
        self._stale_timeout = float(stale_timeout)
        self._enabled = bool(enabled)
        self._k = max(int(num_obstacles), 1)
        self._layout = self.state_layout(n, self._k)
        self._offsets = np.cumsum((0,) + self._layout)
        self._empty_report = DangerReport.empty(n, 0.0, evaluation.link_names)

        self.measured_state_input = self.DeclareVectorInputPort("measured_state", 2 * n)
        self.obstacles_input = self.DeclareAbstractInputPort(
            "obstacles", AbstractValue.Make(SphereSet.empty()))
        self.answer_input = self.DeclareAbstractInputPort(
            "answer", AbstractValue.Make(PlanAnswer(0, PlanStatus.OK)))
        #: Optional: 1 while the arm's status is fresh and valid, 0 when its watchdog has
        #: tripped (a real arm over LCM, hardware/lcm_systems.py): a fault, a controlled stop.
        #: Left unconnected (a simulated arm), the status is always good.
        self.arm_status_ok_input = self.DeclareVectorInputPort("arm_status_ok", 1)
        self._arm_status_watched = None  # whether the port is connected (found on first use)

        self._x_index = self.DeclareDiscreteState(int(self._offsets[-1]))
        # One abstract state (Drake copies each abstract value on every update: one copy per
        # tick); its pieces are output ports computed only when read (the replanner at its
        # poll rate, the visualizer at 30 Hz).
        self._memory_index = self.DeclareAbstractState(AbstractValue.Make(PlannerMemory(
            ModeState(), initial_plan, NoRequest(n), self._empty_report, self._empty_report)))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._dt, 0.0, self._update)

        self.planner_state_output = self.DeclareStateOutputPort("planner_state", self._x_index)

        def piece(name, field, model):
            def calc(context, output):
                output.set_value(getattr(self.memory(context), field))
            return self.DeclareAbstractOutputPort(
                name, lambda: AbstractValue.Make(model), calc,
                prerequisites_of_calc={self.abstract_state_ticket(self._memory_index)})

        self.request_output = piece("request", "request", NoRequest(n))
        self.commanded_report_output = piece("commanded_report", "commanded_report",
                                             self._empty_report)
        self.measured_report_output = piece("measured_report", "measured_report",
                                            self._empty_report)
        self.mode_state_output = piece("mode_state", "modes", ModeState())

    # ------------------------------------------------------------------------------ layout

    @staticmethod
    def state_layout(n: int, num_obstacles: int = 1) -> tuple[int, ...]:
        """Sizes of the pieces of ``planner_state`` (module docstring): commanded (2n), forces
        (n), mode (1), status, planned state (2n), measured summary, planned summary,
        commanded acceleration (n)."""
        k = max(int(num_obstacles), 1)
        return (2 * n, n, 1, len(STATUS_FIELDS), 2 * n, 2 + 2 * k, 2 + 2 * k, n)

    #: Names of the pieces of ``state_layout``, in order.
    LAYOUT_NAMES = ("commanded_state", "virtual_forces", "mode", "status", "planned_state",
                    "measured_summary", "planned_summary", "commanded_acceleration")

    def split_state(self, x) -> dict:
        """``planner_state`` (one vector or a (T, ...) log) split into LAYOUT_NAMES."""
        x = np.asarray(x, float)
        o = self._offsets
        return {name: x[..., o[i]:o[i + 1]] for i, name in enumerate(self.LAYOUT_NAMES)}

    @staticmethod
    def split_summary(summary) -> dict:
        """A summary block (or a (T, 2 + 2K) log of them) by piece (SplitDangerSummary)."""
        return SplitDangerSummary(summary)

    @staticmethod
    def status_field(status, name: str):
        """One named column of a status block (or a (T, S) log of them)."""
        return np.asarray(status, float)[..., _STATUS[name]]

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def evaluation(self) -> DangerEvaluation:
        return self._evaluation

    def memory(self, context) -> PlannerMemory:
        return context.get_abstract_state(self._memory_index).get_value()

    def mode_state(self, context) -> ModeState:
        return self.memory(context).modes

    def active_plan(self, context) -> ActivePlan:
        return self.memory(context).plan

    # ----------------------------------------------------------------------------- helpers

    def _clamp(self, x):
        """(q, qdot) of x clamped to the joint and velocity limits (NaN stays NaN; np.clip's
        result, without its per-call overhead)."""
        n = self._n
        return (np.minimum(np.maximum(x[:n], self._q_lower), self._q_upper),
                np.minimum(np.maximum(x[n:2 * n], self._v_lower), self._v_limit))

    def _initialize(self, context, state):
        """The commanded state starts at the measured one (the plan's first state if that is
        not finite), clamped; the summaries report no critical point."""
        x_m = self.measured_state_input.Eval(context)
        plan = self.active_plan(context)
        now = plan.state(context.get_time())
        x = np.zeros(int(self._offsets[-1]))
        x[:self._n], x[self._n:2 * self._n] = self._clamp(
            x_m if np.isfinite(x_m).all() else now)
        o = self._offsets
        x[o[4]:o[5]] = now
        WriteDangerSummary(None, x[o[5]:o[6]])
        WriteDangerSummary(None, x[o[6]:o[7]])
        x[o[7]:o[8]] = plan.acceleration(context.get_time())
        state.get_mutable_discrete_state(self._x_index).SetFromVector(x)

    def _checked(self, answer: PlanAnswer | None, t: float, q_c):
        """(answer, ActivePlan or None): an OK answer's trajectory sampled for adoption; an OK
        answer that cannot be executed (no trajectory, the wrong number of joints, longer than
        MAX_PLAN_S, not starting at rest where the arm holds, NaN) is treated as "no safe
        path"."""
        if answer is None or answer.status != PlanStatus.OK:
            return answer, None
        problem = None
        trajectory = answer.trajectory
        if trajectory is None or trajectory.rows() != self._n or trajectory.cols() != 1:
            problem = "the plan's trajectory is missing or has the wrong size"
        elif not trajectory.end_time() - trajectory.start_time() <= MAX_PLAN_S:
            problem = f"the plan is longer than {MAX_PLAN_S:g} s"
        elif not (np.abs(trajectory.value(trajectory.start_time()).ravel() - q_c).max()
                  <= PLAN_START_TOLERANCE_RAD and np.abs(trajectory.EvalDerivative(
                      trajectory.start_time(), 1)).max() <= self._rest_speed):
            problem = "the plan does not start at rest where the arm holds"
        else:
            plan = ActivePlan.sample(trajectory, answer.request_id, t, self._dt)
            if np.isfinite(plan.table).all():
                return answer, plan
            problem = "the plan's trajectory is not finite"
        return dataclasses.replace(answer, status=PlanStatus.NO_SAFE_PATH, trajectory=None,
                                   reason=problem), None

    def _checked_shortcut(self, answer: PlanAnswer, t: float, plan: ActivePlan,
                          request: ReplanRequest):
        """(answer, the running plan switched to the shortcut, or None): an OK shortcut is
        taken only if its trajectory starts at the running plan's state at the switch time
        (position and velocity, SHORTCUT_START_TOLERANCE), ends strictly before the request's
        ``end_before`` (the plan's end less the least gain), is finite and the switch is not
        past; otherwise it is treated as "no safe path" and the plan runs on."""
        if answer.status != PlanStatus.OK:
            return answer, None
        problem = None
        trajectory = answer.trajectory
        t_switch = request.start_time
        if trajectory is None or trajectory.rows() != self._n or trajectory.cols() != 1:
            problem = "the shortcut's trajectory is missing or has the wrong size"
        elif not trajectory.end_time() - trajectory.start_time() <= MAX_PLAN_S:
            problem = f"the shortcut is longer than {MAX_PLAN_S:g} s"
        elif t_switch is None or t > t_switch + 1e-9:
            problem = "the shortcut's switch time has passed"
        elif not (t_switch + trajectory.end_time() - trajectory.start_time()
                  < request.end_before):
            problem = "the shortcut does not end earlier than the running plan"
        else:
            x_switch = plan.state(t_switch)
            t0 = trajectory.start_time()
            jump_q = np.abs(trajectory.value(t0).ravel() - x_switch[:self._n]).max()
            jump_v = np.abs(trajectory.EvalDerivative(t0, 1).ravel() - x_switch[self._n:]).max()
            if not (jump_q <= SHORTCUT_START_TOLERANCE and jump_v <= SHORTCUT_START_TOLERANCE):
                problem = "the shortcut does not start at the running plan's state"
            else:
                switched = plan.switched(trajectory, answer.request_id, t_switch, t)
                if np.isfinite(switched.table).all():
                    return answer, switched
                problem = "the shortcut's trajectory is not finite"
        return dataclasses.replace(answer, status=PlanStatus.NO_SAFE_PATH, trajectory=None,
                                   reason=problem), None

    def _shortcut_look(self, plan: ActivePlan, t: float, asked: SphereSet,
                       now: SphereSet) -> tuple[float, float, bool]:
        """(remaining_s, direct_s, scene_changed) of ``Tick`` on a shortcut look: the plan's
        time left after the switch time, the lower bound of a move from its state then to its
        end (every plan ends at the goal) within the replanned paths' limits, and whether the
        obstacles ``now`` differ from those the last request was planned against (``asked``)
        by more than scene_change_m and have settled (planning/scene.py)."""
        t_switch = t + self._modes.shortcut_lead
        x = plan.state(t_switch)
        n = self._n
        direct = min_time_to_goal(x[:n], x[n:], plan.table[-1, :n], self._shortcut_limits)
        changed = (scene_change_m(asked, now) > self._scene_change_m
                   and scene_settled(now, self._settled_speed))
        return max(plan.end_time - t_switch, 0.0), direct, changed

    def _fault_reasons(self, context, t, obstacles, reports) -> tuple[tuple[str, ...], int]:
        """(reasons, fault_kind bits): each report's problems (the measured one's cover a
        non-finite measured state and invalid obstacles; the others a non-finite plan), once
        each, and stale perception. A problem of the obstacle set is invalid perception;
        any other report problem an invalid robot state or plan; and, where the arm's status
        is watched (``arm_status_ok``), a tripped watchdog."""
        reasons, kind = [], 0
        perceived = obstacles._problems  # noqa: SLF001 - computed once per set
        for r in reports:
            if r is not None:
                for problem in r.problems:
                    kind |= (FAULT_INVALID_PERCEPTION if problem in perceived
                             else FAULT_INVALID_STATE)
                    if problem not in reasons:
                        reasons.append(problem)
        if t - obstacles.stamp > self._stale_timeout + 1e-9:
            reasons.append(f"perception is stale ({t - obstacles.stamp:.3f} s old)")
            kind |= FAULT_STALE_PERCEPTION
        if self._arm_status_watched and not self.arm_status_ok_input.Eval(context)[0] > 0.5:
            reasons.append("the arm's status is stale or invalid")
            kind |= FAULT_ARM_STATUS
        return tuple(reasons), kind

    @property
    def safety_step(self) -> SafetyStep:
        return self._step

    def _step_acceleration(self, v_to, v_from):
        """The feedforward's qddot of a safety step: what it did to the commanded velocity,
        within +-max_acceleration (only a clamp at a joint limit, the last resort, jumps)."""
        a = self._forces.max_acceleration
        return np.minimum(np.maximum((v_to - v_from) / self._dt, -a), a)

    def _evasive_step(self, q_c, v_c, report, M):
        """One tick of the safety trajectory from the commanded state: eqs (7), (8), (10) with
        the world's and the arm's own repulsion, within the braking curves and the speed caps
        (SafetyStep, core/clearance_kernels.safe_step)."""
        return self._step.evade(q_c, v_c, report, M)

    def _stop_step(self, q_c, v_c, M=None):
        """Controlled stop: eq (10) damping on every joint, within the braking curves (M: the
        mass matrix at q_c, if this tick already has it)."""
        if M is None:
            M = self._evaluation.mass_matrix(q_c)
        q, v, force = self._step.stop(q_c, v_c, M)
        # Damping alone decays exponentially; finish the stop once it is negligible.
        return q, np.where(np.abs(v) < 1e-4, 0.0, v), force

    # ------------------------------------------------------------------------------ update

    def _update(self, context, state):
        n, dt = self._n, self._dt
        t = context.get_time()
        o = self._offsets
        # The State of an unrestricted update starts as a copy of the current one: the new
        # planner_state is written in place (no copy out and back in).
        x = state.get_mutable_discrete_state(self._x_index).get_mutable_value()
        q_c, v_c = x[:n].copy(), x[n:2 * n].copy()
        memory: PlannerMemory = context.get_abstract_state(self._memory_index).get_value()
        modes, plan, request = memory.modes, memory.plan, memory.request
        x_m = self.measured_state_input.Eval(context)
        obstacles = self.obstacles_input.Eval(context)
        evaluate = self._evaluation.evaluate
        # a finite sum means every entry is finite (NaN and inf propagate); else check each
        finite_m = math.isfinite(sum(x_m.tolist())) or bool(np.isfinite(x_m).all())

        # a non-finite measured state gives a report with problems (a fault), never "safe"
        measured = evaluate(x_m[:n], x_m[n:], obstacles, t, summary=x[o[5]:o[6]])
        planned = commanded = M = None
        if modes.mode == Mode.NOMINAL or not self._enabled:
            nxt = plan.state(t + dt)
            planned = evaluate(nxt[:n], nxt[n:], obstacles, t, summary=x[o[6]:o[7]])
        else:
            WriteDangerSummary(None, x[o[6]:o[7]])
            commanded, M = evaluate(q_c, v_c, obstacles, t, with_mass_matrix=True)
        if self._arm_status_watched is None:  # connections never change once built
            self._arm_status_watched = self.arm_status_ok_input.HasValue(context)
        reasons, fault_kind = self._fault_reasons(context, t, obstacles,
                                                  (measured, planned, commanded))
        di_m = measured.max_di
        force = self._no_forces
        stepped = False  # whether the safety step (evasion or stop) moved the command

        accel = None  # the commanded acceleration: the plan's, unless a safety step ran
        if not self._enabled:  # --no-safety: the plan drives the arm, danger only logged
            q_c, v_c = self._clamp(plan.state(t))
            acted = planned
        else:
            answer = adopted = None
            remaining, direct, changed = 0.0, math.inf, True
            if modes.pending is not None:
                answer = self.answer_input.Eval(context)
                if answer.request_id == modes.pending.request_id:
                    answer, adopted = (
                        self._checked(answer, t, q_c) if modes.pending.switch_time is None
                        else self._checked_shortcut(answer, t, plan, request))
            elif (t >= modes.shortcut_at - 1e-9 and self._shortcut_limits is not None
                  and mode_machine.shortcut_due(modes, t, self._modes)):
                remaining, direct, changed = self._shortcut_look(plan, t, request.obstacles,
                                                                 obstacles)
            # v_c is finite (clamped; the defensive check below); x_m's speed only if finite
            at_rest = (finite_m and _max_abs(v_c) < self._rest_speed
                       and _max_abs(x_m[n:]) < self._rest_speed)
            tick = Tick(t, reasons,
                        trigger_di=max(planned.max_di if planned else 0.0, di_m),
                        acting_di=max(commanded.max_di if commanded else 0.0, di_m),
                        at_rest=at_rest, answer=answer, remaining_s=remaining,
                        direct_s=direct, scene_changed=changed)
            new_modes, action = mode_machine.step(modes, tick, self._modes)
            acted = None
            if action == Action.FOLLOW_PLAN:
                q_c, v_c = self._clamp(plan.state(t))
                acted = planned
            elif action == Action.ADOPT_SHORTCUT:  # the same state as the plan's until the switch
                plan = adopted
                q_c, v_c = self._clamp(plan.state(t))
                acted = planned
            elif action == Action.ADOPT_PLAN:
                plan = adopted
                q_c, v_c = self._clamp(plan.state(t))
                acted = commanded
            elif action in (Action.SEED_AND_STOP, Action.STOP):
                if action == Action.SEED_AND_STOP and finite_m:
                    q_c, v_c = self._clamp(x_m)
                    M = None  # evaluated at the old commanded state, if at all
                v_from = v_c
                q_c, v_c, force = self._stop_step(q_c, v_c, M)
                accel = self._step_acceleration(v_c, v_from)
                stepped = True
            else:  # SEED_AND_EVADE, EVADE
                if action == Action.SEED_AND_EVADE or commanded is None:
                    if action == Action.SEED_AND_EVADE:
                        q_c, v_c = self._clamp(x_m)
                    commanded, M = evaluate(q_c, v_c, obstacles, t, with_mass_matrix=True)
                acted = commanded
                v_from = v_c
                q_c, v_c, force = self._evasive_step(q_c, v_c, commanded, M)
                accel = self._step_acceleration(v_c, v_from)
                stepped = True
            if new_modes.pending is not None and new_modes.pending is not modes.pending:
                p = new_modes.pending
                if p.switch_time is None:  # from rest, where the arm holds
                    request = ReplanRequest(p.request_id, p.time, q_c.copy(), p.deadline,
                                            obstacles)
                else:  # a shortcut from the running plan's state at the switch time
                    x_switch = plan.state(p.switch_time)
                    request = ReplanRequest(
                        p.request_id, p.time, x_switch[:n].copy(), p.deadline, obstacles,
                        v_start=x_switch[n:].copy(), start_time=p.switch_time,
                        end_before=plan.end_time - self._modes.shortcut_gain)
            modes = new_modes

        c = modes.counters
        info = self._step.info if stepped else _NO_STEP
        x[o[3]:o[4]] = (c.replan_requests, c.evasive_onsets, c.faults, modes.goal_unreachable,
                        acted.max_di if acted is not None else 0.0, modes.fault_active,
                        c.replans_executed, c.replans_rejected, c.replans_timed_out,
                        modes.pending is not None, plan.plan_id, plan.complete(t),
                        fault_kind, obstacles.stamp, info[clearance_kernels.INFO_WORLD],
                        info[clearance_kernels.INFO_SELF], info[clearance_kernels.INFO_FLAGS],
                        c.shortcut_requests, c.shortcuts_adopted, c.shortcuts_refused)
        x[:n], x[n:2 * n], x[o[1]:o[2]] = q_c, v_c, force
        x[o[2]] = modes.mode
        x[o[4]:o[5]] = plan.state(t)
        x[o[7]:o[8]] = plan.acceleration(t) if accel is None else accel
        if not math.isfinite(sum(x.tolist())) and not np.isfinite(x).all():  # never NaN
            previous = context.get_discrete_state(self._x_index).value()
            bad = ~np.isfinite(x)
            x[:] = np.where(bad, np.nan_to_num(previous), x)
            x[n:3 * n][bad[n:3 * n]] = 0.0  # hold still where a speed or force is not finite
            x[o[7]:o[8]][bad[o[7]:o[8]]] = 0.0  # and do not accelerate
        if acted is None:  # a controlled stop: no danger was evaluated to act on
            acted = DangerReport.empty(n, t, self._evaluation.link_names, _STOPPED)
        state.get_mutable_abstract_state(self._memory_index).set_value(PlannerMemory(
            modes, plan, request, acted, measured))
