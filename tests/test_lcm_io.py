"""drake_safety/hardware: the LCM messages and systems between station and controller.

Every LCM test uses one in-process ``DrakeLcm("memq://")`` (no network traffic); diagrams
dispatch its messages with an ``LcmInterfaceSystem``.
"""

from __future__ import annotations

import re
import struct

import drake
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F

from drake_safety.core.spheres import SphereSet
from drake_safety.hardware.lcm_systems import (
    AddArmLcmController,
    AddArmLcmStation,
    AddDepthImageLcmController,
    AddDepthImageLcmStation,
    ArmStatusWatchdog,
    LcmToSpheres,
    SpheresToLcm,
)
from drake_safety.hardware.sphere_messages import (
    DecodeSpheres,
    EncodeSpheres,
    SphereMessageError,
)
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP

#: The documented layout (sphere_messages.py), written out here independently of the code.
LAYOUT = [("x", 7, 0), ("y", 7, 4), ("z", 7, 8), ("radius", 7, 12), ("vx", 7, 16),
          ("vy", 7, 20), ("vz", 7, 24), ("obstacle_id", 5, 28), ("region", 5, 32)]


def _spheres(stamp=1.234567) -> SphereSet:
    rng = np.random.default_rng(7)
    return SphereSet(rng.uniform(-2, 2, (5, 3)), [0.1, 0.2, 0.05, 0.0, 0.3],
                     rng.uniform(-1, 1, (5, 3)), [3, 3, 8, 8, 1], stamp,
                     regions=[0, 4, -1, 11, 9])


def _assert_same_as_float32(got: SphereSet, want: SphereSet):
    for name in ("p_WC", "radii", "v_WC"):
        np.testing.assert_array_equal(getattr(got, name),
                                      getattr(want, name).astype(np.float32).astype(float))
    np.testing.assert_array_equal(got.obstacle_ids, want.obstacle_ids)
    np.testing.assert_array_equal(got.regions, want.regions)
    assert got.stamp == want.stamp
    assert got.problems() == []


def _eval(port, root_context):
    return port.Eval(port.get_system().GetMyContextFromRoot(root_context))


# --- messages -----------------------------------------------------------------------------


def test_encode_writes_the_documented_layout():
    msg = EncodeSpheres(_spheres())
    assert [(f.name, f.datatype, f.byte_offset, f.count) for f in msg.fields] == \
        [(n, t, o, 1) for n, t, o in LAYOUT]
    assert (msg.num_fields, msg.width, msg.height, msg.point_step, msg.row_step) == \
        (9, 5, 1, 36, 180)
    assert (msg.data_size, len(msg.data), msg.frame_name, msg.utime) == \
        (180, 180, "world", 1234567)
    assert msg.flags == drake.lcmt_point_cloud.IS_STRICTLY_FINITE
    # sphere 1, by hand: little-endian float32 x 7 then int32 x 2
    x, y, z, r, vx, vy, vz, oid, region = struct.unpack_from("<7f2i", bytes(msg.data), 36)
    s = _spheres()
    assert (x, y, z) == tuple(np.float32(s.p_WC[1]).astype(float))
    assert (r, vx, vy, vz) == (np.float32(0.2), *np.float32(s.v_WC[1]))
    assert (oid, region) == (3, 4)


def test_round_trip_through_bytes():
    s = _spheres()
    msg = drake.lcmt_point_cloud.decode(EncodeSpheres(s).encode())
    _assert_same_as_float32(DecodeSpheres(msg), s)


