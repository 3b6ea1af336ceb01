"""The loop through LCM (issue 16), in one process over one ``DrakeLcm("memq://")``: no
network traffic. The simulated station behind the scenario's channels and the controller
against the hardware station give the direct wiring's outcome; the controller commands the
same for the same inputs; a status that stops or freezes, or a malformed message, is a fault
and a controlled stop; a first status that never comes is a clear error."""

from __future__ import annotations

import drake
import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem

from drake_safety.controller import MakeControllerModels, MakeSafetyController
from drake_safety.core.spheres import SphereSet
from drake_safety.diagram import ConnectByPortName
from drake_safety.hardware.processes import NoArmStatusError, RunController
from drake_safety.hardware.sphere_messages import EncodeSpheres
from drake_safety.hardware.stations import InitializeWithFirstStatus, MakeHardwareStation
from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario
from drake_safety.systems.safety_planner import FAULT_ARM_STATUS, SafetyPlanner


def test_crs_fig7_through_lcm_has_the_direct_outcome(runs):
    """Same evasion, no contact, the goal reached, the minimum distance within 1 cm; the
    goal within 0.1 s (the messages' delay: one to two control periods each way)."""
    direct = runs("crs_fig7").summary
    through = SimulateScenario(LoadScenario("crs_fig7"), lcm=DrakeLcm("memq://")).summary
    assert not through["collision"] and through["harmless"]
    assert through["goal_reached"] and through["faults"] == 0
    assert through["evasive_onsets"] == direct["evasive_onsets"] == 1
    assert through["min_distance_m"] == pytest.approx(direct["min_distance_m"], abs=0.01)
    assert through["time_to_goal_s"] == pytest.approx(direct["time_to_goal_s"], abs=0.1)


def _status(q, v, utime, n=None):
    n = len(q) if n is None else n
    msg = drake.lcmt_iiwa_status()
    msg.utime = int(utime)
    msg.num_joints = n
    zeros = [0.0] * n
    msg.joint_position_measured = list(q)[:n] + [0.0] * max(0, n - len(q))
    msg.joint_velocity_estimated = list(v)[:n] + [0.0] * max(0, n - len(v))
    for name in ("joint_position_commanded", "joint_position_ipo", "joint_torque_measured",
                 "joint_torque_commanded", "joint_torque_external"):
        setattr(msg, name, zeros)
    return msg


class _Controller:
    """The controller against the hardware station of planar_pass (hardware channels), the
    arm's status and the spheres published by the test itself."""

    def __init__(self, *overrides):
        self.scenario = LoadScenario("planar_pass", overrides=list(overrides))
        self.hw = self.scenario.hardware
        self.lcm = DrakeLcm("memq://")
        builder = DiagramBuilder()
        interface = builder.AddNamedSystem("lcm", LcmInterfaceSystem(self.lcm))
        self.station = builder.AddSystem(MakeHardwareStation(self.scenario, interface))
        self.controller = builder.AddSystem(MakeSafetyController(self.scenario))
        ConnectByPortName(builder, station=self.station, controller=self.controller)
        # the commands as the arm would receive them (an LcmSubscriberSystem in the diagram:
        # a raw DrakeLcm.Subscribe callback run inside AdvanceTo crashes newer pydrake)
        self.monitor = builder.AddSystem(LcmSubscriberSystem.Make(
            self.hw.command_channel, drake.lcmt_iiwa_command, interface))
        self.simulator = Simulator(builder.Build())
        self.commands = []
        self.q = np.asarray(self.scenario.robot.initial_q, float)
        self.spheres = SphereSet(np.array([[2.0, 0.0, 0.5]]), np.array([0.2]),
                                 np.zeros((1, 3)), np.array([0]))

    def publish(self, t, status=True, spheres=True, utime=None, **kw):
        if status:
            msg = _status(self.q, 0 * self.q, t * 1e6 if utime is None else utime, **kw)
            self.lcm.Publish(self.hw.status_channel, msg.encode())
        if spheres:
            s = self.spheres
            stamped = SphereSet(s.p_WC, s.radii, s.v_WC, s.obstacle_ids, stamp=t)
            self.lcm.Publish(self.hw.spheres_channel, EncodeSpheres(stamped).encode())
        self.lcm.HandleSubscriptions(0)

    def start(self):
        self.publish(0.0)
        InitializeWithFirstStatus(self.simulator)

    def step_to(self, t, **kw):
        self.publish(t, **kw)
        self.simulator.AdvanceTo(t)
        self.lcm.HandleSubscriptions(0)  # the command published at the end of this step
        msg = self.monitor.get_output_port().Eval(
            self.monitor.GetMyContextFromRoot(self.simulator.get_context()))
        if msg.num_joints and (not self.commands or msg.utime != self.commands[-1].utime):
            self.commands.append(msg)

    def out(self, name):
        return self.controller.GetOutputPort(name).Eval(
            self.controller.GetMyContextFromRoot(self.simulator.get_context()))


