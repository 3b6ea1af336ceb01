"""Every built-in scenario with overrides, against tests/data/reference_summaries.json.

    python tools/reference_check.py perception.rate_hz=100    # e.g. perception at 100 Hz

Runs each scenario of the reference file with and without safety (the test's durations) with
the given ``key.path=value`` overrides and prints, per run, OK or the reference values that
differ (collision, onsets, goal, replans, faults exactly; the minimum distance to 1 mm), as
tests/test_scenarios.py judges them. ~2 min on 2 cores.
"""

from __future__ import annotations

import json
import pathlib
import sys

from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario

REFERENCE = pathlib.Path(__file__).resolve().parents[1] / "tests/data/reference_summaries.json"


def main(overrides) -> int:
    reference = json.loads(REFERENCE.read_text())
    differ = 0
    for name, ref in reference.items():
        for safety in (True, False):
            scenario = LoadScenario(name, overrides=list(overrides) + (
                [] if safety else ["safety.enabled=false"]))
            summary = SimulateScenario(
                scenario, duration=None if safety else ref["no_safety_duration_s"]).summary
            expected = ref["safety" if safety else "no_safety"]
            diffs = {k: (summary[k], v) for k, v in expected.items()
                     if (abs(summary[k] - v) > 1e-3 if k == "min_distance_m"
                         else summary[k] != v)}
            differ += bool(diffs)
            print(f"{name} safety={safety}: " + ("OK" if not diffs else
                  ", ".join(f"{k} {a!r} (reference {b!r})" for k, (a, b) in diffs.items())),
                  flush=True)
    print(f"{differ} of {2 * len(reference)} runs differ from the reference")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
