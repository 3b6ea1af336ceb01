"""The danger index of Kulić & Croft, equations (1)-(6).

Pure NumPy, vectorised: every factor function takes arrays (or scalars) and returns an array
of the broadcast shape (a 0-d input gives a NumPy float). Nothing here imports Drake.

    f_D(d) = k_D (1/d - 1/D_max)^2   for d <= D_max, else 0          (1)
    k_D    = (D_min D_max / (D_min - D_max))^2                        (2)
    f_V(v) = k_V (v - V_min)^2       for v >= V_min, else 0           (3)
    k_V    = (1 / (V_max - V_min))^2                                  (4)
    f_I(I) = I / I_max                                                (5)
    DI     = f_D f_V f_I                                              (6)

Readings where the paper is silent (also in docs/algorithm.md):

* Contact. Eq (1) diverges as d -> 0 and is undefined for d <= 0 (penetration). Distances are
  clamped to ``DangerParams.d_floor`` (default 1 mm) before eq (1) is applied, so contact gives a
  large but finite factor (about 6.4e5 with Table 1) and DI never becomes inf or NaN.
* I_max. Neither table gives it. The presets use I_max = 1 kg: f_I is then the effective mass
  in kilograms, so a 1 kg effective mass at D_min closing at V_max has DI = 1. See the presets.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

#: Default clamp for eq (1) at contact or penetration (metres).
DEFAULT_CONTACT_FLOOR_M = 1e-3
#: Approach velocities are clipped to this in eq (3) so f_V stays finite [m/s] (no physical
#: robot or person approaches faster; it only guards against overflow to inf and 0 * inf).
MAX_APPROACH_VELOCITY_MPS = 1e6


@dataclasses.dataclass(frozen=True)
class DangerParams:
    """Parameters of the danger index, eqs (1)-(6), and the evasion threshold DI_t.

    Attributes:
        d_min: D_min [m], the minimum allowable distance: f_D(d_min) = 1.
        d_max: D_max [m], beyond which f_D = 0.
        v_min: V_min [m/s], below which f_V = 0. Must be negative (section II.D: "V_min must be
            smaller than zero to ensure stability").
        v_max: V_max [m/s], the maximum safe approach velocity: f_V(v_max) = 1.
        i_max: I_max [kg], the maximum safe effective inertia, eq (5).
        threshold: DI_t, the danger index above which the planned trajectory is discarded.
        d_floor: distances below this (contact, penetration) are clamped to it in eq (1) [m].
    """

    d_min: float
    d_max: float
    v_min: float
    v_max: float
    i_max: float = 1.0
    threshold: float = 0.3
    d_floor: float = DEFAULT_CONTACT_FLOOR_M

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(
                value, bool
            ):
                raise ValueError(f"DangerParams.{field.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"DangerParams.{field.name} must be finite, got {value!r}")
        if not 0 < self.d_min:
            raise ValueError(f"DangerParams.d_min must be > 0, got {self.d_min}")
        if not self.d_min < self.d_max:
            raise ValueError(
                f"DangerParams.d_max must be > d_min ({self.d_min}), got {self.d_max}"
            )
        if not 0 < self.d_floor < self.d_min:
            raise ValueError(
                f"DangerParams.d_floor must be in (0, d_min={self.d_min}), got {self.d_floor}"
            )
        if not self.v_min < self.v_max:
            raise ValueError(
                f"DangerParams.v_max must be > v_min ({self.v_min}), got {self.v_max}"
            )
        if self.v_min >= 0:
            raise ValueError(
                f"DangerParams.v_min must be < 0, got {self.v_min}: the paper (section II.D) "
                "requires V_min < 0 for stability, so that a point moving away from the "
                "obstacle still sees a non-zero velocity factor and the motion is damped"
            )
        if not self.i_max > 0:
            raise ValueError(f"DangerParams.i_max must be > 0, got {self.i_max}")
        if not self.threshold >= 0:
            raise ValueError(f"DangerParams.threshold must be >= 0, got {self.threshold}")

    @property
    def k_d(self) -> float:
        """k_D of eq (2)."""
        return (self.d_min * self.d_max / (self.d_min - self.d_max)) ** 2

    @property
    def k_v(self) -> float:
        """k_V of eq (4)."""
        return (1.0 / (self.v_max - self.v_min)) ** 2

    def replace(self, **changes) -> DangerParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


#: Table 1 of the paper (simulations, the planar 3-DoF arm). I_max = 1 kg (not in the paper):
#: f_I reads as the effective mass in kg; the planar arm's distal critical points have effective
#: masses of roughly 0.5-3 kg, so DI crosses DI_t = 0.3 well before D_min.
TABLE1 = DangerParams(d_min=0.4, d_max=0.8, v_min=-0.2, v_max=1.0, i_max=1.0, threshold=0.3)

#: Table 2 of the paper (experiments, the CRS A460). I_max = 1 kg for the same reason.
TABLE2 = DangerParams(d_min=0.6, d_max=1.0, v_min=-0.5, v_max=0.5, i_max=1.0, threshold=0.3)

PRESETS = {"table1": TABLE1, "table2": TABLE2}


def _as_checked_array(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if np.isnan(a).any():
        raise ValueError(f"{name} contains NaN; the danger index is undefined for it")
    return a


def _result(a: np.ndarray):
    return a[()] if a.ndim == 0 else a


def distance_factor(d, p: DangerParams):
    """f_D of eq (1), with k_D of eq (2). d [m] is clamped below to ``p.d_floor``."""
    d = _as_checked_array("distance d", d)
    dc = np.maximum(d, p.d_floor)
    f = p.k_d * (1.0 / dc - 1.0 / p.d_max) ** 2
    return _result(np.where(d <= p.d_max, f, 0.0))


def velocity_factor(v, p: DangerParams):
    """f_V of eq (3), with k_V of eq (4). v [m/s] is positive when closing.

    v is clipped to ``MAX_APPROACH_VELOCITY_MPS`` so the factor stays finite; v = +inf is
    refused (an unbounded factor); v = -inf gives 0.
    """
    v = _as_checked_array("approach velocity v", v)
    if np.isposinf(v).any():
        raise ValueError("approach velocity v is +inf; the danger index would be unbounded")
    vc = np.clip(v, p.v_min, MAX_APPROACH_VELOCITY_MPS)
    f = p.k_v * (vc - p.v_min) ** 2
    return _result(np.where(v >= p.v_min, f, 0.0))


def inertia_factor(i, p: DangerParams):
    """f_I of eq (5): effective inertia I_CP [kg] over I_max."""
    i = _as_checked_array("effective inertia", i)
    if (i < 0).any() or np.isinf(i).any():
        raise ValueError("effective inertia must be finite and >= 0")
    return _result(i / p.i_max)


def danger_index(d, v, i, p: DangerParams):
    """DI = f_D(d) f_V(v) f_I(i), eq (6). Zero unless all three factors are non-zero.

    The product is taken only where every factor is non-zero (so an overflowing factor never
    meets a zero one as 0 * inf = NaN) and is capped at the largest finite float.
    """
    f_d = np.asarray(distance_factor(d, p))
    f_v = np.asarray(velocity_factor(v, p))
    f_i = np.asarray(inertia_factor(i, p))
    nonzero = (f_d > 0) & (f_v > 0) & (f_i > 0)
    with np.errstate(over="ignore", invalid="ignore"):  # 0 * inf is discarded by where
        di = np.where(nonzero, f_d * f_v * f_i, 0.0)
    return _result(np.minimum(di, np.finfo(float).max))