def test_the_command_for_given_inputs_is_the_direct_controllers():
    """The same state and spheres, given on the controller's ports directly and sent over
    LCM: every command message (stamped with the controller's time) carries the direct
    controller's desired position and feedforward torque at that time (the spheres travel as
    float32: to 1e-6), the first one included: no default command before the status."""
    loop = _Controller()
    loop.q = np.array([0.3, -0.4, 0.5])
    loop.spheres = SphereSet(np.array([[0.9, 0.1, 0.4], [1.0, -0.2, 0.6]]),
                             np.array([0.15, 0.1]), np.array([[-0.5, 0, 0], [0, 0.2, 0]]),
                             np.array([0, 0]))
    loop.start()
    dt = loop.scenario.simulation.control_period
    for k in range(1, 7):
        loop.step_to(k * dt)

    direct = MakeSafetyController(loop.scenario, MakeControllerModels(loop.scenario))
    simulator = Simulator(direct)
    context = simulator.get_mutable_context()
    direct.GetInputPort("planar_3dof.state_estimated").FixValue(context, np.r_[loop.q, 0, 0, 0])
    s = loop.spheres
    direct.GetInputPort("people.spheres").FixValue(
        context, SphereSet(s.p_WC, s.radii, s.v_WC, s.obstacle_ids, stamp=0.0))
    simulator.Initialize()
    expected = {}
    for k in range(7):
        simulator.AdvanceTo(k * dt)
        expected[k * 1000] = (
            direct.GetOutputPort("planar_3dof.desired_state").Eval(context)[:3].copy(),
            direct.GetOutputPort("planar_3dof.feedforward_torque").Eval(context).copy())
    assert len(loop.commands) >= 5
    for sent in loop.commands:
        q_d, tau = expected[sent.utime]
        assert sent.num_joints == 3 and sent.num_torques == 3
        np.testing.assert_allclose(sent.joint_position, q_d, atol=1e-6)
        np.testing.assert_allclose(sent.joint_torque, tau, rtol=1e-6, atol=1e-6)
    assert np.abs(loop.commands[0].joint_position - loop.q).max() < 1e-3  # from where it is
    assert np.abs(tau).max() > 1.0  # gravity: a real torque, not zeros on both sides


@pytest.mark.parametrize("fault", ["stops", "freezes"])
def test_a_status_that_stops_or_freezes_stops_the_arm_within_the_watchdog_bound(fault):
    loop = _Controller()
    loop.start()
    dt = loop.scenario.simulation.control_period
    t_fault = 0.05
    k = 1
    while k * dt < t_fault:
        loop.step_to(k * dt)
        k += 1
    assert loop.out("mode")[0] == Mode.NOMINAL
    bound = loop.hw.status_max_age_s + 2 * dt  # the age, then the watchdog's and planner's tick
    while k * dt < t_fault + bound - 1e-9:
        if fault == "stops":
            loop.step_to(k * dt, status=False)
        else:
            loop.step_to(k * dt, utime=(t_fault - dt) * 1e6)  # the same message, again
        k += 1
    loop.step_to(k * dt, status=False)
    assert loop.out("mode")[0] == Mode.FAULT
    status = loop.out("status")
    assert int(SafetyPlanner.status_field(status, "fault_kind")) & FAULT_ARM_STATUS
    desired = loop.out("planar_3dof.desired_state")
    assert np.isfinite(desired).all() and np.isfinite(loop.out("planar_3dof.torque")).all()


def test_a_wrong_size_status_is_a_fault_not_a_crash():
    loop = _Controller()
    loop.start()
    dt = loop.scenario.simulation.control_period
    for k in range(1, 5):
        loop.step_to(k * dt)
    for k in range(5, 10):
        loop.step_to(k * dt, n=7)  # a 7-joint status for a 3-joint arm
    assert loop.out("mode")[0] == Mode.FAULT
    assert int(SafetyPlanner.status_field(loop.out("status"), "fault_kind")) & FAULT_ARM_STATUS


def test_malformed_spheres_are_a_fault_not_a_crash():
    loop = _Controller()
    loop.start()
    dt = loop.scenario.simulation.control_period
    for k in range(1, 5):
        loop.step_to(k * dt)
    stale = loop.scenario.perception.stale_timeout_s
    k = 5
    while k * dt < 4 * dt + stale + 3 * dt:
        loop.lcm.Publish(loop.hw.spheres_channel, b"not a point cloud")
        loop.step_to(k * dt, spheres=False)
        k += 1
    assert loop.out("mode")[0] == Mode.FAULT
    fault = loop.station.GetOutputPort("people.spheres_fault").Eval(
        loop.station.GetMyContextFromRoot(loop.simulator.get_context()))
    assert fault[0] == 1.0


def test_no_first_status_is_a_clear_error_not_a_hang():
    scenario = LoadScenario("planar_pass", overrides=["hardware.first_message_timeout_s=0.2"])
    with pytest.raises(NoArmStatusError, match="no lcmt_iiwa_status on channel 'ARM_STATUS' "
                                               "after 0.2 s"):
        RunController(scenario, "memq://", duration=0.01, out=lambda line: None)


def test_undecodable_bytes_on_the_status_channel_are_a_fault_not_a_crash():
    loop = _Controller()
    loop.start()
    dt = loop.scenario.simulation.control_period
    for k in range(1, 4):
        loop.step_to(k * dt)
    for k in range(4, 12):
        loop.lcm.Publish(loop.hw.status_channel, b"\x00garbage")
        loop.step_to(k * dt, status=False)
    assert loop.out("mode")[0] == Mode.FAULT
    assert int(SafetyPlanner.status_field(loop.out("status"), "fault_kind")) & FAULT_ARM_STATUS
