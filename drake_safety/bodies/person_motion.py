"""Building blocks of a person's scripted motion (pure NumPy): time profiles, the piecewise
joint trajectory and the analytic two-link arm IK. ``person.py`` turns a ``PersonConfig``'s
motions into these.

Time profiles. A move from q_a to q_b over [t_0, t_0 + T] is ``q(t) = q_a + s(τ) (q_b - q_a)``
with τ = (t - t_0) / T clipped to [0, 1]:

* ``min_jerk``: s(τ) = 10τ³ - 15τ⁴ + 6τ⁵ (as ``motion.py``); rest at both ends (zero velocity
  and acceleration), peak speed 15/8 of the mean at τ = 1/2.
* ``constant`` (ramp fraction ρ = ramp_s / T, 0 < ρ <= 1/2): the *speed* rises from 0 to v_c
  with the min-jerk shape over ρ, stays at v_c, and falls back over the last ρ. A ramp covers
  half of what full speed would, so ``v_c = 1 / (1 - ρ)`` (in units of distance / T): a walk of
  D metres in T seconds with ramps of r seconds has the cruise speed D / (T - r). With
  S1(x) = ∫₀ˣ s = 2.5x⁴ - 3x⁵ + x⁶:

      s(τ) = v_c ρ S1(τ/ρ)                   τ < ρ
           = v_c (τ - ρ/2)                   ρ <= τ <= 1 - ρ
           = 1 - v_c ρ S1((1 - τ)/ρ)         τ > 1 - ρ

  continuous in s, ds/dτ and d²s/dτ² (the acceleration is continuous, as with min-jerk).

Joint trajectory. :class:`JointTrajectory` holds n generalized coordinates, each moved by
non-overlapping segments (one profile each) and held still between them. It is compiled once into
a table of time intervals (every segment start and end is an interval boundary), so evaluating
it at t is one ``bisect`` and one profile per segment moving in that interval (pure Python,
``JointTrajectory.at``); ``at_times`` evaluates many times at once (NumPy, vectorised over the
times).

Two-link IK. :func:`two_link_ik` places the wrist-side point W of a shoulder (S) → elbow (E) →
W chain of lengths l1, l2 at a target point: with d = |p_ST| clipped to the workspace
[d_min, l1 + l2] (d_min from the largest elbow flexion), the elbow flexion θ and the shoulder
angle α between p_ST and the upper arm follow from the law of cosines,

    cos(π - θ) = (l1² + l2² - d²) / (2 l1 l2),    cos α = (l1² + d² - l2²) / (2 l1 d),

and the elbow lies in the plane spanned by p_ST and a hint direction (down and outwards, as a
relaxed arm's elbow). A target beyond reach gives the arm stretched along p_ST.
"""

import bisect
import math

import numpy as np

from drake_safety.bodies.motion import min_jerk

#: Names of the time profiles (``PersonMotionConfig.profile``).
PROFILES = ("min_jerk", "constant")


def _s1(x):
    """∫₀ˣ of the min-jerk shape: 2.5x⁴ - 3x⁵ + x⁶ (S1(1) = 1/2)."""
    x2 = x * x
    return x2 * x2 * (2.5 - 3.0 * x + x2)


