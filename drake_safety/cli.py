"""The ``drake-safety`` command line: ``paper``, ``run``, ``diagram``, ``bench``, ``spheres``."""

from __future__ import annotations

import argparse
import json
import sys


def _cmd_paper(args) -> int:
    from drake_safety.core.danger import PRESETS
    from drake_safety.paper.paper_1d import write_paper_figures

    s = write_paper_figures(args.out, params=PRESETS[args.params], km=args.km)
    print(f"wrote fig2_li_vs_di.png, fig3_phase_portrait.png, fig4_time_trajectory.png, "
          f"paper_1d.json to {args.out}")
    print(json.dumps({"fig2": {k: s["fig2"][k] for k in ("di_closest_approach_m",
                                                         "li_closest_approach_m")},
                      "stability": s["stability"]}, indent=2))
    return 0


def _cmd_bench(args) -> int:
    from drake_safety.bench import format_table, run_benchmarks

    results = run_benchmarks(quick=args.quick)
    for line in format_table(results):
        print(line)
    if args.out:
        import pathlib

        out = pathlib.Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


def _cmd_spheres(args) -> int:
    from drake_safety.bodies.sphere_generation import (
        FormatReport,
        GenerateRobotSpheresForModel,
        WriteRobotSpheresYaml,
    )

    generated = GenerateRobotSpheresForModel(
        args.model, max_excess=args.max_excess,
        max_spheres_per_geometry=args.max_spheres_per_geometry)
    command = (f"drake-safety spheres {args.model} --out {args.out} "
               f"--max-excess {args.max_excess:g}")
    if args.max_spheres_per_geometry != _DEFAULT_MAX_SPHERES:
        command += f" --max-spheres-per-geometry {args.max_spheres_per_geometry}"
    path = WriteRobotSpheresYaml(generated, args.out, command)
    for line in FormatReport(generated):
        print(line)
    print(f"wrote {path}")
    return 0


_DEFAULT_MAX_SPHERES = 64  # sphere_generation.DEFAULT_MAX_SPHERES_PER_GEOMETRY (lazy import)


def _cmd_profile(args) -> int:
    from drake_safety.bench import profile_scenario

    profile_scenario(args.scenario, duration=args.duration, top=args.top)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="drake-safety",
        description="Real-time safety for human-robot interaction (Kulić & Croft) on Drake.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    paper = sub.add_parser("paper", help="the 1-D point-robot figures 2-4 and paper_1d.json")
    paper.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    paper.add_argument("--params", default="table1", choices=["table1", "table2"])
    paper.add_argument("--km", type=float, default=25.0, help="virtual-force gain Km [N]")
    paper.set_defaults(func=_cmd_paper)

    bench = sub.add_parser(
        "bench", help="timings: the safety tick, the closed loop, scaling, distances, startup "
        "(prints a table)")
    bench.add_argument("--quick", action="store_true",
                       help="shorter simulations and fewer repetitions (a smoke test)")
    bench.add_argument("--out", metavar="FILE.json", help="also write the results as JSON")
    bench.set_defaults(func=_cmd_bench)

    profile = sub.add_parser("profile", help="cProfile of a scenario run (headless), top "
                             "functions by own time")
    profile.add_argument("scenario", help="a YAML file or a built-in name")
    profile.add_argument("--duration", type=float, default=3.0, help="simulated seconds")
    profile.add_argument("--top", type=int, default=18, help="functions to list")
    profile.set_defaults(func=_cmd_profile)

    spheres = sub.add_parser(
        "spheres", help="generate a robot's sphere sets from its collision geometry")
    spheres.add_argument("model", help="a model file or package://drake_safety/... URL "
                         "(a floating root body is welded to the world)")
    spheres.add_argument("--out", required=True, help="the .spheres.yaml file to write")
    spheres.add_argument("--max-excess", type=float, default=0.02, metavar="METRES",
                         help="largest distance of a sphere point from the geometry "
                              "(default 0.02 m)")
    spheres.add_argument("--max-spheres-per-geometry", type=int, default=_DEFAULT_MAX_SPHERES,
                         metavar="N", help=f"default {_DEFAULT_MAX_SPHERES}")
    spheres.set_defaults(func=_cmd_spheres)

    from drake_safety.cli_run import add_scenario_commands

    add_scenario_commands(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"drake-safety {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
