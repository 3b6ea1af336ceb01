"""The safety tick and the closed loop of this checkout, or of another one, as docs/performance.md
compares them back to back.

    git worktree add /tmp/before <commit>
    python tools/bench_before_after.py /tmp/before   # that commit's code (its drake_safety)
    python tools/bench_before_after.py               # this checkout's

Each prints one JSON line: per scenario the safety tick's median / p99 [us] and the medians
(and means) of the other 1 kHz Python systems (``bench._bench_safety_tick``) and the closed
loop's ratio to the bare Drake loop and its real-time factor (``closed_loop``: 3 s, the
median of 3 pairs back to back). Run both in one window (``tools/bench_alternating.sh``
alternates them): absolute times on a shared machine move between windows, the ratios are
the result.
"""

from __future__ import annotations

import json
import sys

if len(sys.argv) > 1:  # an other checkout's package first on the path
    sys.path.insert(0, sys.argv[1])

from drake_safety import bench  # noqa: E402

DURATIONS = {"crs_two_people": 4.0, "planar_clear": 3.0}



def closed_loop(name: str, duration: float = 3.0, pairs: int = 3) -> dict:
    """The diagram against the bare loop in pairs back to back, the same way for either
    checkout (its own ``SimulateScenario`` and ``bench._bare_loop``): the median ratio."""
    import gc
    import statistics

    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    ratios, walls, gains = [], [], None
    for _ in range(pairs):
        gc.collect()
        result = SimulateScenario(scenario, duration=duration)
        wall = float(result.summary["wall_time_s"])
        if gains is None:
            # a checkout before the station/controller split has bench._station (the one
            # diagram inside the run's); after it, _pid_gains takes the run's diagram
            station = (bench._station(result.diagram) if hasattr(bench, "_station")
                       else result.diagram)
            gains = bench._pid_gains(station, scenario)
        ratios.append(wall / bench._bare_loop(scenario, gains, duration)[0])
        walls.append(wall)
    wall = statistics.median(walls)
    return {"wall_ratio_to_bare_loop": statistics.median(ratios),
            "real_time_factor": duration / wall}


out = {}
for name, duration in DURATIONS.items():
    tick = bench._bench_safety_tick(name, duration)
    loop = closed_loop(name)
    out[name] = {"median_us": tick["median_us"], "p99_us": tick["p99_us"],
                 "other_python_systems_median_us": tick.get("other_python_systems_median_us"),
                 "other_python_systems_mean_us": tick.get("other_python_systems_mean_us"),
                 "wall_ratio_to_bare_loop": loop["wall_ratio_to_bare_loop"],
                 "real_time_factor": loop["real_time_factor"]}
print(json.dumps({"package": bench.__file__, **out}))
