"""The planning configs (``task:`` and ``replanner:`` of a scenario) and their validation.

``TaskConfig`` is the nominal task (planning/task_plan.py); ``ReplannerConfig`` the
danger-aware replanner (systems/replanner.py, the planners of planning/registry.py) and its
protocol with the safety planner. Each validates its own fields (``Validate(where, path)``).

The planner a scenario may name is checked against ``PLANNER_NAMES``, not against the
registry: validating a name does not import the planners (and Drake's trajectory optimization
with them); planning/registry.py asserts that its registry has exactly these names.
"""

import dataclasses
import math
from dataclasses import field

from drake_safety.validation import finite, join, require

#: The planners ``replanner.planner`` may name (planning/registry.py's ``PLANNERS``).
PLANNER_NAMES = ("direct", "rrt_connect", "trajopt")

@dataclasses.dataclass
class TaskConfig:
    """The nominal task: joint-space waypoints [rad] reached at the given times [s].

    The nominal trajectory is a cubic spline with zero end velocities through the waypoints.
    The goal is the last waypoint.
    """

    waypoints: list[list[float]] = field(
        default_factory=lambda: [[0.0, 0.0, 0.0], [math.pi / 2, 0.0, 0.0]]
    )
    times: list[float] = field(default_factory=lambda: [0.0, 4.0])
    goal_tolerance_rad: float = 0.02
    #: Peak joint speed of a replanned trajectory [rad/s] (planning/problem.py: its segments
    #: are timed so that no joint goes faster; capped by the model's velocity limits).
    replan_speed_rad_s: float = 0.5

    def Validate(self, where: str = "<config>", path: str = "task",
                 initial_q: list[float] | None = None):
        """Args: initial_q: the arm's initial configuration (``robot.initial_q``): the task
        starts there, with one angle per joint; None: the first waypoint's size."""
        n = len(self.waypoints[0]) if initial_q is None and self.waypoints else (
            len(initial_q or ()))
        require(len(self.waypoints) >= 1, where, join(path, "waypoints"),
                "needs at least one waypoint")
        require(len(self.waypoints) == len(self.times), where, join(path, "times"),
                f"must have one time per waypoint ({len(self.waypoints)}), got "
                f"{len(self.times)}")
        for k, w in enumerate(self.waypoints):
            require(len(w) == n and finite(w), where, f"{join(path, 'waypoints')}[{k}]",
                    f"must be {n} finite joint angles")
        require(finite(self.times)
                and all(b > a for a, b in zip(self.times, self.times[1:], strict=False)),
                where, join(path, "times"), "must be finite and strictly increasing")
        require(len(self.times) == 0 or self.times[0] >= 0, where, join(path, "times"),
                "must start at >= 0")
        require(initial_q is None or len(self.waypoints[0]) != n
                or all(abs(a - b) <= 1e-6 for a, b in zip(self.waypoints[0], initial_q,
                                                            strict=True)),
                where, f"{join(path, 'waypoints')}[0]",
                f"must equal robot.initial_q {initial_q} (the task starts where the arm is; a "
                "jump would be a step command)")
        require(finite([self.goal_tolerance_rad]) and self.goal_tolerance_rad > 0, where,
                join(path, "goal_tolerance_rad"), "must be > 0")
        require(finite([self.replan_speed_rad_s]) and self.replan_speed_rad_s > 0, where,
                join(path, "replan_speed_rad_s"), "must be > 0")


