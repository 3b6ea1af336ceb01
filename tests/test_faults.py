"""Bad perception in a whole diagram: a controlled stop, a recorded fault, then recovery."""

from __future__ import annotations

import numpy as np
import pytest

from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario
from drake_safety.systems.safety_planner import Mode


@pytest.fixture(scope="module")
def dropout_run():
    # Perception delivers nothing new from 0.5 s to 0.9 s while the arm is moving (nominal).
    scenario = LoadScenario("planar_pass", overrides=["perception.dropouts=[[0.5, 0.9]]"])
    return SimulateScenario(scenario, duration=4.0)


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


def test_recovers_after_the_fault(dropout_run):
    mode = dropout_run.log["mode"][:, 0]
    t = dropout_run.log["t"]
    after = mode[t > 1.0]
    assert (after != Mode.FAULT).all()
    assert not dropout_run.summary["collision"]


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
