"""The ``safety_tick`` section: the safety systems' work per control tick, timed as the
Simulator calls it (see ``drake_safety.bench``)."""

from __future__ import annotations

import gc
import time

import numpy as np

from drake_safety.bench.common import SAFETY_SYSTEMS, _stats_us
from drake_safety.bench.timing import (
    _evaluation_objects,
    _leaf_systems,
    _python_system_classes,
    _TickTimer,
    _timed_declarations,
)
from drake_safety.diagram import WorldPlant
from drake_safety.planning.task_plan import TaskTrajectory


def _bench_safety_tick(name: str, duration: float) -> dict:
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.run import LOGGED_PORTS
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    dt = scenario.simulation.control_period
    timer = _TickTimer(dt)
    classes = _python_system_classes(MakeSafetySimulation(scenario))  # a probe, discarded
    with _timed_declarations(classes, timer):
        station = MakeSafetySimulation(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    station.set_name("simulation")
    for port in LOGGED_PORTS:  # as SimulateScenario logs them
        if station.HasOutputPort(port):
            LogVectorOutput(station.GetOutputPort(port), builder, dt)
    # The mode, to tell nominal from evasive ticks (a C++ port: adds no Python work).
    mode_logger = LogVectorOutput(station.GetOutputPort("mode"), builder, dt)
    diagram = builder.Build()
    leaves = {system.get_name(): system for system in _leaf_systems(station)}
    present = [s for s in SAFETY_SYSTEMS if s in leaves]
    counted = {}
    for s in present:
        objs = _evaluation_objects(leaves[s])
        counted[s] = sum(timer.count_evaluations(s, o) for o in objs)

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    gc.collect()
    timer.active = True
    t0 = time.perf_counter()
    try:
        simulator.AdvanceTo(duration)
    finally:
        timer.active = False
    wall = time.perf_counter() - t0

    station_context = station.GetMyContextFromRoot(context)
    obstacle_spheres = len(station.GetOutputPort("true_spheres").Eval(station_context)) \
        if station.HasOutputPort("true_spheres") else None
    modes = {}
    if mode_logger is not None:
        log = mode_logger.FindLog(context)
        for t, m in zip(log.sample_times(), log.data()[0], strict=True):
            modes[int(round(t / dt))] = int(round(m))

    timed = [s for s in present if timer.time.get(s)]
    method = "simulator_hooks"
    ticks = sorted({k for s in timed for k in timer.time[s]})
    if ticks:
        ticks = ticks[:-1]  # the last tick's planner update is after AdvanceTo's end
    if not timed or not ticks:
        return _fallback_safety_tick(scenario, duration, station, wall)
    per_tick = np.array([sum(timer.time[s].get(k, 0.0) for s in timed) for k in ticks])
    # Tick k's work follows the mode its update leaves (logged at k + 1).
    mode_after = np.array([modes.get(k + 1, modes.get(k, -1)) for k in ticks])
    nominal = mode_after == 0
    evasive = np.isin(mode_after, (1, 2))
    fault = mode_after == 3

    def per_system(table, how):
        return {s: float(how([table[s].get(k, 0) for k in ticks])) for s in present}

    out = {"scenario": name, "obstacle_spheres": obstacle_spheres,
           "robot_spheres": _robot_sphere_count(scenario),
           "joints": len(scenario.robot.initial_q), "simulated_s": float(duration),
           "control_period_s": dt, "method": method, "systems_timed": timed}
    out.update(_stats_us(per_tick))
    out["fraction_of_tick"] = out["median_us"] * 1e-6 / dt
    cpu_tick = np.array([sum(timer.cpu[s].get(k, 0.0) for s in timed) for k in ticks])
    out["cpu"] = _stats_us(cpu_tick)
    out["nominal"] = _stats_us(per_tick[nominal])
    out["evasive"] = _stats_us(per_tick[evasive])
    if fault.any():
        out["fault"] = _stats_us(per_tick[fault])
    out["median_us_by_system"] = {
        s: float(np.median([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in timed}
    for phase, mask in (("nominal", nominal), ("evasive", evasive)):
        if mask.any():
            sel = [k for k, m in zip(ticks, mask, strict=True) if m]
            out[phase]["median_us_by_system"] = {
                s: float(np.median([timer.time[s].get(k, 0.0) for k in sel]) * 1e6)
                for s in timed}
            out[phase]["evaluations_per_tick"] = {
                s: float(np.mean([timer.evals[s].get(k, 0) for k in sel]))
                for s in present if counted.get(s)}
    out["evaluations_per_tick"] = per_system(timer.evals, np.mean) if any(counted.values()) \
        else {}
    out["evaluate_mean_us"] = {
        s: float(np.sum([timer.eval_time[s][k] for k in ticks])
                 / max(sum(timer.evals[s][k] for k in ticks), 1) * 1e6)
        for s in present if counted.get(s)}
    others = sorted(set(timer.time) - set(SAFETY_SYSTEMS))
    out["other_python_systems_median_us"] = {
        s: float(np.median([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in others}
    out["other_python_systems_mean_us"] = {
        s: float(np.mean([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in others}
    out["timed_run_real_time_factor"] = duration / wall
    return out


def _robot_sphere_count(scenario):
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres

    try:
        return LoadRobotSpheres(scenario.robot.spheres_url).num_spheres
    except (OSError, ValueError):
        return None


def _fallback_safety_tick(scenario, duration, station, wall) -> dict:
    """No Python callbacks to hook (the systems moved to C++ or were renamed): time the three
    evaluations per tick directly at states along the nominal trajectory, against the
    diagram's true spheres at each time."""
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres
    from drake_safety.danger_evaluation import DangerEvaluation
    from drake_safety.world import ArmInstance

    plant = WorldPlant(station)
    arm = ArmInstance(plant, scenario.robot)
    evaluation = DangerEvaluation(plant, LoadRobotSpheres(scenario.robot.spheres_url),
                                  scenario.safety.danger_params(),
                                  scenario.safety.effective_mass_cap_kg, model_instance=arm)
    traj = TaskTrajectory(scenario.task.times, scenario.task.waypoints)
    dtraj = traj.derivative(1)
    ctx = station.CreateDefaultContext()
    port = station.GetOutputPort("true_spheres")
    dt = scenario.simulation.control_period
    times = []
    for t in np.linspace(0.0, duration, 200):
        ctx.SetTime(t)
        obstacles = port.Eval(ctx)
        q, v = traj.value(t).ravel(), dtraj.value(t).ravel()
        t0 = time.perf_counter()
        evaluation.evaluate(q, v, obstacles, t)
        evaluation.evaluate(q + v * dt, v, obstacles, t)
        evaluation.evaluate(q, v, obstacles, t, with_mass_matrix=True)
        times.append(time.perf_counter() - t0)
    out = {"scenario": scenario.name, "obstacle_spheres": len(port.Eval(ctx)),
           "robot_spheres": evaluation.spheres.num_spheres,
           "joints": len(scenario.robot.initial_q), "simulated_s": float(duration),
           "control_period_s": dt, "method": "direct_fallback (no hookable callbacks)",
           "systems_timed": []}
    out.update(_stats_us(times))
    out["fraction_of_tick"] = out["median_us"] * 1e-6 / dt
    out["timed_run_real_time_factor"] = duration / wall
    return out
