"""Bad perception in a whole diagram: a controlled stop, a recorded fault, then recovery."""

from __future__ import annotations

import numpy as np
import pytest

from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario


@pytest.fixture(scope="module")
def dropout_run():
    # Perception delivers nothing new from 0.5 s to 0.9 s while the arm is moving (nominal).
    scenario = LoadScenario("planar_pass", overrides=["perception.dropouts=[[0.5, 0.9]]"])
    return SimulateScenario(scenario)


def test_stale_perception_stops_the_arm_and_records_a_fault(dropout_run):
    s, log = dropout_run.summary, dropout_run.log
    t, mode = log["t"], log["mode"][:, 0]
    timeout = LoadScenario("planar_pass").perception.stale_timeout_s
    fault = mode == Mode.FAULT
    assert s["faults"] == 1
    # The fault starts once the data is older than the timeout, and ends when data returns.
    assert t[fault][0] == pytest.approx(0.5 + timeout, abs=3e-3)
    assert t[fault][-1] == pytest.approx(0.9, abs=3e-3)
    # Controlled stop: the commanded joint speeds decay during the fault.
    speed = np.abs(log["commanded_state"][:, 3:]).max(axis=1)
    in_fault = np.flatnonzero(fault)
    assert speed[in_fault[-1]] < 0.2 * max(speed[in_fault[0]], 1e-9) + 1e-3
    # Nothing in the control path is NaN.
    assert np.isfinite(log["commanded_state"]).all() and np.isfinite(log["effort"]).all()


def test_recovers_after_the_fault_and_completes_the_task(dropout_run):
    s, log = dropout_run.summary, dropout_run.log
    after = log["mode"][log["t"] > 1.0, 0]
    assert (after != Mode.FAULT).all()
    assert not s["collision"]
    # The task resumes: after the stop the arm is evasive (the person is coming), then a plan
    # from where it stands, checked safe, takes it to the goal.
    mode = log["mode"][:, 0]
    recovered = np.flatnonzero(mode[:-1] == Mode.FAULT)[-1] + 1
    assert mode[recovered] == Mode.EVASIVE
    assert (mode[recovered:] == Mode.NOMINAL).any()
    assert s["goal_reached"] and not s["goal_unreachable"]
    assert s["replans_executed"] >= 1


def test_repeated_faults_still_complete_the_task():
    """Five short dropouts: each stops the arm, each recovery gets a new plan once calm, and
    the task still completes."""
    windows = [[0.3, 0.4], [0.6, 0.7], [2.0, 2.1], [5.0, 5.1], [6.0, 6.1]]
    scenario = LoadScenario("planar_pass", overrides=[f"perception.dropouts={windows}"])
    s = SimulateScenario(scenario).summary
    assert s["faults"] == 5
    assert s["replans_executed"] >= 2
    assert s["goal_reached"] and not s["goal_unreachable"] and not s["collision"]


def test_latency_and_noise_stay_safe():
    """Perception at 100 Hz with 20 ms latency, 5 mm noise and a velocity filter still avoids
    the person (with an inflated radius to cover the noise)."""
    scenario = LoadScenario("planar_pass", overrides=[
        "perception.rate_hz=100", "perception.latency_s=0.02", "perception.noise_std_m=0.005",
        "perception.velocity_filter_s=0.05", "perception.radius_inflation_m=0.02",
        "perception.stale_timeout_s=0.1"])
    r = SimulateScenario(scenario, duration=4.0)
    assert not r.summary["collision"]
    assert r.summary["min_distance_m"] > 0.05
    assert np.isfinite(r.log["commanded_state"]).all()
