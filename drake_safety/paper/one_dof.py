"""The paper's one-dimensional point robot, section II.B, equations (7)-(9).

A point robot of mass m moves on a line at position x. Obstacle 1 (if any) is on its left at
x_1(t) < x, obstacle 2 (if any) on its right at x_2(t) > x; both may move. With
d_1 = x - x_1, d_2 = x_2 - x and approach velocities (positive when closing, eq 3's convention)
v_1 = -(xdot - x_1dot), v_2 = xdot - x_2dot, the virtual force is

    one obstacle:  F_SE = Km DI(d, v)                       pushing away from it   (7)
    two obstacles: F_BE = Km [DI(d_1, v_1) - DI(d_2, v_2)]  (positive = to the right) (8)
    a = F / m                                                                       (9)

DI uses f_I = m / I_max (the point's effective inertia is its mass).

Integration (the paper is silent): a fixed-step classical Runge-Kutta (RK4) at dt = 1 ms, the
control rate of the paper's experiments. The function is smooth away from d_max and v_min, so
RK4 at 1 ms is accurate to well below a millimetre here; the tests check it against a 0.1 ms run.

Linear-impedance (LI) baseline of Fig. 2 (parameters not in the paper): a spring-damper that
engages inside D_max, F_LI = K_LI (D_max - d) + B_LI v (v closing), zero for d > D_max. Unless
given, K_LI and B_LI are matched to the DI force's slopes dF/dd and dF/dv at D_min at rest
(``matched_linear_impedance``): the two laws agree for small motions at the edge of the unsafe
distance, so the comparison isolates what the non-linearity does closer to the obstacle. (Matched
at the middle of [D_min, D_max] instead, the LI is so soft that it hits the obstacle.)
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable

import numpy as np

from drake_safety.core.danger import TABLE1, DangerParams, danger_index

#: Default virtual-force gain Km [N] for the 1-D examples (not in the paper): with m = 1 kg and
#: Table 1 it gives a damping ratio of about 1.08 at the two-obstacle equilibrium (overdamped).
DEFAULT_KM = 25.0
DEFAULT_DT = 1e-3


def _static(x: float) -> Callable[[float], tuple[float, float]]:
    return lambda t: (x, 0.0)


@dataclasses.dataclass(frozen=True)
class PointRobot1D:
    """Point robot between up to two obstacles.

    Attributes:
        params: danger-index parameters.
        km: Km [N], the virtual-force gain of eqs (7)-(8).
        mass: m [kg], eq (9).
        left: obstacle 1 motion t -> (x_1, x_1dot), or None.
        right: obstacle 2 motion t -> (x_2, x_2dot), or None.
    """

    params: DangerParams = TABLE1
    km: float = DEFAULT_KM
    mass: float = 1.0
    left: Callable[[float], tuple[float, float]] | None = None
    right: Callable[[float], tuple[float, float]] | None = None

    def __post_init__(self):
        if not (math.isfinite(self.km) and self.km > 0):
            raise ValueError(f"km must be finite and > 0, got {self.km}")
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be finite and > 0, got {self.mass}")

    @staticmethod
    def between(separation: float = 1.0, **kwargs) -> PointRobot1D:
        """Two static obstacles at x = 0 and x = separation (Figs. 3 and 4)."""
        return PointRobot1D(left=_static(0.0), right=_static(separation), **kwargs)

    def distances(self, t, x, xdot):
        """(d_1, v_1, d_2, v_2); NaN-free, inf where an obstacle is absent."""
        d1 = v1 = d2 = v2 = None
        if self.left is not None:
            x1, x1dot = self.left(t)
            d1, v1 = x - x1, -(xdot - x1dot)
        if self.right is not None:
            x2, x2dot = self.right(t)
            d2, v2 = x2 - x, xdot - x2dot
        return d1, v1, d2, v2

    def force(self, t: float, x, xdot):
        """F_SE (eq 7) or F_BE (eq 8); positive pushes to the right. x, xdot may be arrays."""
        d1, v1, d2, v2 = self.distances(t, x, xdot)
        f = np.zeros(np.broadcast(x, xdot).shape)
        if d1 is not None:
            f = f + self.km * danger_index(d1, v1, self.mass, self.params)
        if d2 is not None:
            f = f - self.km * danger_index(d2, v2, self.mass, self.params)
        return f

    def acceleration(self, t: float, x, xdot):
        """a = F / m, eq (9)."""
        return self.force(t, x, xdot) / self.mass


@dataclasses.dataclass(frozen=True)
class LinearImpedance1D:
    """The LI baseline: F = K (D_max - d) + B v inside D_max (v closing), pushing away."""

    stiffness: float
    damping: float
    d_max: float
    mass: float = 1.0
    left: Callable[[float], tuple[float, float]] | None = None
    right: Callable[[float], tuple[float, float]] | None = None

    def _one(self, d, v):
        return np.where(d <= self.d_max, self.stiffness * (self.d_max - d) + self.damping * v, 0.0)

    def acceleration(self, t: float, x, xdot):
        f = np.zeros(np.broadcast(x, xdot).shape)
        if self.left is not None:
            x1, x1dot = self.left(t)
            f += self._one(x - x1, -(xdot - x1dot))
        if self.right is not None:
            x2, x2dot = self.right(t)
            f -= self._one(x2 - x, xdot - x2dot)
        return f / self.mass


def matched_linear_impedance(robot: PointRobot1D, d_match: float | None = None):
    """LI gains matching the DI force slopes at (d_match, v = 0); default D_min.
    Returns (K_LI [N/m], B_LI [N s/m])."""
    p = robot.params
    d0 = p.d_min if d_match is None else d_match
    h = 1e-6

    def f(d, v):
        return robot.km * float(danger_index(d, v, robot.mass, p))

    k = -(f(d0 + h, 0.0) - f(d0 - h, 0.0)) / (2 * h)
    b = (f(d0, h) - f(d0, -h)) / (2 * h)
    return k, b


@dataclasses.dataclass(frozen=True)
class Trajectory1D:
    """A simulated run: times t (N,), positions x and velocities xdot (N,) or (N, B) for a batch
    of B initial states; ``contact`` (bool or (B,)) tells which runs reached the stop distance."""

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    contact: np.ndarray


def simulate(model, x0, xdot0, duration: float, dt: float = DEFAULT_DT,
             stop_distance: float | None = None) -> Trajectory1D:
    """Integrate xddot = model.acceleration(t, x, xdot) with fixed-step RK4.

    x0 and xdot0 may be arrays (a batch of initial states integrated together).

    Args:
        model: a PointRobot1D or LinearImpedance1D.
        stop_distance: optional; a run that comes this close to an obstacle (e.g. 0: contact)
            is frozen there and flagged in ``contact``.
    """
    if not (dt > 0 and duration > 0):
        raise ValueError("dt and duration must be > 0")
    x0, xdot0 = np.broadcast_arrays(np.asarray(x0, float), np.asarray(xdot0, float))
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    x = np.zeros((n + 1, *x0.shape))
    xd = np.zeros_like(x)
    x[0], xd[0] = x0, xdot0
    frozen = np.zeros(x0.shape, bool)
    acc = model.acceleration
    for k in range(n):
        tk, xk, vk = t[k], x[k], xd[k]
        a1 = acc(tk, xk, vk)
        v2 = vk + dt / 2 * a1
        a2 = acc(tk + dt / 2, xk + dt / 2 * vk, v2)
        v3 = vk + dt / 2 * a2
        a3 = acc(tk + dt / 2, xk + dt / 2 * v2, v3)
        v4 = vk + dt * a3
        a4 = acc(tk + dt, xk + dt * v3, v4)
        x[k + 1] = np.where(frozen, xk, xk + dt / 6 * (vk + 2 * v2 + 2 * v3 + v4))
        xd[k + 1] = np.where(frozen, 0.0, vk + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4))
        if not (np.isfinite(x[k + 1]).all() and np.isfinite(xd[k + 1]).all()):
            raise FloatingPointError(f"1-D integration diverged at t = {t[k + 1]:.4f} s")
        if stop_distance is not None:
            frozen = frozen | (_gap(model, t[k + 1], x[k + 1]) <= stop_distance)
    return Trajectory1D(t, x, xd, frozen)


def _gap(model, t, x):
    """Distance to the nearest obstacle."""
    gap = np.full(np.shape(x), np.inf)
    if model.left is not None:
        gap = np.minimum(gap, x - model.left(t)[0])
    if model.right is not None:
        gap = np.minimum(gap, model.right(t)[0] - x)
    return gap


@dataclasses.dataclass(frozen=True)
class Linearisation:
    """Small-signal model m e'' + c e' + k e = 0 about the two-obstacle equilibrium."""

    equilibrium_d: float
    stiffness: float
    damping: float
    natural_frequency: float  # rad/s
    damping_ratio: float

    @property
    def underdamped(self) -> bool:
        return self.damping_ratio < 1.0


