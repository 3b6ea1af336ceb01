"""Tests of drake_safety.paper.one_dof: the paper's 1-D point robot, eqs (7)-(9), section II.B/D."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from drake_safety.core.danger import TABLE1, TABLE2, danger_index, distance_factor, velocity_factor
from drake_safety.paper.one_dof import (
    DEFAULT_KM,
    LinearImpedance1D,
    PointRobot1D,
    Trajectory1D,
    check_damping,
    linearise_two_obstacles,
    matched_linear_impedance,
    settling_time,
    simulate,
)


def _static(x):
    return lambda t: (x, 0.0)


# --------------------------------------------------------------------------- hand formulas (TABLE1)

def f_d_prime(d, p):
    """d f_D / d d = -2 k_D (1/d - 1/D_max) / d^2 (inside D_max)."""
    return -2.0 * p.k_d * (1.0 / d - 1.0 / p.d_max) / d**2


def f_v_prime(v, p):
    """d f_V / d v = 2 k_V (v - V_min) (above V_min)."""
    return 2.0 * p.k_v * (v - p.v_min)


# --------------------------------------------------------------------------- PointRobot1D

@pytest.mark.parametrize("field", ["km", "mass"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_point_robot_validation(field, bad):
    with pytest.raises(ValueError, match=field):
        PointRobot1D(**{field: bad})


def test_force_eqs_7_and_8_by_hand():
    km, m = 10.0, 2.0
    one = PointRobot1D(km=km, mass=m, left=_static(0.0))
    # d = 0.5, v = +0.3 closing (robot moving left towards the obstacle)
    expected = km * float(danger_index(0.5, 0.3, m, TABLE1))
    assert expected > 0
    assert one.force(0.0, 0.5, -0.3) == pytest.approx(expected, rel=1e-12)
    assert one.acceleration(0.0, 0.5, -0.3) == pytest.approx(expected / m, rel=1e-12)
    right = PointRobot1D(km=km, mass=m, right=_static(1.0))
    assert right.force(0.0, 0.5, 0.3) == pytest.approx(-expected, rel=1e-12)
    both = PointRobot1D.between(1.0, km=km, mass=m)
    # x = 0.45, xdot = 0.1: d1 = 0.45, v1 = -0.1, d2 = 0.55, v2 = 0.1
    f = km * (danger_index(0.45, -0.1, m, TABLE1) - danger_index(0.55, 0.1, m, TABLE1))
    assert both.force(0.0, 0.45, 0.1) == pytest.approx(float(f), rel=1e-12)
    # vectorised
    xs = np.array([0.3, 0.5, 0.7])
    np.testing.assert_allclose(both.force(0.0, xs, 0.0),
                               [both.force(0.0, x, 0.0) for x in xs], rtol=1e-12)
    assert both.force(0.0, 0.5, 0.0) == pytest.approx(0.0, abs=1e-12)
    # no obstacle: no force
    assert PointRobot1D().force(0.0, 0.3, 1.0) == 0.0


# --------------------------------------------------------------------------- two obstacles

def test_two_obstacle_equilibrium_is_midpoint_from_every_start():
    robot = PointRobot1D.between(1.0)
    d = np.linspace(0.1, 0.9, 9)
    v = np.linspace(-1.0, 1.0, 9)
    X, V = np.meshgrid(d, v)
    traj = simulate(robot, X.ravel(), V.ravel(), 10.0, stop_distance=0.0)
    assert traj.x.shape == (10001, 81)
    assert not traj.contact.any()
    assert traj.x.min() > 0.05 and traj.x.max() < 0.95  # never close to either obstacle
    np.testing.assert_allclose(traj.x[-1], 0.5, atol=1e-3)
    np.testing.assert_allclose(traj.xdot[-1], 0.0, atol=1e-3)


def test_linearise_matches_hand_formula_table1():
    robot = PointRobot1D.between(1.0)  # DEFAULT_KM, m = 1
    p, km, m = TABLE1, robot.km, robot.mass
    d0 = 0.5
    f_i = m / p.i_max
    # f_D(0.5) = 0.36, f_D'(0.5) = -2 0.64 0.75 / 0.25 = -3.84,
    # f_V(0) = 0.04 / 1.44, f_V'(0) = 2 0.2 / 1.44
    assert f_d_prime(d0, p) == pytest.approx(-3.84, rel=1e-12)
    assert f_v_prime(0.0, p) == pytest.approx(0.4 / 1.44, rel=1e-12)
    k = -2 * km * f_i * f_d_prime(d0, p) * velocity_factor(0.0, p)
    c = 2 * km * f_i * distance_factor(d0, p) * f_v_prime(0.0, p)
    assert k == pytest.approx(2 * 25 * 3.84 * 0.04 / 1.44, rel=1e-12)  # 5.333
    assert c == pytest.approx(2 * 25 * 0.36 * 0.4 / 1.44, rel=1e-12)  # 5.0
    lin = linearise_two_obstacles(robot)
    assert lin.equilibrium_d == 0.5
    assert lin.stiffness == pytest.approx(k, rel=1e-6)
    assert lin.damping == pytest.approx(c, rel=1e-6)
    assert lin.natural_frequency == pytest.approx(math.sqrt(k / m), rel=1e-6)
    assert lin.damping_ratio == pytest.approx(c / (2 * math.sqrt(k * m)), rel=1e-6)
    assert lin.damping_ratio == pytest.approx(1.0825, abs=1e-3)
    assert not lin.underdamped


@pytest.mark.parametrize("km, m, sep", [(5.0, 1.0, 1.0), (40.0, 2.5, 1.2), (12.0, 0.5, 0.9)])
def test_linearise_general_hand_formula(km, m, sep):
    robot = PointRobot1D.between(sep, km=km, mass=m)
    d0 = sep / 2
    k = -2 * km * m * f_d_prime(d0, TABLE1) * velocity_factor(0.0, TABLE1)
    c = 2 * km * m * distance_factor(d0, TABLE1) * f_v_prime(0.0, TABLE1)
    lin = linearise_two_obstacles(robot, sep)
    assert lin.stiffness == pytest.approx(k, rel=1e-5)
    assert lin.damping == pytest.approx(c, rel=1e-5)
    assert lin.damping_ratio == pytest.approx(c / (2 * math.sqrt(k * m)), rel=1e-5)


def test_linearisation_agrees_with_force_slopes():
    # k and c are the negative slopes of F_BE at the midpoint at rest
    robot = PointRobot1D.between(1.0)
    h = 1e-6
    k = -(robot.force(0, 0.5 + h, 0.0) - robot.force(0, 0.5 - h, 0.0)) / (2 * h)
    c = -(robot.force(0, 0.5, h) - robot.force(0, 0.5, -h)) / (2 * h)
    lin = linearise_two_obstacles(robot)
    assert lin.stiffness == pytest.approx(float(k), rel=1e-5)
    assert lin.damping == pytest.approx(float(c), rel=1e-5)


@pytest.mark.parametrize("sep", [1.6, 2.0, 5.0])
def test_linearise_raises_beyond_d_max(sep):
    robot = PointRobot1D.between(sep)
    with pytest.raises(ValueError, match="d_max"):
        linearise_two_obstacles(robot, sep)
    with pytest.raises(ValueError, match="d_max"):
        check_damping(robot, sep)


def test_check_damping_warns_for_small_km():
    robot = PointRobot1D.between(1.0, km=5.0)
    with pytest.warns(UserWarning, match="underdamped"):
        lin = check_damping(robot)
    # zeta = 1 / (2 sqrt(16/15)) = 0.484
    assert lin.underdamped
    assert lin.damping_ratio == pytest.approx(1.0 / (2 * math.sqrt(16.0 / 15.0)), rel=1e-5)


def test_check_damping_quiet_for_default_km():
    robot = PointRobot1D.between(1.0)
    assert robot.km == DEFAULT_KM
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lin = check_damping(robot)
    assert lin.damping_ratio > 1.0


STARTS = np.array([0.3, 0.25, 0.35, 0.4, 0.45])  # left of the midpoint, at rest


@pytest.fixture(scope="module")
def overdamped_batch():
    return simulate(PointRobot1D.between(1.0), STARTS, 0.0, 8.0, stop_distance=0.0)


@pytest.fixture(scope="module")
def overdamped_run(overdamped_batch):
    b = overdamped_batch
    return Trajectory1D(b.t, b.x[:, 0], b.xdot[:, 0], b.contact[0])


def test_underdamped_overshoots_and_overdamped_does_not(overdamped_batch):
    under = simulate(PointRobot1D.between(1.0, km=5.0), STARTS, 0.0, 6.0, stop_distance=0.0)
    over = overdamped_batch
    assert not under.contact.any() and not over.contact.any()
    # underdamped: every run crosses the midpoint by millimetres or more
    assert np.all(under.x.max(axis=0) > 0.5 + 5e-3)
    # overdamped: approaches from one side only
    assert np.all(over.x.max(axis=0) <= 0.5 + 1e-6)
    np.testing.assert_allclose(over.x[-1], 0.5, atol=1e-3)


def test_settling_time(overdamped_run):
    traj = overdamped_run
    ts = settling_time(traj, 0.5)
    assert 0.5 < ts < 6.0
    after = traj.t >= ts
    assert np.all(np.abs(traj.x[after] - 0.5) < 0.01)
    assert np.all(np.abs(traj.xdot[after]) < 0.01)
    k = int(np.flatnonzero(after)[0]) - 1  # the last sample outside the band
    assert abs(traj.x[k] - 0.5) >= 0.01 or abs(traj.xdot[k]) >= 0.01
    assert settling_time(traj, 0.9) == math.inf
    with pytest.raises(ValueError):
        settling_time(simulate(PointRobot1D.between(), [0.3, 0.4], 0.0, 0.1), 0.5)


# --------------------------------------------------------------------------- Fig. 2: DI vs LI

def test_matched_linear_impedance_by_hand():
    robot = PointRobot1D(left=_static(0.0))
    p, km = TABLE1, robot.km
    for d_match in (TABLE1.d_min, 0.6):
        K, B = matched_linear_impedance(robot, d_match)
        assert K == pytest.approx(
            -km * f_d_prime(d_match, p) * velocity_factor(0.0, p), rel=1e-5)
        assert B == pytest.approx(km * distance_factor(d_match, p) * f_v_prime(0.0, p),
                                  rel=1e-5)
    # at D_min: K = 25 * 10 / 36, B = 25 * 0.4 / 1.44
    K, B = matched_linear_impedance(robot, TABLE1.d_min)
    assert K == pytest.approx(250.0 / 36.0, rel=1e-5)
    assert B == pytest.approx(10.0 / 1.44, rel=1e-5)


def test_fig2_di_reacts_harder_and_stays_farther_than_li():
    di = PointRobot1D(left=_static(0.0))
    K, B = matched_linear_impedance(di)
    li = LinearImpedance1D(K, B, TABLE1.d_max, left=_static(0.0))
    a = simulate(di, 0.2, -1.0, 2.0, stop_distance=0.0)
    b = simulate(li, 0.2, -1.0, 2.0, stop_distance=0.0)
    assert not a.contact
    closest_di, closest_li = a.x.min(), b.x.min()
    assert closest_di > 0.18  # DI barely lets it in: f_D(0.2) = 9, F = 225 N at once
    assert closest_di > closest_li + 0.02
    # deceleration (acceleration to the right, away from the obstacle) in the first 5 ms
    first = slice(0, 6)
    acc_di = di.acceleration(0.0, a.x[first], a.xdot[first])
    acc_li = li.acceleration(0.0, b.x[first], b.xdot[first])
    assert acc_di[0] == pytest.approx(225.0, rel=1e-9)  # 25 * 9 * f_V(1) = 1 * m = 1
    assert np.all(acc_di > 0) and np.all(acc_li > 0)
    assert np.all(acc_di > 3 * acc_li)
    # both are eventually pushed away
    assert a.xdot[-1] > 0 and a.x[-1] > 0.2


def test_linear_impedance_force_by_hand():
    li = LinearImpedance1D(10.0, 2.0, 0.8, mass=2.0, left=_static(0.0), right=_static(1.0))
    # x = 0.3: left d = 0.3, v = -0.5 (xdot = 0.5); right d = 0.7, v = 0.5
    f_left = 10.0 * (0.8 - 0.3) + 2.0 * (-0.5)
    f_right = 10.0 * (0.8 - 0.7) + 2.0 * 0.5
    assert li.acceleration(0.0, 0.3, 0.5) == pytest.approx((f_left - f_right) / 2.0)
    far = LinearImpedance1D(10.0, 2.0, 0.8, left=_static(0.0))
    assert far.acceleration(0.0, 0.9, -1.0) == 0.0


# --------------------------------------------------------------------------- moving obstacle

def _approaching_left(t):
    """Left obstacle x_1(t) = min(0.3 t, 0.3): approaches at 0.3 m/s for 1 s, then stops."""
    return (min(0.3 * t, 0.3), 0.3 if t < 1.0 else 0.0)


def test_moving_obstacle_pushes_robot_away_between_two():
    robot = PointRobot1D(left=_approaching_left, right=_static(1.0))
    traj = simulate(robot, 0.5, 0.0, 7.0, stop_distance=0.0)
    x1 = np.minimum(0.3 * traj.t, 0.3)
    assert not traj.contact
    assert (traj.x - x1).min() > 0.3 and (1.0 - traj.x).min() > 0.3  # never near a touch
    # it ends at the new midpoint between 0.3 and 1.0
    assert traj.x[-1] == pytest.approx(0.65, abs=1e-3)
    assert abs(traj.xdot[-1]) < 1e-3
    # while the left obstacle approaches, the robot is pushed to the right
    during = (traj.t > 0.05) & (traj.t < 1.0)
    assert np.all(traj.xdot[during] > 0)
    assert traj.x[traj.t == 1.0][0] > 0.55


def test_moving_obstacle_pushes_single_robot_right():
    moving = simulate(PointRobot1D(left=_approaching_left), 0.5, 0.0, 5.0, stop_distance=0.0)
    static = simulate(PointRobot1D(left=_static(0.0)), 0.5, 0.0, 5.0, stop_distance=0.0)
    x1 = np.minimum(0.3 * moving.t, 0.3)
    assert not moving.contact
    assert np.all(np.diff(moving.x) >= 0)  # only ever moves right
    assert (moving.x - x1).min() > 0.4
    assert moving.x[-1] > static.x[-1] + 0.5
    assert moving.x[-1] - 0.3 > TABLE1.d_max  # pushed out of range of the stopped obstacle


# --------------------------------------------------------------------------- integration

def test_rk4_1ms_matches_0p1ms():
    di = PointRobot1D(left=_static(0.0))  # Fig. 2: the stiffest transient
    coarse = simulate(di, 0.2, -1.0, 0.5, dt=1e-3)
    fine = simulate(di, 0.2, -1.0, 0.5, dt=1e-4)
    assert coarse.t.shape == (501,) and fine.t.shape == (5001,)
    np.testing.assert_allclose(fine.t[::10], coarse.t, atol=1e-12)
    assert np.abs(fine.x[::10] - coarse.x).max() < 1e-4
    two = PointRobot1D.between(1.0, km=5.0)
    starts = np.array([0.1, 0.5, 0.85])
    coarse = simulate(two, starts, [-1.0, 1.0, 0.5], 0.5, dt=1e-3)
    fine = simulate(two, starts, [-1.0, 1.0, 0.5], 0.5, dt=1e-4)
    assert np.abs(fine.x[::10] - coarse.x).max() < 1e-4


def test_simulate_validation_and_stop_distance():
    robot = PointRobot1D(left=_static(0.0))
    with pytest.raises(ValueError):
        simulate(robot, 0.5, 0.0, 1.0, dt=0.0)
    with pytest.raises(ValueError):
        simulate(robot, 0.5, 0.0, -1.0)
    # a soft linear impedance: a fast approach hits the obstacle and is frozen there
    weak = LinearImpedance1D(0.1, 0.0, TABLE2.d_max, left=_static(0.0))
    traj = simulate(weak, [0.3, 2.0], [-2.0, 0.0], 1.0, stop_distance=0.0)
    np.testing.assert_array_equal(traj.contact, [True, False])
    hit = np.flatnonzero(traj.x[:, 0] <= 0.0)[0]
    assert np.all(traj.x[hit:, 0] == traj.x[hit, 0]) and np.all(traj.xdot[hit + 1:, 0] == 0.0)
    assert np.all(traj.x[:, 1] == 2.0)  # out of range: no force at all
