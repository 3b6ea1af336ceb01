"""The tables of docs/perception.md: truth against camera perception, and the camera's latency.

    python tools/perception_table.py [--quick | --only NAME]   # ~6 min on 2 cores

For crs_fig7 and crs_two_people: the truth scenario, its camera scenario (latency 0.09 s),
then the camera scenario with pipeline.latency_s 0, 0.05, 0.1 and 0.2 s (stale_timeout_s
moved with it: latency + 1/fps + 26 ms, as the camera scenarios derive it). Each row is one
``SimulateScenario`` run (headless); camera rows also judge the delivered frames with
``perception.evaluation.EvaluateConservativeness``. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import sys

from drake_safety.perception.evaluation import DEFAULT_MARGIN_M, EvaluateConservativeness
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario

LATENCIES_S = (0.0, 0.05, 0.1, 0.2)
MARGIN_OVER_FRAME_S = 0.026  # stale_timeout_s - (latency + 1/fps) in the camera scenarios


def _row(label, scenario) -> dict:
    r = SimulateScenario(scenario)
    s = r.summary
    row = {"run": label, "collision": s["collision"], "min_distance_m": s["min_distance_m"],
           "time_evasive_s": s["time_evasive_s"], "goal_reached": s["goal_reached"],
           "time_to_goal_s": s["time_to_goal_s"], "faults": s["faults"],
           "max_age_s": s["perception_frames"]["max_age_s"],
           "real_time_factor": s["real_time_factor"]}
    if r.perception_frames:
        c = EvaluateConservativeness(scenario, r.diagram,
                                     r.perception_frames, DEFAULT_MARGIN_M)
        row.update(covered=c.covered_fraction, excess_p95_m=c.distance_excess_p95_m,
                   velocity_error_median_m_s=c.velocity_error_median_m_s, report=c)
    print(f"  {({k: v for k, v in row.items() if k != 'report'})}", file=sys.stderr,
          flush=True)
    return row


def _latency(name: str, latency: float):
    fps = 30.0
    return LoadScenario(name, overrides=[
        f"perception.pipeline.latency_s={latency}",
        f"perception.stale_timeout_s={latency + 1 / fps + MARGIN_OVER_FRAME_S:.4f}"])


def _fmt(x, spec="{:.3f}"):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return spec.format(x)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="crs_fig7 only")
    parser.add_argument("--only", choices=("crs_fig7", "crs_two_people"), help="one scenario")
    args = parser.parse_args(argv)
    names = ("crs_fig7",) if args.quick else ("crs_fig7", "crs_two_people")
    if args.only:
        names = (args.only,)
    for name in names:
        rows = [_row("truth", LoadScenario(name)),
                _row("camera (0.09 s)", LoadScenario(f"{name}_camera"))]
        rows += [_row(f"camera, latency {lat:g} s", _latency(f"{name}_camera", lat))
                 for lat in LATENCIES_S]
        print(f"\n### {name}\n")
        print("| perception | collision | min distance [m] | time evasive [s] | goal (time) "
              "| faults | oldest data used [s] | frames covered | distance excess p95 [m] "
              "| velocity error median [m/s] | real-time factor |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            goal = _fmt(r["goal_reached"]) + (f" ({r['time_to_goal_s']:.1f} s)"
                                              if r["time_to_goal_s"] is not None else "")
            print(f"| {r['run']} | {_fmt(r['collision'])} | {_fmt(r['min_distance_m'])} "
                  f"| {_fmt(r['time_evasive_s'], '{:.2f}')} | {goal} | {r['faults']} "
                  f"| {_fmt(r['max_age_s'])} | {_fmt(r.get('covered'), '{:.1%}')} "
                  f"| {_fmt(r.get('excess_p95_m'))} "
                  f"| {_fmt(r.get('velocity_error_median_m_s'), '{:.2f}')} "
                  f"| {_fmt(r['real_time_factor'], '{:.2f}')} |")
        c = rows[1]["report"]  # the camera scenario as it is
        print(f"\n{name}_camera: {c.frames_in_view} frames in view, covered at "
              f"{100 * c.margin_m:.0f} cm: {c.covered_fraction:.1%} (every true sphere: "
              f"{c.covered_fraction_all:.1%}); margin needed p99 {100 * c.margin_p99_m:.1f} cm "
              f"(max {100 * c.margin_max_m:.1f}); distance excess median / p95 / max "
              f"{100 * c.distance_excess_median_m:.1f} / {100 * c.distance_excess_p95_m:.1f} / "
              f"{100 * c.distance_excess_max_m:.1f} cm; velocity error median / p95 "
              f"{c.velocity_error_median_m_s:.2f} / {c.velocity_error_p95_m_s:.2f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
