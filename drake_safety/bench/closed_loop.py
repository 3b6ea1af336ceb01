"""The ``closed_loop`` section: ``SimulateScenario`` against a bare Drake loop."""

from __future__ import annotations

import gc
import time

import numpy as np

from drake_safety.planning.task_plan import TaskTrajectory


def _pid_gains(station, scenario):
    from drake_safety.diagram import AutoPidGains, ControllerOf, ControllerPlant

    pid = ControllerOf(station).GetSubsystemByName("pid")
    if hasattr(pid, "get_Kp_vector"):
        return pid.get_Kp_vector(), pid.get_Ki_vector(), pid.get_Kd_vector()

    return AutoPidGains(ControllerPlant(station), scenario)


def _bare_loop(scenario, gains, duration: float) -> tuple[float, str]:
    """Wall time of AdvanceTo(duration) of the bare Drake loop, and what it holds."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.controllers import InverseDynamics, PidController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, LogVectorOutput, TrajectorySource

    from drake_safety.world import AddWorld

    dt = scenario.simulation.control_period
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, scenario.simulation.time_step)
    arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                   scenario.robot.model_name)
    plant.Finalize()
    plant.SetDefaultPositions(arm, np.asarray(scenario.robot.initial_q, float))
    n = plant.num_velocities(arm)
    kp, ki, kd = gains
    pid = builder.AddSystem(PidController(kp, ki, kd))
    task = TaskTrajectory(scenario.task.times, scenario.task.waypoints)
    source = builder.AddSystem(TrajectorySource(task, 1, True))
    state = plant.get_state_output_port(arm)
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), pid.get_input_port_desired_state())
    parts = "discrete MultibodyPlant+SceneGraph (world), PidController, TrajectorySource"
    control = pid.get_output_port_control()
    if scenario.controller.gravity_compensation:
        gravity = builder.AddSystem(InverseDynamics(
            plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        adder = builder.AddSystem(Adder(2, n))
        builder.Connect(state, gravity.get_input_port_estimated_state())
        builder.Connect(control, adder.get_input_port(0))
        builder.Connect(gravity.get_output_port_generalized_force(), adder.get_input_port(1))
        control = adder.get_output_port()
        parts += ", gravity compensation (InverseDynamics)"
    builder.Connect(control, plant.get_actuation_input_port(arm))
    LogVectorOutput(state, builder, dt)
    LogVectorOutput(control, builder, dt)
    parts += ", 2 loggers"
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - t0, parts


def _bench_closed_loop(name: str, duration: float, pairs: int) -> dict:
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    walls, bares, calls = [], [], []
    gains = parts = None
    for _ in range(pairs):  # back to back: a slow phase of the machine hits both
        gc.collect()
        t0 = time.perf_counter()
        result = SimulateScenario(scenario, duration=duration)
        calls.append(time.perf_counter() - t0)
        walls.append(float(result.summary["wall_time_s"]))
        if gains is None:
            gains = _pid_gains(result.diagram, scenario)
        bare, parts = _bare_loop(scenario, gains, duration)
        bares.append(bare)
    ratios = [w / b for w, b in zip(walls, bares, strict=True)]
    wall, bare = float(np.median(walls)), float(np.median(bares))
    return {"scenario": name, "simulated_s": float(duration), "pairs": pairs,
            "wall_s": wall, "bare_wall_s": bare,
            "wall_ratio_to_bare_loop": float(np.median(ratios)),
            "wall_ratios": ratios, "ratio_of_fastest": min(walls) / min(bares),
            "real_time_factor": duration / wall, "bare_real_time_factor": duration / bare,
            "simulate_scenario_call_s": float(np.median(calls)), "bare_loop": parts}
