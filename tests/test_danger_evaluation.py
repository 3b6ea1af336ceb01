"""DangerEvaluation on the planar 3-DoF arm, checked against independent computations.

Independent means: sphere centres from the plant's body poses computed here, distances by brute
force over every sphere pair, velocities and gradients by finite differences of those distances,
the effective mass from the plant's Jacobian and mass matrix, the factors from eqs (1)-(5).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from drake_safety.core.danger import TABLE1
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation, DangerReport

CAP = 4.5  # the arm's moving mass, what the diagram uses as the cap


@pytest.fixture(scope="module")
def evaluation(arm):
    plant, spheres = arm
    return DangerEvaluation(plant, spheres, TABLE1, CAP)


def _obstacles(centres, radii, velocities=None, ids=None, stamp=0.0):
    c = np.atleast_2d(np.asarray(centres, float))
    n = c.shape[0]
    v = np.zeros((n, 3)) if velocities is None else np.atleast_2d(velocities)
    ids = np.arange(n) if ids is None else np.asarray(ids)
    return SphereSet(c, np.broadcast_to(np.asarray(radii, float), (n,)), v, ids, stamp)


class _Reference:
    """Independent geometry of the arm's spheres (own plant context)."""

    def __init__(self, plant, spheres):
        self.plant = plant
        self.spheres = spheres
        self.context = plant.CreateDefaultContext()
        self.bodies = [plant.GetBodyByName(name) for name in spheres.body_names]

    def centres(self, q):
        self.plant.SetPositions(self.context, q)
        out = np.zeros((self.spheres.num_spheres, 3))
        for i in range(self.spheres.num_spheres):
            body = self.bodies[self.spheres.link_of_sphere[i]]
            X_WB = self.plant.EvalBodyPoseInWorld(self.context, body)
            out[i] = X_WB.multiply(self.spheres.p_BS[i])
        return out

    def pair_distance(self, q, i_r, c_h, r_h):
        c_r = self.centres(q)[i_r]
        return float(np.linalg.norm(c_r - c_h) - self.spheres.radii[i_r] - r_h)

    def closest(self, q, obstacles: SphereSet, link, obstacle_id):
        """Brute force: (d, robot sphere, obstacle sphere) of the closest pair."""
        c = self.centres(q)
        best = (np.inf, -1, -1)
        for i in np.flatnonzero(self.spheres.link_of_sphere == link):
            for h in np.flatnonzero(obstacles.obstacle_ids == obstacle_id):
                d = np.linalg.norm(c[i] - obstacles.p_WC[h]) - self.spheres.radii[i] \
                    - obstacles.radii[h]
                if d < best[0]:
                    best = (d, i, h)
        return best

    def effective_mass(self, q, link, p_W, u):
        self.plant.SetPositions(self.context, q)
        body = self.bodies[link]
        X_WB = self.plant.EvalBodyPoseInWorld(self.context, body)
        p_BQ = X_WB.inverse().multiply(p_W)
        J = self.plant.CalcJacobianTranslationalVelocity(
            self.context, JacobianWrtVariable.kV, body.body_frame(), p_BQ,
            self.plant.world_frame(), self.plant.world_frame())
        M = self.plant.CalcMassMatrix(self.context)
        w = J.T @ u
        return 1.0 / float(w @ np.linalg.solve(M, w))


@pytest.fixture(scope="module")
def ref(arm):
    return _Reference(*arm)


Q = np.array([0.3, -0.4, 0.6])
V = np.array([0.4, -0.3, 0.5])
# Two obstacles: a person of two spheres above the arm, one sphere in front of it.
OBSTACLES = _obstacles([[0.5, 0.0, 0.55], [0.8, 0.0, 0.6], [1.25, 0.0, -0.05]],
                       [0.15, 0.12, 0.1], ids=[0, 0, 1])


def _row(report, link, obstacle):
    rows = np.flatnonzero((report.link == link) & (report.obstacle == obstacle))
    assert rows.size == 1
    return int(rows[0])


def _pairs(report, ref, obstacles):
    """For every (link, obstacle): the report's row k and the reference's closest pair."""
    for link in range(3):
        for obstacle in (0, 1):
            d, i_r, i_h = ref.closest(Q, obstacles, link, obstacle)
            yield _row(report, link, obstacle), d, i_r, i_h


def test_one_row_per_link_and_obstacle(evaluation):
    report = evaluation.evaluate(Q, V, OBSTACLES, time=1.25)
    assert report.valid and report.problems == ()
    assert len(report) == 6
    assert sorted(zip(report.link.tolist(), report.obstacle.tolist(), strict=True)) == [
        (k, o) for k in range(3) for o in (0, 1)]
    assert report.link_names == ("link1", "link2", "link3")
    assert report.time == 1.25
    assert report.distance_gradient.shape == (6, 3)


