"""Keyframe motion of an obstacle's reference point (pure NumPy).

A :class:`KeyframeMotion` passes through ``positions[k]`` at ``times[k]``. Each segment between
two consecutive keyframes is a minimum-jerk move: with ``τ = (t - t_k) / (t_{k+1} - t_k)``,

    p(t) = p_k + s(τ) (p_{k+1} - p_k),     s(τ) = 10τ³ - 15τ⁴ + 6τ⁵,

so every segment starts and stops at rest (zero velocity and acceleration at both ends) and the
whole motion is C² across keyframes. Before the first and after the last keyframe the point holds
still. A single keyframe is a body that never moves.
"""

from __future__ import annotations

import numpy as np


def min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(τ) and ds/dτ of the minimum-jerk profile, for τ already clipped to [0, 1]."""
    tau2 = tau * tau
    s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
    ds = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2)  # 30τ²(1 - τ)²
    return s, ds


class KeyframeMotion:
    """Piecewise minimum-jerk motion through keyframes, at rest outside them.

    Args:
        times: (K,) keyframe times [s], finite and strictly increasing, K >= 1.
        positions: (K, 3) positions [m] (world frame W) reached at ``times``.

    Raises:
        ValueError: Wrong shapes, non-finite values or times that do not increase.
    """

    def __init__(self, times, positions):
        t = np.array(times, dtype=float, copy=True).reshape(-1)
        p = np.array(positions, dtype=float, copy=True)
        if t.size < 1:
            raise ValueError("KeyframeMotion needs at least one keyframe")
        if p.ndim != 2 or p.shape != (t.size, 3):
            raise ValueError(
                f"KeyframeMotion.positions must have shape ({t.size}, 3) (one 3-vector per "
                f"time), got {p.shape}"
            )
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            raise ValueError("KeyframeMotion times and positions must be finite")
        if (np.diff(t) <= 0).any():
            raise ValueError(f"KeyframeMotion.times must be strictly increasing, got {t}")
        t.setflags(write=False)
        p.setflags(write=False)
        self._times = t
        self._positions = p

    @classmethod
    def from_config(cls, cfg) -> KeyframeMotion:
        """The motion of a ``scenario.HumanBodyConfig`` (its ``times`` and ``positions``)."""
        return cls(cfg.times, cfg.positions)

    @property
    def times(self) -> np.ndarray:
        """(K,) keyframe times [s] (read-only)."""
        return self._times

    @property
    def positions(self) -> np.ndarray:
        """(K, 3) keyframe positions [m] (read-only)."""
        return self._positions

    def _segments(self, t):
        """Segment index, clipped phase τ and duration for every time in t (flattened)."""
        t = np.asarray(t, dtype=float)
        flat = t.reshape(-1)
        if self._times.size == 1:
            zeros = np.zeros(flat.shape)
            return t.shape, np.zeros(flat.shape, int), zeros, np.ones(flat.shape)
        k = np.clip(np.searchsorted(self._times, flat, side="right") - 1, 0,
                    self._times.size - 2)
        duration = self._times[k + 1] - self._times[k]
        tau = np.clip((flat - self._times[k]) / duration, 0.0, 1.0)
        return t.shape, k, tau, duration

    def _delta(self, k: np.ndarray) -> np.ndarray:
        if self._times.size == 1:
            return np.zeros((k.size, 3))
        return self._positions[k + 1] - self._positions[k]

    def position(self, t) -> np.ndarray:
        """p_WB(t) [m]: shape (3,) for a scalar t, t.shape + (3,) for an array."""
        shape, k, tau, _ = self._segments(t)
        s, _ = min_jerk(tau)
        p = self._positions[k] + s[:, None] * self._delta(k)
        return p.reshape(shape + (3,))

    def velocity(self, t) -> np.ndarray:
        """v_WB(t) [m/s]: shape (3,) for a scalar t, t.shape + (3,) for an array.

        Zero before the first and after the last keyframe, and at every keyframe.
        """
        shape, k, tau, duration = self._segments(t)
        _, ds = min_jerk(tau)
        v = (ds / duration)[:, None] * self._delta(k)
        return v.reshape(shape + (3,))
