"""The compiled kernels (drake_safety/core/kernels.py) against their NumPy references.

Free of pydrake: runs with numpy + numba alone (``pytest --noconftest tests/test_kernels.py``).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from drake_safety.core import kernels
from drake_safety.core.inertia import effective_masses, effective_masses_numpy
from drake_safety.core.spheres import (
    CriticalPoints,
    SphereSet,
    find_critical_points,
    find_critical_points_numpy,
)

REPO = pathlib.Path(__file__).resolve().parents[1]
FIELDS = [f.name for f in dataclasses.fields(CriticalPoints)]


def assert_same(cp: CriticalPoints, ref: CriticalPoints):
    """Same rows, same dtypes and shapes, same values bit for bit (NaN equal to NaN)."""
    assert isinstance(cp, CriticalPoints)
    for name in FIELDS:
        a, b = getattr(cp, name), getattr(ref, name)
        assert a.dtype == b.dtype and a.shape == b.shape, (name, a.dtype, b.dtype, a.shape,
                                                           b.shape)
        np.testing.assert_array_equal(a, b, err_msg=name, strict=True)


def both(p_WR, r_R, links, obstacles):
    cp = find_critical_points(p_WR, r_R, links, obstacles)
    ref = find_critical_points_numpy(p_WR, r_R, links, obstacles)
    assert_same(cp, ref)
    return cp


def random_problem(rng, n_r=None, n_h=None, ids_kind=None):
    """A random problem with the awkward cases drawn often: unsorted, non-contiguous link and
    obstacle ids, interleaved spheres, overlaps (negative d), many distinct ids."""
    n_r = int(rng.integers(1, 25)) if n_r is None else n_r
    n_h = int(rng.integers(1, 200)) if n_h is None else n_h
    link_values = rng.permutation(np.arange(0, 30, 3))[: int(rng.integers(1, 7))]
    links = rng.choice(link_values, n_r)
    if rng.random() < 0.5:
        links = np.sort(links)  # consecutive per link, like a real arm
    p_WR = rng.uniform(-1, 1, (n_r, 3))
    r_R = rng.uniform(0.0, 0.3, n_r)
    kind = rng.integers(4) if ids_kind is None else ids_kind
    if kind == 0:  # runs (one person after another)
        ids = np.repeat(rng.choice([3, 1, 7, -2], 4, replace=False), n_h)[:n_h]
        ids = np.sort(ids) if rng.random() < 0.5 else ids
    elif kind == 1:  # interleaved, unsorted
        ids = rng.choice([3, 1, 3, 7], n_h)
    elif kind == 2:  # many distinct ids: the sorting path of the grouping
        ids = rng.integers(-10**12, 10**12, n_h)
        ids[rng.integers(0, n_h, n_h // 3)] = ids[0]
    else:  # one obstacle
        ids = np.full(n_h, 5)
    obstacles = SphereSet(rng.uniform(-1.2, 1.2, (n_h, 3)), rng.uniform(0.0, 0.4, n_h),
                          rng.normal(size=(n_h, 3)), ids)
    return p_WR, r_R, links, obstacles


# --------------------------------------------------------------------------- critical points

@pytest.mark.parametrize("seed", range(6))
def test_equals_numpy_on_random_problems(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        p_WR, r_R, links, obstacles = random_problem(rng)
        cp = both(p_WR, r_R, links, obstacles)
        assert len(cp) == len(np.unique(links)) * len(np.unique(obstacles.obstacle_ids))


@pytest.mark.parametrize("n_h", [40, 76, 160, 640])
def test_equals_numpy_crs_like(n_h):
    """17 robot spheres on 6 links against 2 people, as in the CRS scenarios."""
    rng = np.random.default_rng(n_h)
    links = np.repeat(np.arange(6), [2, 3, 3, 3, 3, 3])
    p_WR = np.cumsum(rng.normal(0, 0.12, (17, 3)), axis=0)
    for ids in (np.repeat([0, 1], n_h // 2), np.arange(n_h) % 2):
        obstacles = SphereSet(rng.uniform([0.2, -0.6, 0.0], [1.2, 0.6, 1.8], (n_h, 3)),
                              rng.uniform(0.04, 0.12, n_h), rng.normal(size=(n_h, 3)), ids)
        assert len(both(p_WR, rng.uniform(0.04, 0.1, 17), links, obstacles)) == 12


def test_ids_non_contiguous_unsorted():
    obstacles = SphereSet([[1.0, 0, 0], [0, 2.0, 0], [0.5, 0, 0], [0, 0, 3.0]], [0.1] * 4,
                          np.arange(12.0).reshape(4, 3), [3, 1, 3, 7])
    cp = both([[0, 0, 0.0], [0, 0, 1.0]], [0.1, 0.2], [4, 2], obstacles)
    assert cp.link.tolist() == [2, 2, 2, 4, 4, 4]
    assert cp.obstacle.tolist() == [1, 3, 7, 1, 3, 7]
    assert cp.obstacle_sphere.tolist() == [1, 2, 3, 1, 2, 3]
    np.testing.assert_array_equal(cp.v_obstacle[1], [6.0, 7.0, 8.0])


@pytest.mark.parametrize("which", ["robot", "obstacles", "both"])
def test_empty(which):
    robot = (np.zeros((0, 3)), np.zeros(0), np.zeros(0, int)) if which != "obstacles" else (
        np.zeros((2, 3)), np.full(2, 0.1), np.array([0, 1]))
    obstacles = SphereSet.empty() if which != "robot" else SphereSet(
        np.ones((3, 3)), np.full(3, 0.1), np.zeros((3, 3)), [0, 0, 1])
    assert len(both(*robot, obstacles)) == 0
    # the kernel itself returns empty buffers too
    ints, floats = kernels.critical_points(
        robot[0], robot[1], robot[2], obstacles.p_WC, obstacles.radii, obstacles.v_WC,
        obstacles.obstacle_ids, 1e-9, 0.0, 0.0, 1.0)
    assert ints.shape == (4, 0) and floats.shape == (0,)


def test_one_link_one_sphere_each():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p_WR, r_R, _, obstacles = random_problem(rng, n_r=int(rng.integers(1, 5)),
                                                 n_h=int(rng.integers(1, 6)))
        both(p_WR, r_R, np.full(len(r_R), 2), obstacles)


def test_coincident_centres_and_overlaps():
    # centres closer than COINCIDENT_CENTRES_M take u = +z; overlapping spheres: d < 0
    c = np.array([0.3, 0.2, 0.1])
    obstacles = SphereSet([c, c + [0, 0, 1e-10], c + [0.05, 0, 0], [5.0, 0, 0]],
                          [0.2, 0.1, 0.3, 0.1], np.zeros((4, 3)), [0, 1, 2, 3])
    cp = both([c, c + [0.0, 0.01, 0]], [0.1, 0.1], [0, 0], obstacles)
    np.testing.assert_array_equal(cp.u[0], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(cp.u[1], [0.0, 0.0, 1.0])
    assert (cp.distance[:3] < 0).all()
    assert np.isfinite(cp.u).all()


def test_ties_go_to_the_smallest_flat_index():
    # Obstacle sphere 2 duplicates sphere 0; robot sphere 1 duplicates robot sphere 0; sphere 3
    # mirrors sphere 0 through the robot centre (the same squares, so the same d exactly).
    obstacles = SphereSet([[1.0, 0.5, 0.25], [0, 3, 0], [1.0, 0.5, 0.25], [-1.0, -0.5, -0.25]],
                          [0.1] * 4, np.zeros((4, 3)), [0, 0, 0, 0])
    cp = both([[0, 0, 0.0], [0, 0, 0.0]], [0.2, 0.2], [0, 0], obstacles)
    assert cp.robot_sphere.tolist() == [0] and cp.obstacle_sphere.tolist() == [0]
    # reversed order: the tie now goes to the other spheres
    flipped = SphereSet(obstacles.p_WC[::-1], obstacles.radii, obstacles.v_WC, [0, 0, 0, 0])
    cp = both([[0, 0, 0.0], [0, 0, 0.0]], [0.2, 0.2], [0, 0], flipped)
    assert cp.robot_sphere.tolist() == [0] and cp.obstacle_sphere.tolist() == [0]
    # a tie between (i_r=0, i_h=3) and (i_r=1, i_h=0): flat 3 < 4 + 0, robot sphere 0 wins
    obstacles = SphereSet([[2.0, 0, 0], [9, 9, 9], [9, 9, 9], [-1.0, 0, 0]], [0.1] * 4,
                          np.zeros((4, 3)), [0, 0, 0, 0])
    cp = both([[0, 0, 0.0], [1.0, 0, 0]], [0.2, 0.2], [0, 0], obstacles)
    assert (cp.robot_sphere[0], cp.obstacle_sphere[0]) == (0, 3)


def test_near_ties_one_ulp_apart():
    """Spheres at (a, b, c) and (a, c, b): equal distances but for rounding, which depends on
    the order of the sum of squares. The kernel must round as the reference does."""
    rng = np.random.default_rng(9)
    found = 0
    while found < 20:
        a, b, c = rng.uniform(0.1, 1.0, 3)
        s_ref = (a * a + c * c) + b * b  # (a, b, c) as NumPy's einsum sums it
        s_alt = (a * a + b * b) + c * c  # ... and (a, c, b)
        if np.sqrt(s_ref) == np.sqrt(s_alt):
            continue
        found += 1
        obstacles = SphereSet([[9, 9, 9], [a, b, c], [a, c, b]], [0.1] * 3, np.zeros((3, 3)),
                              [0, 0, 0])
        cp = both([[0, 0, 0.0]], [0.1], [0], obstacles)
        assert cp.obstacle_sphere[0] == (1 if np.sqrt(s_ref) < np.sqrt(s_alt) else 2)


def test_ties_random_lattice():
    """Integer lattices make many exact ties; both must pick the same pair."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        n_r, n_h = int(rng.integers(1, 10)), int(rng.integers(1, 40))
        p_WR = rng.integers(-2, 3, (n_r, 3)).astype(float)
        p_WC = rng.integers(-3, 4, (n_h, 3)).astype(float)
        obstacles = SphereSet(p_WC, rng.choice([0.0, 0.5], n_h), np.zeros((n_h, 3)),
                              rng.choice([4, 2, 4, 9], n_h))
        both(p_WR, rng.choice([0.0, 0.25], n_r), rng.integers(0, 3, n_r), obstacles)