def test_decode_of_a_hand_made_message():
    msg = drake.lcmt_point_cloud()
    msg.utime, msg.frame_name, msg.width, msg.height = -2500, "world", 2, 1
    msg.point_step, msg.row_step = 36, 72
    for name, kind, offset in LAYOUT:
        f = drake.lcmt_point_cloud_field()
        f.name, f.datatype, f.byte_offset, f.count = name, kind, offset, 1
        msg.fields.append(f)
    msg.num_fields = 9
    msg.data = (struct.pack("<7f2i", 1.5, -2.0, 0.25, 0.125, 1.0, 0.0, -3.0, 42, -1)
                + struct.pack("<7f2i", 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 7, 10))
    msg.data_size = 72
    s = DecodeSpheres(msg)
    np.testing.assert_array_equal(s.p_WC, [[1.5, -2.0, 0.25], [0.0, 0.5, 1.0]])
    np.testing.assert_array_equal(s.radii, [0.125, 0.0])
    np.testing.assert_array_equal(s.v_WC, [[1.0, 0.0, -3.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(s.obstacle_ids, [42, 7])
    np.testing.assert_array_equal(s.regions, [-1, 10])
    assert s.stamp == -0.0025


def test_empty_and_no_sample_sets_round_trip():
    empty = DecodeSpheres(EncodeSpheres(SphereSet.empty(3.0)))
    assert len(empty) == 0 and empty.stamp == 3.0 and empty.problems() == []
    msg = EncodeSpheres(SphereSet.empty(NO_SAMPLE_STAMP))
    assert msg.utime == -10**15
    assert DecodeSpheres(msg).stamp == NO_SAMPLE_STAMP


def test_utime_argument_restamps():
    assert DecodeSpheres(EncodeSpheres(_spheres(), utime=2_000_001)).stamp == 2.000001
    with pytest.raises(SphereMessageError, match="utime"):
        EncodeSpheres(_spheres(), utime=1.5)


def test_ids_outside_int32_are_refused():
    s = SphereSet(np.zeros((1, 3)), [0.1], np.zeros((1, 3)), [2**31], 0.0)
    with pytest.raises(SphereMessageError, match="obstacle_ids must fit in int32"):
        EncodeSpheres(s)


def _field(msg, index):
    return msg.fields[index]


def _set_float(msg, sphere, field_index, value):
    data = bytearray(msg.data)
    struct.pack_into("<f", data, 36 * sphere + 4 * field_index, value)
    msg.data = bytes(data)


def _set_int(msg, sphere, field_index, value):
    data = bytearray(msg.data)
    struct.pack_into("<i", data, 36 * sphere + 4 * field_index, value)
    msg.data = bytes(data)


def _drop_last_field(m):
    m.fields = m.fields[:-1]
    m.num_fields = 8


def _truncate(m):
    m.data = m.data[:-4]
    m.data_size = len(m.data)


MALFORMED = {
    "field name": (lambda m: setattr(_field(m, 3), "name", "r"), "field 3 is ('r'"),
    "field type": (lambda m: setattr(_field(m, 0), "datatype", 8), "field 0 is ('x', FLOAT64"),
    "field offset": (lambda m: setattr(_field(m, 8), "byte_offset", 30), "field 8"),
    "field count": (lambda m: setattr(_field(m, 4), "count", 3), "count 3"),
    "missing field": (_drop_last_field, "8 fields"),
    "num_fields": (lambda m: setattr(m, "num_fields", 10), "num_fields is 10"),
    "truncated data": (_truncate, "data has 176 bytes, expected width * point_step"),
    "data_size": (lambda m: setattr(m, "data_size", 100), "data_size is 100"),
    "width": (lambda m: setattr(m, "width", 6), "data has 180 bytes"),
    "point_step": (lambda m: setattr(m, "point_step", 32), "point_step is 32"),
    "row_step": (lambda m: setattr(m, "row_step", 1), "row_step is 1"),
    "height": (lambda m: setattr(m, "height", 2), "height is 2"),
    "frame": (lambda m: setattr(m, "frame_name", "camera"), "frame_name is 'camera'"),
    "big endian": (lambda m: setattr(m, "flags", drake.lcmt_point_cloud.IS_BIGENDIAN),
                   "IS_BIGENDIAN"),
    "NaN centre": (lambda m: _set_float(m, 2, 1, float("nan")),
                   "y is NaN or inf at sphere(s) [2]"),
    "inf velocity": (lambda m: _set_float(m, 4, 6, float("inf")),
                     "vz is NaN or inf at sphere(s) [4]"),
    "NaN radius": (lambda m: _set_float(m, 0, 3, float("nan")), "radius is NaN"),
    "negative radius": (lambda m: _set_float(m, 1, 3, -0.1),
                        "radius is negative at sphere(s) [1]"),
    "region code": (lambda m: _set_int(m, 3, 8, 12),
                    "region is no body-region code in [-1, 11] at sphere(s) [3]"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_decode_refuses_malformed_messages(case):
    mutate, reason = MALFORMED[case]
    msg = drake.lcmt_point_cloud.decode(EncodeSpheres(_spheres()).encode())
    DecodeSpheres(msg)  # well-formed before the change
    mutate(msg)
    with pytest.raises(SphereMessageError, match=re.escape(reason)):
        DecodeSpheres(msg)


def test_an_invalid_set_is_sent_and_refused():
    nan = np.full((2, 3), np.nan)
    s = SphereSet(nan, [0.1, 0.1], nan, [1, 2], 0.5, validate=False)
    msg = EncodeSpheres(s)
    assert not msg.flags & drake.lcmt_point_cloud.IS_STRICTLY_FINITE
    with pytest.raises(SphereMessageError, match="x is NaN"):
        DecodeSpheres(msg)


def test_sphere_message_error_is_a_value_error():
    assert issubclass(SphereMessageError, ValueError)
    with pytest.raises(SphereMessageError, match="lcmt_point_cloud"):
        DecodeSpheres(drake.lcmt_iiwa_status())


# --- sphere systems -----------------------------------------------------------------------


def _sphere_link(spheres: SphereSet, period=0.01):
    """Station (source -> SpheresToLcm -> publisher) and controller (subscriber ->
    LcmToSpheres) in one diagram over one memq LCM."""
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(lcm))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(spheres)))
    to_lcm = builder.AddSystem(SpheresToLcm())
    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        "SPHERES", drake.lcmt_point_cloud, bus, publish_period=period))
    builder.Connect(source.get_output_port(), to_lcm.GetInputPort("spheres"))
    builder.Connect(to_lcm.GetOutputPort("message"), publisher.get_input_port())
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make("SPHERES", drake.lcmt_point_cloud,
                                                            bus))
    from_lcm = builder.AddSystem(LcmToSpheres())
    builder.Connect(subscriber.get_output_port(), from_lcm.GetInputPort("message"))
    return lcm, builder.Build(), from_lcm


