"""The fused evaluation (core/evaluation_kernel.py) against the step-by-step path.

``DangerEvaluation.evaluate`` runs ``evaluation_kernel.evaluate_state`` (one compiled call) when
the arm's kinematics are compiled; ``_step_by_step`` runs the same kernels one Python call at a
time. Both must give bit-identical reports and summaries (the reference summaries of every
scenario depend on it), and the kernel's refusals must reach the fallbacks. Drake's own
per-body path is compared in test_arm_kinematics.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core import evaluation_kernel
from drake_safety.core.danger import TABLE2
from drake_safety.core.inertia import effective_masses_numpy
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation, WriteDangerSummary
from drake_safety.resources import AddDrakeSafetyPackage

FIELDS = ("link", "obstacle", "region", "p_robot", "p_obstacle", "u", "distance",
          "approach_velocity", "effective_mass", "f_d", "f_v", "f_i", "di",
          "distance_gradient")


@pytest.fixture(scope="module")
def crs():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (instance,) = parser.AddModels(url="package://drake_safety/crs_a460.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", instance),
                     RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.2, -0.1, 0.75]))
    plant.Finalize()
    spheres = LoadRobotSpheres("package://drake_safety/crs_a460.spheres.yaml")
    return DangerEvaluation(plant, spheres, TABLE2, 6.0,
                            region_weights={"skull_forehead": 2.0, "hand": 0.5})


def _people(rng, centres, n=24, k=3):
    """n spheres near random robot spheres, k obstacle ids, mixed body regions."""
    i = rng.integers(0, len(centres), n)
    p = centres[i] + rng.normal(size=(n, 3)) * 0.25
    regions = rng.integers(-1, 12, n)
    return SphereSet(p, rng.uniform(0.03, 0.12, n), rng.normal(size=(n, 3)) * 0.5,
                     rng.permutation(np.arange(n) % k), 0.0, regions=regions)


def test_fused_reports_and_summaries_are_bit_identical_to_step_by_step(crs):
    rng = np.random.default_rng(11)
    fused_calls = 0
    for _ in range(40):
        q = rng.uniform(-2.0, 2.0, 6)
        v = rng.uniform(-1.5, 1.5, 6)
        obstacles = _people(rng, crs.robot_sphere_centres(q))
        s_fused = np.full(2 + 2 * 3, np.nan)
        s_step = np.full(2 + 2 * 3, np.nan)
        a, Ma = crs.evaluate(q, v, obstacles, 1.5, with_mass_matrix=True, summary=s_fused)
        b, Mb = crs._step_by_step(q, v, obstacles, 1.5, True)
        WriteDangerSummary(b, s_step)
        assert a.valid and b.valid and len(a) == 6 * 3
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        np.testing.assert_array_equal(Ma, Mb)
        np.testing.assert_array_equal(s_fused, s_step)
        assert a.max_di == b.max_di and a.time == 1.5 and a.link_names == b.link_names
        fused_calls += 1
    assert fused_calls == 40


def test_the_region_weight_reaches_the_fused_danger_index(crs):
    """DI = f_D f_V f_I w: the weight is the obstacle sphere's region's (-1: no person, 1)."""
    rng = np.random.default_rng(5)
    q, v = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    report = crs.evaluate(q, v, _people(rng, crs.robot_sphere_centres(q)))
    weight = {-1: 1.0, 0: 2.0, 9: 0.5}  # skull_forehead = 0, hand = 9
    for k in range(len(report)):
        w = weight.get(int(report.region[k]), 1.0)
        assert report.di[k] == pytest.approx(report.f_d[k] * report.f_v[k] * report.f_i[k] * w,
                                             rel=1e-12)


def _call(crs, q, v, obstacles, M, summary=None):
    return evaluation_kernel.evaluate_state(
        q, v, *crs._chain_args, obstacles.p_WC, obstacles.radii, obstacles.v_WC,
        obstacles.obstacle_ids, obstacles.regions, crs._region_weight, M,
        *crs._kernel_constants, np.zeros(0) if summary is None else summary)


def test_kernel_refuses_a_mass_matrix_its_cholesky_cannot_take(crs):
    rng = np.random.default_rng(2)
    q, v = rng.uniform(-1, 1, 6), np.zeros(6)
    obstacles = _people(rng, crs.robot_sphere_centres(q))
    M = crs.mass_matrix(q).copy()
    M[0, 1] += 1e-9  # not exactly symmetric
    assert _call(crs, q, v, obstacles, M)[0] == evaluation_kernel.MASS_MATRIX_REFUSED
    assert _call(crs, q, v, obstacles, -np.eye(6))[0] == evaluation_kernel.MASS_MATRIX_REFUSED
    good = np.ascontiguousarray(crs.mass_matrix(q))
    assert _call(crs, q, v, obstacles, good)[0] == evaluation_kernel.OK


def test_a_refused_mass_matrix_falls_back_to_the_general_solve(crs, monkeypatch):
    """evaluate: when the kernel refuses M, the step-by-step path's NumPy solve answers."""
    rng = np.random.default_rng(4)
    q, v = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    obstacles = _people(rng, crs.robot_sphere_centres(q))
    plant = crs.plant
    real = plant.CalcMassMatrix

    class Plant:  # the real plant, but a mass matrix off symmetric by one rounding step
        def __getattr__(self, name):
            return getattr(plant, name)

        def CalcMassMatrix(self, context):
            M = real(context).copy()
            M[2, 3] = np.nextafter(M[2, 3], np.inf)
            return M

    plant.SetPositions(crs._context, q)
    M = Plant().CalcMassMatrix(crs._context)
    monkeypatch.setattr(crs, "plant", Plant())
    report = crs.evaluate(q, v, obstacles)
    monkeypatch.setattr(crs, "plant", plant)
    fused = crs.evaluate(q, v, obstacles)
    assert report.valid and len(report) == len(fused) == 18
    np.testing.assert_array_equal(report.link, fused.link)
    # the general solve with the perturbed M, computed here from the report's own rows
    J = np.empty((len(report), 3, 6))
    crs.kinematics.update(q)
    crs.kinematics.jacobians(report.link, report.p_robot, J)  # J at p_r: the same along u
    np.testing.assert_allclose(report.effective_mass, effective_masses_numpy(J, M, report.u, 6.0),
                               rtol=1e-9)
    np.testing.assert_allclose(report.effective_mass, fused.effective_mass, rtol=1e-6)


