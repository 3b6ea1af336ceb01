"""drake_safety.core.virtual_force: eqs (7), (8), (10) per joint, qddot = F / M_jj, the integrator.

Every expected number here is worked out by hand from the paper's section II.C and docs/algorithm.md
(how this project reads the paper where it is silent).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_safety.core.virtual_force import (
    VirtualForceParams,
    braking_speed,
    integrate_commanded_state,
    joint_accelerations,
    joint_virtual_forces,
)

KM = 2.0
B = 3.0
ACTIVATION = 0.3
MIN_GRADIENT = 0.01

P = VirtualForceParams(km=KM, damping=B, extra_damping=0.0, activation=ACTIVATION,
                       min_gradient=MIN_GRADIENT, max_acceleration=50.0)


def _forces(di, grad, qdot, p=P):
    force, case = joint_virtual_forces(np.asarray(di, float), np.asarray(grad, float),
                                       np.asarray(qdot, float), p)
    return np.asarray(force), np.asarray(case)


# ------------------------------------------------------------------------ joint_virtual_forces


def test_no_active_point_is_damping_eq10():
    qdot = np.array([0.5, -1.0, 2.0])
    # every DI at or below the activation level: all ignored
    di = [0.1, 0.2, ACTIVATION]
    grad = [[0.5, 0.5, 0.5], [-0.5, -0.5, -0.5], [1.0, 1.0, 1.0]]
    force, case = _forces(di, grad, qdot)
    np.testing.assert_allclose(force, [-1.5, 3.0, -6.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(case, [0, 0, 0])


def test_no_critical_points_at_all_is_damping_eq10():
    # regression: reshape(0, -1) of the empty gradient used to raise ValueError
    qdot = np.array([0.5, -1.0, 2.0])
    force, case = _forces(np.zeros(0), np.zeros((0, 3)), qdot)
    np.testing.assert_allclose(force, -B * qdot)
    np.testing.assert_array_equal(case, [0, 0, 0])


def test_single_positive_direction_eq7():
    # both points push joint 0 in + (moving q0 up increases their distances)
    di = [0.5, 0.9]
    grad = [[0.1], [0.3]]
    force, case = _forces(di, grad, [7.0])
    assert force[0] == pytest.approx(KM * 0.9, abs=1e-15)  # max DI, velocity irrelevant
    assert case[0] == 1


def test_single_negative_direction_eq7():
    di = [1.25, 0.4]
    grad = [[-0.2], [-0.05]]
    force, case = _forces(di, grad, [-3.0])
    assert force[0] == pytest.approx(-KM * 1.25, abs=1e-15)
    assert case[0] == 1


def test_opposing_directions_eq8():
    # + side: DI 0.5 and 0.7 (max 0.7); - side: DI 0.9 and 0.4 (max 0.9)
    di = [0.5, 0.7, 0.9, 0.4]
    grad = [[0.1], [0.2], [-0.3], [-0.1]]
    force, case = _forces(di, grad, [1.0])
    assert force[0] == pytest.approx(KM * (0.7 - 0.9), abs=1e-15)
    assert case[0] == 2
    # swap the sides: the sign flips
    force, _ = _forces(di, -np.asarray(grad), [1.0])
    assert force[0] == pytest.approx(KM * (0.9 - 0.7), abs=1e-15)


def test_mixed_joints_activation_and_min_gradient():
    """Four joints, each in a different case; inactive and non-moving points are ignored."""
    qdot = np.array([0.5, -1.0, 2.0, 4.0])
    di = [0.5, 0.9, 0.2, 1.5]
    grad = [
        [0.1, 0.1, 0.0, 0.005],       # p0: joint 3 barely moves it (|g| < min_gradient)
        [0.2, -0.1, 0.0, -0.3],       # p1
        [-0.5, -0.5, -0.5, 0.5],      # p2: below activation, ignored everywhere
        [0.009, -0.009, 0.009, 0.0],  # p3: the largest DI, but no joint moves it enough
    ]
    force, case = _forces(di, grad, qdot)
    expected = [
        KM * 0.9,          # joint 0: p0, p1 both + -> eq 7 with max DI 0.9
        KM * (0.5 - 0.9),  # joint 1: p0 +, p1 - -> eq 8
        -B * 2.0,          # joint 2: nothing active moves it -> eq 10
        -KM * 0.9,         # joint 3: only p1 (-) counts -> eq 7
    ]
    np.testing.assert_allclose(force, expected, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(case, [1, 2, 0, 1])


def test_gradient_exactly_at_min_gradient_is_skipped():
    force, case = _forces([1.0, 1.0], [[MIN_GRADIENT], [-MIN_GRADIENT]], [2.0])
    assert case[0] == 0
    assert force[0] == pytest.approx(-B * 2.0)


def test_extra_damping_applies_to_eqs_7_and_8_only():
    bx = 0.7
    p = dataclasses.replace(P, extra_damping=bx)
    qdot = np.array([0.5, -1.0, 2.0])
    di = [0.5, 0.9]
    grad = [[0.1, 0.1, 0.0], [0.2, -0.1, 0.0]]
    force, case = _forces(di, grad, qdot, p)
    np.testing.assert_array_equal(case, [1, 2, 0])
    np.testing.assert_allclose(force, [KM * 0.9 - bx * 0.5,
                                       KM * (0.5 - 0.9) - bx * (-1.0),
                                       -B * 2.0],  # eq 10 is unchanged by B_x
                               rtol=0, atol=1e-14)


def test_forces_scale_with_km_and_damping():
    p = dataclasses.replace(P, km=10.0, damping=0.25)
    force, _ = _forces([0.8], [[-1.0, 0.0]], [1.0, -4.0], p)
    np.testing.assert_allclose(force, [-8.0, 1.0], rtol=0, atol=1e-14)


def test_one_point_one_joint_accepts_scalars_and_columns():
    # a 1-DoF arm with one critical point: di, dd/dq and qdot may come as scalars or columns
    for di, grad, qdot in [(0.9, 0.2, 1.5), ([[0.9]], [[0.2]], [[1.5]]),
                           ([[0.9], [0.4]], [[0.2], [-0.3]], [[1.5]])]:
        force, case = joint_virtual_forces(di, grad, qdot, P)
        assert np.shape(force) == (1,) and np.shape(case) == (1,)
        if np.size(di) == 1:  # eq 7: Km * 0.9
            assert force[0] == pytest.approx(KM * 0.9, abs=1e-15) and case[0] == 1
        else:  # eq 8: Km (0.9 - 0.4)
            assert force[0] == pytest.approx(KM * (0.9 - 0.4), abs=1e-15) and case[0] == 2
    force, case = joint_virtual_forces([0.1, 0.2], [[0.5, 0.5], [0.5, 0.5]],
                                       [[0.5], [-1.0]], P)  # a qdot column, no active point
    np.testing.assert_allclose(force, [-B * 0.5, B * 1.0], rtol=0, atol=1e-15)


def test_single_precision_inputs_are_computed_in_double():
    """float32 DI, gradients and velocities (exactly representable values) give the float64
    forces of the hand calculation, not float32-rounded ones (gains 0.3, 0.7, 0.1 are not
    representable in float32)."""
    p = VirtualForceParams(km=0.3, damping=0.7, extra_damping=0.1, activation=ACTIVATION,
                           min_gradient=MIN_GRADIENT, max_acceleration=50.0)
    di = np.float32([0.5, 0.75])
    grad = np.float32([[0.25, -0.5, 0.0], [0.5, 0.25, 0.0]])
    qdot = np.float32([0.5, -0.25, 1.5])
    force, case = joint_virtual_forces(di, grad, qdot, p)
    assert force.dtype == np.float64
    np.testing.assert_array_equal(case, [1, 2, 0])
    np.testing.assert_allclose(force, [0.3 * 0.75 - 0.1 * 0.5,            # eq 7 + B_x
                                       0.3 * (0.75 - 0.5) - 0.1 * -0.25,  # eq 8 + B_x
                                       -0.7 * 1.5],                       # eq 10
                               rtol=1e-14, atol=0)


# ------------------------------------------------------------------------ joint_accelerations


def test_joint_accelerations_use_the_diagonal_and_clamp():
    M = np.array([[2.0, 0.5, 0.1],
                  [0.5, 4.0, 0.2],
                  [0.1, 0.2, 0.5]])
    qdd = joint_accelerations([10.0, -10.0, 1.0], M, 3.0)
    # 10 / 2 = 5 -> clamped to 3; -10 / 4 = -2.5; 1 / 0.5 = 2
    np.testing.assert_allclose(qdd, [3.0, -2.5, 2.0], rtol=0, atol=1e-15)
    qdd = joint_accelerations([-100.0, 0.0, 0.0], M, 3.0)
    np.testing.assert_allclose(qdd, [-3.0, 0.0, 0.0], rtol=0, atol=1e-15)


# ------------------------------------------------------------------- integrate_commanded_state

WIDE_LO = np.full(3, -10.0)
WIDE_HI = np.full(3, 10.0)


def test_integrate_formula():
    q = np.array([0.1, 0.2, 0.3])
    v = np.array([1.0, -1.0, 0.5])
    a = np.array([2.0, 4.0, -10.0])
    q1, v1 = integrate_commanded_state(q, v, a, 0.01, WIDE_LO, WIDE_HI, np.full(3, 5.0))
    # q + v dt + a dt^2 / 2 ; v + a dt
    np.testing.assert_allclose(q1, [0.1101, 0.1902, 0.3045], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v1, [1.02, -0.96, 0.4], rtol=0, atol=1e-15)


def test_integrate_clamps_velocity():
    q = np.array([0.1, 0.2, 0.3])
    v = np.array([1.0, -1.0, 0.5])
    a = np.array([2.0, 4.0, -10.0])
    q1, v1 = integrate_commanded_state(q, v, a, 0.01, WIDE_LO, WIDE_HI,
                                       np.array([1.0, 0.5, 2.0]))
    np.testing.assert_allclose(v1, [1.0, -0.5, 0.4], rtol=0, atol=1e-15)
    # the position step is the trapezoid of the old and the clamped new velocity
    np.testing.assert_allclose(q1, [0.11, 0.1925, 0.3045], rtol=0, atol=1e-15)


def test_integrate_position_clamp_zeroes_outward_velocity_only():
    q = np.array([0.1, 0.2, 0.1])
    v = np.array([1.0, -1.0, 1.0])
    a = np.array([2.0, 4.0, -300.0])
    lo = np.array([-1.0, 0.195, -1.0])
    hi = np.array([0.11, 1.0, 0.09])
    q1, v1 = integrate_commanded_state(q, v, a, 0.01, lo, hi, np.full(3, 5.0))
    # joint 0: 0.1101 > 0.11 going up -> q = 0.11, v = 0
    # joint 1: 0.1902 < 0.195 going down -> q = 0.195, v = 0
    # joint 2: 0.1 + 0.01 - 0.015 = 0.095 > 0.09, but v = 1 - 3 = -2 already points inward: kept
    np.testing.assert_allclose(q1, [0.11, 0.195, 0.09], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v1, [0.0, 0.0, -2.0], rtol=0, atol=1e-15)


def test_integrate_slow_velocities_at_the_limits():
    """|v| < 1 rad/s: at the lower limit an inward velocity is kept, at the upper limit an
    outward one is zeroed (the mirror image of the test above)."""
    q = np.array([0.2, 0.5])
    v = np.array([-1.0, 0.5])
    a = np.array([150.0, 0.0])
    lo = np.array([0.199, -1.0])
    hi = np.array([1.0, 0.502])
    q1, v1 = integrate_commanded_state(q, v, a, 0.01, lo, hi, np.full(2, 5.0))
    # joint 0: 0.2 - 0.01 + 0.0075 = 0.1975 < 0.199, but v = -1 + 1.5 = 0.5 points inward: kept
    # joint 1: 0.5 + 0.005 = 0.505 > 0.502 going up at 0.5 -> q = 0.502, v = 0
    np.testing.assert_allclose(q1, [0.199, 0.502], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v1, [0.5, 0.0], rtol=0, atol=1e-15)


def test_braking_speed_by_hand():
    """x^2 + a dt x - 2 a D = 0 with D = q_limit - q - qdot dt / 2: a = 20, dt = 0.01, q = 0,
    qdot = 1, q_limit = 0.5 -> D = 0.495, x = (-0.2 + sqrt(0.04 + 79.2)) / 2 = 4.35151...;
    beyond the limit (or exactly at it) 0."""
    x = braking_speed(np.array([0.0, 0.6, 0.5]), np.array([1.0, 0.0, 0.0]),
                      np.array([0.5, 0.5, 0.5]), 20.0, 0.01)
    np.testing.assert_allclose(x, [(-0.2 + np.sqrt(0.04 + 79.2)) / 2, 0.0, 0.0], rtol=1e-15)
    # continuous limit: dt -> 0 gives sqrt(2 a (q_limit - q))
    assert braking_speed(0.0, 0.0, 0.5, 20.0, 1e-9) == pytest.approx(np.sqrt(20.0), rel=1e-6)


def test_integrate_brakes_towards_the_limits_within_the_acceleration():
    """Joint 0 heads up at 2 rad/s 0.05 rad short of its limit (less a 0.01 margin): its next
    speed is the braking bound, but at most a dt below the current one, so it decelerates at
    a (the curve was already exceeded: the acceleration limit wins). Joint 1 heads down far
    from its limit: unconstrained. Joint 2 sits inside the margin and is pushed out: it may
    not move further out (speed 0), but may move back in."""
    a, dt = 20.0, 1e-3
    q = np.array([0.95, 0.0, -0.995])
    v = np.array([2.0, -1.0, 0.0])
    qdd = np.array([5.0, -5.0, -20.0])
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    q1, v1 = integrate_commanded_state(q, v, qdd, dt, lo, hi, np.full(3, 5.0), a, 0.01)
    assert braking_speed(0.95, 2.0, 0.99, a, dt) < 2.0 - a * dt  # beyond the curve
    np.testing.assert_allclose(v1, [2.0 - a * dt, -1.005, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(q1, q + 0.5 * (v + v1) * dt, rtol=0, atol=1e-15)
    q2, v2 = integrate_commanded_state(q, v, np.array([0.0, 0.0, 20.0]), dt, lo, hi,
                                       np.full(3, 5.0), a, 0.01)
    assert v2[2] == pytest.approx(a * dt)  # back inside: allowed


def test_integrate_at_rest_with_zero_acceleration_stays_put():
    q = np.array([0.3, -0.2, 0.4])
    q1, v1 = integrate_commanded_state(q, np.zeros(3), np.zeros(3), 1e-3, WIDE_LO, WIDE_HI,
                                       np.ones(3))
    np.testing.assert_array_equal(q1, q)
    np.testing.assert_array_equal(v1, np.zeros(3))


# ------------------------------------------------------------------------- VirtualForceParams

GOOD = dict(km=1.0, damping=1.0, extra_damping=0.0, activation=0.3, min_gradient=1e-3,
            max_acceleration=20.0)


def test_params_accept_zero_damping_and_activation():
    p = VirtualForceParams(**{**GOOD, "damping": 0.0, "extra_damping": 0.0, "activation": 0.0})
    assert p.damping == 0.0 and p.activation == 0.0


@pytest.mark.parametrize("field", list(GOOD))
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_params_reject_negative_and_non_finite(field, value):
    with pytest.raises(ValueError, match=field):
        VirtualForceParams(**{**GOOD, field: value})


@pytest.mark.parametrize("field", ["km", "min_gradient", "max_acceleration"])
def test_params_reject_zero_where_positive_required(field):
    with pytest.raises(ValueError, match=field):
        VirtualForceParams(**{**GOOD, field: 0.0})