def test_spheres_round_trip_through_lcm_systems():
    s = _spheres(stamp=0.004)
    lcm, diagram, from_lcm = _sphere_link(s)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    before = _eval(from_lcm.GetOutputPort("spheres"), context)
    assert len(before) == 0 and before.stamp == NO_SAMPLE_STAMP
    assert _eval(from_lcm.GetOutputPort("fault"), context)[0] == 0
    simulator.AdvanceTo(0.025)
    _assert_same_as_float32(_eval(from_lcm.GetOutputPort("spheres"), context), s)
    assert _eval(from_lcm.GetOutputPort("fault"), context)[0] == 0
    assert _eval(from_lcm.GetOutputPort("error"), context) == ""


def test_lcm_to_spheres_before_any_message_is_stale_not_a_fault():
    system = LcmToSpheres()
    context = system.CreateDefaultContext()
    system.GetInputPort("message").FixValue(context, drake.lcmt_point_cloud())  # a default
    out = system.GetOutputPort("spheres").Eval(context)
    assert len(out) == 0 and out.stamp == NO_SAMPLE_STAMP and out.problems() == []
    assert system.GetOutputPort("fault").Eval(context)[0] == 0
    assert system.error_message(context) == ""


@pytest.mark.parametrize("case", ["field name", "truncated data", "NaN centre",
                                  "negative radius", "width"])
def test_lcm_to_spheres_turns_malformed_messages_into_a_stale_set_and_a_fault(case):
    mutate, reason = MALFORMED[case]
    msg = EncodeSpheres(_spheres(stamp=2.0))
    mutate(msg)
    system = LcmToSpheres()
    context = system.CreateDefaultContext()
    context.SetTime(2.0)
    system.GetInputPort("message").FixValue(context, msg)
    out = system.GetOutputPort("spheres").Eval(context)  # no exception
    assert len(out) == 0
    assert out.stamp == NO_SAMPLE_STAMP  # stale: the safety planner stops on it
    assert context.get_time() - out.stamp > 1e8
    assert system.GetOutputPort("fault").Eval(context)[0] == 1
    assert reason in system.GetOutputPort("error").Eval(context)
    assert system.error_message(context) == system.GetOutputPort("error").Eval(context)

    # a good message afterwards clears the fault
    system.GetInputPort("message").FixValue(context, EncodeSpheres(_spheres(stamp=2.0)))
    assert len(system.GetOutputPort("spheres").Eval(context)) == 5
    assert system.GetOutputPort("fault").Eval(context)[0] == 0
    assert system.error_message(context) == ""


