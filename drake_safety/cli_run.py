"""``drake-safety run`` and ``drake-safety diagram``: scenario commands of the CLI."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys


def _load(args):
    from drake_safety.scenario import LoadScenario

    overrides = list(args.set or [])
    if getattr(args, "no_safety", False):
        overrides.append("safety.enabled=false")
    return LoadScenario(args.scenario, overrides=overrides)


def _cmd_run(args) -> int:
    from pydrake.geometry import Meshcat

    from drake_safety.run import SimulateScenario, WriteRunOutputs

    scenario = _load(args)
    if args.hardware:
        return _run_hardware(args, scenario)
    out = pathlib.Path(args.out or f"out/{scenario.name}"
                       + ("_no_safety" if not scenario.safety.enabled else ""))
    meshcat = None
    if args.meshcat or not args.no_playback:
        meshcat = Meshcat()
        if args.meshcat:
            print(f"Meshcat live view: {meshcat.web_url()}", flush=True)
    result = SimulateScenario(scenario, meshcat=meshcat, record=not args.no_playback,
                              realtime_rate=1.0 if args.meshcat else 0.0,
                              duration=args.duration)
    if args.no_playback:
        result.meshcat = None
    WriteRunOutputs(result, out)
    print(json.dumps(result.summary, indent=2))
    from drake_safety.plots import PLOT_FILES

    print(f"wrote {out}/summary.json, log.npz, {', '.join(PLOT_FILES)}"
          + ("" if args.no_playback else f"; open {out}/playback.html in a browser"))
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat stays up until you press Enter... ")
    return 0


def _run_hardware(args, scenario) -> int:
    from drake_safety.hardware.processes import NoArmStatusError, RunController

    try:
        summary = RunController(scenario, args.lcm, args.duration)
    except NoArmStatusError as e:
        print(f"drake-safety run --hardware: {e}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out or f"out/{scenario.name}_hardware")
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}/summary.json")
    return 0


def _cmd_station(args) -> int:
    from drake_safety.hardware.processes import RunStation

    RunStation(_load(args), args.lcm, args.duration)
    return 0


def _cmd_diagram(args) -> int:
    from drake_safety.diagram import MakeSafetySimulation

    scenario = _load(args)
    diagram = MakeSafetySimulation(scenario)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dot = out.with_suffix(".dot")
    dot.write_text(diagram.GetGraphvizString(max_depth=args.depth))
    print(f"wrote {dot}")
    if shutil.which("dot"):
        svg = out.with_suffix(".svg")
        subprocess.run(["dot", "-Tsvg", str(dot), "-o", str(svg)], check=True)
        print(f"wrote {svg}")
    else:
        print("(install graphviz's `dot` to also get an .svg)")
    return 0


def add_scenario_commands(sub) -> None:
    run = sub.add_parser("run", help="simulate a scenario; write summary, log, playback, plots")
    run.add_argument("scenario", help="a YAML file, or a built-in name such as planar_clear")
    run.add_argument("--out", help="output folder (default out/<scenario name>)")
    run.add_argument("--meshcat", action="store_true",
                     help="serve a live Meshcat view (printed URL) and run in real time")
    run.add_argument("--no-safety", action="store_true", help="turn the safety system off")
    run.add_argument("--no-playback", action="store_true", help="skip playback.html")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scenario field, e.g. --set safety.threshold=0.5")
    run.add_argument("--hardware", action="store_true",
                     help="run the controller alone against the LCM station on the scenario's "
                          "hardware channels (a real arm's driver, or `drake-safety station`)")
    run.add_argument("--lcm", metavar="URL", help="the LCM URL (default: the scenario's "
                     "hardware.lcm_bus), e.g. udpm://239.255.76.67:7667?ttl=0")
    run.add_argument("--duration", type=float, help="seconds to run (default: the scenario's)")
    run.set_defaults(func=_cmd_run)

    station = sub.add_parser("station", help="serve the scenario's simulated arm, people and "
                             "sensor behind LCM (for `drake-safety run --hardware`)")
    station.add_argument("scenario")
    station.add_argument("--lcm", metavar="URL", help="the LCM URL (default: the scenario's "
                         "hardware.lcm_bus)")
    station.add_argument("--duration", type=float, help="seconds to run (default: the "
                         "scenario's)")
    station.add_argument("--set", action="append", metavar="KEY=VALUE")
    station.set_defaults(func=_cmd_station)

    diagram = sub.add_parser("diagram", help="write the diagram's Graphviz (.dot, .svg)")
    diagram.add_argument("scenario")
    diagram.add_argument("--out", required=True, help="output file (.dot; .svg beside it)")
    diagram.add_argument("--set", action="append", metavar="KEY=VALUE")
    diagram.add_argument("--depth", type=int, default=2,
                         help="how deep to draw: 1 the station and the controller with their "
                              "ports, 2 (default) also what is inside each")
    diagram.set_defaults(func=_cmd_diagram)