def test_distance_and_points_match_brute_force(evaluation, ref):
    report = evaluation.evaluate(Q, V, OBSTACLES)
    c = ref.centres(Q)
    for k, d, i_r, i_h in _pairs(report, ref, OBSTACLES):
        assert report.distance[k] == pytest.approx(d, abs=1e-12)
        u = OBSTACLES.p_WC[i_h] - c[i_r]
        u /= np.linalg.norm(u)
        np.testing.assert_allclose(report.u[k], u, atol=1e-12)
        np.testing.assert_allclose(report.p_robot[k], c[i_r] + ref.spheres.radii[i_r] * u,
                                   atol=1e-12)
        np.testing.assert_allclose(report.p_obstacle[k],
                                   OBSTACLES.p_WC[i_h] - OBSTACLES.radii[i_h] * u,
                                   atol=1e-12)
    assert report.min_distance == pytest.approx(report.distance.min())


def test_approach_velocity_is_minus_the_distance_rate(evaluation, ref):
    """v = -d/dt d of the same sphere pair, with the obstacle static (central difference)."""
    report = evaluation.evaluate(Q, V, OBSTACLES)
    h = 1e-6
    for k, _, i_r, i_h in _pairs(report, ref, OBSTACLES):
        c_h, r_h = OBSTACLES.p_WC[i_h], OBSTACLES.radii[i_h]
        rate = (ref.pair_distance(Q + V * h, i_r, c_h, r_h)
                - ref.pair_distance(Q - V * h, i_r, c_h, r_h)) / (2 * h)
        assert report.approach_velocity[k] == pytest.approx(-rate, abs=1e-8)
    # the sign convention: raising the arm towards the person above closes on it (v > 0)
    assert report.approach_velocity[_row(report, 2, 0)] > 0.05


def test_approach_velocity_includes_the_obstacle_velocity(evaluation, ref):
    v_h = np.array([[-0.6, 0.0, -0.3], [-0.6, 0.0, -0.3], [0.2, 0.0, 0.5]])
    moving = _obstacles(OBSTACLES.p_WC, OBSTACLES.radii, v_h, OBSTACLES.obstacle_ids)
    static = evaluation.evaluate(Q, V, OBSTACLES)
    report = evaluation.evaluate(Q, V, moving)
    h = 1e-6
    for k, _, i_r, i_h in _pairs(report, ref, moving):
        r_h = moving.radii[i_h]
        d_plus = ref.pair_distance(Q + V * h, i_r, moving.p_WC[i_h] + v_h[i_h] * h, r_h)
        d_minus = ref.pair_distance(Q - V * h, i_r, moving.p_WC[i_h] - v_h[i_h] * h, r_h)
        expected = -(d_plus - d_minus) / (2 * h)
        assert report.approach_velocity[k] == pytest.approx(expected, abs=1e-8)
        # v = (v_r - v_h) . u: an obstacle moving along +u (away) lowers v by v_h . u
        assert report.approach_velocity[k] == pytest.approx(
            static.approach_velocity[k] - v_h[i_h] @ report.u[k], abs=1e-12)


def test_obstacle_closing_on_resting_arm_gives_positive_velocity(evaluation):
    # arm at rest, a sphere 0.3 m above the tip coming down at 0.5 m/s
    obstacles = _obstacles([[1.2, 0.0, 0.3]], 0.1, [[0.0, 0.0, -0.5]])
    report = evaluation.evaluate(np.zeros(3), np.zeros(3), obstacles)
    k = _row(report, 2, 0)
    assert report.approach_velocity[k] == pytest.approx(0.5, abs=1e-12)


def test_distance_gradient_is_the_finite_difference(evaluation, ref):
    report = evaluation.evaluate(Q, V, OBSTACLES)
    h = 1e-6
    for k, _, i_r, i_h in _pairs(report, ref, OBSTACLES):
        c_h, r_h = OBSTACLES.p_WC[i_h], OBSTACLES.radii[i_h]
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            fd = (ref.pair_distance(Q + e, i_r, c_h, r_h)
                  - ref.pair_distance(Q - e, i_r, c_h, r_h)) / (2 * h)
            assert report.distance_gradient[k, j] == pytest.approx(fd, abs=1e-8)
        # a joint distal to the link does not move it
        assert np.all(report.distance_gradient[k, report.link[k] + 1:]
                      == pytest.approx(0, abs=1e-12))