def ramp_profile(tau: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(τ) and ds/dτ of the ``constant`` profile (ramp fraction 0 < ρ <= 1/2), τ in [0, 1]."""
    tau = np.asarray(tau, dtype=float)
    rho = np.asarray(rho, dtype=float)
    vc = 1.0 / (1.0 - rho)
    x_up = np.minimum(tau / rho, 1.0)
    x_down = np.minimum((1.0 - tau) / rho, 1.0)
    m_up, _ = min_jerk(x_up)
    m_down, _ = min_jerk(x_down)
    s = np.where(tau < rho, vc * rho * _s1(x_up),
                 np.where(tau > 1.0 - rho, 1.0 - vc * rho * _s1(x_down), vc * (tau - 0.5 * rho)))
    ds = vc * np.where(tau < rho, m_up, np.where(tau > 1.0 - rho, m_down, 1.0))
    return s, ds


def _ramp_scalar(tau: float, rho: float) -> tuple[float, float]:
    """``ramp_profile`` for one scalar τ in [0, 1]."""
    vc = 1.0 / (1.0 - rho)
    if tau < rho:
        x = tau / rho
        x2 = x * x
        return vc * rho * x2 * x2 * (2.5 - 3.0 * x + x2), vc * x2 * x * (10.0 - 15.0 * x + 6.0 * x2)
    if tau > 1.0 - rho:
        x = (1.0 - tau) / rho
        x2 = x * x
        return (1.0 - vc * rho * x2 * x2 * (2.5 - 3.0 * x + x2),
                vc * x2 * x * (10.0 - 15.0 * x + 6.0 * x2))
    return vc * (tau - 0.5 * rho), vc


class JointTrajectory:
    """n coordinates moved by non-overlapping segments, held still between them.

    Args:
        q_initial: (n,) values before any segment.
        segments: iterable of ``(coords, t0, T, q_end, rho)``: the coordinate indices moved, the
            start time t0 [s], the duration T > 0 [s], their values at t0 + T, and the ramp
            fraction ρ (0: min-jerk, else the ``constant`` profile). A segment starts from the
            values its coordinates have at t0. Segments that move the same coordinate must not
            overlap in time (``person.py`` checks this and names the motions).

    Raises:
        ValueError: overlapping segments of one coordinate (an internal error past validation).
    """

    def __init__(self, q_initial, segments):
        q_init = np.array(q_initial, dtype=float).reshape(-1)
        n = q_init.size
        segs = sorted(segments, key=lambda s: s[1])
        per_coord = [[] for _ in range(n)]  # (t0, t1, q_start, q_end, rho)
        value = q_init.copy()
        last_end = np.full(n, -np.inf)
        for coords, t0, duration, q_end, rho in segs:
            for c, qe in zip(coords, np.asarray(q_end, float).reshape(-1), strict=True):
                if t0 < last_end[c] - 1e-12:
                    raise ValueError(f"JointTrajectory: coordinate {c} has overlapping segments")
                per_coord[c].append((t0, t0 + duration, value[c], qe, rho))
                value[c] = qe
                last_end[c] = t0 + duration
        events = sorted({t for segs_c in per_coord for s in segs_c for t in s[:2]})
        self._events = events
        rows = len(events) + 1
        self._t0 = np.zeros((rows, n))
        self._inv_t = np.zeros((rows, n))
        self._q0 = np.tile(q_init, (rows, 1))
        self._dq = np.zeros((rows, n))
        self._rho = np.zeros((rows, n))
        for c, segs_c in enumerate(per_coord):
            held = q_init[c]
            k = 0
            for r in range(1, rows):
                t_row = events[r - 1]  # the row covers [events[r-1], events[r])
                while k < len(segs_c) and segs_c[k][1] <= t_row:
                    held = segs_c[k][3]
                    k += 1
                if k < len(segs_c) and segs_c[k][0] <= t_row:
                    t0, t1, qa, qb, rho = segs_c[k]
                    self._t0[r, c], self._inv_t[r, c] = t0, 1.0 / (t1 - t0)
                    self._q0[r, c], self._dq[r, c], self._rho[r, c] = qa, qb - qa, rho
                else:
                    self._q0[r, c] = held
        self._events_array = np.array(events, dtype=float)
        #: (rows, 5, n): t0, 1/T, q at t0, q_end - q_start, ρ per row (``at_times``).
        self._table = np.stack([self._t0, self._inv_t, self._q0, self._dq, self._rho], axis=1)
        # Scalar tables for ``at``: per row, the held values (a list: rows that move nothing
        # cost one list copy) and the moving coordinates grouped by segment, so a row's
        # profile is evaluated once per segment, not once per coordinate:
        # ((t0, 1/T, ρ, ((coordinate, q_start, q_end - q_start), ...)), ...).
        self._q0_lists = [row.tolist() for row in self._q0]
        self._row_segments = []
        for r in range(rows):
            groups: dict[tuple[float, float, float], list] = {}
            for c in np.flatnonzero(self._inv_t[r]):
                key = (float(self._t0[r, c]), float(self._inv_t[r, c]), float(self._rho[r, c]))
                groups.setdefault(key, []).append(
                    (int(c), float(self._q0[r, c]), float(self._dq[r, c])))
            self._row_segments.append(tuple((t0, inv_t, rho, tuple(items))
                                            for (t0, inv_t, rho), items in groups.items()))
        #: Per row, the coordinates it moves (a frozenset; empty: everything held).
        self.row_moving = tuple(frozenset(c for *_, items in segs for c, _, _ in items)
                                for segs in self._row_segments)
        for a in (self._t0, self._inv_t, self._q0, self._dq, self._rho, self._events_array,
                  self._table):
            a.setflags(write=False)

    @property
    def event_times(self) -> list[float]:
        """Every segment start and end [s], sorted."""
        return list(self._events)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q(t), q̇(t)), each (n,), for a scalar time t [s]."""
        _, q, qd = self.at(t)
        return np.array(q), np.array(qd)

    def row(self, t: float) -> int:
        """The index of the time interval holding t (``row_moving[row(t)]`` are the
        coordinates moving at t)."""
        return bisect.bisect_right(self._events, t)

    def at(self, t: float) -> tuple[int, list[float], list[float]]:
        """(row(t), q(t), q̇(t)) with q and q̇ as lists of n floats: ``__call__`` without
        NumPy, for callers that go on with scalar code (pure Python: a few µs per call)."""
        r = bisect.bisect_right(self._events, t)
        q = self._q0_lists[r][:]
        qd = [0.0] * len(q)
        for t0, inv_t, rho, items in self._row_segments[r]:
            tau = (t - t0) * inv_t
            tau = 0.0 if tau < 0.0 else (1.0 if tau > 1.0 else tau)
            if rho == 0.0:  # min_jerk
                tau2 = tau * tau
                s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
                ds = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2) * inv_t
            else:
                s, ds = _ramp_scalar(tau, rho)
                ds *= inv_t
            for c, qa, dq in items:
                q[c] = qa + s * dq
                qd[c] = ds * dq
        return r, q, qd

    def at_times(self, times, coordinates=None) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇), each (T, n), at every time of the 1-D array ``times`` [s] (vectorised;
        agrees with ``__call__`` to rounding). ``coordinates``: a slice or index list to
        evaluate only those (then (T, len) each)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        r = np.searchsorted(self._events_array, t, side="right")
        table = self._table if coordinates is None else self._table[:, :, coordinates]
        t0, inv_t, q0, dq, rho = np.moveaxis(table[r], 1, 0)  # one gather, five (T, n) views
        tau = (t[:, None] - t0) * inv_t
        np.clip(tau, 0.0, 1.0, out=tau)
        s, ds = min_jerk(tau)
        ramp = rho > 0.0
        if ramp.any():
            s[ramp], ds[ramp] = ramp_profile(tau[ramp], rho[ramp])
        return q0 + s * dq, ds * inv_t * dq


