"""The fault-injection windows of a ``PerceptionConfig``, for both perception kinds.

``dropouts``, ``frozen``, ``invalid`` and ``zero_frames`` are [start, end) windows [s];
``latency_spikes`` are [start, end, extra_s] (a sample taken in the window is delivered
extra_s later). ``SpherePerception``, ``DepthCameraSensor`` (the camera's faults) and
``CameraPerception`` (its latency spikes) read them through one ``FaultWindows``, with one
tolerance against event-time round-off.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Tolerance [s] of the time comparisons (latency and windows) against event-time round-off.
TIME_TOLERANCE_S = 1e-9

#: The window lists of a PerceptionConfig, and their widths.
WINDOW_KINDS = {"dropouts": 2, "frozen": 2, "invalid": 2, "zero_frames": 2,
                "latency_spikes": 3}


def _windows(config, name: str, width: int) -> np.ndarray:
    """A window list of the config as a (D, width) array (``PerceptionConfig.Validate``
    checks the windows: rows [start, end) with end > start, and extra_s >= 0)."""
    return np.array([tuple(w) for w in getattr(config, name)], dtype=float).reshape(-1, width)


@dataclasses.dataclass(frozen=True, eq=False)
class FaultWindows:
    """The windows of each kind (``WINDOW_KINDS``) as (D, width) arrays."""

    windows: dict

    @staticmethod
    def FromConfig(config) -> FaultWindows:
        """The windows of a ``PerceptionConfig`` (validated: ``PerceptionConfig.Validate``)."""
        return FaultWindows({name: _windows(config, name, width)
                             for name, width in WINDOW_KINDS.items()})

    def holds(self, kind: str, t: float) -> bool:
        """Whether a window of ``kind`` holds time t: start <= t < end."""
        w = self.windows[kind]
        return bool(len(w) and ((t >= w[:, 0] - TIME_TOLERANCE_S)
                                & (t < w[:, 1] - TIME_TOLERANCE_S)).any())

    def extra_latency(self, t: float) -> float:
        """The largest extra_s of the latency spikes holding t (0 outside them) [s]."""
        w = self.windows["latency_spikes"]
        if not len(w):
            return 0.0
        hit = (t >= w[:, 0] - TIME_TOLERANCE_S) & (t < w[:, 1] - TIME_TOLERANCE_S)
        return float(w[hit, 2].max()) if hit.any() else 0.0


def NewestDelivered(release_times, now: float) -> int:
    """Index of the newest of ``release_times`` (oldest first) at or before ``now`` (within
    TIME_TOLERANCE_S), or -1: the sample a perception with latency delivers at ``now``."""
    cutoff = now + TIME_TOLERANCE_S
    for i in range(len(release_times) - 1, -1, -1):  # newest first: few are kept
        if release_times[i] <= cutoff:
            return i
    return -1
