"""The paper's experiment and the CRS A460 scenarios end to end, through summary.json and the log.

Each scenario is simulated once per module and shared by the tests; without safety the
contacts happen within the first seconds, so those runs are shorter.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_reproduces_reference

from drake_safety.diagram import ControllerPlant, HumanBodiesOf, SafetyPlannerOf, WorldPlant
from drake_safety.planning.mode_machine import Mode
from drake_safety.scenario import LoadScenario


def _evasion(log):
    """Indices of the first evasive stretch (mode EVASIVE)."""
    evasive = np.flatnonzero(log["mode"][:, 0].round() == Mode.EVASIVE)
    assert evasive.size, "the safety system never evaded"
    gaps = np.flatnonzero(np.diff(evasive) > 1)
    end = evasive[gaps[0]] if gaps.size else evasive[-1]
    return evasive[0], end


def test_fig7_the_arm_moves_up_and_away_from_the_person(runs):
    r = runs("crs_fig7")
    s, log = r.summary, r.log
    assert not s["collision"] and s["min_distance_m"] > 0.2
    assert s["obstacle_names"] == ["operator"] and s["closest_person"] == "operator"
    assert s["closest_body_region"] in ("hand", "forearm")  # he reaches with his hands
    start, end = _evasion(log)
    ee = log["ee_position"]
    # The tool rises over the evasion (paper: "the robot moves upwards")...
    assert ee[start:end + 1, 2].max() - ee[start, 2] >= 0.05
    assert ee[end, 2] > ee[start, 2]
    # ...and away from him: its horizontal distance from his pelvis grows.
    person = log["human_positions"][:, :2]
    horizontal = np.linalg.norm(ee[:, :2] - person, axis=1)
    assert horizontal[end] > horizontal[start] + 0.3
    # He lowers his hands and steps back: the arm replans and completes its task.
    assert s["goal_reached"] and s["replans_executed"] >= 1
    assert s["time_to_goal_s"] > 7.0  # not before he has stepped back (t = 7-8.2 s)
    # While he stands there with his hands up no path is safe: the arm holds (HOLDING,
    # goal unreachable while it lasts) and asks again after a back-off, then goes on.
    assert s["replans_rejected"] >= 1
    mode = log["mode"][:, 0].round()
    holding = np.flatnonzero(mode == Mode.HOLDING)
    assert holding.size and (mode[holding[-1]:] == Mode.NOMINAL).sum() > 0
    unreachable = log["status"][:, 3]
    assert unreachable[holding].max() == 1.0 and unreachable[-1] == 0.0
    requests = np.flatnonzero(np.diff(log["status"][:, 0]) > 0) + 1
    assert np.diff(log["t"][requests]).min() >= r.scenario.replanner.backoff_initial_s - 1e-9
    assert s["joint_limits_respected"] and s["max_effort_fraction"] <= 1.0


def test_fig7_without_safety_touches_his_hands(runs):
    s = runs("crs_fig7", safety=False).summary
    assert s["collision"]
    assert s["closest_body_region"] in ("hand", "forearm", "upper_arm")


def test_two_people_opposing_forces_no_collision_no_oscillation(runs):
    r = runs("crs_two_people")
    s, log = r.summary, r.log
    assert s["obstacle_names"] == ["left_person", "right_person"]
    assert not s["collision"] and s["min_distance_m"] > 0.2
    # Both people push the waist (joint 1) in opposite directions at the same time (eq 8):
    # while evasive, points of both people are above the activation level together.
    start, end = _evasion(log)
    both = (log["obstacle_di"][start:end, :2] > LoadScenario("crs_two_people").safety
            .threshold).all(axis=1)
    assert both.any()
    # No sustained oscillation: the waist's velocity changes sign at most a few times, and
    # the arm comes to rest while they stand there (t = 4-6 s).
    t, v = log["t"], log["measured_state"][:, 6:]
    still = (t > 4.0) & (t < 6.0)
    assert (np.diff(np.sign(v[still, 0][np.abs(v[still, 0]) > 1e-3])) != 0).sum() <= 2
    assert np.abs(v[(t > 5.0) & (t < 6.0)]).max() < 0.2
    # Once they lower their hands and step back, a checked plan takes the arm to its goal.
    assert s["goal_reached"] and s["replans_executed"] >= 1 and not s["goal_unreachable"]


def test_two_people_without_safety_collide(runs):
    assert runs("crs_two_people", safety=False).summary["collision"]


def test_singularity_finite_everywhere(runs):
    r = runs("crs_singularity")
    s, log = r.summary, r.log
    for key, value in log.items():
        assert np.isfinite(value).all(), key
    assert not s["collision"] and s["max_effort_fraction"] <= 1.0 and s["joint_limits_respected"]
    # The arm crosses the stretched elbow (q3 = 0) and the wrist singularity (q5 = 0) while
    # the safety system drives it.
    q, mode = log["measured_state"][:, :6], log["mode"][:, 0].round()
    near = (np.abs(q[:, 2]) < 0.05) & (np.abs(q[:, 4]) < 0.05)
    assert (near & (mode == Mode.EVASIVE)).any()
    # Effective inertias and forces stay finite at the singular configuration itself.
    station = r.diagram
    evaluation = SafetyPlannerOf(station).evaluation
    k = int(np.argmax(near & (mode == Mode.EVASIVE)))
    humans = HumanBodiesOf(station)
    report = evaluation.evaluate(q[k], log["measured_state"][k, 6:],
                                 humans.true_spheres_at(float(log["t"][k])))
    assert len(report) and np.isfinite(report.effective_mass).all()
    assert np.isfinite(report.di).all() and np.isfinite(log["virtual_forces"]).all()
    assert s["goal_reached"] and s["replans_executed"] >= 1  # he steps back: it completes


def test_singularity_without_safety_collides(runs):
    assert runs("crs_singularity", safety=False).summary["collision"]


def test_walkby_completes_the_task(runs):
    r = runs("crs_walkby")
    s, log = r.summary, r.log
    assert not s["collision"] and s["goal_reached"]
    # He walks at about 1.2 m/s (his pelvis, between the speed ramps).
    t, p = log["t"], log["human_positions"]
    speed = np.linalg.norm(np.gradient(p[:, :2], t, axis=0), axis=1)
    assert speed.max() == pytest.approx(1.2, abs=0.02)


def test_crs_diagram_uses_the_controller_plant_for_control(runs):
    r = runs("crs_walkby")
    station = r.diagram
    world = WorldPlant(station)
    controller = ControllerPlant(station)
    assert world.HasModelInstanceNamed("table") and not controller.HasModelInstanceNamed("table")
    assert controller.num_positions() == world.num_positions() == 6
    assert r.log["measured_state"].shape[1] == 12 and r.log["ee_position"].shape[1] == 3


@pytest.mark.parametrize("name", ['crs_fig7', 'crs_two_people', 'crs_singularity', 'crs_walkby'])
@pytest.mark.parametrize("safety", [True, False])
def test_reproduces_the_reference_summary(runs, name, safety):
    """No behaviour change: the stored reference (tests/data/reference_summaries.json)."""
    assert_reproduces_reference(runs(name, safety=safety).summary, name, safety)
