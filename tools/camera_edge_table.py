"""The table of docs/perception.md on the camera's edge (issue #15, item 5): each camera
scenario with the pipeline's edge cover (step 7, ``perception.pipeline.border_reach_m`` 0.55 m)
and without it (0), one headless run each.

    python tools/camera_edge_table.py [--only NAME]   # ~15 min on 2 busy cores

Per run: the largest perceived-minus-true distance over the delivered frames with a person
within safety.d_max (``PerceivedDistanceExcess``, with its time and the two distances there,
and the wall time it took), the perceived-minus-true distance over the frames with a person in
view and the containment figures (``EvaluateConservativeness``), the spheres per delivered
frame (median / max), their union's volume (median over every 10th frame, Monte Carlo), the
ground truth's minimum distance, the time evasive, the time to the goal, and the wall time of
the camera's update per frame (render, noise, pipeline, tracker: ``FrameRecord.wall_time_s``).
crs_two_people_camera is also run with its camera where it stood before issue #15 (0.8 m
behind the base, where the people's far shoulders were out of view). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from drake_safety.perception.evaluation import EvaluateConservativeness, PerceivedDistanceExcess
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario

OLD_TWO_PEOPLE_CAMERA = "perception.cameras.0.position=[-0.8, 0.0, 1.8]"
RUNS = (("crs_edge_of_view_camera", []), ("crs_fig7_camera", []),
        ("crs_two_people_camera", []), ("crs_two_people_camera", [OLD_TWO_PEOPLE_CAMERA]))


def _union_volume(centres, radii, rng, samples=40000) -> float:
    lo = (centres - radii[:, None]).min(axis=0)
    hi = (centres + radii[:, None]).max(axis=0)
    x = lo + rng.random((samples, 3)) * (hi - lo)
    inside = np.zeros(samples, bool)
    for c, r in zip(centres, radii, strict=True):
        inside |= ((x - c) ** 2).sum(axis=1) <= r * r
    return float(inside.mean() * np.prod(hi - lo))


def _row(name, overrides, reach) -> dict:
    scenario = LoadScenario(name, overrides=overrides
                            + [f"perception.pipeline.border_reach_m={reach}"])
    r = SimulateScenario(scenario)
    station = r.diagram
    start = time.perf_counter()
    e = PerceivedDistanceExcess(scenario, station, r.perception_frames)
    excess_s = time.perf_counter() - start
    c = EvaluateConservativeness(scenario, station, r.perception_frames)
    used = [f for f in r.perception_frames if f.used and f.spheres is not None]
    counts = np.array([len(f.spheres) for f in used])
    wall = np.array([f.wall_time_s for f in r.perception_frames if f.stamp >= 0])
    rng = np.random.default_rng(0)
    volume = np.median([_union_volume(f.spheres.p_WC, f.spheres.radii, rng)
                        for f in used[::10] if len(f.spheres)])
    s = r.summary
    row = dict(run=name + (" (camera 0.8 m behind the base)" if overrides else ""), reach=reach,
               excess=e, excess_s=excess_s, report=c, spheres=(np.median(counts), counts.max()),
               volume_l=1e3 * volume, min_distance=s["min_distance_m"],
               evasive=s["time_evasive_s"], goal=s["time_to_goal_s"], frames=len(used),
               frame_ms=(1e3 * np.median(wall), 1e3 * np.percentile(wall, 99)))
    print(f"  {row['run']} reach {reach}: excess {e.max_excess_m} at {e.stamp_s}, "
          f"{excess_s * 1e3:.0f} ms", file=sys.stderr, flush=True)
    return row


def _cm(x) -> str:
    return "-" if x is None else f"{100 * x:+.1f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted({n for n, _ in RUNS}), help="one scenario")
    args = parser.parse_args(argv)
    rows = [_row(name, overrides, reach) for name, overrides in RUNS
            if args.only in (None, name) for reach in (0.55, 0.0)]
    print("| run | border_reach_m | excess max [cm] (at, true / perceived [m]) "
          "| excess in view median / p95 / max [cm] | frames in view, covered at 5 cm, "
          "margin p99 (max) [cm] | spheres per frame median / max "
          "| union volume median [l] | min distance [m] | time evasive [s] | goal at [s] "
          "| PerceivedDistanceExcess [ms] | camera update per frame median / p99 [ms] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        e, c = r["excess"], r["report"]
        where = ("" if e.stamp_s is None else
                 f" ({e.stamp_s:.2f} s, {e.true_distance_m:.2f} / "
                 f"{'-' if e.perceived_distance_m is None else f'{e.perceived_distance_m:.2f}'})")
        goal = "-" if r["goal"] is None else f"{r['goal']:.1f}"
        print(f"| {r['run']} | {r['reach']:g} | {_cm(e.max_excess_m)}{where} "
              f"| {_cm(c.distance_excess_median_m)} / {_cm(c.distance_excess_p95_m)} / "
              f"{_cm(c.distance_excess_max_m)} | {c.frames_in_view}, {c.covered_fraction:.1%}, "
              f"{100 * c.margin_p99_m:.1f} ({100 * c.margin_max_m:.1f}) "
              f"| {r['spheres'][0]:.0f} / {r['spheres'][1]} "
              f"| {r['volume_l']:.0f} | {r['min_distance']:.3f} | {r['evasive']:.2f} | {goal} "
              f"| {1e3 * r['excess_s']:.0f} ({r['frames']} frames) "
              f"| {r['frame_ms'][0]:.1f} / {r['frame_ms'][1]:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
