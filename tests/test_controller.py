"""MakeSafetyController on its own: no world plant, inputs given on its ports (as a real arm's
station would give them), the arm-status watchdog input as a fault and a controlled stop."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_safety.controller import MakeSafetyController
from drake_safety.core.spheres import SphereSet
from drake_safety.planning.mode_machine import Mode
from drake_safety.scenario import LoadScenario
from drake_safety.systems.safety_planner import FAULT_ARM_STATUS, SafetyPlanner

ARM = "planar_3dof"


def _run(status_ok: float | None, ticks: int = 30):
    """The controller of planar_clear for ``ticks`` control periods, at rest at its initial
    configuration with nobody near (a fresh, empty sphere set), the arm's status fixed to
    ``status_ok`` (None: the port left unconnected)."""
    scenario = LoadScenario("planar_clear")
    controller = MakeSafetyController(scenario)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    q0 = np.asarray(scenario.robot.initial_q, float)
    controller.GetInputPort(f"{ARM}.state_estimated").FixValue(context, np.r_[q0, 0 * q0])
    controller.GetInputPort("people.spheres").FixValue(context, SphereSet.empty(stamp=1.0))
    if status_ok is not None:
        controller.GetInputPort(f"{ARM}.status_ok").FixValue(context, [status_ok])
    simulator.AdvanceTo(ticks * scenario.simulation.control_period)
    status = controller.GetOutputPort("status").Eval(context)
    mode = controller.GetOutputPort("mode").Eval(context)[0]
    torque = controller.GetOutputPort(f"{ARM}.torque").Eval(context)
    desired = controller.GetOutputPort(f"{ARM}.desired_state").Eval(context)
    return mode, status, torque, desired


@pytest.mark.parametrize("status_ok", [1.0, None])
def test_a_fresh_arm_status_runs_the_task(status_ok):
    mode, status, torque, desired = _run(status_ok)
    assert mode == Mode.NOMINAL
    assert SafetyPlanner.status_field(status, "faults") == 0
    assert np.isfinite(torque).all() and np.isfinite(desired).all()


def test_a_tripped_arm_watchdog_is_a_fault_and_a_controlled_stop():
    mode, status, torque, desired = _run(0.0)
    assert mode == Mode.FAULT
    assert int(SafetyPlanner.status_field(status, "fault_kind")) & FAULT_ARM_STATUS
    assert SafetyPlanner.status_field(status, "fault_active") == 1
    assert np.abs(desired[3:]).max() == 0.0  # held at rest: nothing is commanded to move
    assert np.isfinite(torque).all()