def test_effective_mass_from_jacobian_and_mass_matrix(arm, ref):
    plant, spheres = arm
    big_cap = DangerEvaluation(plant, spheres, TABLE1, 1e9)
    report = big_cap.evaluate(Q, V, OBSTACLES)
    for k in range(len(report)):
        m = ref.effective_mass(Q, report.link[k], report.p_robot[k], report.u[k])
        assert report.effective_mass[k] == pytest.approx(m, rel=1e-9)
    # hand check at q = 0 (arm along +x), a sphere right above the tip: u = +z, the tip point
    # (1.2, 0, 0.065) moves along z; m_u = 1 / (J_z^T M^-1 J_z)
    obstacles = _obstacles([[1.2, 0.0, 0.5]], 0.1)
    report = big_cap.evaluate(np.zeros(3), np.zeros(3), obstacles)
    k = _row(report, 2, 0)
    np.testing.assert_allclose(report.u[k], [0, 0, 1], atol=1e-12)
    # J_z columns: d z / d q_j = x-distance from joint j to the point = 1.2, 0.8, 0.4
    ctx = plant.CreateDefaultContext()
    M = plant.CalcMassMatrix(ctx)
    w = np.array([1.2, 0.8, 0.4])
    assert report.effective_mass[k] == pytest.approx(1.0 / (w @ np.linalg.solve(M, w)),
                                                     rel=1e-9)


def test_effective_mass_cap(arm, evaluation, ref):
    plant, spheres = arm
    # behind the base on -x: link1's closest sphere is the one on the base axis; its robot point
    # (-0.065, 0, 0) moves only along z, perpendicular to u = -x: unbounded mass -> the cap
    obstacles = _obstacles([[-0.4, 0.0, 0.0]], 0.1)
    report = evaluation.evaluate(np.zeros(3), np.zeros(3), obstacles)
    k = _row(report, 0, 0)
    np.testing.assert_allclose(report.u[k], [-1, 0, 0], atol=1e-12)
    assert report.effective_mass[k] == CAP
    # a small cap bounds every row, larger rows keep their value
    small = DangerEvaluation(plant, spheres, TABLE1, 2.3)
    report = small.evaluate(Q, V, OBSTACLES)
    for k in range(len(report)):
        m = ref.effective_mass(Q, report.link[k], report.p_robot[k], report.u[k])
        assert report.effective_mass[k] == pytest.approx(min(m, 2.3), rel=1e-9)
    assert (report.effective_mass == 2.3).sum() == 3 and (report.effective_mass < 2.3).sum() == 3


def _f_d(d, p):
    if d > p.d_max:
        return 0.0
    d = max(d, p.d_floor)
    k_d = (p.d_min * p.d_max / (p.d_min - p.d_max)) ** 2
    return k_d * (1.0 / d - 1.0 / p.d_max) ** 2


def _f_v(v, p):
    return 0.0 if v < p.v_min else (v - p.v_min) ** 2 / (p.v_max - p.v_min) ** 2


def test_danger_index_is_the_product_of_the_factors(evaluation):
    report = evaluation.evaluate(Q, V, OBSTACLES)
    p = TABLE1
    for k in range(len(report)):
        assert report.f_d[k] == pytest.approx(_f_d(report.distance[k], p), rel=1e-12)
        assert report.f_v[k] == pytest.approx(_f_v(report.approach_velocity[k], p), rel=1e-12)
        assert report.f_i[k] == pytest.approx(report.effective_mass[k] / p.i_max, rel=1e-12)
        assert report.di[k] == pytest.approx(report.f_d[k] * report.f_v[k] * report.f_i[k],
                                             rel=1e-12)
    assert report.max_di == pytest.approx(report.di.max())
    assert report.max_di > 0.3  # this state is dangerous under Table 1
    # f_D(D_min) = 1 and f_V(V_max) = 1: the scaling of eqs (2), (4)
    assert _f_d(p.d_min, p) == pytest.approx(1.0) and _f_v(p.v_max, p) == pytest.approx(1.0)


def test_contact_is_finite(evaluation):
    # a sphere overlapping link3 (d < 0): the distance is clamped to the floor in eq (1)
    obstacles = _obstacles([[1.0, 0.0, 0.05]], 0.1)
    report = evaluation.evaluate(np.zeros(3), np.array([0.0, 0.0, 1.0]), obstacles)
    k = _row(report, 2, 0)
    assert report.distance[k] < 0
    assert report.f_d[k] == pytest.approx(_f_d(TABLE1.d_floor, TABLE1), rel=1e-12)
    assert np.isfinite(report.di).all() and report.max_di > 1e4


def test_with_mass_matrix(arm, evaluation):
    plant, _ = arm
    report, M = evaluation.evaluate(Q, V, OBSTACLES, with_mass_matrix=True)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, Q)
    np.testing.assert_allclose(M, plant.CalcMassMatrix(ctx), rtol=1e-12)
    assert len(report) == 6
    np.testing.assert_allclose(evaluation.mass_matrix(Q), M, rtol=1e-12)


