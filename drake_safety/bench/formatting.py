"""``format_table``: the results as one aligned, human-readable table."""

from __future__ import annotations


def _us(x) -> str:
    return f"{x:,.0f} us" if x >= 100 else f"{x:.1f} us"


def format_table(results: dict) -> list[str]:
    """The results as one aligned, human-readable table (lines)."""
    rows = []
    add = rows.append
    for e in results["safety_tick"]["by_scenario"]:
        case = f"{e['scenario']} ({e['obstacle_spheres']} obst. spheres)"
        add(("safety_tick", case, "per tick median / p99",
             f"{_us(e['median_us'])} / {_us(e['p99_us'])}"))
        add(("", "", "fraction of the 1 kHz tick", f"{e['fraction_of_tick']:.3f}"))
        for phase in ("nominal", "evasive"):
            p = e.get(phase)
            if p and p["ticks"]:
                evals = sum(p.get("evaluations_per_tick", {}).values())
                add(("", "", f"  {phase} median / p99 ({p['ticks']} ticks, "
                     f"{evals:.1f} evals/tick)", f"{_us(p['median_us'])} / {_us(p['p99_us'])}"))
        if "cpu" in e:
            add(("", "", "  thread CPU time median / p99",
                 f"{_us(e['cpu']['median_us'])} / {_us(e['cpu']['p99_us'])}"))
        by = e.get("median_us_by_system", {})
        if by:
            add(("", "", "  median by system",
                 ", ".join(f"{k} {_us(v)}" for k, v in by.items())))
        other = e.get("other_python_systems_median_us", {})
        if other:
            add(("", "", "  other Python systems (not in the tick), median",
                 ", ".join(f"{k} {_us(v)}" for k, v in other.items())))
        other = e.get("other_python_systems_mean_us", {})
        if other:
            add(("", "", "  other Python systems (not in the tick), mean",
                 ", ".join(f"{k} {_us(v)}" for k, v in other.items())))
    for e in results["closed_loop"]["by_scenario"]:
        add(("closed_loop", f"{e['scenario']} ({e['simulated_s']:g} s)",
             f"wall / bare loop (median of {e['pairs']} pairs)",
             f"{e['wall_ratio_to_bare_loop']:.1f}x ({e['wall_s']:.2f} s / "
             f"{e['bare_wall_s']:.3f} s; pairs "
             + ", ".join(f"{r:.1f}x" for r in e["wall_ratios"]) + ")"))
        add(("", "", "real-time factor (diagram / bare)",
             f"{e['real_time_factor']:.2f} / {e['bare_real_time_factor']:.1f}"))
    s = results["scaling"]
    add(("scaling", "crs_a460, obstacle spheres",
         " / ".join(str(n) for n in s["obstacle_spheres"]),
         " / ".join(_us(x) for x in s["tick_us_by_spheres"])))
    add(("", "", "us per sphere; tick(640)/tick(40)",
         f"{s['us_per_sphere']:.2f}; {s['ratio_640_over_40']:.2f} (target <= 4)"))
    add(("", "40 obstacle spheres, joints", " / ".join(str(n) for n in s["joints"]),
         " / ".join(_us(x) for x in s["tick_us_by_joints"])))
    add(("", "", "us per joint; tick(24)/tick(6)",
         f"{s['us_per_joint']:.1f}; {s['ratio_24_over_6_joints']:.2f} (target <= 4.5)"))
    d = results["distances"]
    add(("distances", f"{d['robot']} vs {len(d['people'])} people, {d['configurations']} cfgs",
         "speedup vs SceneGraph (pair queries / evaluate)",
         f"{d['speedup_vs_scenegraph']:.1f}x (one pairwise call: "
         f"{d['speedup_pairwise_query_vs_evaluate']:.1f}x)"))
    add(("", "", "over-estimates; max / median under-estimate",
         f"{d['over_estimates']} of {d['pairs']}; {d['max_under_estimate_m']:.3f} m / "
         f"{d['median_under_estimate_m']:.3f} m"))
    st = results["startup"]
    add(("startup", "crs_fig7, run to first tick", "cold / warm",
         f"{st['cold_s']:.2f} s / {st['warm_s']:.2f} s"))
    if "default_cache_s" in st:
        add(("", "", "with the package's own kernel caches", f"{st['default_cache_s']:.2f} s"))
    w = st["warm"]
    add(("", "", "warm: import / build / first tick",
         f"{w['import_s']:.2f} / {w['build_s']:.2f} / {w['first_tick_s']:.2f} s"))
    m = results["micro"]
    ss = m["safety_step"]
    add(("micro", f"safety step, CRS ({ss['fixed_primitives']} fixed primitives, "
         f"{ss['self_pairs']} self pairs)", "with / without clearance; evaluation",
         f"{ss['with_clearance_us']:.1f} / {ss['without_clearance_us']:.1f} us "
         f"({ss['ratio_with_over_without']:.1f}x); {ss['evaluate_us']:.0f} us"))
    add(("", "danger_index", "vectorised over loop",
         f"{m['danger_index']['speedup_vectorised_over_loop']:.0f}x"))
    add(("", "critical_points", "vectorised over loop",
         f"{m['critical_points']['speedup_vectorised_over_loop']:.0f}x"))
    for size, k in m["critical_points_kernel_vs_numpy"].items():
        add(("", f"critical_points 17 x {size}", "compiled kernel / NumPy reference",
             f"{k['kernel_us']:.1f} us / {k['numpy_us']:.0f} us ({k['speedup']:.0f}x)"))
    rp = results.get("replanning", {"by_scenario": {}})
    for name, e in rp["by_scenario"].items():
        add(("replanning", f"{name} ({e['requests']} requests, {e['solvable_requests']} "
             "solvable)", "in the run", ", ".join(e["in_the_run"]) or "-"))
        for planner in (k for k, v in e.items() if isinstance(v, dict)):
            p = e[planner]
            rate = ("-" if p["success_on_solvable"] is None
                    else f"{100 * p['success_on_solvable']:.0f} %")
            plan = ("-" if p["median_plan_duration_s"] is None
                    else f"{p['median_plan_duration_s']:.1f} s")
            add(("", "", f"  {planner}: OK on solvable / median / max; plan length",
                 f"{rate} / {p['median_s']:.3f} s / {p['max_s']:.3f} s; {plan}"
                 if p["calls"] else "-"))
    fl = results.get("floor")
    if fl:
        add(("floor", "an empty Python system at 1 kHz", "per tick: discrete / unrestricted "
             "update", f"{_us(fl['empty_discrete_update_tick_us'])} / "
             f"{_us(fl['empty_unrestricted_update_tick_us'])}"))
        add(("", "the 3 Python systems' topology, empty", "per tick",
             _us(fl["empty_topology_tick_us"])))
        if "loggers_tick_us" in fl:
            add(("", "the run's loggers at 1 kHz", "per tick", _us(fl["loggers_tick_us"])))
        ev = fl["evaluation"]
        add(("", f"one {ev['scenario']} evaluation", "tight loop: whole / Drake's "
             "SetPositions + M / the kernel call", f"{_us(ev['tight_loop_us'])} / "
             f"{_us(ev['drake_calls_tight_loop_us'])} / {_us(ev['kernel_call_us'])}"))
        ep = fl.get("evaluation_planar")
        if ep:
            add(("", f"one {ep['scenario']} evaluation ({ep['obstacle_spheres']} obstacle "
                 "spheres)", "tight loop: the kernel call", _us(ep["kernel_call_us"])))
    for name, e in results.get("camera", {"by_scenario": {}})["by_scenario"].items():
        add(("camera", f"{name} ({e['frames']} frames)", "per frame median / p99",
             f"{e['median_ms']:.1f} ms / {e['p99_ms']:.1f} ms"))
        add(("", "", "spheres per frame (median); real-time factor",
             f"{e['median_spheres']:.0f}; {e['real_time_factor']:.2f}"))
    head = ("section", "case", "metric", "value")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(3)]
    mach = results["machine"]
    lines = [f"drake-safety bench{' --quick' if results['quick'] else ''}: python "
             f"{mach['python']}, drake {mach['drake']}, {mach['cpus']} cpus, "
             f"{results['elapsed_s']:.0f} s"]
    for r in [head, *rows]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True))
                     + "  " + r[3])
        if r is head:
            lines.append("-" * (sum(widths) + 6 + 10))
    return lines