def test_non_finite_inputs_like_numpy():
    """NaN sorts last in the reference's sort (and +inf before it): the kernel agrees."""
    rng = np.random.default_rng(3)
    for _ in range(100):
        p_WR, r_R, links, obstacles = random_problem(rng, n_h=int(rng.integers(1, 12)))
        p = obstacles.p_WC.copy()
        p[rng.random(len(p)) < 0.4] = np.nan
        p[rng.random(len(p)) < 0.2, 1] = np.inf
        bad = SphereSet(p, obstacles.radii, obstacles.v_WC, obstacles.obstacle_ids,
                        validate=False)
        with np.errstate(invalid="ignore"):  # the reference's inf / inf
            both(p_WR, r_R, links, bad)
    all_nan = SphereSet(np.full((3, 3), np.nan), [0.1] * 3, np.zeros((3, 3)), [1, 1, 2],
                        validate=False)
    both([[0, 0, 0.0]], [0.1], [0], all_nan)


def test_inputs_of_any_layout_and_type():
    rng = np.random.default_rng(4)
    p_WR, r_R, links, obstacles = random_problem(rng, n_r=12, n_h=50)
    ref = find_critical_points_numpy(p_WR, r_R, links, obstacles)
    assert_same(find_critical_points(p_WR.tolist(), r_R.tolist(), links.tolist(), obstacles),
                ref)
    p_F = np.asfortranarray(p_WR)
    r_strided = np.repeat(r_R, 2)[::2]
    ro = links.astype(np.int32)
    ro.setflags(write=False)
    assert_same(find_critical_points(p_F, r_strided, ro, obstacles), ref)
    # one compiled version serves them all: nothing compiles inside a tick
    assert len(kernels.critical_points.signatures) == 1
    assert len(kernels.effective_masses.signatures) == 1