def test_no_obstacles_gives_an_empty_valid_report(evaluation):
    report = evaluation.evaluate(Q, V, SphereSet.empty())
    assert report.valid and len(report) == 0
    assert report.max_di == 0.0
    assert report.min_distance == float("inf")
    assert report.distance_gradient.shape == (0, 3)
    report, M = evaluation.evaluate(Q, V, SphereSet.empty(), with_mass_matrix=True)
    assert len(report) == 0 and M.shape == (3, 3)


def _assert_invalid(report: DangerReport):
    assert not report.valid
    assert len(report.problems) >= 1
    assert len(report) == 0
    assert report.max_di == 0.0
    assert report.distance_gradient.shape == (0, 3)


@pytest.mark.parametrize("q, v", [
    ([np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([0.0, 0.0, 0.0], [0.0, np.inf, 0.0]),
    ([0.0, 0.0], [0.0, 0.0, 0.0]),  # wrong shape
])
def test_invalid_state_gives_problems_not_nan(evaluation, q, v):
    report = evaluation.evaluate(q, v, OBSTACLES)
    _assert_invalid(report)
    report, M = evaluation.evaluate(q, v, OBSTACLES, with_mass_matrix=True)
    _assert_invalid(report)
    assert M is None


@pytest.mark.parametrize("field", ["p_WC", "radii", "v_WC"])
def test_invalid_sphere_set_gives_problems_not_nan(evaluation, field):
    values = dict(p_WC=[[1.0, 0.0, 0.3]], radii=[0.1], v_WC=[[0.0, 0.0, 0.0]])
    values[field] = np.full_like(np.asarray(values[field], float), np.nan)
    bad = SphereSet(values["p_WC"], values["radii"], values["v_WC"], [0], 0.0, validate=False)
    report = evaluation.evaluate(Q, V, bad)
    _assert_invalid(report)
    assert any(field in problem for problem in report.problems)


def test_negative_radius_and_bad_stamp_give_problems(evaluation):
    bad = SphereSet([[1.0, 0.0, 0.3]], [-0.1], [[0.0, 0.0, 0.0]], [0], np.nan, validate=False)
    report = evaluation.evaluate(Q, V, bad)
    _assert_invalid(report)
    assert len(report.problems) == 2


def test_evaluation_keeps_no_state_between_calls(evaluation):
    a = evaluation.evaluate(Q, V, OBSTACLES)
    evaluation.evaluate(np.zeros(3), np.ones(3), OBSTACLES)
    b = evaluation.evaluate(Q, V, OBSTACLES)
    np.testing.assert_array_equal(a.di, b.di)
    np.testing.assert_array_equal(a.distance_gradient, b.distance_gradient)


def test_region_weights_scale_di_of_that_region_only(arm):
    """safety.region_weights: DI of a point on a weighted region is w times the paper's DI;
    the report names the region of each critical point (the obstacle sphere's code)."""
    from drake_safety.bodies.body_regions import region_code

    plant, spheres = arm
    hand, chest = region_code("hand"), region_code("chest")
    # Two people (ids 0, 1) in front of the stretched arm, approaching it.
    obstacles = SphereSet([[0.9, 0.0, 0.45], [0.5, 0.0, -0.45]], [0.1, 0.1],
                          [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], [0, 1], 0.0,
                          regions=[hand, chest])
    q, v = np.zeros(3), np.array([0.2, 0.0, 0.0])
    plain = DangerEvaluation(plant, spheres, TABLE1, CAP).evaluate(q, v, obstacles)
    weighted = DangerEvaluation(plant, spheres, TABLE1, CAP,
                                region_weights={"hand": 2.5}).evaluate(q, v, obstacles)
    assert (plain.region == np.where(plain.obstacle == 0, hand, chest)).all()
    assert (weighted.region == plain.region).all()
    on_hand = plain.region == hand
    assert on_hand.any() and (~on_hand).any() and (plain.di[on_hand] > 0).any()
    np.testing.assert_allclose(weighted.di[on_hand], 2.5 * plain.di[on_hand], rtol=1e-12)
    np.testing.assert_array_equal(weighted.di[~on_hand], plain.di[~on_hand])
    # The factors stay the paper's; only their product is weighted.
    np.testing.assert_array_equal(weighted.f_d, plain.f_d)


def test_plain_obstacles_have_no_region(arm):
    plant, spheres = arm
    report = DangerEvaluation(plant, spheres, TABLE1, CAP).evaluate(
        np.zeros(3), np.zeros(3), _obstacles([[0.9, 0.0, 0.4]], 0.1))
    assert len(report) and (report.region == -1).all()
