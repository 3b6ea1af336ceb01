"""Tests of drake_safety.core.inertia: effective (reflected) mass m_u = 1 / (u^T J M^-1 J^T u)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drake_safety.core import inertia, kernels
from drake_safety.core.inertia import (
    DEFAULT_EFFECTIVE_MASS_CAP_KG,
    effective_mass,
    effective_masses,
    effective_masses_numpy,
)

# --------------------------------------------------------------------------- single rod


@pytest.mark.parametrize("inertia, r", [(0.5, 0.4), (2.0, 1.0), (0.03, 0.1)])
def test_single_rod_along_motion(inertia, r):
    # revolute joint about z, point at distance r on +x: it moves along +y at r rad^-1
    J = np.array([[0.0], [r], [0.0]])
    M = np.array([[inertia]])
    assert effective_mass(J, M, [0, 1, 0]) == pytest.approx(inertia / r**2, rel=1e-12)
    assert effective_mass(J, M, [0, -1, 0]) == pytest.approx(inertia / r**2, rel=1e-12)
    # 45 degrees from the motion: u.J = r / sqrt 2, m = 2 I / r^2
    u = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    assert effective_mass(J, M, u, cap=1e6) == pytest.approx(2 * inertia / r**2, rel=1e-12)


@pytest.mark.parametrize("u", [[1, 0, 0], [0, 0, 1], [-1, 0, 0]])
def test_single_rod_perpendicular_is_capped(u):
    J = np.array([[0.0], [0.4], [0.0]])
    M = np.array([[0.5]])
    assert effective_mass(J, M, u) == DEFAULT_EFFECTIVE_MASS_CAP_KG
    assert effective_mass(J, M, u, cap=7.5) == 7.5


def test_point_on_joint_axis_is_capped():
    # r = 0: the point does not move at all
    assert effective_mass(np.zeros((3, 1)), np.array([[1.0]]), [0, 1, 0], cap=42.0) == 42.0


def test_cap_below_one_kilogram():
    # any cap > 0 is valid: I / r^2 = 0.01 / 0.25 = 0.04 kg stays, 1 / 0.25 = 4 kg is capped
    J = np.array([[0.0], [0.5], [0.0]])
    assert effective_mass(J, np.array([[0.01]]), [0, 1, 0], cap=0.25) == pytest.approx(0.04)
    assert effective_mass(J, np.array([[1.0]]), [0, 1, 0], cap=0.25) == 0.25


def test_integer_and_list_inputs():
    # a hand-written Jacobian and mass matrix: I / r^2 = 8 / 2^2 = 2 kg
    assert effective_mass([[0], [2], [0]], [[8]], [0, 1, 0]) == pytest.approx(2.0, rel=1e-15)
    out = effective_masses([[[0], [2], [0]], [[1], [0], [0]]], [[8]], [[0, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(out, [2.0, 8.0], rtol=1e-15)


def test_cap_bounds_large_masses():
    # I / r^2 = 1000 kg is above a 100 kg cap
    J = np.array([[0.0], [0.01], [0.0]])
    assert effective_mass(J, np.array([[0.1]]), [0, 1, 0]) == DEFAULT_EFFECTIVE_MASS_CAP_KG
    assert effective_mass(J, np.array([[0.1]]), [0, 1, 0], cap=1e4) == pytest.approx(1000.0)


# --------------------------------------------------------------------------- 2-link arm

M1, M2, L1, L2 = 1.5, 0.8, 0.4, 0.3


def arm_mass_matrix(q):
    """Point masses m1 at the elbow, m2 at the tip (massless links), derived by hand:
    T = 1/2 m1 l1^2 q1'^2 + 1/2 m2 |v_tip|^2 with
    |v_tip|^2 = l1^2 q1'^2 + l2^2 (q1' + q2')^2 + 2 l1 l2 c2 q1' (q1' + q2')."""
    c2 = math.cos(q[1])
    m11 = M1 * L1**2 + M2 * (L1**2 + L2**2 + 2 * L1 * L2 * c2)
    m12 = M2 * (L2**2 + L1 * L2 * c2)
    m22 = M2 * L2**2
    return np.array([[m11, m12], [m12, m22]])


def arm_tip_jacobian(q):
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    return np.array([
        [-L1 * s1 - L2 * s12, -L2 * s12],
        [L1 * c1 + L2 * c12, L2 * c12],
        [0.0, 0.0],
    ])


def arm_tip(q):
    return np.array([L1 * math.cos(q[0]) + L2 * math.cos(q[0] + q[1]),
                     L1 * math.sin(q[0]) + L2 * math.sin(q[0] + q[1]), 0.0])


def test_arm_jacobian_is_the_derivative_of_the_tip():
    # guards the hand derivation used below
    q = np.array([0.3, 1.1])
    h = 1e-6
    J_num = np.column_stack([(arm_tip(q + h * e) - arm_tip(q - h * e)) / (2 * h)
                             for e in np.eye(2)])
    np.testing.assert_allclose(arm_tip_jacobian(q), J_num, atol=1e-8)


def test_arm_elbow_at_right_angle_by_hand():
    # q = (0, pi/2): elbow at (l1, 0), tip at (l1, l2), link 2 along +y.
    q = (0.0, math.pi / 2)
    J, M = arm_tip_jacobian(q), arm_mass_matrix(q)
    # Along y the push runs down link 2 into the elbow, which moves along y too: m1 + m2.
    assert effective_mass(J, M, [0, 1, 0]) == pytest.approx(M1 + M2, rel=1e-9)
    # Along x, joint 2 turns freely and the elbow stays: only the tip mass m2.
    assert effective_mass(J, M, [1, 0, 0]) == pytest.approx(M2, rel=1e-9)
    # Out of the plane the arm cannot move: capped.
    assert effective_mass(J, M, [0, 0, 1]) == DEFAULT_EFFECTIVE_MASS_CAP_KG


@pytest.mark.parametrize("q", [(0.3, 1.1), (-1.0, 2.5), (2.0, -0.7), (0.0, 0.4)])
@pytest.mark.parametrize("angle", [0.0, 0.7, 1.9, 3.0, -2.2])
def test_arm_matches_task_space_inertia(q, angle):
    """Away from singularities, the planar task-space inertia is Lambda = J^-T M J^-1
    (only the 2x2 planar Jacobian is inverted, never M) and m_u = 1 / (u^T Lambda^-1 u)."""
    J, M = arm_tip_jacobian(q), arm_mass_matrix(q)
    u = np.array([math.cos(angle), math.sin(angle), 0.0])
    Jp = J[:2]
    Jinv = np.linalg.inv(Jp)
    Lam = Jinv.T @ M @ Jinv
    expected = 1.0 / (u[:2] @ np.linalg.inv(Lam) @ u[:2])
    assert expected < DEFAULT_EFFECTIVE_MASS_CAP_KG  # a real, uncapped comparison
    assert effective_mass(J, M, u) == pytest.approx(expected, rel=1e-9)
    # and by the explicit 2x2 inverse of M
    w = J.T @ u
    det = M[0, 0] * M[1, 1] - M[0, 1] ** 2
    denom = (M[1, 1] * w[0] ** 2 - 2 * M[0, 1] * w[0] * w[1] + M[0, 0] * w[1] ** 2) / det
    assert effective_mass(J, M, u) == pytest.approx(1.0 / denom, rel=1e-9)


@pytest.mark.parametrize("q1", [0.0, 0.6, -2.0])
def test_arm_stretched_out_radial_is_capped(q1):
    # q2 = 0: the tip cannot move radially (singular); tangentially it can.
    q = (q1, 0.0)
    J, M = arm_tip_jacobian(q), arm_mass_matrix(q)
    radial = np.array([math.cos(q1), math.sin(q1), 0.0])
    tangential = np.array([-math.sin(q1), math.cos(q1), 0.0])
    assert effective_mass(J, M, radial) == DEFAULT_EFFECTIVE_MASS_CAP_KG
    assert effective_mass(J, M, -radial, cap=3.0) == 3.0
    # tangential: J^T u = (l1 + l2, l2); by the 2x2 inverse of M at c2 = 1
    w = np.array([L1 + L2, L2])
    det = np.linalg.det(M)
    denom = (M[1, 1] * w[0] ** 2 - 2 * M[0, 1] * w[0] * w[1] + M[0, 0] * w[1] ** 2) / det
    m_t = effective_mass(J, M, tangential)
    assert m_t == pytest.approx(1.0 / denom, rel=1e-9)
    # joint 2 is free, so pushing the tip sideways moves only m2 (the elbow stays): m2
    assert m_t == pytest.approx(M2, rel=1e-9)


# --------------------------------------------------------------------------- vectorised

def test_effective_masses_matches_scalar():
    rng = np.random.default_rng(3)
    qs = rng.uniform(-math.pi, math.pi, (6, 2))
    q_ref = (0.4, 1.2)
    M = arm_mass_matrix(q_ref)
    # K different points (Jacobians), one mass matrix
    Js = np.stack([arm_tip_jacobian(q) for q in qs] + [arm_tip_jacobian((0.0, 0.0))])
    us = rng.normal(size=(7, 3))
    us[:, 2] *= 0.1
    us /= np.linalg.norm(us, axis=1, keepdims=True)
    us[-1] = [1.0, 0.0, 0.0]  # the stretched-out radial case: capped
    out = effective_masses(Js, M, us, cap=50.0)
    assert out.shape == (7,)
    for k in range(7):
        assert out[k] == pytest.approx(effective_mass(Js[k], M, us[k], cap=50.0), rel=1e-12)
    assert out[-1] == 50.0
    assert np.all((out > 0) & (out <= 50.0))


def test_effective_masses_single_and_empty():
    J = np.array([[0.0], [0.5], [0.0]])
    out = effective_masses(J, np.array([[1.0]]), [0, 1, 0])  # (3, n) and (3,) accepted
    np.testing.assert_allclose(out, [4.0])
    empty = effective_masses(np.zeros((0, 3, 2)), np.eye(2), np.zeros((0, 3)))
    assert empty.shape == (0,)


@pytest.mark.parametrize("cap", [0.0, -1.0, math.nan])
def test_cap_validation(cap):
    J = np.array([[0.0], [0.5], [0.0]])
    with pytest.raises(ValueError, match="cap"):
        effective_mass(J, np.array([[1.0]]), [0, 1, 0], cap=cap)
    with pytest.raises(ValueError, match="cap"):
        effective_masses(J[None], np.array([[1.0]]), [[0, 1, 0]], cap=cap)


# --------------------------------------------------------------------------- the two paths
# effective_masses runs a compiled kernel (Cholesky of M) for a symmetric positive-definite M
# and well-shaped inputs, and the general NumPy solve (effective_masses_numpy) otherwise.

Q_RIGHT_ANGLE = (0.0, math.pi / 2)
# At q = (0, pi/2) (test_arm_elbow_at_right_angle_by_hand): along y m1 + m2, along x m2, out of
# the plane capped.
UNIT_Y_X_Z = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
BY_HAND_Y_X_Z = [M1 + M2, M2]


class _SpyKernels:
    """Stands in for drake_safety.core.kernels: counts the calls, runs the real kernel."""

    def __init__(self):
        self.calls = 0

    def effective_masses(self, *args):
        self.calls += 1
        return kernels.effective_masses(*args)


@pytest.fixture
def spy(monkeypatch):
    spy = _SpyKernels()
    monkeypatch.setattr(inertia, "_KERNELS", [spy])
    return spy


def test_effective_masses_numpy_by_hand():
    J = np.stack([arm_tip_jacobian(Q_RIGHT_ANGLE)] * 3)
    M = arm_mass_matrix(Q_RIGHT_ANGLE)
    out = effective_masses_numpy(J, M, UNIT_Y_X_Z, cap=5.0)
    np.testing.assert_allclose(out, BY_HAND_Y_X_Z + [5.0], rtol=1e-9)
    # a 2-DoF point in general position, by the explicit 2x2 inverse of M
    q = (0.3, 1.1)
    J, M = arm_tip_jacobian(q), arm_mass_matrix(q)
    u = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    w = J.T @ u
    det = M[0, 0] * M[1, 1] - M[0, 1] ** 2
    denom = (M[1, 1] * w[0] ** 2 - 2 * M[0, 1] * w[0] * w[1] + M[0, 0] * w[1] ** 2) / det
    np.testing.assert_allclose(effective_masses_numpy(J[None], M, u[None]), [1.0 / denom],
                               rtol=1e-12)


def test_spd_inputs_use_the_compiled_kernel(spy):
    J = np.stack([arm_tip_jacobian(Q_RIGHT_ANGLE)] * 2)
    out = effective_masses(J, arm_mass_matrix(Q_RIGHT_ANGLE), UNIT_Y_X_Z[:2])
    assert spy.calls == 1
    np.testing.assert_allclose(out, BY_HAND_Y_X_Z, rtol=1e-9)


def test_not_exactly_symmetric_mass_matrix_takes_the_numpy_solve(spy):
    # M off symmetric by one ulp (as a computed mass matrix can be): the kernel declines it
    M = arm_mass_matrix(Q_RIGHT_ANGLE)
    M[0, 1] = np.nextafter(M[0, 1], math.inf)
    J = np.stack([arm_tip_jacobian(Q_RIGHT_ANGLE)] * 3)
    out = effective_masses(J, M, UNIT_Y_X_Z, cap=5.0)
    assert spy.calls == 1
    np.testing.assert_allclose(out, BY_HAND_Y_X_Z + [5.0], rtol=1e-9)


def test_mismatched_shapes_never_reach_the_kernel(spy):
    # a 2-joint Jacobian with a 1x1 mass matrix: the NumPy solve refuses it
    with pytest.raises(ValueError):
        effective_masses(np.ones((1, 3, 2)), np.eye(1), [[0.0, 1.0, 0.0]])
    assert spy.calls == 0


def test_kernels_imported_at_first_use(monkeypatch):
    monkeypatch.setattr(inertia, "_KERNELS", [])
    assert effective_mass([[0.0], [0.5], [0.0]], [[1.0]], [0, 1, 0]) == pytest.approx(4.0)
    assert inertia._KERNELS == [kernels]