def test_malformed_bytes_on_the_channel_give_a_fault_in_a_simulation():
    lcm, diagram, from_lcm = _sphere_link(_spheres(stamp=0.0), period=1.0)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(0.01)
    assert _eval(from_lcm.GetOutputPort("fault"), context)[0] == 0
    bad = EncodeSpheres(_spheres(stamp=0.01))
    _set_float(bad, 0, 0, float("nan"))
    lcm.Publish("SPHERES", bad.encode())
    simulator.AdvanceTo(0.02)
    out = _eval(from_lcm.GetOutputPort("spheres"), context)
    assert len(out) == 0 and out.stamp == NO_SAMPLE_STAMP
    assert _eval(from_lcm.GetOutputPort("fault"), context)[0] == 1
    assert "x is NaN" in _eval(from_lcm.GetOutputPort("error"), context)


# --- arm status and command ---------------------------------------------------------------

N = 6  # not the iiwa's 7: nothing may assume it
Q = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
V = np.array([1.0, 2.0, -3.0, 4.0, -5.0, 6.0])
TAU_MEASURED = np.array([0.5, 0.25, 0.0, -1.0, 2.0, 3.5])
Q_DESIRED = np.array([1.0, 1.1, 1.2, 1.3, 1.4, 1.5])
TAU_DESIRED = np.array([-2.0, -1.0, 0.0, 1.0, 2.0, 3.0])


def _arm_link(control_mode="position_and_torque", watchdog=None):
    """Station and controller halves of a 6-joint arm in one diagram over one memq LCM;
    the station's measured state and the controller's desired state are constants."""
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(lcm))
    station = AddArmLcmStation(builder, bus, N, command_channel="CMD", status_channel="STATUS",
                               status_period=0.005, control_mode=control_mode)
    controller = AddArmLcmController(builder, bus, N, status_channel="STATUS",
                                     command_channel="CMD", control_period=0.001,
                                     control_mode=control_mode)

    def const(value, port):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(), port)

    const(Q, station["position_measured"])
    const(V, station["velocity_estimated"])
    const(TAU_MEASURED, station["torque_measured"])
    if "desired_state" in controller:
        const(np.concatenate([Q_DESIRED, np.full(N, 99.0)]), controller["desired_state"])
    if "torque" in controller:
        const(TAU_DESIRED, controller["torque"])
    if watchdog is not None:
        builder.AddSystem(watchdog)
        builder.Connect(controller["status_message"], watchdog.GetInputPort("status"))
    return lcm, builder.Build(), station, controller


def test_arm_status_and_command_round_trip_for_six_joints():
    watchdog = ArmStatusWatchdog(N, period=0.001, max_age_s=0.012, first_message_timeout_s=0.1,
                                 channel="STATUS")
    lcm, diagram, station, controller = _arm_link(watchdog=watchdog)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    # before any status: zeros; before any command: the station holds the measured position
    np.testing.assert_array_equal(_eval(controller["state_estimated"], context), np.zeros(2 * N))
    np.testing.assert_array_equal(_eval(station["position_commanded"], context), Q)
    np.testing.assert_array_equal(_eval(station["torque_commanded"], context), np.zeros(N))
    simulator.AdvanceTo(0.0205)
    np.testing.assert_array_equal(_eval(controller["state_estimated"], context),
                                  np.concatenate([Q, V]))
    np.testing.assert_array_equal(_eval(controller["torque_measured"], context), TAU_MEASURED)
    assert _eval(controller["time_measured"], context)[0] == pytest.approx(0.02)
    # the command's position is q_d (v_d dropped), its torque the torque input
    np.testing.assert_array_equal(_eval(station["position_commanded"], context), Q_DESIRED)
    np.testing.assert_array_equal(_eval(station["torque_commanded"], context), TAU_DESIRED)
    status = _eval(controller["status_message"], context)
    assert status.num_joints == N and status.utime == 20000
    np.testing.assert_array_equal(status.joint_position_commanded, Q_DESIRED)
    np.testing.assert_array_equal(status.joint_torque_commanded, TAU_DESIRED)
    assert _eval(watchdog.GetOutputPort("ok"), context)[0] == 1
    assert watchdog.problems(watchdog.GetMyContextFromRoot(context)) == []


