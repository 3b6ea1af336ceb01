"""Each built-in scenario's time to goal against the straight-line time from where the arm held
when it asked for its way back (docs/planning.md, "The way back").

    python tools/time_to_goal_table.py [CHECKOUT] [SCENARIO ...] [--markdown]

CHECKOUT (a directory with a drake_safety package, e.g. an extracted older commit) is imported
instead of this one, so the same table can be made before and after a change. Without
SCENARIO, every built-in scenario except the camera ones (``*_camera``), one after the other,
each for its own ``simulation.duration_s`` with safety on.

Columns: ``time_to_goal_s`` (summary.json: from when the arm stays at the goal), ``asked_s``
(the time of the last request from rest whose plan the arm executed: where it held when it
asked for the way back), ``straight_line_s`` (the time-optimal straight joint-space move from
that configuration at rest to the goal within the replanned paths' limits,
``task.replan_speed_rad_s`` capped by the model's velocity limits and
``replanner.acceleration_limit_rad_s2``: bang-coast-bang along the line), ``earliest_s`` (asked
+ the modelled planning latency + straight line: when the goal would be reached had the straight
line been taken at once) and ``goal_reached``. The straight-line time is computed here, not by
the checkout's code, so both sides use the same yardstick.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

CAMERA_SUFFIX = "_camera"


def straight_line_s(q_start, q_goal, v_limit, a_limit) -> float:
    """Time-optimal straight move from rest to rest: along s in [0, 1] the joints bound
    sdot <= min_j v_j / |D_j|, sddot <= min_j a_j / |D_j|; bang-bang or bang-coast-bang."""
    import numpy as np

    d = np.abs(np.asarray(q_goal, float) - np.asarray(q_start, float))
    if not d.any():
        return 0.0
    moving = d > 0
    v = float(np.min(np.asarray(v_limit)[moving] / d[moving]))
    a = float(np.min(np.asarray(a_limit)[moving] / d[moving]))
    return 2.0 * (1.0 / a) ** 0.5 if 1.0 <= v * v / a else 1.0 / v + v / a


def row(name: str) -> dict:
    """Simulate ``name`` and measure its row of the table."""
    import numpy as np

    from drake_safety.diagram import ControllerPlant, JointLimits
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    result = SimulateScenario(scenario)
    station = result.diagram
    _, _, v_model, _ = JointLimits(ControllerPlant(station))
    v_limit = np.minimum(scenario.task.replan_speed_rad_s,
                         v_model * scenario.safety.velocity_limit_scale)
    a_limit = np.full(len(v_limit), scenario.replanner.acceleration_limit_rad_s2)
    executed = set(np.unique(result.log["plan_id"]).astype(int).tolist())
    from_rest = [r.request for r in result.planning_records
                 if getattr(r.request, "start_time", None) is None
                 and r.request.request_id in executed]
    out = {"scenario": name, "time_to_goal_s": result.summary["time_to_goal_s"],
           "asked_s": None, "straight_line_s": None, "earliest_s": None,
           "goal_reached": result.summary["goal_reached"]}
    if from_rest:
        request = from_rest[-1]
        straight = straight_line_s(request.q_start, scenario.task.waypoints[-1], v_limit,
                                   a_limit)
        out.update(asked_s=round(request.time, 3), straight_line_s=round(straight, 2),
                   earliest_s=round(request.time + scenario.replanner.latency_s + straight, 2))
    return out


def markdown(rows: list[dict]) -> str:
    keys = ("scenario", "time_to_goal_s", "asked_s", "straight_line_s", "earliest_s",
            "goal_reached")
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join("—" if r[k] is None else str(r[k]) for k in keys) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkout", nargs="?", help="a checkout to import instead of this one")
    parser.add_argument("scenarios", nargs="*")
    parser.add_argument("--markdown", action="store_true", help="a Markdown table, not JSON")
    args = parser.parse_args(argv)
    if args.checkout and pathlib.Path(args.checkout, "drake_safety").is_dir():
        sys.path.insert(0, str(pathlib.Path(args.checkout).resolve()))
    elif args.checkout:  # not a checkout: a scenario name
        args.scenarios.insert(0, args.checkout)
    from drake_safety.resources import available_scenarios

    names = args.scenarios or [n for n in available_scenarios()
                               if not n.endswith(CAMERA_SUFFIX)]
    rows = []
    for name in names:
        rows.append(row(name))
        if not args.markdown:
            print(json.dumps(rows[-1]), flush=True)
    if args.markdown:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
