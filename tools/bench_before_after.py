"""The safety tick and the closed loop of this checkout, or of another one, as docs/performance.md
compares them back to back.

    git worktree add /tmp/before <commit>
    python tools/bench_before_after.py /tmp/before   # that commit's code (its drake_safety)
    python tools/bench_before_after.py               # this checkout's

Each prints one JSON line: per scenario the safety tick's median / p99 [us] and the medians of
the other 1 kHz Python systems (``bench._bench_safety_tick``) and the closed loop's ratio to
the bare Drake loop and its real-time factor (``bench._bench_closed_loop``, 3 s, 3 bare
repeats). Run both in one window (``tools/bench_alternating.sh`` alternates them):
absolute times on a shared machine move between windows, the ratios are the result.
"""

from __future__ import annotations

import json
import sys

if len(sys.argv) > 1:  # an other checkout's package first on the path
    sys.path.insert(0, sys.argv[1])

from drake_safety import bench  # noqa: E402

DURATIONS = {"crs_two_people": 4.0, "planar_clear": 3.0}

out = {}
for name, duration in DURATIONS.items():
    tick = bench._bench_safety_tick(name, duration)
    loop = bench._bench_closed_loop(name, 3.0, 3)
    out[name] = {"median_us": tick["median_us"], "p99_us": tick["p99_us"],
                 "other_python_systems_median_us": tick.get("other_python_systems_median_us"),
                 "other_python_systems_mean_us": tick.get("other_python_systems_mean_us"),
                 "wall_ratio_to_bare_loop": loop["wall_ratio_to_bare_loop"],
                 "real_time_factor": loop["real_time_factor"]}
print(json.dumps({"package": bench.__file__, **out}))
