"""The paper's planar scenarios end to end, judged through summary.json (issue: Figs. 5, 6).

Each scenario is simulated once per module (with and without safety) and shared by the tests.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_reproduces_reference

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.diagram import HumanBodiesOf, SafetyPlannerOf, WorldPlant
from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SUMMARY_KEYS, WriteRunOutputs
from drake_safety.scenario import LoadScenario


def test_clear_with_safety_clears_both_obstacles_and_reaches_the_goal(runs):
    s = runs("planar_clear").summary
    assert not s["collision"]
    assert s["min_distance_m"] > 0.05
    assert s["cleared"], s["final_danger_index"]  # ends with every DI below DI_t
    assert s["evasive_onsets"] == 1
    # The arm stays further from the lower, approaching obstacle (paper, Fig. 5).
    d = dict(zip(s["obstacle_names"], s["min_distance_per_obstacle_m"], strict=True))
    assert d["lower"] > d["upper"]
    # Once calm it gets a plan around the upper obstacle and reaches its goal.
    assert s["goal_reached"] and not s["goal_unreachable"]
    assert s["replans_executed"] == 1 and s["replan_requests"] == 1
    assert s["planning_time_s"]["calls"] == 1 and s["planning_time_s"]["max"] > 0
    assert s["time_to_goal_s"] is not None and s["time_to_goal_s"] < s["duration_s"]
    assert s["final_joint_speed_rad_s"] < 0.02
    assert s["joint_limits_respected"]
    assert s["faults"] == 0


def test_clear_replans_under_the_upper_obstacle(runs):
    """The executed replan folds the outer links (q2 well below 0) to pass below the upper
    obstacle, where the straight way to the goal is unsafe; along it the plan's next state
    (the one-step-ahead check) stays below DI_t, so the arm never evades again."""
    log = runs("planar_clear").log
    mode, plan_id = log["mode"][:, 0], log["plan_id"][:, 0]
    replanned = plan_id == 1
    assert replanned.any() and (mode[replanned] == Mode.NOMINAL).all()
    assert log["planned_state"][replanned, 1].min() < -0.5
    threshold = LoadScenario("planar_clear").safety.threshold
    assert log["max_di_planned"][replanned, 0].max() < threshold
    assert log["max_di_measured"][replanned, 0].max() < threshold
    onsets = np.count_nonzero((mode[1:] == Mode.EVASIVE) & (mode[:-1] == Mode.NOMINAL))
    assert onsets == 1


def test_return_completes_after_three_visits(runs):
    """A person steps into the way three times and stays a step away: each visit is evaded,
    each calm gets a checked plan, and the task completes (a budget of three replans would
    have been used up before the last visit). The way back after the third visit is asked
    for while he walks to his last place (8-9 s): checked against him moving on at his
    velocity, it meets him where he stops, so it is evaded once more (the fourth onset,
    about 10 s), and the next calm's plan takes the arm home."""
    r = runs("planar_return")
    s, log = r.summary, r.log
    assert not s["collision"] and s["harmless"]
    assert s["evasive_onsets"] == 4
    onsets = r.log["t"][np.flatnonzero(np.diff(
        (r.log["mode"][:, 0].round() == Mode.EVASIVE).astype(int)) == 1) + 1]
    assert 9.5 < onsets[-1] < 11.0  # after his last visit (6.5-8 s), while the arm goes home
    assert s["replans_executed"] >= 3 and s["replan_requests"] > 3
    assert s["goal_reached"] and not s["goal_unreachable"]
    # at the end the person stands within D_max of the arm, with DI well below DI_t
    scenario = LoadScenario("planar_return")
    assert s["min_distance_per_obstacle_m"][0] < scenario.safety.d_max
    assert log["true_distances"][-1, 0] < scenario.safety.d_max
    assert s["final_danger_index"] < 0.5 * scenario.safety.threshold