@dataclasses.dataclass
class ReplannerConfig:
    """The danger-aware replanner (planning/, systems/replanner.py) and its protocol.

    After an evasion, once the arm has been calm for ``safety.hold_time_s``, the safety planner
    requests a plan from where the arm holds to the goal; the replanner answers with a path
    predicted safe (DI <= danger_margin x DI_t along it, at its own speed, against the obstacles
    as last perceived moved on at their velocity), "no safe path" or "timed out".
    """

    #: ``rrt_connect`` (tries the direct line first), ``direct`` (the straight line only) or
    #: ``trajopt`` (Drake's KinematicTrajectoryOptimization; slower, docs/planning.md).
    planner: str = "rrt_connect"
    #: Modelled planning latency, in simulated time: the answer comes this long after the
    #: request (the arm holds meanwhile) [s].
    latency_s: float = 0.2
    #: The safety side waits this long for an answer, then holds and retries [s].
    timeout_s: float = 1.0
    #: After "no safe path" or a timeout: wait this long before asking again, doubling up to
    #: ``backoff_cap_s`` (reset when a plan is executed) [s].
    backoff_initial_s: float = 0.5
    backoff_cap_s: float = 4.0
    #: How often the replanner reads its request input [s].
    poll_period_s: float = 0.01
    #: Joint acceleration limit of planned paths [rad/s^2] (their peak speed is
    #: ``task.replan_speed_rad_s``, capped by the model's velocity limits).
    acceleration_limit_rad_s2: float = 2.0
    #: A plan is predicted safe while DI <= danger_margin x safety.threshold along it.
    danger_margin: float = 0.7
    #: Time step of the dense danger check of a planned trajectory [s].
    check_step_s: float = 0.005
    #: RRT-Connect: tree-growing iterations before "no safe path".
    max_iterations: int = 1500
    #: Seed of the sampling planner (each request adds its id): runs are deterministic.
    seed: int = 0
    #: While a replanned plan runs, look this often for a shortcut from where the arm will be
    #: (its position and velocity a latency ahead), and wait at least this long after a refused
    #: one (doubling to ``backoff_cap_s``); 0: never (docs/planning.md, "The way back") [s].
    shortcut_period_s: float = 0.5
    #: Ask for a shortcut only when the plan's remaining time exceeds a lower bound of the
    #: direct move by more than this; take one only if it ends at least this much earlier [s].
    shortcut_min_gain_s: float = 0.5
    #: ... and only when the perceived obstacles have moved by more than this since the last
    #: request (planning/scene.py: against the same obstacles the same way would be found) [m].
    shortcut_scene_change_m: float = 0.05
    #: ... and have settled: every perceived sphere slower than this (a plan is checked against
    #: the obstacles moved on at their velocity; a person walking off may stop) [m/s].
    shortcut_settled_speed_m_s: float = 0.1

    def Validate(self, where: str = "<config>", path: str = "replanner",
                 control_period: float = 0.0):
        """Args: control_period: the safety planner's period (``simulation.control_period``):
        an answer reaches it up to a control period after the replanner sends it."""
        require(self.planner in PLANNER_NAMES, where, join(path, "planner"),
                f"must be one of {sorted(PLANNER_NAMES)}, got {self.planner!r}")
        for name in ("latency_s", "timeout_s", "backoff_initial_s", "backoff_cap_s",
                     "poll_period_s", "acceleration_limit_rad_s2", "danger_margin",
                     "check_step_s"):
            v = getattr(self, name)
            low_ok = v >= 0 if name == "latency_s" else v > 0
            require(finite([v]) and low_ok, where, join(path, name),
                    f"must be {'>= 0' if name == 'latency_s' else '> 0'}, got {v}")
        require(self.danger_margin <= 1.0, where, join(path, "danger_margin"),
                "must be <= 1 (a plan is predicted safe below danger_margin * safety.threshold)")
        require(self.backoff_initial_s <= self.backoff_cap_s, where, join(path, "backoff_cap_s"),
                f"must be >= {join(path, 'backoff_initial_s')} ({self.backoff_initial_s})")
        require(self.max_iterations > 0, where, join(path, "max_iterations"), "must be > 0")
        slowest = self.latency_s + self.poll_period_s + control_period
        require(slowest < self.timeout_s, where, join(path, "timeout_s"),
                f"must exceed {join(path, 'latency_s')} + {join(path, 'poll_period_s')} + the "
                f"control period ({slowest:g} s), or every answer would come too late and the "
                "arm would hold for good")
        require(self.seed >= 0, where, join(path, "seed"), "must be >= 0")
        require(finite([self.shortcut_period_s])
                and 0 <= self.shortcut_period_s <= self.backoff_cap_s,
                where, join(path, "shortcut_period_s"),
                f"must be in [0, {join(path, 'backoff_cap_s')} = {self.backoff_cap_s}] (0: no "
                f"shortcuts), got {self.shortcut_period_s}")
        for name, strict in (("shortcut_min_gain_s", True), ("shortcut_scene_change_m", False),
                             ("shortcut_settled_speed_m_s", False)):
            v = getattr(self, name)
            require(finite([v]) and (v > 0 if strict else v >= 0), where, join(path, name),
                    f"must be {'>' if strict else '>='} 0, got {v}")