def two_link_ik(p_ST, l1: float, l2: float, elbow_hint, max_flexion: float
                ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Unit directions of the upper arm and the forearm that put the end at p_ST (or closest).

    Args:
        p_ST: 3-vector from the shoulder S to the target T.
        l1: length S → E (upper arm) [m].
        l2: length E → end (forearm plus half the hand) [m].
        elbow_hint: 3-vector; the elbow goes to the side of p_ST this points to.
        max_flexion: the largest elbow flexion θ [rad] (θ = 0: straight arm), < π.

    Returns:
        (u, w, reached): u = p_SE / l1 and w = p_E,end / l2 (unit vectors), and whether the end
        is at the target (False: stretched towards it, or folded at max_flexion).
    """
    D = np.asarray(p_ST, dtype=float).reshape(3)
    d = float(np.linalg.norm(D))
    d_max = l1 + l2
    d_min = math.sqrt(max(l1 * l1 + l2 * l2 - 2.0 * l1 * l2 * math.cos(math.pi - max_flexion),
                          0.0))
    if d < 1e-9:
        D_hat, d = np.array([1.0, 0.0, 0.0]), 0.0
    else:
        D_hat = D / d
    dc = min(max(d, d_min), d_max)
    reached = abs(dc - d) <= 1e-12 * max(1.0, d)
    cos_alpha = min(max((l1 * l1 + dc * dc - l2 * l2) / (2.0 * l1 * dc), -1.0), 1.0)
    hint = np.asarray(elbow_hint, dtype=float).reshape(3)
    n = hint - (hint @ D_hat) * D_hat
    if np.linalg.norm(n) < 1e-9:  # target along the hint: any perpendicular will do
        n = np.cross(D_hat, [0.0, 1.0, 0.0] if abs(D_hat[1]) < 0.9 else [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    u = cos_alpha * D_hat + math.sqrt(max(1.0 - cos_alpha * cos_alpha, 0.0)) * n
    w = dc * D_hat - l1 * u
    w /= np.linalg.norm(w)
    return u, w, bool(reached)


def arm_frame(f: float, a: float) -> np.ndarray:
    """R_PA of the upper-arm frame A for shoulder flexion f and abduction a [rad]:
    ``R_PA = Ry(-f) Rx(a)``; A's -z is the upper arm direction u (hanging: f = a = 0, u = -z).

    Columns: X = (cos f, 0, sin f), Y = (-sin a sin f, cos a, sin a cos f), Z = -u with
    u = (cos a sin f, sin a, -cos a cos f). Flexion swings the arm forwards (+x), abduction
    towards +y (for the left arm outwards).
    """
    cf, sf, ca, sa = math.cos(f), math.sin(f), math.cos(a), math.sin(a)
    return np.array([[cf, -sa * sf, -ca * sf],
                     [0.0, ca, -sa],
                     [sf, sa * cf, ca * cf]])


def _nearest_angle(angle: float, reference: float) -> float:
    """angle + 2πk closest to reference."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


def arm_angles(u, w, previous) -> np.ndarray:
    """Arm coordinates (f, a, φ, θ) [rad] of the directions u (upper arm) and w (forearm).

    f and φ are unwrapped to the values nearest ``previous`` (the coordinates the move starts
    from), so the interpolation takes the short way; φ keeps its previous value when the arm is
    straight (θ ≈ 0, φ undefined) and f too when the upper arm points along ±y (cos a ≈ 0).
    """
    u = np.asarray(u, dtype=float)
    w = np.asarray(w, dtype=float)
    f_prev, _, phi_prev, _ = (float(v) for v in previous)
    a = math.asin(min(max(u[1], -1.0), 1.0))
    f = f_prev if math.hypot(u[0], u[2]) < 1e-9 else _nearest_angle(
        math.atan2(u[0], -u[2]), f_prev)
    R_PA = arm_frame(f, a)
    w_A = R_PA.T @ w
    theta = math.acos(min(max(-w_A[2], -1.0), 1.0))
    phi = phi_prev if math.hypot(w_A[0], w_A[1]) < 1e-9 else _nearest_angle(
        math.atan2(w_A[1], w_A[0]), phi_prev)
    return np.array([f, a, phi, theta])
