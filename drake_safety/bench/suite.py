"""``run_benchmarks``: every section in one run."""

from __future__ import annotations

import os
import platform
import time

from drake_safety.bench.camera import _bench_camera
from drake_safety.bench.closed_loop import _bench_closed_loop
from drake_safety.bench.common import PRIMARY, SCENARIOS, _jsonable, _Settings
from drake_safety.bench.distances import _bench_distances
from drake_safety.bench.floor import _bench_floor
from drake_safety.bench.micro import _bench_micro
from drake_safety.bench.replanning import _bench_replanning
from drake_safety.bench.safety_tick import _bench_safety_tick
from drake_safety.bench.scaling import _bench_scaling
from drake_safety.bench.startup import _bench_startup


def _machine() -> dict:
    try:
        from importlib.metadata import version

        drake = version("drake")
    except Exception:  # pragma: no cover - a source build of drake
        drake = "unknown"
    return {"python": platform.python_version(), "processor": platform.machine(),
            "drake": drake, "cpus": os.cpu_count()}


def _primary(entries: list[dict]) -> dict:
    """The primary scenario's entry with every scenario's under ``by_scenario``."""
    first = next((e for e in entries if e["scenario"] == PRIMARY), entries[0])
    return {**first, "by_scenario": entries}


def run_benchmarks(quick: bool = False) -> dict:
    """Every section (module docstring); ``quick``: shorter simulations, fewer repeats."""
    settings = _Settings(quick)
    t0 = time.perf_counter()
    results = {"machine": _machine(), "quick": bool(quick)}
    results["safety_tick"] = _primary([_bench_safety_tick(name, settings.tick_duration[name])
                                       for name in SCENARIOS])
    results["closed_loop"] = _primary([
        _bench_closed_loop(name, settings.loop_duration, settings.loop_pairs)
        for name in SCENARIOS])
    results["scaling"] = _bench_scaling(settings)
    results["distances"] = _bench_distances(settings)
    results["startup"] = _bench_startup(settings)
    results["micro"] = _bench_micro(settings)
    results["replanning"] = _bench_replanning(settings)
    results["floor"] = _bench_floor(settings)
    results["camera"] = _bench_camera(settings)
    results["elapsed_s"] = time.perf_counter() - t0
    return _jsonable(results)
