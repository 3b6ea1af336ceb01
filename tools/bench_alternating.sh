#!/usr/bin/env bash
# The before/after comparison of docs/performance.md, alternating to spread the shared
# machine's slow and fast phases over both: N rounds of tools/bench_before_after.py on the
# checkout at BEFORE (a git worktree) then on this one; one JSON line per run, then the
# median of each figure per side.
#
#   git worktree add /tmp/before <commit>
#   bash tools/bench_alternating.sh /tmp/before 4
set -euo pipefail
before=$(cd "${1:?usage: bench_alternating.sh BEFORE_CHECKOUT [ROUNDS]}" && pwd -P)
if [ ! -d "$before/drake_safety" ]; then
  echo "bench_alternating.sh: $before has no drake_safety package" >&2
  exit 2
fi
rounds=${2:-4}
here=$(cd "$(dirname "$0")" && pwd)
python=${PYTHON:-python}
out=$(mktemp)
for _ in $(seq "$rounds"); do
  "$python" "$here/bench_before_after.py" "$before" | tail -1 >> "$out"
  "$python" "$here/bench_before_after.py" | tail -1 >> "$out"
done
cat "$out"
"$python" - "$out" "$before" <<'PY'
import json, statistics, sys
runs = [json.loads(line) for line in open(sys.argv[1])]
import os
before = os.path.realpath(sys.argv[2]) + os.sep
for side in ("before", "after"):
    rows = [r for r in runs
            if os.path.realpath(r["package"]).startswith(before) == (side == "before")]
    for name in ("crs_two_people", "planar_clear"):
        med = lambda key: statistics.median(r[name][key] for r in rows)  # noqa: E731
        def others_of(key):
            return {k: statistics.median(r[name][key][k] for r in rows)
                    for k in (rows[0][name].get(key) or {})}
        others = others_of("other_python_systems_median_us")
        means = others_of("other_python_systems_mean_us")
        print(f"{side:6s} {name:15s} tick median {med('median_us'):4.0f} us, p99 "
              f"{med('p99_us'):4.0f} us; closed loop {med('wall_ratio_to_bare_loop'):4.1f}x, "
              f"RTF {med('real_time_factor'):.2f}; others "
              + ", ".join(f"{k} {v:.0f} us" for k, v in others.items())
              + ("; their means " + ", ".join(f"{k} {v:.0f} us" for k, v in means.items())
                 if means else ""))
PY
rm -f "$out"
