"""Danger-aware planners: a direct move and RRT-Connect, both judged by ``PathDanger``.

Each planner turns a ``PlanningProblem`` into a ``PlanAnswer``. Both share the last step
(``finish_path``): the joint-space waypoints are timed within the velocity and acceleration
limits and the timed trajectory is checked densely against the obstacles predicted at each
time. Tried in order, the first predicted safe is kept: a C2 spline through the waypoints that
does not stop at them (problem.smooth_path; it may cut corners), rest-to-rest cubic segments
that stay on the checked segments (problem.rest_to_rest_path), and the same at half the speed
(a slower arm has a smaller velocity factor, eq 3). None safe => "no safe path".

* ``DirectPlanner``: the straight joint-space line to the goal (what the task planner replanned
  before danger-aware replanning). Fast, and enough whenever nothing stands in the way.
* ``RrtConnectPlanner``: bidirectional RRT (Kuffner & LaValle 2000) in the joint-limit box,
  seeded, a fixed iteration budget, segments checked every ``edge_resolution_rad`` at the
  plan's peak speed against the obstacles swept over the plan's horizon, then shortcut. It
  tries the direct line first.

Determinism: no decision depends on the wall clock; the only randomness is numpy's generator
seeded by (problem.seed). ``planning_time_s`` is measured and reported, never used.
"""

from __future__ import annotations

import time

import numpy as np

from drake_safety.planning.problem import (
    PathDanger,
    PlanAnswer,
    PlanningProblem,
    PlanStatus,
    rest_to_rest_duration,
    rest_to_rest_path,
    smooth_path,
    swept_obstacles,
    within_joint_limits,
)

#: Time scales tried by ``finish_path`` (1 = at the limits, 2 = half speed).
TIME_SCALES = (1.0, 2.0)


def finish_path(name: str, waypoints, problem: PlanningProblem, danger: PathDanger,
                limit: float, started: float) -> PlanAnswer:
    """Time ``waypoints`` and check the trajectory densely (see the module docstring)."""
    worst, tau = np.inf, 0.0
    candidates = [smooth_path(waypoints, problem.limits)] if len(waypoints) > 2 else []
    candidates += [rest_to_rest_path(waypoints, problem.limits, time_scale=scale)
                   for scale in TIME_SCALES]
    for trajectory in candidates:
        if not within_joint_limits(trajectory, problem.limits):
            continue  # the spline overshoots a joint limit between waypoints
        worst, tau = danger.trajectory_max_di(trajectory, problem.t_start, problem.obstacles,
                                              stop_above=limit)
        if worst <= limit:
            return PlanAnswer(0, PlanStatus.OK, trajectory, "", time.perf_counter() - started,
                              name, worst, limit)
    return PlanAnswer(0, PlanStatus.NO_SAFE_PATH, None,
                      f"{name}: predicted DI {worst:.3g} > {limit:.3g} at {tau:.2f} s into "
                      "the plan", time.perf_counter() - started, name, worst, limit)


def _horizon(problem: PlanningProblem, cap: float) -> float:
    """How far ahead the obstacles are swept for untimed segments: 3x the direct move's
    duration, at most ``cap`` [s]."""
    direct = rest_to_rest_duration(problem.q_goal - problem.q_start, problem.limits.v_limit,
                                   problem.limits.a_limit)
    return min(3.0 * direct + 0.5, cap)


class DirectPlanner:
    """The straight joint-space line from start to goal, timed and checked."""

    name = "direct"

    def __init__(self, danger: PathDanger):
        self.danger = danger

    def plan(self, problem: PlanningProblem) -> PlanAnswer:
        started = time.perf_counter()
        limit = self.danger.limit(problem)
        return finish_path(self.name, [problem.q_start, problem.q_goal], problem, self.danger,
                           limit, started)