@pytest.mark.parametrize("mode", ["position_only", "torque_only"])
def test_arm_control_modes(mode):
    lcm, diagram, station, controller = _arm_link(control_mode=mode)
    assert ("desired_state" in controller) == (mode == "position_only")
    assert ("torque" in controller) == (mode == "torque_only")
    assert ("position_commanded" in station) == (mode == "position_only")
    assert ("torque_commanded" in station) == (mode == "torque_only")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(0.0205)
    status = _eval(controller["status_message"], context)
    if mode == "position_only":
        np.testing.assert_array_equal(_eval(station["position_commanded"], context), Q_DESIRED)
        np.testing.assert_array_equal(status.joint_torque_commanded, np.zeros(N))
    else:
        np.testing.assert_array_equal(_eval(station["torque_commanded"], context), TAU_DESIRED)
        np.testing.assert_array_equal(status.joint_position_commanded, Q)


def test_unknown_control_mode_is_refused():
    with pytest.raises(ValueError, match="control_mode 'fast'"):
        AddArmLcmController(DiagramBuilder(), DrakeLcm("memq://"), N, control_mode="fast")


def _status(utime, num_joints=N, q=Q):
    msg = drake.lcmt_iiwa_status()
    msg.utime = utime
    msg.num_joints = num_joints
    for name in ("joint_position_measured", "joint_velocity_estimated",
                 "joint_position_commanded", "joint_position_ipo", "joint_torque_commanded",
                 "joint_torque_measured", "joint_torque_external"):
        setattr(msg, name, list(np.resize(q, num_joints)))
    return msg


