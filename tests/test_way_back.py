"""planar_step_in_out end to end: the way back after a person steps in and out (issue 15,
item 6; docs/planning.md, "The way back").

A person steps into the planar arm's way and out within 2.5 s (Table 2), waits low beside the
arm's start and walks off at 5-6 s. The arm's second request (about 4.1 s) is answered with a
detour the other way round; once he has gone, a shortcut asked for from the running detour
takes over. Judged here by hand: the time to goal against a bound built from the straight-line
move from where the arm held, every executed plan re-checked by an independent evaluation, and
the commanded motion within the replanned paths' limits (the switch is smooth).
"""

from __future__ import annotations

import numpy as np
import pytest

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.diagram import SafetyPlannerOf
from drake_safety.planning.mode_machine import Mode
from drake_safety.planning.problem import PlanStatus
from drake_safety.scenario import LoadScenario

NAME = "planar_step_in_out"
#: He has walked off beyond D_max of anything the arm reaches by then (the scenario's last
#: keyframe: (2.6, 0, 0), 1.4 m from the arm's farthest reach of 1.2 m).
T_GONE = 6.0
#: The bound's allowance for noticing (a shortcut look every 0.5 s, doubled once after a
#: refusal while he is still there: 1 s) and for turning round from the detour's motion
#: (braking from 0.5 rad/s at 2 rad/s^2 takes 0.25 s and 0.0625 rad, coming back as long).
NOTICE_S, TURN_S = 1.0, 0.5
DURATION_S = 14.0


@pytest.fixture(scope="module")
def run():
    from drake_safety.run import SimulateScenario

    return SimulateScenario(LoadScenario(NAME), duration=DURATION_S)


def straight_line_by_hand(q0, q1, v, a):
    """D / v + v / a for the joint of the largest move (all joints share v and a here)."""
    d = float(np.max(np.abs(np.asarray(q1) - np.asarray(q0))))
    assert d >= v * v / a  # long enough to reach the speed limit
    return d / v + v / a


def _adoption_times(run):
    """request id -> the time its plan was adopted (row k of the log holds tick k-1)."""
    t, plan_id = run.log["t"], run.log["plan_id"][:, 0]
    dt = run.scenario.simulation.control_period
    return {int(p): float(t[np.flatnonzero(plan_id == p)[0]] - dt)
            for p in np.unique(plan_id) if p > 0}


def test_the_scenario_uses_table_2():
    p = LoadScenario(NAME).safety.danger_params()
    assert (p.d_min, p.d_max, p.v_min, p.v_max, p.threshold) == (0.6, 1.0, -0.5, 0.5, 0.3)


def test_a_shortcut_takes_the_arm_home_soon_after_the_person_has_gone(run):
    """The goal within: he is gone (6 s), plus how far the detour took the arm away from where
    it held meanwhile (at most the time it ran before 6 s, at the same speed), plus the straight
    line from where it held, the lead of the shortcut, and the allowances for noticing and
    turning round. Without shortcuts the detour runs to about 15 s; before this change the
    arm reached the goal at 19.8 s."""
    s = run.summary
    sc = run.scenario
    assert s["goal_reached"] and not s["collision"]
    rest = [r for r in run.planning_records if r.request.start_time is None]
    shortcuts = [r for r in run.planning_records if r.request.start_time is not None]
    adopted = _adoption_times(run)
    detour = [r for r in rest if r.request.request_id in adopted][-1]
    taken = [r for r in shortcuts if r.request.request_id in adopted]
    assert taken, "no shortcut was taken"
    # the summary counts them (the mode machine's counters, logged in the status)
    assert s["shortcuts_adopted"] == len(taken) >= 1
    assert s["shortcut_requests"] == len(shortcuts) >= s["shortcuts_adopted"]
    assert s["shortcuts_refused"] == s["shortcut_requests"] - s["shortcuts_adopted"]
    v, a = sc.task.replan_speed_rad_s, sc.replanner.acceleration_limit_rad_s2
    straight = straight_line_by_hand(detour.request.q_start, sc.task.waypoints[-1], v, a)
    assert 3.0 < straight < 4.0
    lead = taken[0].request.start_time - taken[0].request.time
    away = max(T_GONE - adopted[detour.request.request_id], 0.0)
    bound = T_GONE + away + straight + lead + NOTICE_S + TURN_S
    assert s["time_to_goal_s"] <= bound, (s["time_to_goal_s"], bound)
    # the detour itself would have ended later than the shortcut, by the gain asked for
    detour_end = adopted[detour.request.request_id] + detour.answer.trajectory.end_time()
    assert s["time_to_goal_s"] <= detour_end - sc.replanner.shortcut_min_gain_s
    # no evasion after the detour was adopted: the way back was safe
    mode = run.log["mode"][:, 0]
    after = run.log["t"] >= adopted[detour.request.request_id] + 0.01
    assert (mode[after] == Mode.NOMINAL).all()


