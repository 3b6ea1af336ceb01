"""The ``floor`` section: what the 1 kHz path costs before the safety system computes anything."""

from __future__ import annotations

import time

import numpy as np

from drake_safety.bench.common import PRIMARY, _median_time, _Settings
from drake_safety.diagram import SafetyPlannerOf


def _empty_python_systems_tick_us(kind: str, duration: float) -> float:
    """Wall time per 1 ms tick [us] of a diagram of Python LeafSystems that compute nothing:

    * "discrete": one system whose periodic discrete update reads a 12-vector input and
      writes one entry of its 80-vector state;
    * "unrestricted": the same as an unrestricted update, with an abstract state it sets;
    * "topology": the package's 1 kHz Python topology, empty: a source with an abstract output
      at the context time (HumanBodies) -> a sampler with an unrestricted update, an abstract
      state and an abstract output (SpherePerception) -> a consumer with an unrestricted
      update reading it and a 12-vector, writing a discrete and an abstract state
      (SafetyPlanner)."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantVectorSource

    class Held:
        def __deepcopy__(self, memo):
            return self  # as the package's abstract states

    held = Held()

    def abstract_output(system, calc, *tickets):
        return system.DeclareAbstractOutputPort(
            "out", lambda: AbstractValue.Make(held), calc,
            prerequisites_of_calc={system.time_ticket(), *tickets})

    class Source(LeafSystem):
        def __init__(self):
            super().__init__()
            self.out = abstract_output(self, lambda context, output: output.set_value(held))

    class Sampler(LeafSystem):
        def __init__(self):
            super().__init__()
            self.inp = self.DeclareAbstractInputPort("in", AbstractValue.Make(held))
            self.s = self.DeclareAbstractState(AbstractValue.Make(held))
            self.DeclarePeriodicUnrestrictedUpdateEvent(1e-3, 0.0, self.update)
            self.out = abstract_output(self, self.calc, self.abstract_state_ticket(self.s))

        def update(self, context, state):
            self.inp.Eval(context)
            state.get_mutable_abstract_state(self.s).set_value(Held())

        def calc(self, context, output):
            output.set_value(context.get_abstract_state(self.s).get_value())

    class Consumer(LeafSystem):
        def __init__(self, update_kind, abstract_input):
            super().__init__()
            self.inp = (self.DeclareAbstractInputPort("in", AbstractValue.Make(held))
                        if abstract_input else None)
            self.u = self.DeclareVectorInputPort("u", 12)
            self.x = self.DeclareDiscreteState(80)
            if update_kind == "discrete":
                self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self.discrete)
            else:
                self.s = self.DeclareAbstractState(AbstractValue.Make(held))
                self.DeclarePeriodicUnrestrictedUpdateEvent(1e-3, 0.0, self.unrestricted)

        def discrete(self, context, discrete_state):
            u = self.u.Eval(context)
            discrete_state.get_mutable_vector().get_mutable_value()[0] = u[0]

        def unrestricted(self, context, state):
            if self.inp is not None:
                self.inp.Eval(context)
            u = self.u.Eval(context)
            state.get_mutable_discrete_state(self.x).get_mutable_value()[0] = u[0]
            state.get_mutable_abstract_state(self.s).set_value(Held())

    builder = DiagramBuilder()
    topology = kind == "topology"
    consumer = builder.AddSystem(Consumer("discrete" if kind == "discrete" else "unrestricted",
                                          topology))
    constant = builder.AddSystem(ConstantVectorSource(np.ones(12)))
    builder.Connect(constant.get_output_port(), consumer.u)
    if topology:
        source, sampler = builder.AddSystem(Source()), builder.AddSystem(Sampler())
        builder.Connect(source.out, sampler.inp)
        builder.Connect(sampler.out, consumer.inp)
    return _simulated_tick_us(builder.Build(), duration)


def _simulated_tick_us(diagram, duration: float) -> float:
    """Wall time per 1 ms tick [us] of simulating ``diagram`` for ``duration`` s."""
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram)
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    return (time.perf_counter() - t0) / (duration / 1e-3) * 1e6


def _bench_floor(settings: _Settings) -> dict:
    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.run import LOGGED_PORTS
    from drake_safety.scenario import LoadScenario

    out = {f"empty_{kind}_update_tick_us": _empty_python_systems_tick_us(
        kind, settings.floor_duration) for kind in ("discrete", "unrestricted")}
    out["empty_topology_tick_us"] = _empty_python_systems_tick_us(
        "topology", settings.floor_duration)
    scenario = LoadScenario(PRIMARY)
    station = MakeSafetySimulation(scenario)
    out["loggers_tick_us"] = _loggers_tick_us(
        [station.GetOutputPort(p).size() for p in LOGGED_PORTS], settings.floor_duration)
    context = station.CreateDefaultContext()
    context.SetTime(2.0)  # both people near the arm
    obstacles = station.GetOutputPort("true_spheres").Eval(context)
    evaluation = SafetyPlannerOf(station).evaluation
    q = np.array(scenario.robot.initial_q, float)
    v = np.full(q.shape, 0.3)
    plant, plant_context = evaluation.plant, evaluation._context  # noqa: SLF001

    def drake_calls():
        plant.SetPositions(plant_context, q)
        plant.CalcMassMatrix(plant_context)

    samples = 200 if settings.quick else 2000
    out["evaluation"] = {
        "scenario": PRIMARY, "obstacle_spheres": len(obstacles),
        "tight_loop_us": _median_time(lambda: evaluation.evaluate(q, v, obstacles, 2.0),
                                      samples) * 1e6,
        "drake_calls_tight_loop_us": _median_time(drake_calls, samples) * 1e6,
        "kernel_call_us": _kernel_call_us(evaluation, q, v, obstacles, samples)}
    planar = LoadScenario("planar_clear")
    station = MakeSafetySimulation(planar)
    context = station.CreateDefaultContext()
    context.SetTime(1.5)
    obstacles = station.GetOutputPort("true_spheres").Eval(context)
    evaluation = SafetyPlannerOf(station).evaluation
    q = np.array(planar.robot.initial_q, float)
    out["evaluation_planar"] = {
        "scenario": "planar_clear", "obstacle_spheres": len(obstacles),
        "kernel_call_us": _kernel_call_us(evaluation, q, np.full(q.shape, 0.3), obstacles,
                                          samples)}
    return out


def _loggers_tick_us(widths, duration: float) -> float:
    """Wall time per 1 ms tick [us] of one ``LogVectorOutput`` at 1 kHz per width (constant
    sources of those widths), less the same diagram without the loggers: what logging every
    tick costs (``run.LOGGED_PORTS``)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

    def tick_us(logged: bool) -> float:
        builder = DiagramBuilder()
        for width in widths:
            source = builder.AddSystem(ConstantVectorSource(np.ones(width)))
            if logged:
                LogVectorOutput(source.get_output_port(), builder, 1e-3)
        return _simulated_tick_us(builder.Build(), duration)

    return tick_us(True) - tick_us(False)


def _kernel_call_us(evaluation, q, v, obstacles, samples: int) -> float:
    """The median time [us] of one ``evaluation_kernel.evaluate_state`` call from Python at
    (q, v), as ``DangerEvaluation._fused`` makes it (the mass matrix computed beforehand)."""
    from drake_safety.core import evaluation_kernel

    evaluation.plant.SetPositions(evaluation._context, q)  # noqa: SLF001
    args = evaluation.kernel_arguments(
        q, v, obstacles, evaluation.plant.CalcMassMatrix(evaluation._context))  # noqa: SLF001
    return _median_time(lambda: evaluation_kernel.evaluate_state(*args), samples) * 1e6