def test_mismatched_lengths_raise():
    obstacles = SphereSet([[1.0, 0, 0]], [0.1], [[0, 0, 0.0]], [0])
    with pytest.raises(ValueError, match="radii"):
        find_critical_points(np.zeros((3, 3)), [0.1, 0.1], [0, 0, 0], obstacles)
    with pytest.raises(ValueError, match="link"):
        find_critical_points(np.zeros((3, 3)), [0.1] * 3, [0, 0], obstacles)


def _second_closest(p_WR, r_R, links, obstacles) -> CriticalPoints:
    """A wrong search (the second-closest pair where a group has two): the tests must see it."""
    ref = find_critical_points_numpy(p_WR, r_R, links, obstacles)
    d = (np.linalg.norm(obstacles.p_WC[None] - np.asarray(p_WR)[:, None], axis=2)
         - np.asarray(r_R)[:, None] - obstacles.radii[None])
    i_h = ref.obstacle_sphere.copy()
    for k in range(len(ref)):
        members = obstacles.obstacle_ids == ref.obstacle[k]
        row = np.where(members, d[ref.robot_sphere[k]], np.inf)
        if members.sum() > 1:
            i_h[k] = np.argsort(row, kind="stable")[1]
    return dataclasses.replace(ref, obstacle_sphere=i_h)


