"""Bad perception in a whole diagram: a controlled stop, a recorded fault, then recovery."""

from __future__ import annotations

import numpy as np
import pytest

from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario
from drake_safety.systems.safety_planner import STATUS_FIELDS, SafetyPlanner
from drake_safety.systems.sphere_perception import SpherePerception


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


WINDOWS = {"frozen": (0.3, 0.45), "invalid": (0.8, 0.9), "latency_spikes": (1.2, 1.35)}


@pytest.fixture(scope="module")
def truth_faults_run():
    """Frozen, invalid and delayed perception (one window each) and random sample losses."""
    (f0, f1), (i0, i1), (s0, s1) = WINDOWS.values()
    scenario = LoadScenario("planar_pass", overrides=[
        f"perception.frozen=[[{f0}, {f1}]]", f"perception.invalid=[[{i0}, {i1}]]",
        f"perception.latency_spikes=[[{s0}, {s1}, 0.1]]", "perception.drop_probability=0.2"])
    return scenario, SimulateScenario(scenario, duration=2.0)


@pytest.mark.parametrize("kind", list(WINDOWS))
def test_each_truth_fault_stops_the_arm_in_time_and_recovers(truth_faults_run, kind):
    """Each window gives one FAULT (a controlled stop) that starts within stale_timeout_s +
    one sample period of the window's start (+ one control tick: the log records the mode
    set by the planner's update of the tick before), invalid data at once (the planner
    reads the first invalid sample not lost on the next tick, the log shows it one tick
    later), and ends within a few sample periods of fresh valid data (the window's end; the
    random losses may take a few samples more)."""
    scenario, r = truth_faults_run
    t, mode = r.log["t"], r.log["mode"][:, 0]
    p = scenario.perception
    start, end = WINDOWS[kind]
    period, tick = 1.0 / p.rate_hz, scenario.simulation.control_period
    fault = (mode == Mode.FAULT) & (t >= start) & (t < end + 0.05)
    onset, last = t[fault][0], t[fault][-1]
    assert start <= onset <= start + p.stale_timeout_s + period + tick + 1e-6
    if kind == "invalid":
        perception = SpherePerception(p)
        k = round(start / period)
        while perception.fault_at(k * period, k) == "drop":
            k += 1
        assert onset == pytest.approx(k * period + 2 * tick, abs=1e-6)
    assert end <= last + 2 * period and last <= end + 10 * period  # recovery
    in_window = (t >= onset) & (t <= last)
    assert (mode[in_window] == Mode.FAULT).all()  # one fault, no flicker
    speed = np.abs(r.log["commanded_state"][:, 3:]).max(axis=1)
    assert speed[in_window][-1] <= speed[in_window][0] + 1e-9  # a stop, not a motion


def test_truth_faults_are_recorded_and_nothing_is_nan(truth_faults_run):
    scenario, r = truth_faults_run
    s, log = r.summary, r.log
    assert s["faults"] == 3  # the random losses (p = 0.2 at 1 kHz) never go stale
    durations = [0.15 - 0.05, 0.1, 0.15 - 0.05]  # about: stale after the timeout; invalid at once
    assert s["time_in_fault_s"] == pytest.approx(sum(durations), abs=0.03)
    assert (log["mode"][log["t"] > 1.4, 0] != Mode.FAULT).all()
    assert np.isfinite(log["commanded_state"]).all() and np.isfinite(log["effort"]).all()
    assert not s["collision"]


