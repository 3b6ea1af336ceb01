"""A digest of every logged array of built-in scenarios: whether two checkouts' runs are bit
for bit the same (docs/performance.md).

    python tools/log_digest.py [CHECKOUT] [--duration S] [SCENARIO ...]

CHECKOUT (a directory with a drake_safety package, e.g. a git worktree) is imported instead of
this one. Prints one JSON object: scenario -> the first 12 hex digits of a SHA-1 over the
sorted log names and their arrays' bytes (``RunResult.log``), less the wall-clock logs
(``WALL_CLOCK_LOGS``: a camera run's ``frame_wall_time`` differs between any two runs).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys

DEFAULT_SCENARIOS = ("planar_clear", "planar_blocked", "crs_two_people", "crs_singularity")

#: Logs of wall-clock times, never the same twice: left out of the digest.
WALL_CLOCK_LOGS = ("frame_wall_time",)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkout", nargs="?", help="a checkout to import instead of this one")
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("scenarios", nargs="*")
    args = parser.parse_args(argv)
    if args.checkout and pathlib.Path(args.checkout, "drake_safety").is_dir():
        sys.path.insert(0, args.checkout)
    elif args.checkout:  # not a checkout: a scenario name
        args.scenarios.insert(0, args.checkout)
    import numpy as np

    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    out = {}
    for name in args.scenarios or DEFAULT_SCENARIOS:
        log = SimulateScenario(LoadScenario(name), duration=args.duration).log
        digest = hashlib.sha1()
        for key in sorted(set(log) - set(WALL_CLOCK_LOGS)):
            digest.update(key.encode())
            digest.update(np.ascontiguousarray(log[key]).tobytes())
        out[name] = digest.hexdigest()[:12]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
