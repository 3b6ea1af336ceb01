"""The ``camera`` section: the depth-camera pipeline's cost per frame."""

from __future__ import annotations

import numpy as np

from drake_safety.bench.common import CAMERA_SCENARIOS, _Settings


def _bench_camera(settings: _Settings) -> dict:
    """Per-frame cost of the camera perception in each CAMERA_SCENARIOS run (frame log)."""
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    out = {}
    for name in CAMERA_SCENARIOS:
        r = SimulateScenario(LoadScenario(name), duration=settings.camera_duration)
        frames = [f for f in r.perception_frames if f.stamp >= 0]  # not the warm-up frames
        wall = np.array([f.wall_time_s for f in frames])
        spheres = [len(f.spheres) for f in frames if f.spheres is not None]
        out[name] = {"frames": len(frames),
                     "median_ms": float(np.median(wall) * 1e3),
                     "p99_ms": float(np.percentile(wall, 99) * 1e3),
                     "median_spheres": float(np.median(spheres)) if spheres else 0.0,
                     "real_time_factor": r.summary["real_time_factor"]}
    return {"by_scenario": out}
