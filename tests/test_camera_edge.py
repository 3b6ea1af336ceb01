"""What the camera cannot see is not free space (issue #15, item 5).

A person at the edge of the camera's view (diagrams/crs_edge_of_view_camera.yaml: his right
arm out of view, reaching for the arm) is perceived nearer than he is with the pipeline's
edge cover (perception/pipeline.py, step 7) and farther without it; the per-run figure
(``PerceivedDistanceExcess``) against frames built by hand; the tracker follows a person's seen
spheres, not the cover; the new fields' validation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_safety.clearance import GroundTruth
from drake_safety.core.spheres import SphereSet
from drake_safety.diagram import HumanBodiesOf, SafetyPlannerOf, WorldPlant
from drake_safety.perception.evaluation import PerceivedDistanceExcess
from drake_safety.perception.tracker import Detection, PersonTracker, TrackerState
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario, ScenarioError, TrackerConfig
from drake_safety.world import ArmInstance

EDGE = "crs_edge_of_view_camera"
#: The stated bound on the perceived-minus-true distance of a camera run [m]
#: (docs/perception.md, "How conservative the camera is").
STATED_EXCESS_M = 0.0


@pytest.fixture(scope="module")
def edge_runs():
    """The edge-of-view scenario with the edge cover (the default) and without it."""
    out = {}
    for label, overrides, duration in (
            ("cover", [], None),  # the scenario's 4 s
            ("no_cover", ["perception.pipeline.border_reach_m=0"], 3.0)):  # his hand is in by 2.9 s
        scenario = LoadScenario(EDGE, overrides=overrides)
        out[label] = (scenario, SimulateScenario(scenario, duration=duration))
    return out


def _excess(scenario, result):
    return PerceivedDistanceExcess(scenario, result.diagram,
                                   result.perception_frames)


def test_without_the_cover_the_edge_of_view_person_is_perceived_too_far(edge_runs):
    scenario, result = edge_runs["no_cover"]
    e = _excess(scenario, result)
    # His hand, out of view, comes within ~0.46 m of the arm; what the camera sees of him
    # stays ~0.9 m away.
    assert e.max_excess_m > 0.25, e
    assert e.true_distance_m < 0.6 and e.perceived_distance_m > e.true_distance_m + 0.25
    assert e.frames_judged > 30


def test_with_the_cover_the_perceived_distance_never_exceeds_the_true_one(edge_runs):
    scenario, result = edge_runs["cover"]
    e = _excess(scenario, result)
    assert e.frames_judged > 30
    assert e.max_excess_m <= STATED_EXCESS_M, e
    assert not result.summary["collision"] and result.summary["faults"] == 0
    # summary.json reports the same figure for every camera run
    assert result.summary["perceived_distance_excess"] == e.as_dict()
    assert edge_runs["no_cover"][1].summary["perceived_distance_excess"]["max_excess_m"] > 0.25
    assert result.summary["harmless"]
    # The cover comes after the seen spheres: some delivered frames hold more spheres than
    # the same run without it ever delivers.
    counts = [len(f.spheres) for f in result.perception_frames if f.spheres is not None]
    plain = [len(f.spheres) for f in edge_runs["no_cover"][1].perception_frames
             if f.spheres is not None]
    assert max(counts) > max(plain)


def _frame(template, stamp, q, spheres, used=True):
    return dataclasses.replace(template, stamp=float(stamp), q=np.asarray(q, float),
                               spheres=spheres, used=used)


def test_perceived_distance_excess_of_frames_built_by_hand(edge_runs):
    scenario, result = edge_runs["no_cover"]
    station = result.diagram
    humans = HumanBodiesOf(station)
    plant = WorldPlant(station)
    robot = SafetyPlannerOf(station).evaluation.spheres
    judge = GroundTruth(plant, ArmInstance(plant, scenario.robot), robot, humans)
    log = result.log
    nq = plant.num_positions()
    true_d = judge.distances(log["t"], log["measured_state"])[:, 0]
    near = int(np.argmin(true_d))  # the hand nearest the arm
    far = int(np.flatnonzero(true_d > scenario.safety.d_max + 0.05)[0])
    assert true_d[near] < scenario.safety.d_max - 0.2
    t_near, t_far = log["t"][near], log["t"][far]
    q_near, q_far = log["measured_state"][near, :nq], log["measured_state"][far, :nq]
    template = result.perception_frames[-1]

    def truth(t, grow=0.0):  # the people's true spheres, radii changed by grow
        s = humans.true_spheres_at(float(t))
        return SphereSet(s.p_WC, s.radii + grow, s.v_WC, s.obstacle_ids, s.stamp)

    frames = [_frame(template, t_near, q_near, truth(t_near, -0.03)),  # 3 cm too far
              _frame(template, t_near - 0.1, q_near, truth(t_near - 0.1, +0.1)),
              _frame(template, t_far, q_far, SphereSet.empty(t_far)),  # beyond d_max
              _frame(template, t_near, q_near, SphereSet.empty(t_near), used=False)]
    e = PerceivedDistanceExcess(scenario, station, frames)
    assert e.max_excess_m == pytest.approx(0.03, abs=1e-9)
    assert e.stamp_s == pytest.approx(t_near)
    assert e.true_distance_m == pytest.approx(true_d[near], abs=1e-9)
    assert e.frames_judged == 2  # not the frame beyond d_max, not the unused one
    # A person within d_max whom the camera missed altogether: d_max - d_t.
    frames.append(_frame(template, t_near, q_near, SphereSet.empty(t_near)))
    e = PerceivedDistanceExcess(scenario, station, frames)
    assert e.max_excess_m == pytest.approx(scenario.safety.d_max - true_d[near], abs=1e-9)
    assert e.perceived_distance_m is None and e.frames_judged == 3
    # No judged frame: no figure.
    e = PerceivedDistanceExcess(scenario, station, frames[2:3])
    assert e.max_excess_m is None and e.frames_judged == 0


def test_the_tracker_follows_the_seen_spheres_not_the_cover():
    # A person standing still at the edge of the view: his seen spheres do not move, the
    # cover beyond the edge changes from frame to frame. His track stays at rest.
    tracker = PersonTracker(TrackerConfig(), per_sphere_velocity=False)
    seen = np.array([[2.0, 1.4, 1.0], [2.0, 1.4, 1.3]])
    rng = np.random.default_rng(0)
    state = TrackerState()
    for k in range(30):
        cover = np.array([2.0, 1.8, 1.2]) + rng.uniform(-0.3, 0.3, (int(rng.integers(3, 9)), 3))
        d = Detection(np.vstack((seen, cover)), np.full(2 + len(cover), 0.2), num_seen=2)
        np.testing.assert_allclose(d.centroid, seen.mean(axis=0))
        state, _ = tracker.step(state, k / 30, [d])
    (track,) = state.tracks
    assert np.linalg.norm(track.velocity) < 1e-9
    assert track.num_seen == 2
    # Without num_seen the same detections make the cover's jitter a velocity.
    state = TrackerState()
    rng = np.random.default_rng(0)
    for k in range(30):
        cover = np.array([2.0, 1.8, 1.2]) + rng.uniform(-0.3, 0.3, (int(rng.integers(3, 9)), 3))
        d = Detection(np.vstack((seen, cover)), np.full(2 + len(cover), 0.2))
        state, _ = tracker.step(state, k / 30, [d])
    assert np.linalg.norm(state.tracks[0].velocity) > 0.05


def test_detection_num_seen_is_checked():
    c = np.zeros((3, 3))
    with pytest.raises(ValueError, match="num_seen"):
        Detection(c, np.ones(3), num_seen=0)
    with pytest.raises(ValueError, match="num_seen"):
        Detection(c, np.ones(3), num_seen=4)
    with pytest.raises(ValueError, match="num_seen"):
        Detection(c, np.ones(3), num_seen=1.5)
    assert Detection(c, np.ones(3), num_seen=3).num_seen is None  # all seen


@pytest.mark.parametrize("field, value", [
    ("border_reach_m", -0.1), ("border_reach_m", ".nan"), ("border_reach_m", ".inf"),
    ("border_band_px", 0), ("border_band_px", -2)])
def test_the_edge_fields_validation_names_the_field(field, value):
    with pytest.raises(ScenarioError, match=f"perception.pipeline.{field}"):
        LoadScenario(EDGE, overrides=[f"perception.pipeline.{field}={value}"])


def test_the_edge_fields_defaults_and_the_scenario():
    s = LoadScenario(EDGE)
    assert s.perception.pipeline.border_reach_m == 0.55
    assert s.perception.pipeline.border_band_px == 1
    assert s.perception.kind == "camera" and len(s.perception.cameras) == 1
    assert s.simulation.duration_s <= 4.0
    LoadScenario(EDGE, overrides=["perception.pipeline.border_reach_m=0",
                                  "perception.pipeline.border_band_px=3"])


def test_the_camera_checks_what_was_seen_not_the_cover():
    """The spheres the camera saw in a frame (for 'the same body seen under another track'
    and 'seen again') leave the cover out, and a track is contained by its seen centres."""
    from drake_safety.perception.tracker import Track
    from drake_safety.systems.camera_perception import _contained, _seen_spheres

    seen_part = np.array([[1.0, 0.0, 1.0], [1.0, 0.3, 1.0]])
    cover = np.array([[1.0, 0.9, 1.0], [1.3, 0.9, 1.0], [1.0, 1.2, 1.2]])
    d = Detection(np.vstack((seen_part, cover)), np.full(5, 0.15), num_seen=2)
    other = Detection(np.array([[3.0, 0.0, 1.0]]), np.array([0.2]))
    seen = _seen_spheres([d, other], 2.0)
    np.testing.assert_array_equal(seen.p_WC, np.vstack((seen_part, other.centres)))
    np.testing.assert_array_equal(seen.radii, [0.15, 0.15, 0.2])
    assert seen.stamp == 2.0 and len(_seen_spheres((), 2.0)) == 0
    # A lost track whose seen spheres lie inside the spheres seen now is the same body, however
    # many cover spheres it had beyond the view; by all its centres (2 of 5) it would not be.
    c = np.vstack((seen_part + [0.0, 0.05, 0.0], cover))
    track = Track(7, -1, c, np.full(5, 0.1), np.full(5, -1), np.zeros_like(c), np.zeros(3),
                  c[:2].mean(axis=0), (0.0, 0.0, 0.0), 0.0, num_seen=2)
    assert _contained(track, seen, 0.12)
    assert not _contained(track._replace(num_seen=None), seen, 0.12)