def linearise_two_obstacles(robot: PointRobot1D, separation: float = 1.0) -> Linearisation:
    """Linearise eq (9) with static obstacles ``separation`` apart about the midpoint.

    By symmetry the rest state at the midpoint is an equilibrium (DI_1 = DI_2). With
    f_I = m / I_max, d_0 = separation / 2:
        k = -2 Km f_I f_D'(d_0) f_V(0),   c = 2 Km f_I f_D(d_0) f_V'(0)
    (derivatives taken numerically on the library's own factor functions).
    Raises ValueError if the midpoint lies beyond D_max (no restoring force there).
    """
    p = robot.params
    d0 = 0.5 * separation
    if d0 >= p.d_max:
        raise ValueError(
            f"the midpoint is {d0} m from each obstacle, beyond d_max = {p.d_max}: "
            "the danger index is zero there and there is no unique equilibrium"
        )
    h = 1e-6
    m = robot.mass

    def di(d, v):
        return float(danger_index(d, v, m, p))

    k = -robot.km * ((di(d0 + h, 0) - di(d0 - h, 0)) - (di(d0 - h, 0) - di(d0 + h, 0))) / (2 * h)
    c = robot.km * ((di(d0, h) - di(d0, -h)) + (di(d0, h) - di(d0, -h))) / (2 * h)
    wn = math.sqrt(max(k, 0.0) / m)
    zeta = c / (2 * math.sqrt(k * m)) if k > 0 else math.inf
    return Linearisation(d0, k, c, wn, zeta)


def check_damping(robot: PointRobot1D, separation: float = 1.0) -> Linearisation:
    """Linearise and warn (UserWarning) when the equilibrium is underdamped (section II.D)."""
    lin = linearise_two_obstacles(robot, separation)
    if lin.underdamped:
        warnings.warn(
            f"underdamped danger-index parameters: damping ratio {lin.damping_ratio:.2f} < 1 "
            f"at the two-obstacle equilibrium (Km={robot.km}, m={robot.mass}); expect "
            "oscillation (paper section II.D). Raise Km or narrow [V_min, V_max].",
            stacklevel=2,
        )
    return lin


def settling_time(traj: Trajectory1D, target: float, tol_x: float = 0.01,
                  tol_v: float = 0.01) -> float:
    """First time after which |x - target| < tol_x and |xdot| < tol_v for the rest of the run
    (inf if never)."""
    if traj.x.ndim != 1:
        raise ValueError("settling_time takes a single run, not a batch")
    inside = (np.abs(traj.x - target) < tol_x) & (np.abs(traj.xdot) < tol_v)
    if not inside[-1]:
        return math.inf
    outside = np.flatnonzero(~inside)
    return float(traj.t[0] if outside.size == 0 else traj.t[outside[-1] + 1])