def test_the_comparison_catches_a_wrong_kernel():
    rng = np.random.default_rng(11)
    caught = 0
    for _ in range(20):
        problem = random_problem(rng, n_h=30, ids_kind=0)
        with pytest.raises(AssertionError):
            assert_same(_second_closest(*problem), find_critical_points(*problem))
        caught += 1
    assert caught == 20


def test_groups_is_a_stable_argsort():
    rng = np.random.default_rng(5)
    cases = [np.zeros(0, np.int64), np.array([3, 1, 3, 7]), np.arange(200) % 3,
             np.repeat([5, -1, 5, 2], 30), rng.integers(-9, 9, 300),
             rng.integers(0, 10**6, 500)]  # the last two exceed kernels._MAX_KEYS
    for keys in cases:
        keys = np.ascontiguousarray(keys, np.int64)
        order, starts, unique = kernels._groups(keys)
        np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))
        np.testing.assert_array_equal(unique, np.unique(keys))
        sizes = np.diff(starts)
        np.testing.assert_array_equal(sizes, [np.sum(keys == u) for u in unique])


# --------------------------------------------------------------------------- effective masses

def _spd(rng, n, cond):
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = (q * np.geomspace(1.0, 1.0 / cond, n)) @ q.T
    return np.triu(M) + np.triu(M, 1).T  # exactly symmetric


@pytest.mark.parametrize("n", [1, 2, 3, 6, 7, 12])
def test_effective_masses_equal_numpy(n):
    rng = np.random.default_rng(n)
    for cond in (1.0, 1e2, 1e4):
        M = _spd(rng, n, cond) * rng.uniform(0.1, 10)
        k = int(rng.integers(1, 30))
        J = rng.normal(size=(k, 3, n))
        u = rng.normal(size=(k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        J[0] = 0.0  # J^T u = 0: capped
        cap = float(rng.uniform(1, 100))
        ref = effective_masses_numpy(J, M, u, cap)
        out = effective_masses(J, M, u, cap)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=0)
        assert out[0] == 1.0 / (1.0 / cap)  # the cap, as the reference computes it
        out_k, ok = kernels.effective_masses(J, M, u, cap)
        assert ok
        np.testing.assert_array_equal(out_k, out)


def test_effective_masses_capping_at_the_boundary():
    M = np.diag([2.0, 0.5])
    J = np.array([[[1.0, 0], [0, 0], [0, 0]], [[0, 1.0], [0, 0], [0, 0]],
                  [[1e-9, 0], [0, 0], [0, 0]]])
    u = np.array([[1.0, 0, 0]] * 3)
    for cap in (0.5, 2.0, 3.0, 1e30):
        np.testing.assert_allclose(effective_masses(J, M, u, cap),
                                   effective_masses_numpy(J, M, u, cap), rtol=1e-12)


def test_effective_masses_fall_back_for_other_matrices():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(4, 3, 3))
    u = rng.normal(size=(4, 3))
    cases = {"indefinite": np.diag([1.0, -2.0, 3.0]),
             "asymmetric": np.array([[2.0, 0.1, 0], [0.0, 1.0, 0], [0, 0, 1.0]]),
             "NaN": np.where(np.eye(3) > 0, np.nan, 0.0)}
    for name, M in cases.items():
        _, ok = kernels.effective_masses(J, M, u, 100.0)
        assert not ok, name
        np.testing.assert_array_equal(effective_masses(J, M, u, 100.0),
                                      effective_masses_numpy(J, M, u, 100.0), err_msg=name)
    J_nan = J.copy()
    J_nan[1, 0, 0] = np.nan
    np.testing.assert_array_equal(effective_masses(J_nan, np.eye(3), u),
                                  effective_masses_numpy(J_nan, np.eye(3), u))
    with pytest.raises(np.linalg.LinAlgError):
        effective_masses(J, np.zeros((3, 3)), u)  # singular: as before


# --------------------------------------------------------------------------- compilation

def test_warm_up_runs():
    kernels.warm_up()


_CHILD = textwrap.dedent("""
    import warnings
    warnings.simplefilter("error")  # numba's cache warnings would fail the child
    import numba.core.caching as caching
    def read_only(self):
        raise PermissionError("read-only file system")
    caching.InTreeCacheLocator.ensure_cache_path = read_only  # the package dir
    if {nothing_writable}:
        caching._CacheLocator.ensure_cache_path = read_only  # every cache dir
    import numpy as np
    from drake_safety.core import kernels  # compiles (or loads) kernels.py's kernels on import
    p, r, ids = np.array([[0.0, 0, 0], [1, 0, 0]]), np.full(2, 0.1), np.array([0, 1])
    kernels.critical_points(p, r, ids, p, r, p, ids, 1e-9, 0.0, 0.0, 1.0)  # and it runs
    print(sum(kernels.critical_points.stats.cache_hits.values()))
""")