class RrtConnectPlanner:
    """RRT-Connect in joint space with danger-checked segments, then shortcutting.

    Args:
        danger: the PathDanger used for every check.
        step_rad: max-norm length of one tree extension [rad].
        max_iterations: tree-growing iterations before "no safe path".
        shortcut_iterations: random shortcut attempts on the found path.
        goal_bias: probability of sampling the goal (the start for the other tree).
        sweep_step_s, horizon_cap_s: the obstacles are swept every sweep_step_s over the
            plan's horizon (at most horizon_cap_s) for the untimed segment checks.
    """

    name = "rrt_connect"

    def __init__(self, danger: PathDanger, step_rad: float = 0.3, max_iterations: int = 1500,
                 shortcut_iterations: int = 60, goal_bias: float = 0.1,
                 sweep_step_s: float = 0.25, horizon_cap_s: float = 6.0):
        if not (step_rad > 0 and max_iterations > 0 and shortcut_iterations >= 0
                and 0 <= goal_bias < 1 and sweep_step_s > 0 and horizon_cap_s > 0):
            raise ValueError("RrtConnectPlanner parameters out of range")
        self.danger = danger
        self.step = float(step_rad)
        self.max_iterations = int(max_iterations)
        self.shortcut_iterations = int(shortcut_iterations)
        self.goal_bias = float(goal_bias)
        self.sweep_step_s = float(sweep_step_s)
        self.horizon_cap_s = float(horizon_cap_s)

    def plan(self, problem: PlanningProblem) -> PlanAnswer:
        started = time.perf_counter()
        limit = self.danger.limit(problem)
        horizon = _horizon(problem, self.horizon_cap_s)
        swept = swept_obstacles(problem.obstacles, problem.t_start, problem.t_start + horizon,
                                self.sweep_step_s)
        speed = problem.limits.v_limit
        q0, q1 = np.asarray(problem.q_start, float), np.asarray(problem.q_goal, float)

        def safe(qa, qb):
            return self.danger.segment_is_safe(qa, qb, speed, swept, limit)

        if safe(q0, q1):
            answer = finish_path(self.name, [q0, q1], problem, self.danger, limit, started)
            if answer.status == PlanStatus.OK:
                return answer
        path = self._grow(q0, q1, problem, safe)
        if path is None:
            return PlanAnswer(0, PlanStatus.NO_SAFE_PATH, None,
                              f"{self.name}: no path found in {self.max_iterations} iterations",
                              time.perf_counter() - started, self.name, np.inf, limit)
        path = self._shortcut(path, np.random.default_rng([problem.seed, 1]), safe)
        return finish_path(self.name, path, problem, self.danger, limit, started)

    # ------------------------------------------------------------------ the two trees

    def _grow(self, q0, q1, problem: PlanningProblem, safe):
        rng = np.random.default_rng([problem.seed, 0])
        lo, hi = problem.limits.q_lower, problem.limits.q_upper
        trees = [([q0], [-1]), ([q1], [-1])]  # (nodes, parent index)
        for _ in range(self.max_iterations):
            a, b = trees
            target = (b[0][0] if rng.random() < self.goal_bias
                      else rng.uniform(lo, hi))
            new = self._extend(a, target, safe)
            if new is not None and self._connect(b, a[0][new], safe):
                path_a = self._path_to_root(a, new)
                path_b = self._path_to_root(b, len(b[0]) - 1)
                path = path_a[::-1] + path_b[1:]  # both end at the joining node
                if trees[0][0][0] is not q0:  # the trees were swapped: a grew from the goal
                    path = path[::-1]
                return path
            trees.reverse()
        return None

    def _extend(self, tree, target, safe):
        nodes, parents = tree
        X = np.asarray(nodes)
        near = int(np.argmin(np.linalg.norm(X - target, axis=1)))
        delta = target - X[near]
        span = float(np.abs(delta).max())
        if span == 0.0:
            return None
        new = X[near] + delta * min(1.0, self.step / span)
        if not safe(X[near], new):
            return None
        nodes.append(new)
        parents.append(near)
        return len(nodes) - 1

    def _connect(self, tree, target, safe) -> bool:
        """Extend ``tree`` towards ``target`` until it reaches it (True) or is trapped."""
        while True:
            new = self._extend(tree, target, safe)
            if new is None:
                return False
            if np.abs(tree[0][new] - target).max() < 1e-12:
                return True

    @staticmethod
    def _path_to_root(tree, index):
        nodes, parents = tree
        path = []
        while index >= 0:
            path.append(nodes[index])
            index = parents[index]
        return path

    def _shortcut(self, path, rng, safe):
        path = list(path)
        for _ in range(self.shortcut_iterations):
            if len(path) <= 2:
                break
            i, j = sorted(rng.choice(len(path), size=2, replace=False))
            if j - i > 1 and safe(path[i], path[j]):
                path = path[:i + 1] + path[j:]
        return path