def test_every_executed_plan_was_safe_against_what_it_was_planned_for(run):
    """Each executed plan (the rest plans from their adoption, the shortcuts from their switch
    time), every millisecond, by an independent evaluation against its request's obstacles
    moved on at their perceived velocity: DI below its limit, below DI_t."""
    sf = run.scenario.safety
    plant = SafetyPlannerOf(run.diagram).evaluation.plant
    judge = DangerEvaluation(plant, LoadRobotSpheres(run.scenario.robot.spheres_url),
                             sf.danger_params(), sf.effective_mass_cap_kg)
    adopted = _adoption_times(run)
    executed = [r for r in run.planning_records if r.request.request_id in adopted]
    assert len(executed) >= 3
    for rec in executed:
        assert rec.answer.status == PlanStatus.OK
        traj, o = rec.answer.trajectory, rec.request.obstacles
        t0 = (adopted[rec.request.request_id] if rec.request.start_time is None
              else rec.request.start_time)
        worst = 0.0
        for tau in np.r_[np.arange(0.0, traj.end_time(), 1e-3), traj.end_time()]:
            h = t0 + tau - o.stamp
            moved = o.moved(o.p_WC + h * o.v_WC, o.v_WC, o.stamp + h)
            worst = max(worst, judge.evaluate(traj.value(tau).ravel(),
                                              traj.EvalDerivative(tau, 1).ravel(),
                                              moved).max_di)
        assert worst <= rec.answer.di_limit + 1e-9 < sf.threshold


def test_the_way_back_is_within_the_limits_and_smooth_at_the_switch(run):
    """While the arm follows a replanned plan, the commanded speed is within
    task.replan_speed_rad_s and the commanded acceleration (its difference quotient at the
    control period) within replanner.acceleration_limit_rad_s2, the shortcut's switch
    included: it continues the detour's position and velocity."""
    sc = run.scenario
    log = run.log
    v_max, a_max = sc.task.replan_speed_rad_s, sc.replanner.acceleration_limit_rad_s2
    x, t = log["commanded_state"], log["t"]
    following = (log["mode"][:, 0] == Mode.NOMINAL) & (log["plan_id"][:, 0] > 0)
    both = following[1:] & following[:-1]
    v = x[:, 3:]
    assert (np.abs(v[following]) <= v_max * (1 + 1e-6)).all()
    accel = np.diff(v, axis=0) / np.diff(t)[:, None]
    assert (np.abs(accel[both]) <= a_max * (1 + 1e-6)).all()
    dq = np.diff(x[:, :3], axis=0)
    assert (np.abs(dq[both]) <= v_max * np.diff(t)[both, None] * (1 + 1e-6)).all()
    # and the arm moves at the switch: it did not stop to change plans
    for rec in run.planning_records:
        if rec.request.start_time is not None and rec.request.request_id in _adoption_times(run):
            k = int(np.argmin(np.abs(t - rec.request.start_time)))
            assert np.abs(v[k]).max() > 0.1