@pytest.mark.parametrize("name", ["planar_clear", "planar_return"])
def test_every_executed_plan_was_safe_against_what_it_was_planned_for(runs, name):
    """Each plan the arm executed, sampled every millisecond from the tick it was adopted at
    (read from the log), by an independent evaluation against the obstacles of its request
    moved on at their perceived velocity, keeps DI below the plan limit and so below DI_t."""
    from drake_safety.planning.problem import PlanStatus

    r = runs(name)
    sf = r.scenario.safety
    station = r.diagram
    plant = SafetyPlannerOf(station).evaluation.plant
    judge = DangerEvaluation(plant, LoadRobotSpheres(r.scenario.robot.spheres_url),
                             sf.danger_params(), sf.effective_mass_cap_kg)
    t, plan_id = r.log["t"], r.log["plan_id"][:, 0]
    executed = [rec for rec in r.planning_records if rec.answer.status == PlanStatus.OK
                and (plan_id == rec.request.request_id).any()]
    from_rest = [rec for rec in executed if rec.request.start_time is None]
    assert len(from_rest) == r.summary["replans_executed"] >= 1
    dt = r.scenario.simulation.control_period
    for rec in executed:
        traj, o = rec.answer.trajectory, rec.request.obstacles
        # row k of the log holds tick k-1's result: the plan was adopted at t[k] - dt; a
        # shortcut (asked while a plan ran) starts at its switch time
        t_adopt = t[np.flatnonzero(plan_id == rec.request.request_id)[0]] - dt
        assert t_adopt > rec.request.time + r.scenario.replanner.latency_s - 1e-9
        if rec.request.start_time is not None:
            assert t_adopt <= rec.request.start_time + 1e-9
            t_adopt = rec.request.start_time
        worst = 0.0
        for tau in np.r_[np.arange(0.0, traj.end_time(), 1e-3), traj.end_time()]:
            h = t_adopt + tau - o.stamp
            moved = o.moved(o.p_WC + h * o.v_WC, o.v_WC, o.stamp + h)
            worst = max(worst, judge.evaluate(traj.value(tau).ravel(),
                                              traj.EvalDerivative(tau, 1).ravel(),
                                              moved).max_di)
        assert worst <= rec.answer.di_limit + 1e-9 < sf.threshold


def test_a_run_is_deterministic():
    """The same scenario twice: the same plans, the same motion (the planner is seeded)."""
    from drake_safety.run import SimulateScenario

    a, b = (SimulateScenario(LoadScenario("planar_return"), duration=6.0) for _ in range(2))
    assert a.summary["replans_executed"] >= 1
    np.testing.assert_array_equal(a.log["measured_state"], b.log["measured_state"])
    np.testing.assert_array_equal(a.log["status"], b.log["status"])


def test_return_without_safety_makes_contact(runs):
    assert runs("planar_return", safety=False).summary["collision"]


def test_clear_without_safety_hits_an_obstacle(runs):
    s = runs("planar_clear", safety=False).summary
    assert s["collision"]
    assert s["evasive_onsets"] == 0 and s["time_evasive_s"] == 0.0


def test_pass_evades_then_completes_the_task(runs):
    s = runs("planar_pass").summary
    assert not s["collision"]
    assert s["evasive_onsets"] >= 1
    assert s["replan_requests"] >= 1
    assert s["goal_reached"], s["goal_error_rad"]
    assert not s["goal_unreachable"]
    assert s["cleared"]


def test_pass_without_safety_makes_contact(runs):
    assert runs("planar_pass", safety=False).summary["collision"]


