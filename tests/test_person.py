"""The person model: skeleton, spheres and regions, scripted motions, validation.

Expectations come from Winter's fractions of the stature H (D. A. Winter, "Biomechanics and
Motor Control of Human Movement", Fig. 4.1, after Drillis & Contini), from geometry computed
here, or from the definition of the time profiles, never from the code under test.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed

from drake_safety.bodies.body_regions import BODY_REGIONS, region_code
from drake_safety.bodies.person import PersonConfig, PersonModel
from drake_safety.bodies.person import PersonMotionConfig as Move
from drake_safety.bodies.person_motion import JointTrajectory, ramp_profile, two_link_ik

H = 1.75
# Winter Fig. 4.1 (heights above the floor and segment lengths), fractions of H.
SHOULDER, ELBOW, WRIST, FINGERTIP, HIP, KNEE, ANKLE = 0.818, 0.630, 0.485, 0.377, 0.530, 0.285, \
    0.039
SHOULDER_WIDTH, UPPER_ARM, FOREARM, HAND, THIGH, SHANK = 0.259, 0.186, 0.146, 0.108, 0.245, \
    0.246
TARGET = [0.45, 0.0, 1.1]


def _person(motions=(), **kw) -> PersonModel:
    return PersonModel(PersonConfig(name="operator", motions=list(motions), **kw))


def _idx(model, name):
    return model.sphere_names.index(name)


def _point(model, t, name):
    return model.points_at(t)[model.point_names.index(name)]


# ------------------------------------------------------------------------ spheres, regions


def test_sphere_count_and_regions():
    model = _person()
    assert model.num_spheres == 38
    assert model.radii.shape == (38,) and model.regions.shape == (38,)
    assert set(model.regions.tolist()) == set(range(len(BODY_REGIONS)))  # every region present
    counts = {name: int((model.regions == region_code(name)).sum()) for name in BODY_REGIONS}
    assert counts == {"skull_forehead": 1, "face": 1, "neck": 2, "back_shoulders": 4,
                      "chest": 2, "abdomen": 2, "pelvis": 2, "upper_arm": 6, "forearm": 4,
                      "hand": 2, "thigh": 8, "lower_leg": 4}
    assert (model.radii > 0).all()


@pytest.mark.parametrize("heading_deg, forward", [(0.0, [1, 0]), (90.0, [0, 1]),
                                                  (180.0, [-1, 0])])
def test_face_is_in_front_and_the_head_is_on_top(heading_deg, forward):
    model = _person(heading_deg=heading_deg)
    p, _ = model.spheres_at(0.0)
    face = p[model.regions == region_code("face")][0]
    skull = p[model.regions == region_code("skull_forehead")][0]
    assert np.dot(face[:2] - skull[:2], forward) > 0.01
    assert face[2] < skull[2]
    assert skull[2] == p[:, 2].max()  # the highest sphere centre


def test_hand_spheres_are_at_the_ends_of_the_arms():
    model = _person(position=[0.0, 0.0], heading_deg=0.0)
    p, _ = model.spheres_at(0.0)
    hands = p[model.regions == region_code("hand")]
    # Hanging arms: hand centres half a hand below the wrists, at the shoulders' y.
    np.testing.assert_allclose(np.sort(hands[:, 1]), [-SHOULDER_WIDTH / 2 * H,
                                                      SHOULDER_WIDTH / 2 * H], atol=1e-12)
    np.testing.assert_allclose(hands[:, 2], (SHOULDER - UPPER_ARM - FOREARM - HAND / 2) * H,
                               atol=1e-12)


# ---------------------------------------------------------------------- standing dimensions


def test_standing_pose_matches_winter():
    model = _person(position=[0.3, -0.2], heading_deg=0.0)
    z = {n: _point(model, 0.0, n)[2] / H for n in model.point_names}
    for side in ("left", "right"):
        assert z[f"shoulder_{side}"] == pytest.approx(SHOULDER, abs=1e-12)
        assert z[f"elbow_{side}"] == pytest.approx(ELBOW, abs=0.003)
        assert z[f"wrist_{side}"] == pytest.approx(WRIST, abs=0.002)
        assert z[f"hip_{side}"] == pytest.approx(HIP, abs=1e-12)
        assert z[f"knee_{side}"] == pytest.approx(KNEE, abs=1e-12)
        assert z[f"ankle_{side}"] == pytest.approx(ANKLE, abs=1e-12)
    width = _point(model, 0.0, "shoulder_left") - _point(model, 0.0, "shoulder_right")
    np.testing.assert_allclose(width, [0.0, SHOULDER_WIDTH * H, 0.0], atol=1e-12)
    # The visual shapes: the head reaches H, the hands reach the fingertip height.
    R, p = model.segment_poses_at(0.0)
    shapes = {s.name: (s, k) for k, s in enumerate(model.segment_shapes)}
    head, k = shapes["head"]
    assert p[k, 2] + head.radius == pytest.approx(H, abs=1e-12)
    for side in ("left", "right"):
        hand, k = shapes[f"hand_{side}"]
        bottom = p[k, 2] - abs(R[k, 2, 2]) * hand.length / 2 - hand.radius
        assert bottom / H == pytest.approx(FINGERTIP, abs=0.002)
    # The root point: the pelvis centre at hip height above the floor point.
    np.testing.assert_allclose(model.root_position_at(0.0), [0.3, -0.2, HIP * H], atol=1e-12)


def test_height_scaling():
    small, tall = _person(height=1.75), _person(height=2.0)
    ratio = 2.0 / 1.75
    for a, b in zip(small.segment_shapes, tall.segment_shapes, strict=True):
        assert b.length == pytest.approx(ratio * a.length, rel=1e-12)
        assert b.radius == pytest.approx(ratio * a.radius, rel=1e-12)
    np.testing.assert_allclose(tall.radii, ratio * small.radii, rtol=1e-12)
    # Skeleton points relative to the floor point scale too (both stand at the same place).
    floor = np.array([0.9, 0.0, 0.0])
    np.testing.assert_allclose(tall.points_at(0.0) - floor,
                               ratio * (small.points_at(0.0) - floor), atol=1e-12)
    upper = np.linalg.norm(_point(tall, 0.0, "elbow_left") - _point(tall, 0.0, "shoulder_left"))
    assert upper == pytest.approx(UPPER_ARM * 2.0, abs=1e-12)


# ------------------------------------------------------------------------------ envelopment


def _surface_points(shape, R, p, rng, count=400):
    """Points on a sphere's or capsule's surface (world), uniform directions."""
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if shape.kind == "sphere":
        return p + shape.radius * d
    z = rng.uniform(-shape.length / 2, shape.length / 2, count)
    # Cylinder part: perpendicular directions; caps: the hemisphere directions at each end.
    perp = d - d[:, 2:3] * np.array([0.0, 0.0, 1.0])
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    side = np.column_stack([shape.radius * perp[:, :2], z])
    caps = np.where(d[:, 2:3] >= 0, 1.0, -1.0) * np.array([0, 0, shape.length / 2]) \
        + shape.radius * d
    local = np.vstack([side, caps, [[0, 0, shape.length / 2 + shape.radius],
                                    [0, 0, -shape.length / 2 - shape.radius]]])
    return p + local @ R.T


MOTIONS = [
    Move(action="raise_hands", start=0.5, duration=1.0, target=TARGET),
    Move(action="reach", start=2.0, duration=1.0, target=[0.9, -1.0, 0.4], hand="left"),
    Move(action="walk", start=3.5, duration=2.0, to=[0.0, 1.5]),
]


@pytest.mark.parametrize("t", [0.0, 1.0, 1.5, 2.6, 4.4, 5.0])
def test_spheres_envelop_the_visual_shapes(t):
    model = _person(MOTIONS)
    rng = np.random.default_rng(3)
    p_S, _ = model.spheres_at(t)
    R, p = model.segment_poses_at(t)
    for k, shape in enumerate(model.segment_shapes):
        q = _surface_points(shape, R[k], p[k], rng)
        gap = (np.linalg.norm(q[:, None] - p_S[None], axis=2) - model.radii).min(axis=1)
        assert gap.max() <= 1e-9, shape.name


def test_segment_poses_follow_the_skeleton():
    model = _person(MOTIONS)
    for t in (0.0, 1.0, 4.4):
        R, p = model.segment_poses_at(t)
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (len(R), 1, 1)),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
        for name, a, b in (("upper_arm_left", "shoulder_left", "elbow_left"),
                           ("forearm_right", "elbow_right", "wrist_right"),
                           ("thigh_left", "hip_left", "knee_left"),
                           ("lower_leg_right", "knee_right", "ankle_right")):
            k = [s.name for s in model.segment_shapes].index(name)
            pa, pb = _point(model, t, a), _point(model, t, b)
            np.testing.assert_allclose(p[k], (pa + pb) / 2, atol=1e-12)
            axis = (pb - pa) / np.linalg.norm(pb - pa)
            assert abs(R[k][:, 2] @ axis) == pytest.approx(1.0, abs=1e-12)
            assert model.segment_shapes[k].length == pytest.approx(np.linalg.norm(pb - pa))


# ------------------------------------------------------------------------------------ arms


def test_raise_hands_puts_the_hands_at_a_reachable_target():
    model = _person([Move(action="raise_hands", start=1.0, duration=1.0, target=TARGET)])
    # Reachable: from the right shoulder (world (0.9, 0.2266, 1.4315)) the target is 0.60 m
    # away, the arm reaches (0.186 + 0.146 + 0.054) H = 0.6755 m to the hand centre.
    s = _point(model, 0.0, "shoulder_right")
    assert np.linalg.norm(np.array(TARGET) - s) < (UPPER_ARM + FOREARM + HAND / 2) * H
    for t in (2.0, 2.5, 10.0):
        p, v = model.spheres_at(t)
        np.testing.assert_allclose(p[_idx(model, "hand_left")], TARGET, atol=1e-9)
        np.testing.assert_allclose(p[_idx(model, "hand_right")], TARGET, atol=1e-9)
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
    # The links keep their lengths on the way.
    for t in np.linspace(1.0, 2.0, 7):
        for side in ("left", "right"):
            sh, el, wr = (_point(model, t, f"{n}_{side}") for n in ("shoulder", "elbow", "wrist"))
            assert np.linalg.norm(el - sh) == pytest.approx(UPPER_ARM * H, abs=1e-12)
            assert np.linalg.norm(wr - el) == pytest.approx(FOREARM * H, abs=1e-12)


def test_unreachable_target_stretches_the_arm_towards_it():
    far = [-1.0, 0.3, 1.6]
    model = _person([Move(action="reach", start=0.0, duration=1.0, target=far, hand="right")])
    s = _point(model, 0.0, "shoulder_right")
    direction = (np.array(far) - s) / np.linalg.norm(np.array(far) - s)
    p, _ = model.spheres_at(1.0)
    expected = s + (UPPER_ARM + FOREARM + HAND / 2) * H * direction
    np.testing.assert_allclose(p[_idx(model, "hand_right")], expected, atol=1e-9)
    np.testing.assert_allclose(_point(model, 1.0, "elbow_right"), s + UPPER_ARM * H * direction,
                               atol=1e-9)
    # The left arm did not move.
    np.testing.assert_allclose(_point(model, 1.0, "hand_left"), _point(model, 0.0, "hand_left"),
                               atol=1e-15)


def test_lower_hands_returns_to_the_standing_pose():
    model = _person([Move(action="raise_hands", start=0.0, duration=1.0, target=TARGET),
                     Move(action="lower_hands", start=2.0, duration=1.5)])
    np.testing.assert_allclose(model.spheres_at(3.5)[0], model.spheres_at(0.0)[0], atol=1e-12)


def test_two_link_ik_reaches_points_in_the_workspace():
    rng = np.random.default_rng(0)
    for _ in range(50):
        target = rng.normal(size=3)
        target *= rng.uniform(0.2, 0.6) / np.linalg.norm(target)
        u, w, reached = two_link_ik(target, 0.3, 0.35, [0, 0.4, -1], math.radians(150))
        assert reached
        np.testing.assert_allclose(0.3 * u + 0.35 * w, target, atol=1e-12)
        assert np.linalg.norm(u) == pytest.approx(1) and np.linalg.norm(w) == pytest.approx(1)


# ------------------------------------------------------------------------------- timing


def test_minimum_jerk_timing_of_a_walk():
    model = _person([Move(action="walk", start=1.0, duration=2.0, to=[0.9, 1.0])],
                    heading_deg=90.0)
    start, end = np.array([0.9, 0.0, HIP * H]), np.array([0.9, 1.0, HIP * H])
    np.testing.assert_allclose(model.root_position_at(1.0), start, atol=1e-15)
    np.testing.assert_allclose(model.root_position_at(2.0), (start + end) / 2, atol=1e-12)
    np.testing.assert_allclose(model.root_position_at(3.0), end, atol=1e-12)
    v = model.evaluate(2.0, frames=False).v_WR
    np.testing.assert_allclose(v, [0.0, 15 / 8 * 1.0 / 2.0, 0.0], atol=1e-12)  # peak 1.875 x
    for t in (0.5, 1.0, 3.0, 4.0):  # at rest before, at both ends and after
        np.testing.assert_allclose(model.spheres_at(t)[1], 0.0, atol=1e-12)


def test_arm_coordinates_are_halfway_at_mid_time():
    model = _person([Move(action="raise_hands", start=1.0, duration=2.0, target=TARGET)])
    q0, _ = model.coordinates_at(1.0)
    q1, _ = model.coordinates_at(3.0)
    qm, qdm = model.coordinates_at(2.0)
    np.testing.assert_allclose(qm, (q0 + q1) / 2, atol=1e-12)
    np.testing.assert_allclose(qdm, 15 / 8 * (q1 - q0) / 2.0, atol=1e-12)
    assert np.abs(q1 - q0).max() > 0.3


def test_constant_profile_walk_by_at_1_2_m_s():
    # 3 m in 3.0 s with 0.5 s ramps: cruise at 3 / (3.0 - 0.5) = 1.2 m/s.
    model = _person([Move(action="walk", start=0.0, duration=3.0, to=[0.9, -1.5],
                          profile="constant", ramp_s=0.5)], position=[0.9, 1.5],
                    heading_deg=-90.0)
    for t in (0.5, 1.0, 1.5, 2.0, 2.5):
        np.testing.assert_allclose(model.evaluate(t, frames=False).v_WR, [0.0, -1.2, 0.0],
                                   atol=1e-12)
    np.testing.assert_allclose(model.evaluate(0.0, frames=False).v_WR, 0.0, atol=1e-15)
    np.testing.assert_allclose(model.evaluate(3.0, frames=False).v_WR, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.root_position_at(3.0), [0.9, -1.5, HIP * H], atol=1e-12)
    # Mean speed over the ramps: half the cruise speed (the ramp covers 0.3 m).
    np.testing.assert_allclose(model.root_position_at(0.5)[1], 1.5 - 0.3, atol=1e-12)
    # Legs swing while walking, and are back together (straight down) when the walk ends.
    knee_mid = _point(model, 1.2, "knee_left") - _point(model, 1.2, "hip_left")
    assert np.linalg.norm(knee_mid[:2]) > 0.02
    for side in ("left", "right"):
        leg = _point(model, 3.0, f"ankle_{side}") - _point(model, 3.0, f"hip_{side}")
        np.testing.assert_allclose(leg, [0.0, 0.0, -(THIGH + SHANK) * H], atol=1e-12)


def test_ramp_profile_definition():
    rho = 0.2
    tau = np.linspace(0.0, 1.0, 10001)
    s, ds = ramp_profile(tau, np.full_like(tau, rho))
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-15)
    assert ds[0] == 0.0 and ds[-1] == pytest.approx(0.0, abs=1e-15)
    cruise = (tau > rho) & (tau < 1 - rho)
    np.testing.assert_allclose(ds[cruise], 1 / (1 - rho))
    h = tau[1] - tau[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-6)
    assert (np.diff(s) >= 0).all()


def test_walk_turns_to_the_walking_direction_or_to_face_deg():
    model = _person([Move(action="walk", start=0.0, duration=2.0, to=[0.9, 2.0])],
                    heading_deg=180.0)
    # Turned to +y within the first quarter (0.5 s): the face is on the +y side of the skull.
    p, _ = model.spheres_at(0.5)
    face = p[model.regions == region_code("face")][0]
    skull = p[model.regions == region_code("skull_forehead")][0]
    np.testing.assert_allclose((face - skull)[:2] / np.linalg.norm((face - skull)[:2]), [0, 1],
                               atol=1e-12)
    model = _person([Move(action="walk", start=0.0, duration=2.0, to=[0.9, 2.0],
                          face_deg=180.0)], heading_deg=180.0)
    q, _ = model.coordinates_at(1.0)
    assert q[2] == pytest.approx(math.pi)  # sideways walk, still facing -x
    model = _person([Move(action="turn", start=0.0, duration=1.0, face_deg=-170.0)],
                    heading_deg=170.0)
    q, _ = model.coordinates_at(1.0)
    assert q[2] == pytest.approx(math.radians(190.0))  # the short way: 20°, not 340°


def test_step_back_moves_away_along_minus_heading():
    model = _person([Move(action="step_back", start=1.0, duration=1.0, distance=0.5)],
                    position=[0.9, 0.0], heading_deg=180.0)  # faces the origin
    np.testing.assert_allclose(model.root_position_at(2.0), [1.4, 0.0, HIP * H], atol=1e-12)
    q, _ = model.coordinates_at(2.0)
    assert q[2] == pytest.approx(math.pi)  # still facing the origin
    model = _person([Move(action="step_back", start=0.0, duration=1.0, distance=0.3)],
                    position=[0.0, 0.0], heading_deg=90.0)
    np.testing.assert_allclose(model.root_position_at(1.0)[:2], [0.0, -0.3], atol=1e-12)


# ---------------------------------------------------------------------------- velocities


def test_velocities_match_finite_differences():
    model = _person(MOTIONS + [Move(action="lower_hands", start=6.0, duration=1.0),
                               Move(action="walk", start=6.0, duration=1.5, to=[1.0, 0.5],
                                    profile="constant", ramp_s=0.4)])
    h = 1e-6
    for t in np.linspace(0.0, 8.0, 161):
        p_plus, _ = model.spheres_at(t + h)
        p_minus, _ = model.spheres_at(t - h)
        _, v = model.spheres_at(t)
        numeric = (p_plus - p_minus) / (2 * h)
        assert np.isfinite(v).all()
        np.testing.assert_allclose(v, numeric, atol=1e-6 + 0.01 * np.abs(numeric).max())
        np.testing.assert_allclose(v, numeric, atol=2e-6)


# --------------------------------------------------------------------------- several people


def test_several_people_are_independent():
    a = PersonConfig(name="a", motions=[Move(action="raise_hands", start=0, duration=1,
                                             target=TARGET)])
    b = PersonConfig(name="b", height=1.6, position=[-0.5, 1.0], heading_deg=-45.0,
                     motions=[Move(action="walk", start=0, duration=1, to=[-0.5, 0.0])])
    alone_a, alone_b = PersonModel(a), PersonModel(b, index=1)
    again_a = PersonModel(a)
    for t in (0.0, 0.5, 1.0):
        np.testing.assert_array_equal(alone_a.spheres_at(t)[0], again_a.spheres_at(t)[0])
    assert not np.allclose(alone_b.spheres_at(0.5)[0][:5], alone_a.spheres_at(0.5)[0][:5])
    assert alone_b.radii[0] == pytest.approx(1.6 / 1.75 * alone_a.radii[0])


# ------------------------------------------------------------------------------ validation


def _with(motion_changes=None, **person_changes):
    motions = [Move(action="raise_hands", start=1.0, duration=1.0, target=TARGET),
               Move(action="lower_hands", start=3.0, duration=1.0),
               Move(action="step_back", start=4.0, duration=1.0, distance=0.5)]
    if motion_changes:
        k, changes = motion_changes
        if k >= len(motions):
            motions.append(Move(**changes))
        else:
            motions[k] = dataclasses.replace(motions[k], **changes)
    return PersonConfig(**{"name": "operator", "motions": motions, **person_changes})


P0 = r"people\[0\] \(operator\)"


@pytest.mark.parametrize("cfg, match", [
    (_with(height=0.5), P0 + r"\.height must be in \[1.0, 2.2\]"),
    (_with(height=2.5), P0 + r"\.height"),
    (_with(height=math.nan), P0 + r"\.height"),
    (_with(position=[0.0]), P0 + r"\.position"),
    (_with(position=[0.0, math.inf]), P0 + r"\.position"),
    (_with(heading_deg=math.nan), P0 + r"\.heading_deg"),
    (_with(rgba=[1, 1, 1]), P0 + r"\.rgba"),
    (_with(name=""), r"people\[0\] \(\)\.name"),
    (_with((2, {"duration": -1.0})), P0 + r"\.motions\[2\]\.duration must be > 0, got -1.0"),
    (_with((2, {"duration": 0.0})), P0 + r"\.motions\[2\]\.duration"),
    (_with((1, {"start": -1.0})), P0 + r"\.motions\[1\]\.start"),
    (_with((1, {"start": math.nan})), P0 + r"\.motions\[1\]\.start"),
    (_with((0, {"action": "dance"})), P0 + r"\.motions\[0\]\.action must be one of"),
    (_with((0, {"target": [0.4, 0.0]})), P0 + r"\.motions\[0\]\.target"),
    (_with((0, {"target": [0.4, 0.0, math.nan]})), P0 + r"\.motions\[0\]\.target"),
    (_with((0, {"hand": "middle"})), P0 + r"\.motions\[0\]\.hand"),
    (_with((2, {"distance": None})), P0 + r"\.motions\[2\]\.distance"),
    (_with((2, {"distance": -0.5})), P0 + r"\.motions\[2\]\.distance"),
    (_with((1, {"distance": 0.5})), P0 + r"\.motions\[1\]\.distance applies to step_back"),
    (_with((1, {"target": TARGET})), P0 + r"\.motions\[1\]\.target applies"),
    (_with((3, {"action": "walk", "start": 6.0, "to": [1.0]})), P0 + r"\.motions\[3\]\.to"),
    (_with((3, {"action": "walk", "start": 6.0})), P0 + r"\.motions\[3\]\.to"),
    (_with((3, {"action": "turn", "start": 6.0})), P0 + r"\.motions\[3\]\.face_deg"),
    (_with((2, {"profile": "fast"})), P0 + r"\.motions\[2\]\.profile"),
    (_with((2, {"profile": "constant", "ramp_s": 0.8})), P0 + r"\.motions\[2\]\.ramp_s"),
    # Overlaps on one limb: the right arm (reach) during raise_hands (both arms) ...
    (_with((3, {"action": "reach", "start": 1.5, "target": TARGET})),
     P0 + r"\.motions\[3\] \(reach.*overlaps motions\[0\] \(raise_hands.*right arm"),
    # ... the base: a walk during the step back; stand holds everything.
    (_with((3, {"action": "walk", "start": 4.5, "to": [0, 0]})),
     P0 + r"\.motions\[3\].*overlaps motions\[2\].*base"),
    (_with((3, {"action": "stand", "start": 3.5, "duration": 0.2})),
     P0 + r"\.motions\[3\].*overlaps motions\[1\]"),
])
def test_validation_names_person_and_field(cfg, match):
    with pytest.raises(ValueError, match=match):
        PersonModel(cfg)


def test_index_in_the_message_and_moves_of_different_limbs_may_overlap():
    with pytest.raises(ValueError, match=r"people\[3\] \(operator\)\.height"):
        PersonModel(_with(height=3.0), index=3)
    # An arm may move while the person walks; the hand still ends at the target.
    model = _person([Move(action="walk", start=0.0, duration=2.0, to=[0.6, 0.0]),
                     Move(action="reach", start=1.0, duration=1.0, target=TARGET)])
    np.testing.assert_allclose(model.spheres_at(2.0)[0][_idx(model, "hand_right")], TARGET,
                               atol=1e-9)


def test_yaml_schema():
    cfg = yaml_load_typed(schema=PersonConfig, data="""
