"""The CRS scenarios seen by the depth camera: no collision, measured conservativeness, faults.

Whole diagrams (MakeSafetySimulation with perception.kind camera: VTK cameras, CameraPerception,
the safety planner, the PID), run by ``run.SimulateScenario``; its RunResult carries the
camera's frame log and summary.json's frame counts and fault intervals.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_safety.bodies.person import PersonMotionConfig
from drake_safety.diagram import SimulationOf
from drake_safety.perception.evaluation import DEFAULT_MARGIN_M, EvaluateConservativeness
from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario
from drake_safety.systems.camera_perception import FRAME_STATUSES, FrameLogArrays
from drake_safety.systems.safety_planner import SafetyPlanner

FIG7 = "diagrams/crs_fig7_camera.yaml"


def _simulate(scenario, duration=None):
    """(log, station, frame log, summary's perception_frames) of a headless run."""
    r = SimulateScenario(scenario, duration=duration)
    station = SimulationOf(r.diagram)
    _simulate.summary = r.summary
    return r.log, station, r.perception_frames, r.summary["perception_frames"]


def _faults(log):
    """(start, end) of each FAULT interval of the mode log [s]."""
    fault = np.r_[False, log["mode"][:, 0] == Mode.FAULT, False]
    edges = np.flatnonzero(np.diff(fault.astype(int)))
    t = np.r_[log["t"], log["t"][-1]]
    return [(t[a], t[b - 1]) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_fig7_camera_no_collision_and_conservative():
    scenario = LoadScenario(FIG7)
    log, station, frames, counts = _simulate(scenario)
    assert log["true_distances"].min() > 0.3  # no collision, a wide berth
    assert counts["frames"] == counts["used"] > 30 * scenario.simulation.duration_s
    assert not _faults(log)
    # The arm evades (the person raises his hands at it) and the task goes on afterwards.
    mode = log["mode"][:, 0]
    assert (mode == Mode.EVASIVE).any()
    assert SafetyPlanner.status_field(log["status"][-1], "replans_executed") >= 1
    report = EvaluateConservativeness(scenario, station, frames, margin_m=DEFAULT_MARGIN_M)
    assert report.frames_in_view == report.frames_used == counts["used"]
    assert report.covered_fraction >= 0.99, report
    assert report.distance_excess_p95_m <= 0.02, report
    assert report.velocity_error_median_m_s < 0.3, report


def test_invalid_and_frozen_frames_stop_the_arm_and_it_recovers():
    # NaN/inf depth frames captured in [0.5, 0.8) s, a frozen camera in [1.6, 2.0) s.
    scenario = LoadScenario(FIG7, overrides=["perception.invalid=[[0.5, 0.8]]",
                                             "perception.frozen=[[1.6, 2.0]]"])
    log, station, frames, counts = _simulate(scenario, duration=3.0)
    assert station.HasOutputPort("point_cloud")
    assert counts["invalid"] == 9 and counts["frozen"] == 12  # frames of 0.5 .. 0.7667 s, ...
    arrays = FrameLogArrays(frames)
    invalid = arrays["frame_status"] == FRAME_STATUSES.index("invalid")
    np.testing.assert_allclose(arrays["frame_stamp"][invalid], (15 + np.arange(9)) / 30)
    assert not arrays["frame_used"][invalid].any()
    stale = scenario.perception.stale_timeout_s
    latency = scenario.perception.pipeline.latency_s
    faults = _faults(log)
    assert len(faults) == 2
    # Each fault starts when the last good frame (captured 1/30 s before the window) is older
    # than the timeout, and ends when the first good frame after it arrives (window end +
    # latency); both to a control period and a frame.
    for (start, end), (w0, w1) in zip(faults, [(0.5, 0.8), (1.6, 2.0)], strict=True):
        assert start == pytest.approx(w0 - 1 / 30 + stale, abs=3e-3)
        assert end == pytest.approx(w1 + latency, abs=1 / 30 + 3e-3)
    # No NaN reaches the PID (its inputs: the commanded and the measured state) or the plant.
    for name in ("commanded_state", "measured_state", "effort"):
        assert np.isfinite(log[name]).all(), name
    assert not any(np.isnan(r.spheres.p_WC).any() for r in frames if r.spheres is not None)
    # A controlled stop: in the second fault the commanded speed decays to rest.
    t = log["t"]
    speed = np.abs(log["commanded_state"][:, 6:]).max(axis=1)
    in_fault = (t >= faults[1][0]) & (t <= faults[1][1])
    assert speed[in_fault][-1] < 0.2 * speed[in_fault][0] + 1e-3
    assert (log["mode"][t > 2.2, 0] != Mode.FAULT).all()  # recovered
    # summary.json: both faults with their reasons; log.npz: every frame's stamp
    intervals = _simulate.summary["fault_intervals"]
    assert [(i["start_s"], i["reasons"]) for i in intervals] == [
        (pytest.approx(f[0]), ["stale perception"]) for f in faults]
    np.testing.assert_array_equal(log["frame_stamp"], arrays["frame_stamp"])
    assert counts["max_age_s"] > stale


def test_a_person_walking_out_of_view_beside_the_arm_stops_it():
    # The operator walks out of the camera's view to the arm's side (0.6, -1.4), 1.5 m from
    # its base: a person out of view is not "no person". His track is kept, grown, for
    # tracker.track_timeout_s; then the output is held (stale) and the arm stops, to the end.
    scenario = LoadScenario(FIG7)
    person = dataclasses.replace(scenario.people[0], motions=[PersonMotionConfig(
        action="walk", start=0.2, duration=1.5, to=[0.6, -1.4], face_deg=-90)])
    scenario = dataclasses.replace(scenario, people=[person])
    log, _, frames, counts = _simulate(scenario, duration=3.6)
    unseen = [r.stamp for r in frames if r.status == "ok" and r.num_detections == 0]
    held = [r.stamp for r in frames if r.held]
    assert unseen and held and counts["held"] == len(held)
    timeout = scenario.perception.tracker.track_timeout_s
    assert held[0] == pytest.approx(unseen[0] + timeout, abs=1.5 / 30)
    assert held[-1] == pytest.approx(frames[-1].stamp)  # held to the end: nobody came back
    faults = _faults(log)
    assert len(faults) == 1
    stale = scenario.perception.stale_timeout_s
    assert faults[0][0] == pytest.approx(held[0] - 1 / 30 + stale, abs=3e-3)
    assert faults[0][1] == pytest.approx(log["t"][-1])
    assert np.isfinite(log["commanded_state"]).all() and np.isfinite(log["effort"]).all()
