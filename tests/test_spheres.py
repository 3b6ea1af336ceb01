"""Tests of drake_safety.core.spheres: SphereSet, distances and the critical-point search."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from drake_safety.core.spheres import (
    CriticalPoints,
    SphereSet,
    approach_velocity,
    find_critical_points,
    pairwise_distances,
)


def _sphere_set(n=3, ids=None, seed=0, **overrides):
    rng = np.random.default_rng(seed)
    kwargs = dict(
        p_WC=rng.uniform(-1, 1, (n, 3)),
        radii=rng.uniform(0.05, 0.2, n),
        v_WC=rng.uniform(-1, 1, (n, 3)),
        obstacle_ids=np.arange(n) if ids is None else ids,
    )
    kwargs.update(overrides)
    return SphereSet(**kwargs)


# --------------------------------------------------------------------------- SphereSet

def test_sphere_set_valid():
    s = _sphere_set(4, ids=[2, 2, 5, 5], stamp=1.5)
    assert len(s) == 4
    assert s.p_WC.shape == (4, 3) and s.v_WC.shape == (4, 3)
    assert s.radii.shape == (4,) and s.obstacle_ids.dtype == np.int64
    np.testing.assert_array_equal(s.unique_obstacles, [2, 5])
    assert s.stamp == 1.5 and isinstance(s.stamp, float)


@pytest.mark.parametrize(
    "overrides",
    [
        dict(radii=np.ones(2)),
        dict(v_WC=np.zeros((4, 3))),
        dict(obstacle_ids=np.zeros(2, int)),
        dict(p_WC=np.zeros((3, 2))),
        dict(v_WC=np.zeros((3, 4))),
        dict(radii=np.ones((3, 1))),
        dict(p_WC=np.zeros(9)),
    ],
)
def test_sphere_set_shape_mismatch(overrides):
    with pytest.raises(ValueError, match="SphereSet"):
        _sphere_set(3, **overrides)


@pytest.mark.parametrize("field", ["p_WC", "radii", "v_WC"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_sphere_set_non_finite(field, bad):
    s = _sphere_set(3)
    a = np.array(getattr(s, field))
    a.flat[1] = bad
    with pytest.raises(ValueError, match=rf"SphereSet\.{field}"):
        _sphere_set(3, **{field: a})


def test_sphere_set_nan_stamp():
    with pytest.raises(ValueError, match="stamp"):
        _sphere_set(3, stamp=math.nan)


def test_sphere_set_negative_radius():
    with pytest.raises(ValueError, match="radii"):
        _sphere_set(3, radii=[0.1, -0.01, 0.1])
    # zero radius (a point obstacle) is allowed
    assert len(_sphere_set(3, radii=[0.1, 0.0, 0.1])) == 3


def test_sphere_set_arrays_read_only_and_copied():
    p = np.zeros((2, 3))
    r = np.ones(2)
    s = SphereSet(p, r, np.zeros((2, 3)), [0, 1])
    for a in (s.p_WC, s.radii, s.v_WC, s.obstacle_ids):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 7
    # the set does not alias the caller's arrays
    p[0, 0] = 5.0
    r[0] = 9.0
    assert s.p_WC[0, 0] == 0.0 and s.radii[0] == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.stamp = 3.0  # type: ignore[misc]


def test_sphere_set_unvalidated_reports_problems():
    assert _sphere_set(3).problems() == []
    p = np.zeros((3, 3))
    p[0, 0] = math.nan
    s = SphereSet(p, [0.1, -0.2, 0.1], np.zeros((3, 3)), [0, 1, 2], stamp=math.inf,
                  validate=False)
    problems = s.problems()
    assert len(problems) == 3
    assert any("p_WC" in m for m in problems) and any("radii" in m for m in problems)
    assert any("stamp" in m for m in problems)
    assert not s.p_WC.flags.writeable
    # shapes are checked even without validation
    with pytest.raises(ValueError, match="radii"):
        SphereSet(np.zeros((3, 3)), np.ones(2), np.zeros((3, 3)), [0, 1, 2], validate=False)


def test_sphere_set_empty():
    e = SphereSet.empty(stamp=2.0)
    assert len(e) == 0 and e.p_WC.shape == (0, 3) and e.stamp == 2.0
    assert e.unique_obstacles.size == 0
    # a flat empty centre list is accepted as (0, 3)
    assert SphereSet([], [], [], [], 0.0).p_WC.shape == (0, 3)


# --------------------------------------------------------------------------- distances

def test_pairwise_distances_brute_force():
    rng = np.random.default_rng(1)
    pa, ra = rng.normal(size=(5, 3)), rng.uniform(0, 0.3, 5)
    pb, rb = rng.normal(size=(7, 3)), rng.uniform(0, 0.3, 7)
    d = pairwise_distances(pa, ra, pb, rb)
    assert d.shape == (5, 7)
    for i, j in itertools.product(range(5), range(7)):
        expected = math.dist(pa[i], pb[j]) - ra[i] - rb[j]
        assert d[i, j] == pytest.approx(expected, abs=1e-12)


def test_pairwise_distances_by_hand_and_penetration():
    d = pairwise_distances([[0, 0, 0]], [0.5], [[3, 4, 0], [0.5, 0, 0]], [1.0, 0.25])
    np.testing.assert_allclose(d, [[5 - 1.5, 0.5 - 0.75]])
    assert d[0, 1] < 0  # penetration is negative


# --------------------------------------------------------------------------- critical points

def _brute_force(p_WR, r_R, links, obstacles: SphereSet):
    """{(link, obstacle_id): (d, i_r, i_h)} by an explicit loop over every pair."""
    best = {}
    for i_r in range(len(r_R)):
        for i_h in range(len(obstacles)):
            c = math.dist(p_WR[i_r], obstacles.p_WC[i_h])
            d = c - r_R[i_r] - obstacles.radii[i_h]
            key = (int(links[i_r]), int(obstacles.obstacle_ids[i_h]))
            if key not in best or d < best[key][0]:
                best[key] = (d, i_r, i_h)
    return best


@pytest.mark.parametrize("seed", range(8))
def test_find_critical_points_vs_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_links = int(rng.integers(2, 5))
    per_link = rng.integers(1, 4, n_links)
    # non-contiguous, unsorted link indices
    link_ids = rng.permutation(np.arange(0, 3 * n_links, 3))
    links = np.repeat(link_ids, per_link)
    n_r = links.size
    p_WR = rng.uniform(-1, 1, (n_r, 3))
    r_R = rng.uniform(0.02, 0.15, n_r)

    n_obs = int(rng.integers(2, 4))
    obs_ids = rng.choice(np.arange(10, 100), n_obs, replace=False)
    per_obs = rng.integers(2, 5, n_obs)
    ids = rng.permutation(np.repeat(obs_ids, per_obs))  # spheres of one obstacle interleaved
    n_h = ids.size
    obstacles = SphereSet(rng.uniform(-1.5, 1.5, (n_h, 3)), rng.uniform(0.05, 0.3, n_h),
                          rng.uniform(-1, 1, (n_h, 3)), ids)

    cp = find_critical_points(p_WR, r_R, links, obstacles)
    expected = _brute_force(p_WR, r_R, links, obstacles)

    assert isinstance(cp, CriticalPoints)
    assert len(cp) == len(expected) == n_links * n_obs
    keys = list(zip(cp.link.tolist(), cp.obstacle.tolist(), strict=True))
    assert keys == sorted(expected)  # one row per (link, obstacle), sorted
    for k, key in enumerate(keys):
        d, i_r, i_h = expected[key]
        assert cp.distance[k] == pytest.approx(d, abs=1e-12)
        assert cp.robot_sphere[k] == i_r and cp.obstacle_sphere[k] == i_h
        assert links[cp.robot_sphere[k]] == key[0]
        assert obstacles.obstacle_ids[cp.obstacle_sphere[k]] == key[1]
        u = cp.u[k]
        assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-12)
        direction = obstacles.p_WC[i_h] - p_WR[i_r]
        np.testing.assert_allclose(u, direction / np.linalg.norm(direction), atol=1e-12)
        # robot point on the robot sphere surface, obstacle point on the obstacle surface
        assert np.linalg.norm(cp.p_robot[k] - p_WR[i_r]) == pytest.approx(r_R[i_r], abs=1e-12)
        assert np.linalg.norm(cp.p_obstacle[k] - obstacles.p_WC[i_h]) == pytest.approx(
            obstacles.radii[i_h], abs=1e-12)
        # both points on the centre line; the gap between them along u is d
        np.testing.assert_allclose(cp.p_robot[k], p_WR[i_r] + r_R[i_r] * u, atol=1e-12)
        assert np.dot(cp.p_obstacle[k] - cp.p_robot[k], u) == pytest.approx(d, abs=1e-12)
        np.testing.assert_array_equal(cp.v_obstacle[k], obstacles.v_WC[i_h])


def test_find_critical_points_by_hand():
    # one link with two spheres on the x axis, one obstacle sphere at x = 2
    obstacles = SphereSet([[2.0, 0, 0]], [0.5], [[-1.0, 0, 0]], [4])
    cp = find_critical_points([[0, 0, 0], [1.0, 0, 0]], [0.1, 0.2], [0, 0], obstacles)
    assert len(cp) == 1
    assert cp.robot_sphere[0] == 1
    assert cp.distance[0] == pytest.approx(1.0 - 0.2 - 0.5)
    np.testing.assert_allclose(cp.u[0], [1, 0, 0])
    np.testing.assert_allclose(cp.p_robot[0], [1.2, 0, 0])
    np.testing.assert_allclose(cp.p_obstacle[0], [1.5, 0, 0])
    assert cp.link[0] == 0 and cp.obstacle[0] == 4


@pytest.mark.parametrize("which", ["robot", "obstacles", "both"])
def test_find_critical_points_empty(which):
    robot = (np.zeros((0, 3)), np.zeros(0), np.zeros(0, int)) if which != "obstacles" else (
        np.zeros((2, 3)), np.full(2, 0.1), np.array([0, 1]))
    obstacles = SphereSet.empty() if which != "robot" else _sphere_set(3)
    cp = find_critical_points(*robot, obstacles)
    assert len(cp) == 0
    assert cp.u.shape == (0, 3) and cp.p_robot.shape == (0, 3)
    assert cp.p_obstacle.shape == (0, 3) and cp.v_obstacle.shape == (0, 3)
    assert cp.link.shape == cp.obstacle.shape == cp.distance.shape == (0,)


def test_coincident_centres_give_finite_unit_u():
    obstacles = SphereSet([[0.3, 0.2, 0.1], [5.0, 0, 0]], [0.2, 0.1], np.zeros((2, 3)), [0, 1])
    cp = find_critical_points([[0.3, 0.2, 0.1]], [0.1], [0], obstacles)
    assert len(cp) == 2
    k = int(np.flatnonzero(cp.obstacle == 0)[0])
    assert cp.distance[k] == pytest.approx(-0.3)
    for a in (cp.u, cp.p_robot, cp.p_obstacle, cp.distance):
        assert np.isfinite(a).all()
    assert np.linalg.norm(cp.u[k]) == pytest.approx(1.0)
    assert np.linalg.norm(cp.p_robot[k] - [0.3, 0.2, 0.1]) == pytest.approx(0.1)


# --------------------------------------------------------------------------- approach velocity

def test_approach_velocity_sign():
    u = np.array([[1.0, 0, 0]] * 4)  # obstacle in +x of the robot
    v_r = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 0], [0, 2.0, 0]])
    v_h = np.array([[0, 0, 0], [0, 0, 0], [-0.5, 0, 0], [0.25, 0, 0]])
    v = approach_velocity(v_r, v_h, u)
    # robot towards obstacle: closing (+); robot away: (-); obstacle towards robot: (+);
    # sideways robot motion does not count, obstacle moving away: (-)
    np.testing.assert_allclose(v, [1.0, -1.0, 0.5, -0.25])


def test_approach_velocity_with_critical_points_closing_positive():
    obstacles = SphereSet([[0, 0, 2.0]], [0.3], [[0, 0, -0.4]], [0])
    cp = find_critical_points([[0, 0, 0.0]], [0.1], [0], obstacles)
    v = approach_velocity(np.array([[0.0, 0.0, 0.6]]), cp.v_obstacle, cp.u)
    assert v.shape == (1,) and v[0] == pytest.approx(1.0)


def test_moved_keeps_ids_and_regions_and_records_problems():
    base = SphereSet([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.1, 0.2], np.zeros((2, 3)), [3, 1],
                     1.0, regions=[4, -1])
    moved = base.moved([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]], np.ones((2, 3)), 2.0)
    np.testing.assert_array_equal(moved.p_WC[:, 1], [1.0, 1.0])
    np.testing.assert_array_equal(moved.obstacle_ids, [3, 1])
    np.testing.assert_array_equal(moved.regions, [4, -1])
    np.testing.assert_array_equal(moved.radii, [0.1, 0.2])
    assert moved.stamp == 2.0 and moved.problems() == [] and not moved.p_WC.flags.writeable
    grown = base.moved(base.p_WC, base.v_WC, 2.0, radii=[0.3, 0.4])
    np.testing.assert_array_equal(grown.radii, [0.3, 0.4])
    bad = base.moved([[np.nan, 0.0, 0.0], [1.0, 0.0, 0.0]], np.zeros((2, 3)), 2.0)
    assert bad.problems() == ["SphereSet.p_WC contains NaN or inf"]
    assert base.moved(base.p_WC, base.v_WC, float("inf")).problems()
    with pytest.raises(ValueError, match="do not fit"):
        base.moved(np.zeros((3, 3)), np.zeros((3, 3)), 0.0)


def test_moved_checked_keeps_the_callers_arrays_and_otherwise_is_moved():
    base = SphereSet([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.1, 0.2], np.zeros((2, 3)), [3, 1],
                     1.0, regions=[4, -1])
    p, v = np.arange(6.0).reshape(2, 3), np.ones((2, 3))
    for a in (p, v):
        a.setflags(write=False)
    moved = base.moved_checked(p, v, 2.0)
    assert moved.p_WC is p and moved.v_WC is v  # no copy: the caller's checked table rows
    assert moved.radii is base.radii and moved.obstacle_ids is base.obstacle_ids
    assert moved.regions is base.regions and moved.stamp == 2.0 and moved.problems() == []
    # what moved_checked cannot vouch for goes through moved (a copy, checked, recorded)
    assert base.moved_checked(p, v, math.inf).problems() == [
        "SphereSet.stamp must be finite, got inf"]
    with pytest.raises(ValueError, match="do not fit"):
        base.moved_checked(np.zeros((3, 3)), np.zeros((3, 3)), 0.0)
    bad_regions = SphereSet(np.zeros((2, 3)), [0.1, 0.1], np.zeros((2, 3)), [0, 0], 0.0,
                            validate=False, regions=[-2, 0])
    assert any("regions" in q for q in bad_regions.moved_checked(p, v, 1.0).problems())


def test_region_codes_out_of_range_are_problems():
    from drake_safety.bodies.body_regions import BODY_REGIONS
    from drake_safety.core import spheres as spheres_module

    assert spheres_module._NUM_BODY_REGIONS == len(BODY_REGIONS)
    ok = SphereSet(np.zeros((2, 3)), [0.1, 0.1], np.zeros((2, 3)), [0, 0], 0.0,
                   regions=[-1, len(BODY_REGIONS) - 1])
    assert ok.problems() == []
    for bad in ([-2, 0], [0, len(BODY_REGIONS)]):
        s = SphereSet(np.zeros((2, 3)), [0.1, 0.1], np.zeros((2, 3)), [0, 0], 0.0,
                      validate=False, regions=bad)
        assert any("regions" in p for p in s.problems())


def test_problems_fast_path_finds_what_the_element_checks_find():
    """The compiled one-pass check: NaN or inf anywhere is a problem, huge finite values are
    none, a negative radius is one, and a regions problem survives ``moved``."""
    base = SphereSet(np.zeros((3, 3)), np.full(3, 0.1), np.zeros((3, 3)), [0, 0, 1], 0.0)
    assert base.problems() == []
    big = np.full((3, 3), 1e308)  # finite, but its sum overflows to inf
    assert base.moved(big, -big, 1.0).problems() == []
    for p, v, r, what in [
            (np.where(np.eye(3, dtype=bool), np.nan, 0.0), np.zeros((3, 3)), None, "p_WC"),
            (np.zeros((3, 3)), np.full((3, 3), -np.inf), None, "v_WC"),
            (np.zeros((3, 3)), np.zeros((3, 3)), [0.1, -0.1, 0.1], "radii"),
            (np.zeros((3, 3)), np.zeros((3, 3)), [0.1, np.inf, 0.1], "radii")]:
        problems = base.moved(p, v, 1.0, radii=r).problems()
        assert problems and any(what in q for q in problems), (what, problems)
    assert base.moved(np.zeros((3, 3)), np.zeros((3, 3)), np.nan).problems()
    bad_regions = SphereSet(np.zeros((2, 3)), np.full(2, 0.1), np.zeros((2, 3)), [0, 1], 0.0,
                            validate=False, regions=[0, 99])
    assert any("regions" in q for q in bad_regions.problems())
    assert any("regions" in q for q in bad_regions.moved(np.ones((2, 3)), np.zeros((2, 3)),
                                                         1.0).problems())


def test_sphere_sets_hold_c_ordered_arrays_whatever_they_are_given():
    """The compiled danger kernels take C-contiguous arrays only: a Fortran-ordered input
    (e.g. a broadcast velocity) is stored in C order, by the constructor and by ``moved``."""
    p = np.asfortranarray(np.arange(12.0).reshape(4, 3))
    v = np.broadcast_to([0.1, 0.2, 0.3], (4, 3)).T.copy().T  # a Fortran-ordered (4, 3)
    assert not p.flags.c_contiguous and not v.flags.c_contiguous
    s = SphereSet(p, [0.1] * 4, v, [0, 0, 1, 1], 0.0)
    moved = s.moved(p + 1.0, np.asfortranarray(v), 1.0)
    for a in (s.p_WC, s.v_WC, s.radii, moved.p_WC, moved.v_WC):
        assert a.flags.c_contiguous
    np.testing.assert_array_equal(s.p_WC, p)
    np.testing.assert_array_equal(moved.v_WC, v)
    assert not s.problems() and not moved.problems()