def test_a_malformed_status_on_the_channel_is_a_fault_not_a_crash():
    """Drake's IiwaStatusReceiver aborts the process on a wrong joint count: the gate keeps
    such a message (and NaN) from it; the state holds the last good status."""
    watchdog = ArmStatusWatchdog(N, period=0.001, max_age_s=0.02, first_message_timeout_s=1.0,
                                 channel="STATUS")
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(lcm))
    controller = AddArmLcmController(builder, bus, N, status_channel="STATUS",
                                     command_channel="CMD", control_period=0.001)
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(2 * N))).get_output_port(),
                    controller["desired_state"])
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(N))).get_output_port(),
                    controller["torque"])
    builder.AddSystem(watchdog)
    builder.Connect(controller["status_message"], watchdog.GetInputPort("status"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    lcm.Publish("STATUS", _status(1000).encode())
    simulator.AdvanceTo(0.0035)
    np.testing.assert_array_equal(_eval(controller["state_estimated"], context)[:N], Q)
    assert _eval(watchdog.GetOutputPort("ok"), context)[0] == 1

    for bad in (_status(2000, num_joints=7), _status(3000, q=np.full(N, np.nan))):
        lcm.Publish("STATUS", bad.encode())
        simulator.AdvanceTo(context.get_time() + 0.003)
        state = _eval(controller["state_estimated"], context)
        np.testing.assert_array_equal(state[:N], Q)  # the last good status, no NaN
        assert _eval(watchdog.GetOutputPort("ok"), context)[0] == 0
    reasons = watchdog.problems(watchdog.GetMyContextFromRoot(context))
    assert any("joint_position_measured contains NaN" in r for r in reasons), reasons

    lcm.Publish("STATUS", _status(4000, q=2 * Q).encode())
    simulator.AdvanceTo(context.get_time() + 0.003)
    np.testing.assert_array_equal(_eval(controller["state_estimated"], context)[:N], 2 * Q)
    assert _eval(watchdog.GetOutputPort("ok"), context)[0] == 1


# --- watchdog -----------------------------------------------------------------------------


def _watchdog_sim(max_age_s=0.005, timeout=1.0, channel="ARM_STATUS"):
    watchdog = ArmStatusWatchdog(N, period=0.001, max_age_s=max_age_s,
                                 first_message_timeout_s=timeout, channel=channel)
    simulator = Simulator(watchdog)
    context = simulator.get_mutable_context()
    port = watchdog.GetInputPort("status")
    port.FixValue(context, drake.lcmt_iiwa_status())  # the subscriber's default message
    return watchdog, simulator, context, port


def _ok_age(watchdog, context):
    return (watchdog.GetOutputPort("ok").Eval(context)[0],
            watchdog.GetOutputPort("age_s").Eval(context)[0])


def test_watchdog_fresh_then_frozen():
    watchdog, simulator, context, port = _watchdog_sim(max_age_s=0.005)
    simulator.Initialize()
    assert _ok_age(watchdog, context) == (0.0, 0.0)  # nothing yet: not ok
    port.FixValue(context, _status(0))
    simulator.AdvanceTo(0.0005)
    # a fresh status every ms: the update at k ms sees utime k ms
    for k in range(1, 31):
        port.FixValue(context, _status(1000 * k))
        simulator.AdvanceTo(0.001 * k + 0.0005)
        ok, age = _ok_age(watchdog, context)
        assert ok == 1 and age == 0.0, (k, ok, age)
    # frozen from here: last change seen at the update at 30 ms
    for k in range(31, 36):  # ages 1..5 ms: still ok (max_age_s = 5 ms)
        simulator.AdvanceTo(0.001 * k + 0.0005)
        ok, age = _ok_age(watchdog, context)
        assert ok == 1 and age == pytest.approx(0.001 * (k - 30)), (k, ok, age)
    simulator.AdvanceTo(0.0365)  # 6 ms old
    ok, age = _ok_age(watchdog, context)
    assert ok == 0 and age == pytest.approx(0.006)
    assert "0.0060 s old (utime 30000 did not change" in watchdog.problems(context)[0]
    # the stream resumes: ok again at the next update
    port.FixValue(context, _status(37000))
    simulator.AdvanceTo(0.0375)
    assert _ok_age(watchdog, context) == (1.0, 0.0)


def test_watchdog_wrong_size_or_non_finite_status_is_a_fault():
    watchdog, simulator, context, port = _watchdog_sim()
    port.FixValue(context, _status(1000))
    simulator.AdvanceTo(0.0015)
    assert _ok_age(watchdog, context)[0] == 1
    port.FixValue(context, _status(2000, num_joints=7))
    simulator.AdvanceTo(0.0025)  # no exception
    assert _ok_age(watchdog, context)[0] == 0
    assert "lcmt_iiwa_status.num_joints is 7, expected 6" in watchdog.problems(context)
    port.FixValue(context, _status(3000, q=np.array([0, 0, np.inf, 0, 0, 0])))
    simulator.AdvanceTo(0.0035)
    assert _ok_age(watchdog, context)[0] == 0
    port.FixValue(context, _status(4000))
    simulator.AdvanceTo(0.0045)
    assert _ok_age(watchdog, context) == (1.0, 0.0)
    assert watchdog.problems(context) == []


def test_watchdog_raises_when_no_first_message_comes():
    watchdog, simulator, context, port = _watchdog_sim(timeout=0.05, channel="ARM_STATUS")
    simulator.AdvanceTo(0.0495)  # not yet
    assert _ok_age(watchdog, context) == (0.0, pytest.approx(0.049))
    assert watchdog.problems(context) == ["no lcmt_iiwa_status on channel ARM_STATUS yet"]
    with pytest.raises(RuntimeError, match="no lcmt_iiwa_status on channel ARM_STATUS after "
                                           "0.05 s"):
        simulator.AdvanceTo(0.06)


def test_watchdog_first_message_in_time_never_raises():
    watchdog, simulator, context, port = _watchdog_sim(timeout=0.05, max_age_s=1.0)
    simulator.AdvanceTo(0.0405)
    port.FixValue(context, _status(0))  # a real message may have utime 0
    simulator.AdvanceTo(0.2)
    assert _ok_age(watchdog, context)[0] == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(num_joints=0), "num_joints"),
    (dict(period=0.0), "period"),
    (dict(max_age_s=0.0005), "max_age_s"),
    (dict(first_message_timeout_s=float("nan")), "first_message_timeout_s"),
])
def test_watchdog_refuses_bad_parameters(kwargs, match):
    args = dict(num_joints=N, period=0.001, max_age_s=0.005, first_message_timeout_s=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ArmStatusWatchdog(**args)


# --- depth images -------------------------------------------------------------------------


def test_depth_image_round_trip():
    width, height = 8, 5
    image = ImageDepth32F(width, height)
    depth = np.arange(width * height, dtype=np.float32).reshape(height, width, 1) * 0.125 + 0.3
    depth[0, 0, 0] = np.inf  # too far: RgbdSensor's convention
    image.mutable_data[:] = depth
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(lcm))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    station_port = AddDepthImageLcmStation(builder, bus, "DEPTH", publish_period=1 / 30,
                                           name="cam0")
    builder.Connect(source.get_output_port(), station_port)
    controller_port = AddDepthImageLcmController(builder, bus, "DEPTH", name="cam0")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    before = _eval(controller_port, context)
    assert (before.width(), before.height()) == (0, 0)
    simulator.AdvanceTo(0.05)
    got = _eval(controller_port, context)
    assert (got.width(), got.height()) == (width, height)
    np.testing.assert_array_equal(got.data, depth)