name: operator
height: 1.8
position: [0.9, 0.0]
heading_deg: 180
motions:
  - {action: raise_hands, start: 1.0, duration: 1.0, target: [0.45, 0.0, 1.1]}
  - {action: reach, start: 2.5, duration: 0.5, target: [0.5, 0.1, 1.0], hand: left}
  - {action: lower_hands, start: 4.0, duration: 1.0}
  - {action: step_back, start: 5.0, duration: 1.0, distance: 0.5}
  - {action: walk, start: 6.0, duration: 3.0, to: [1.4, 3.0], profile: constant, ramp_s: 0.5}
  - {action: turn, start: 9.0, duration: 1.0, face_deg: 180}
  - {action: stand, start: 10.0, duration: 1.0}
""")
    assert cfg.height == 1.8 and cfg.motions[1].hand == "left"
    assert cfg.motions[3].distance == 0.5 and cfg.motions[4].to == [1.4, 3.0]
    assert cfg.motions[0].distance is None and cfg.motions[5].face_deg == 180.0
    model = PersonModel(cfg)
    assert model.num_spheres == 38
    np.testing.assert_allclose(model.root_position_at(20.0)[:2], [1.4, 3.0], atol=1e-12)


def test_joint_trajectory_holds_between_segments():
    traj = JointTrajectory([0.0, 5.0], [((0,), 1.0, 1.0, (2.0,), 0.0),
                                        ((0, 1), 3.0, 2.0, (4.0, 6.0), 0.0)])
    for t, q in ((0.0, [0, 5]), (1.5, [1, 5]), (2.5, [2, 5]), (4.0, [3, 5.5]), (9.0, [4, 6])):
        np.testing.assert_allclose(traj(t)[0], q, atol=1e-12)
    with pytest.raises(ValueError, match="overlapping"):
        JointTrajectory([0.0], [((0,), 0.0, 2.0, (1.0,), 0.0), ((0,), 1.0, 1.0, (2.0,), 0.0)])


# ----------------------------------------------------------------------- many times at once

#: Every kind of move, an arm moving during a walk, both profiles, a turn.
BUSY = [
    Move(action="reach", start=0.2, duration=1.3, target=[-1.0, 0.3, 1.6], hand="right"),
    Move(action="walk", start=0.5, duration=2.0, to=[1.0, 0.5], face_deg=90.0),
    Move(action="raise_hands", start=2.0, duration=1.0, target=[1.2, 0.9, 1.3], hand="left"),
    Move(action="step_back", start=3.0, duration=1.0, distance=0.4),
    Move(action="lower_hands", start=3.5, duration=1.0),
    Move(action="walk", start=4.5, duration=2.0, to=[0.0, 0.0], profile="constant",
         ramp_s=0.6),
    Move(action="turn", start=7.0, duration=0.5, face_deg=30.0),
]


def _batch_times(model, rng, count=300):
    """Random times over the script, before its first and after its last event, and exactly
    at every event (every move's start and end)."""
    events = np.array(model.event_times)
    return np.concatenate([rng.uniform(events[0] - 1.0, events[-1] + 1.0, count),
                           [events[0] - 5.0, events[-1] + 100.0], events])


@pytest.mark.parametrize("motions, kw", [(BUSY, {}), (MOTIONS, {"height": 1.6}),
                                         (BUSY[:2], {"heading_deg": -45.0})])
def test_time_batch_matches_the_per_time_queries(motions, kw):
    model = _person(motions, **kw)
    times = _batch_times(model, np.random.default_rng(11))
    p, v = model.spheres_at_times(times)
    root = model.root_positions_at_times(times)
    assert p.shape == v.shape == (len(times), 38, 3) and root.shape == (len(times), 3)
    for k, t in enumerate(times):
        p_t, v_t = model.spheres_at(t)
        np.testing.assert_allclose(p[k], p_t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v[k], v_t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(root[k], model.root_position_at(t), rtol=0, atol=1e-12)
    # Chunks of the time axis change nothing; no times give empty arrays.
    small = _person(motions, **kw)
    small.TIME_CHUNK = 7
    np.testing.assert_allclose(small.spheres_at_times(times)[0], p, rtol=0, atol=1e-15)
    p0, v0 = model.spheres_at_times([])
    assert p0.shape == v0.shape == (0, 38, 3)
    assert model.root_positions_at_times(np.zeros(0)).shape == (0, 3)


def test_joint_trajectory_time_batch_and_scalar_forms_agree():
    traj = PersonModel(PersonConfig(motions=BUSY))._traj
    times = _batch_times(PersonModel(PersonConfig(motions=BUSY)), np.random.default_rng(4))
    q, qd = traj.at_times(times)
    q01, qd01 = traj.at_times(times, slice(0, 2))
    for k, t in enumerate(times):
        q_t, qd_t = traj(t)
        row, q_list, qd_list = traj.at(t)
        assert row == traj.row(t)
        np.testing.assert_array_equal(q_list, q_t)
        np.testing.assert_array_equal(qd_list, qd_t)
        np.testing.assert_allclose(q[k], q_t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd[k], qd_t, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(q01[k], q[k, :2])
        np.testing.assert_array_equal(qd01[k], qd[k, :2])
        moving = traj.row_moving[row]
        held = [c for c in range(12) if c not in moving]
        np.testing.assert_array_equal(qd_t[held], 0.0)


def test_evaluate_returns_fresh_arrays_in_held_intervals():
    model = _person(BUSY)
    t_held = 10.0  # after every move: computed once, then reused
    first = model.evaluate(t_held)
    expected = [np.array(a, copy=True) for a in first]
    for a in first:
        a[...] = np.nan  # the caller owns what it got
    again = model.evaluate(t_held + 1.0)
    for a, b in zip(again, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    fresh = _person(BUSY).evaluate(t_held + 1.0)
    for a, b in zip(again, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    # With and without frames: the same spheres and root; the root velocity helper agrees.
    for t in (0.0, 0.9, 2.5, 5.0, 7.2, 10.0):
        with_frames, without = model.evaluate(t), model.evaluate(t, frames=False)
        assert without.R_WF is None and without.p_WF is None
        assert with_frames.R_WF.shape == (7, 3, 3) and with_frames.p_WF.shape == (7, 3)
        for a, b in zip(with_frames[:4], without[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(model.root_velocity_at(t), without.v_WR)
        np.testing.assert_array_equal(model.root_position_at(t), without.p_WR)