def test_blocked_settles_between_the_obstacles(runs):
    r = runs("planar_blocked")
    s, log = r.summary, r.log
    assert not s["collision"]
    assert s["final_joint_speed_rad_s"] < 1e-3  # settled: joint speeds ~ 0
    # No oscillation over the last 2 s: joint angles move by less than a milliradian.
    t = log["t"]
    tail = log["measured_state"][t > t[-1] - 2.0, :3]
    assert np.ptp(tail, axis=0).max() < 1e-3
    # It cannot clear them (DI stays above DI_t, paper Fig. 6): after blocked_time_s at rest
    # it holds at this safest place and reports the goal unreachable.
    assert not s["cleared"] and s["final_danger_index"] > LoadScenario(
        "planar_blocked").safety.threshold
    assert s["goal_unreachable"] and not s["goal_reached"]
    assert log["mode"][-1, 0] == Mode.HOLDING
    # Balanced in DI: the worst critical point of each obstacle has the same danger (eq 8).
    station = r.diagram
    plant = WorldPlant(station)
    humans = HumanBodiesOf(station)
    scenario = r.scenario
    evaluation = DangerEvaluation(plant, LoadRobotSpheres(scenario.robot.spheres_url),
                                  scenario.safety.danger_params())
    x = log["measured_state"][-1]
    report = evaluation.evaluate(x[:3], x[3:], humans.true_spheres_at(t[-1]))
    di_upper, di_lower = (report.di[report.obstacle == k].max() for k in (0, 1))
    assert di_upper == pytest.approx(di_lower, rel=0.01)


def test_blocked_without_safety_hits_an_obstacle(runs):
    assert runs("planar_blocked", safety=False).summary["collision"]


def test_outputs_are_written(runs, tmp_path):
    r = runs("planar_pass", safety=False)
    WriteRunOutputs(r, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == set(SUMMARY_KEYS)
    with np.load(tmp_path / "log.npz", allow_pickle=False) as log:
        assert log["t"].shape[0] == log["measured_state"].shape[0]
        assert np.isfinite(log["commanded_state"]).all()
    for png in ("joints.png", "distance.png", "danger_index.png", "tool.png", "mode.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    assert not (tmp_path / "playback.html").exists()  # nothing recorded without meshcat


@pytest.mark.parametrize("name", ["planar_clear", "planar_pass", "planar_blocked",
                                  "planar_return"])
def test_control_path_is_finite_and_bounded(runs, name):
    r = runs(name)
    log = r.log
    for key in ("commanded_state", "virtual_forces", "effort"):
        assert np.isfinite(log[key]).all(), key
    plant = WorldPlant(r.diagram)
    limits = plant.GetEffortUpperLimits()
    assert (np.abs(log["effort"]) <= limits + 1e-9).all()
    v_limit = plant.GetVelocityUpperLimits()
    assert (np.abs(log["commanded_state"][:, 3:]) <= v_limit + 1e-9).all()


def test_tool_position_is_logged_and_the_closest_obstacle_named(runs):
    r = runs("planar_pass")
    log, s = r.log, r.summary
    assert log["ee_position"].shape == (log["t"].shape[0], 3)
    # planar_3dof names no tool frame: the last sphere body's origin (link3's, the elbow of
    # the last joint) is logged, 0.4 m links turning about -y (positive q raises the arm).
    q = log["measured_state"][:, :3]
    x = 0.4 * (np.cos(q[:, 0]) + np.cos(q[:, 0] + q[:, 1]))
    z = 0.4 * (np.sin(q[:, 0]) + np.sin(q[:, 0] + q[:, 1]))
    np.testing.assert_allclose(log["ee_position"][:, 0], x, atol=1e-9)
    np.testing.assert_allclose(log["ee_position"][:, 2], z, atol=1e-9)
    np.testing.assert_allclose(log["ee_position"][:, 1], 0.0, atol=1e-9)
    assert s["closest_person"] == s["obstacle_names"][0]
    assert s["closest_body_region"] == "none"  # a plain sphere obstacle is no body part
    assert s["max_danger_obstacle"] == s["obstacle_names"][0]
    assert s["max_danger_body_region"] == "none"
    assert log["obstacle_di"].max() == pytest.approx(s["max_danger_index"])


@pytest.mark.parametrize("name", ["planar_clear", "planar_pass", "planar_blocked",
                                  "planar_return", "planar_step_in_out"])
@pytest.mark.parametrize("safety", [True, False])
def test_reproduces_the_reference_summary(runs, name, safety):
    """The stored reference (tests/data/reference_summaries.json; regenerated only for a
    deliberate change of behaviour)."""
    assert_reproduces_reference(runs(name, safety=safety).summary, name, safety)