def test_kernel_status_for_a_non_finite_state_and_an_overflowing_velocity(crs):
    rng = np.random.default_rng(8)
    q = rng.uniform(-1, 1, 6)
    obstacles = _people(rng, crs.robot_sphere_centres(q))
    M = np.ascontiguousarray(crs.mass_matrix(q))
    for bad in (np.nan, np.inf):
        q_bad = q.copy()
        q_bad[3] = bad
        assert _call(crs, q_bad, np.zeros(6), obstacles, M)[0] == \
            evaluation_kernel.NONFINITE_STATE
        v_bad = np.zeros(6)
        v_bad[0] = bad
        assert _call(crs, q, v_bad, obstacles, M)[0] == evaluation_kernel.NONFINITE_STATE
    # an obstacle sphere up and along +x+y of a robot sphere, closing at 1.7e308 m/s on
    # every axis: (v_r - v_h) . u sums three terms of ~1e308 and overflows to inf
    c = crs.robot_sphere_centres(q)[5]
    fast = SphereSet([c + 0.3 * np.ones(3) / np.sqrt(3)], [0.05], [np.full(3, -1.7e308)], [0],
                     0.0)
    assert _call(crs, q, np.zeros(6), fast, M)[0] == evaluation_kernel.VELOCITY_OVERFLOW
    summary = np.full(4, 7.0)
    report = crs.evaluate(q, np.zeros(6), fast, summary=summary)
    assert not report.valid and report.problems == ("approach velocity overflows",)
    np.testing.assert_array_equal(summary, [0.0, 1e3, 0, -1])


def test_summary_of_an_invalid_state_or_obstacle_set_is_no_danger_and_no_region(crs):
    rng = np.random.default_rng(9)
    q = rng.uniform(-1, 1, 6)
    obstacles = _people(rng, crs.robot_sphere_centres(q))
    for args in ((np.full(6, np.nan), np.zeros(6), obstacles),
                 (q, np.zeros(6), SphereSet(np.full((1, 3), np.nan), [0.1], np.zeros((1, 3)),
                                           [0], 0.0, validate=False))):
        summary = np.full(8, 7.0)
        report = crs.evaluate(*args, summary=summary)
        assert not report.valid
        np.testing.assert_array_equal(summary, [0.0, 1e3, 0, 0, 0, -1, -1, -1])


def test_an_overflowing_danger_index_with_finite_velocities_is_refused(crs):
    """Not only the approach velocity: a DI that overflows (here through a region weight of
    1e308 on a close, closing hand) makes the evaluation refuse, never report inf as DI."""
    plant, spheres = crs.plant, crs.spheres
    heavy = DangerEvaluation(plant, spheres, TABLE2, 6.0, region_weights={"hand": 1e308})
    rng = np.random.default_rng(12)
    q = rng.uniform(-1, 1, 6)
    c = heavy.robot_sphere_centres(q)[5]
    near = SphereSet([c + [0.0, 0.0, 0.12]], [0.05], [[0.0, 0.0, -1.0]], [0], 0.0,
                     regions=[9])  # a hand 7 cm above a robot sphere, coming down at 1 m/s
    M = np.ascontiguousarray(heavy.mass_matrix(q))
    status, _, _, terms, _, _ = _call(heavy, q, np.zeros(6), near, M)
    assert status == evaluation_kernel.VELOCITY_OVERFLOW
    assert np.isfinite(terms[:, 0]).all() and not np.isfinite(terms[:, 4]).all()
    for report in (heavy.evaluate(q, np.zeros(6), near),
                   heavy._step_by_step(q, np.zeros(6), near, 0.0, False)[0]):
        assert not report.valid and report.max_di == 0.0