def test_summary_lists_each_fault_with_its_interval_and_reason(truth_faults_run):
    """summary.json's fault_intervals: one entry per FAULT stretch of the mode log, its
    start and end the log's, and the reason the kind of window that caused it."""
    scenario, r = truth_faults_run
    intervals = r.summary["fault_intervals"]
    assert len(intervals) == r.summary["faults"] == 3
    t, mode = r.log["t"], r.log["mode"][:, 0]
    fault = mode == Mode.FAULT
    starts = t[1:][fault[1:] & ~fault[:-1]]
    ends = t[1:][~fault[1:] & fault[:-1]]
    expected_reasons = (["stale perception"], ["invalid perception"], ["stale perception"])
    for k, (interval, (w0, w1)) in enumerate(zip(intervals, WINDOWS.values(), strict=True)):
        assert interval["start_s"] == starts[k] and interval["end_s"] == ends[k]
        assert w0 <= interval["start_s"] < interval["end_s"] <= w1 + 0.05
        assert interval["reasons"] == list(expected_reasons[k])


def test_the_log_keeps_the_stamp_of_the_perception_each_tick_used(truth_faults_run):
    """status 'perception_stamp': frozen while the data is frozen, the newest sample
    otherwise (at 1 kHz without latency: one tick old)."""
    scenario, r = truth_faults_run
    t = r.log["t"]
    stamps = SafetyPlanner.status_field(r.log["status"], "perception_stamp")
    (f0, f1) = WINDOWS["frozen"]
    frozen = (t > f0 + 0.01) & (t < f1)
    assert np.ptp(stamps[frozen]) < 0.011  # no new stamp in the frozen window
    ages = t - stamps
    calm = t > 1.5
    assert ages[calm].max() < 0.05  # fresh data again (random losses aside)
    frames = r.summary["perception_frames"]
    # 2000 samples at 1 kHz, ~20 % lost at random, 0.4 s of windows without new data
    assert 1200 < frames["delivered"] < 1700
    # the oldest data: the end of the 0.15 s frozen window (random losses add a few ms)
    assert 0.149 <= frames["max_age_s"] <= 0.2


def test_a_fault_from_the_first_tick_is_listed_from_time_zero():
    """Invalid perception from t = 0: the fault interval starts at the first logged tick."""
    scenario = LoadScenario("planar_pass", overrides=["perception.invalid=[[0.0, 0.1]]"])
    r = SimulateScenario(scenario, duration=0.3)
    (first, *rest) = r.summary["fault_intervals"]
    assert first["start_s"] <= 0.002 and first["reasons"] == ["invalid perception"]
    assert 0.1 <= first["end_s"] <= 0.11 and not rest


def test_a_nan_robot_state_fault_is_named_in_the_summary():
    """A measured state that turns NaN: fault_kind 'invalid robot state or plan'."""
    from drake_safety.run import _fault_intervals

    t = np.arange(6) * 1e-3
    mode = np.array([Mode.NOMINAL, Mode.FAULT, Mode.FAULT, Mode.EVASIVE, Mode.FAULT, Mode.FAULT])
    status = np.zeros((6, len(STATUS_FIELDS)))
    status[:, STATUS_FIELDS.index("fault_kind")] = [0, 4, 5, 0, 2, 2]
    assert _fault_intervals(t, mode, status) == [
        {"start_s": 1e-3, "end_s": 3e-3,
         "reasons": ["stale perception", "invalid robot state or plan"]},
        {"start_s": 4e-3, "end_s": None, "reasons": ["invalid perception"]}]


def test_ticks_before_the_first_sample_do_not_count_as_perception_frames():
    """With 20 ms of latency the first ticks have no sample (stamp NO_SAMPLE_STAMP): they
    are a fault, but neither a delivered frame nor an age of 1e9 s."""
    scenario = LoadScenario("planar_pass", overrides=["perception.latency_s=0.02"])
    r = SimulateScenario(scenario, duration=0.3)
    stamps = SafetyPlanner.status_field(r.log["status"], "perception_stamp")
    assert (stamps < -1e8).any()  # the first ticks saw no sample
    frames = r.summary["perception_frames"]
    assert 0.02 <= frames["max_age_s"] <= 0.0215  # latency + one 1 kHz sample period
    assert 270 <= frames["delivered"] <= 281  # 1 kHz samples delivered by 0.3 s
    assert r.summary["fault_intervals"][0]["start_s"] <= 0.002  # the log lags a tick
