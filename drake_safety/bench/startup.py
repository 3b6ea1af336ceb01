"""The ``startup`` section: subprocesses from start to the first simulated tick."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from drake_safety.bench.common import _Settings

_STARTUP_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
import drake_safety.cli, drake_safety.cli_run
from drake_safety.diagram import MakeSafetySimulation
from drake_safety.scenario import LoadScenario
from pydrake.systems.analysis import Simulator
t1 = time.perf_counter()
scenario = LoadScenario("crs_fig7")
diagram = MakeSafetySimulation(scenario)
t2 = time.perf_counter()
simulator = Simulator(diagram)
simulator.Initialize()
simulator.AdvanceTo(scenario.simulation.control_period)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "build_s": t2 - t1, "first_tick_s": t3 - t2}))
"""


def _bench_startup(settings: _Settings) -> dict:
    import importlib.util

    with tempfile.TemporaryDirectory() as cache:
        # Quick: the package's own caches (a JIT compile into an empty cache takes seconds).
        env = None if settings.quick else dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(settings.startup_runs):
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", _STARTUP_SCRIPT], env=env, check=True,
                                  capture_output=True, text=True)
            total = time.perf_counter() - t0
            split = json.loads(done.stdout.strip().splitlines()[-1])
            runs.append({"total_s": total, **split})
    has_kernels = importlib.util.find_spec("drake_safety.core.kernels") is not None
    extra = {}
    if has_kernels and not settings.quick:  # also with the package's own kernel caches
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", _STARTUP_SCRIPT], check=True,
                              capture_output=True, text=True)
        extra["default_cache"] = {"total_s": time.perf_counter() - t0,
                                  **json.loads(done.stdout.strip().splitlines()[-1])}
        extra["default_cache_s"] = extra["default_cache"]["total_s"]
    return {
        "scenario": "crs_fig7", "cold_s": runs[0]["total_s"], "warm_s": runs[-1]["total_s"],
        "cold": runs[0], "warm": runs[-1],
        "what": "python -c: import, LoadScenario + MakeSafetySimulation, Simulator + Initialize + "
                "AdvanceTo(one control period); timed by the parent around subprocess.run. "
                + ("Quick: two runs with the package's own JIT caches." if settings.quick else
                   "Cold = first run with an empty NUMBA_CACHE_DIR (JIT caches cold; OS file "
                   "caches warm), warm = the next run with that cache."),
        "kernels_module": has_kernels, **extra,
    }
