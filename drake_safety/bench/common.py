"""Constants, settings and statistics helpers shared by the bench's sections."""

from __future__ import annotations

import math
import time

import numpy as np

CAMERA_SCENARIOS = ("crs_fig7_camera", "crs_two_people_camera")
#: The subsystems whose work is "the safety tick" (those present in the diagram are summed).
SAFETY_SYSTEMS = ("safety_planner",)
#: Scenarios whose replan requests the ``replanning`` section plans again with every planner.
REPLAN_SCENARIOS = ("planar_clear", "planar_return", "crs_fig7", "crs_two_people")
#: trajopt only on these: on the CRS requests one call takes 30-145 s (measured once, with
#: this bench before the restriction; docs/planning.md), which would blow the bench's budget.
TRAJOPT_SCENARIOS = ("planar_clear", "planar_return")
#: Scenarios of safety_tick and closed_loop; the first is the issue's primary.
SCENARIOS = ("crs_two_people", "planar_clear")
PRIMARY = SCENARIOS[0]
#: The CRS arm (scaling and distances).
CRS_MODEL = "package://drake_safety/crs_a460.sdf"
CRS_SPHERES = "package://drake_safety/crs_a460.spheres.yaml"
PLANAR_MODEL = "package://drake_safety/planar_3dof.sdf"
PLANAR_SPHERES = "package://drake_safety/planar_3dof.spheres.yaml"


class _Settings:
    def __init__(self, quick: bool):
        self.quick = quick
        # Simulated seconds: crs_two_people turns evasive at ~1.53 s, planar_clear at ~1.29 s.
        self.tick_duration = {"crs_two_people": 1.8, "planar_clear": 1.5} if quick else \
            {"crs_two_people": 4.0, "planar_clear": 3.0}
        self.loop_duration = 0.3 if quick else 3.0
        self.loop_pairs = 1 if quick else 3
        self.scaling_samples = 40 if quick else 300
        self.distance_configs = 100 if quick else 1000
        self.distance_repeats = 1 if quick else 3
        self.startup_runs = 2
        self.micro_repeats = 3 if quick else 7
        self.replan_scenarios = REPLAN_SCENARIOS[:1] if quick else REPLAN_SCENARIOS
        self.replan_seeds = 1 if quick else 5
        self.camera_duration = 1.0 if quick else 4.0
        self.floor_duration = 0.5 if quick else 3.0



def _stats_us(seconds) -> dict:
    a = np.asarray(seconds, float) * 1e6
    if a.size == 0:
        return {"ticks": 0, "median_us": math.nan, "p99_us": math.nan, "max_us": math.nan,
                "mean_us": math.nan}
    return {"ticks": int(a.size), "median_us": float(np.median(a)),
            "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max()),
            "mean_us": float(a.mean())}


def _best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _median_time(fn, samples: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = np.empty(samples)
    for k in range(samples):
        t0 = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t0
    return float(np.median(times))


def _slope(x, y) -> float:
    return float(np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)[0])


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None  # strict JSON has no NaN / inf
    return x
