"""The ``replanning`` section: every replan request planned again by each planner."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from drake_safety.bench.common import TRAJOPT_SCENARIOS, _Settings
from drake_safety.diagram import ReplannerOf


def _bench_replanning(settings: _Settings) -> dict:
    """Every replan request of a scenario's run, planned again by every planner with several
    seeds: wall time per call (median, max) and how often each planner answers OK. A request
    counts as solvable if any planner found a path for it with any seed (some requests have
    none: the person is still there), so ``success_on_solvable`` compares the planners."""
    from pydrake.systems.analysis import Simulator

    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.planning.problem import PlanStatus
    from drake_safety.planning.registry import PLANNERS
    from drake_safety.scenario import LoadScenario

    out = {"seeds": settings.replan_seeds, "by_scenario": {}}  # per planner: see below
    for name in settings.replan_scenarios:
        scenario = LoadScenario(name)
        diagram = MakeSafetySimulation(scenario)
        simulator = Simulator(diagram)
        simulator.AdvanceTo(scenario.simulation.duration_s)
        replanner = ReplannerOf(diagram)
        records = replanner.records(replanner.GetMyContextFromRoot(simulator.get_context()))
        # the requests from rest (a shortcut asked while a plan ran starts moving: trajopt
        # plans from rest only)
        records = [r for r in records if r.request.start_time is None]
        danger = replanner.planner.danger
        results = {}  # planner -> [(request index, ok, seconds)]
        for planner_name, planner_class in PLANNERS.items():
            if planner_name == "trajopt" and name not in TRAJOPT_SCENARIOS:
                continue
            planner = planner_class(danger)
            # direct is deterministic; trajopt's seed only reaches its RRT guess
            seeds = {"direct": 1, "trajopt": min(2, settings.replan_seeds)}.get(
                planner_name, settings.replan_seeds)
            for k, record in enumerate(records):
                problem = replanner.problem_for(record.request)
                for seed in range(seeds):
                    started = time.perf_counter()
                    answer = planner.plan(dataclasses.replace(problem, seed=seed))
                    ok = answer.status == PlanStatus.OK
                    results.setdefault(planner_name, []).append(
                        (k, ok, time.perf_counter() - started,
                         answer.trajectory.end_time() - answer.trajectory.start_time()
                         if ok else None))
        solvable = {k for rows in results.values() for k, ok, _, _ in rows if ok}
        entry = {"requests": len(records), "solvable_requests": len(solvable),
                 "in_the_run": [r.answer.status.name.lower() for r in records]}
        for planner_name, rows in results.items():
            times = np.array([t for _, _, t, _ in rows])
            durations = [d for _, ok, _, d in rows if ok]
            on_solvable = [ok for k, ok, _, _ in rows if k in solvable]
            entry[planner_name] = {
                "calls": len(rows), "ok": int(sum(ok for _, ok, _, _ in rows)),
                "success_on_solvable": (float(np.mean(on_solvable)) if on_solvable
                                        else None),
                "median_s": float(np.median(times)) if len(times) else None,
                "max_s": float(times.max()) if len(times) else None,
                "median_plan_duration_s": (float(np.median(durations)) if durations
                                           else None)}
        out["by_scenario"][name] = entry
    return out
