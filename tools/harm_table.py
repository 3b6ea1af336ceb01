"""What each built-in scenario's run touched or overran (summary.json's harm keys), one row each.

    python tools/harm_table.py [SCENARIO ...] [--no-safety] [--set key=value ...]

Without SCENARIO, every built-in scenario (the camera ones too), each for its own
``simulation.duration_s``, with safety on unless ``--no-safety``. Columns: ``harmless``,
``person_contact``, the world and self contacts (pair, first time [s], deepest [m]), the joint
limit impacts faster than 0.2 rad/s (joint, speed on arrival [rad/s]), ``max_joint_speed_fraction``
(measured / the model's limit), ``max_point_speed_evasive_m_s``, ``effort_saturated_s``,
``goal_reached`` and ``time_to_goal_s``. The before column of the issue-15 closing note was
made with this file on the control code before the change with harm.py merged in.
"""

from __future__ import annotations

import argparse


def row(name: str, overrides: list[str]) -> str:
    from drake_safety.harm import HARMLESS_IMPACT_SPEED_RAD_S
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    s = SimulateScenario(LoadScenario(name, overrides=overrides)).summary
    contacts = [f"{'-'.join(c['pair'])}@{c['first_s']:.2f}s/{c['deepest_m'] * 1e3:.1f}mm"
                for c in s["world_contacts"] + s["self_contacts"]]
    impacts = [f"{i['joint']}@{i['speed_rad_s']:.2f}" for i in s["joint_limit_impacts"]
               if i["speed_rad_s"] > HARMLESS_IMPACT_SPEED_RAD_S]
    ttg = s["time_to_goal_s"]
    return (f"| {name} | {s['harmless']} | {s['person_contact']} | {', '.join(contacts) or '-'} "
            f"| {', '.join(impacts) or '-'} | {s['max_joint_speed_fraction']:.3f} "
            f"| {s['max_point_speed_evasive_m_s']:.2f} | {s['effort_saturated_s']:.3f} "
            f"| {s['goal_reached']} | {'-' if ttg is None else f'{ttg:.3f}'} |")


def main(argv=None) -> int:
    from drake_safety.resources import available_scenarios

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*")
    parser.add_argument("--no-safety", action="store_true")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    overrides = args.set + (["safety.enabled=false"] if args.no_safety else [])
    print("| scenario | harmless | person contact | world/self contacts | impacts > 0.2 rad/s "
          "| joint speed / limit | evasive point speed m/s | effort saturated s | goal | "
          "time to goal s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.scenarios or available_scenarios():
        print(row(name, overrides), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
