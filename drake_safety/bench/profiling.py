"""``profile_scenario``: ``drake-safety profile NAME``, a cProfile of one scenario."""

from __future__ import annotations

import sys
import time


def profile_scenario(name: str, duration: float = 3.0, top: int = 18, stream=None) -> float:
    """cProfile of ``name`` simulated headless for ``duration`` s (loggers on, no Meshcat):
    prints the ``top`` functions by own time; returns the profiled wall time [s]. What
    CHANGELOG.md's profiles were made with (``drake-safety profile NAME``)."""
    import cProfile
    import io
    import pstats

    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    SimulateScenario(scenario, duration=duration)
    profiler.disable()
    wall = time.perf_counter() - t0
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(top)
    out = stream if stream is not None else sys.stdout
    print(f"{name}: {duration:g} s simulated in {wall:.2f} s wall (profiled)", file=out)
    print(text.getvalue(), file=out)
    return wall