def _child(tmp_path, nothing_writable: bool) -> int:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", _CHILD.format(nothing_writable=nothing_writable)],
                         env=env, cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""
    return int(out.stdout.split()[-1])


def test_read_only_package_dir_uses_the_user_cache(tmp_path):
    assert _child(tmp_path, False) == 0  # compiled, written to the user-wide cache dir
    assert list((tmp_path / "cache").rglob("kernels.critical_points-*.nbi"))
    assert _child(tmp_path, False) == 1  # loaded from it


def test_no_writable_cache_dir_still_works(tmp_path):
    assert _child(tmp_path, True) == 0
    assert not (tmp_path / "cache").exists()


# ------------------------------------------------------------------------------ danger_terms


def _danger_terms_reference(J, v, v_obstacle, u, distance, m_u, weight, p):
    from drake_safety.core.danger import distance_factor, inertia_factor, velocity_factor

    vel = np.einsum("ki,ki->k", np.einsum("kij,j->ki", J, v) - v_obstacle, u)
    f_d = distance_factor(distance, p)
    f_v = velocity_factor(vel, p)
    f_i = inertia_factor(m_u, p)
    return vel, f_d, f_v, f_i, f_d * f_v * f_i * weight, -np.einsum("ki,kij->kj", u, J)


@pytest.mark.parametrize("seed", range(20))
def test_danger_terms_equal_eqs_1_to_6(seed):
    from drake_safety.core.danger import MAX_APPROACH_VELOCITY_MPS, TABLE1, TABLE2

    rng = np.random.default_rng(seed)
    p = TABLE1 if seed % 2 else TABLE2
    k, n = int(rng.integers(1, 20)), int(rng.integers(1, 8))
    J = rng.normal(size=(k, 3, n))
    v = rng.normal(size=n) * 2
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    v_obstacle = rng.normal(size=(k, 3))
    # distances across every branch of eq (1): penetration (floor), inside, beyond D_max
    distance = rng.uniform(-0.1, 1.2 * p.d_max, k)
    distance[0] = -0.05
    m_u = rng.uniform(0.1, 5.0, k)
    weight = rng.choice([1.0, 2.0, 0.5], k)
    out = kernels.danger_terms(J, v, v_obstacle, u, distance, m_u, weight, p.d_floor,
                               p.d_max, p.k_d, p.v_min, p.k_v, MAX_APPROACH_VELOCITY_MPS,
                               p.i_max)
    expected = _danger_terms_reference(J, v, v_obstacle, u, distance, m_u, weight, p)
    for column, reference in zip(range(5), expected[:5], strict=True):
        np.testing.assert_allclose(out[:, column], reference, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out[:, 5:], expected[5], rtol=1e-12, atol=1e-14)
    assert (out[distance > p.d_max, 1] == 0).all()
    assert (out[out[:, 0] < p.v_min, 2] == 0).all()


def test_danger_terms_clip_the_approach_velocity():
    from drake_safety.core.danger import TABLE1

    p = TABLE1
    J = np.zeros((1, 3, 1))
    J[0, 0, 0] = 1.0
    args = (np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), np.array([0.5]), np.ones(1),
            np.ones(1), p.d_floor, p.d_max, p.k_d, p.v_min, p.k_v, 10.0, p.i_max)
    fast = kernels.danger_terms(J, np.array([1e9]), *args)
    at_clip = kernels.danger_terms(J, np.array([10.0]), *args)
    assert fast[0, 2] == at_clip[0, 2] == pytest.approx(p.k_v * (10.0 - p.v_min) ** 2)


def test_danger_summary_by_hand():
    """max DI, min distance (capped at 1e3 m), and per obstacle id 0..K-1 the worst DI and the
    body region of that point; ids outside 0..K-1 count in the max only; DI 0 gives no
    region."""
    di = np.array([0.2, 0.7, 0.0, 0.5, 0.9])
    obstacle = np.array([1, 1, 0, 1, 3], np.int64)
    region = np.array([4, 6, 2, 8, 1], np.int64)
    out = np.full(2 + 2 * 2, np.nan)
    kernels.danger_summary(di, obstacle, region, 0.35, out)
    np.testing.assert_array_equal(out, [0.9, 0.35, 0.0, 0.7, -1.0, 6.0])
    kernels.danger_summary(np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.inf,
                           out)
    np.testing.assert_array_equal(out, [0.0, 1e3, 0.0, 0.0, -1.0, -1.0])

