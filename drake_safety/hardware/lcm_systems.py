"""LCM systems between the safety station (real or simulated world) and the safety controller.

The station and the controller run as separate diagrams (issue #16, after Drake's
examples/hardware_sim and RussTedrake/manipulation's hardware station); these blocks put
their signals on LCM channels. Each side adds its half with one call; both take an ``lcm``
that is a ``DrakeLcmInterface`` or an ``LcmInterfaceSystem`` (add an ``LcmInterfaceSystem``
to a diagram, as the tests do, so that the Simulator dispatches received messages while it
runs; with a bare ``DrakeLcm`` someone must call ``lcm.HandleSubscriptions(0)``).

Channels (names are parameters; the defaults are Drake's):

* Obstacle spheres, station -> controller: ``drake.lcmt_point_cloud``, one point per sphere
  (fields x, y, z [m], radius [m], vx, vy, vz [m/s] as float32, obstacle_id, region as int32,
  ``utime`` = the measurement stamp [µs]; sphere_messages.py has the layout). Station:
  ``SpheresToLcm`` -> ``LcmPublisherSystem`` at the perception rate; controller:
  ``LcmSubscriberSystem`` -> ``LcmToSpheres``.
* Arm status, station -> controller: ``drake.lcmt_iiwa_status`` ("IIWA_STATUS"), every
  ``status_period`` (Drake's kIiwaLcmStatusPeriod, 5 ms = 200 Hz, by default). ``utime`` =
  the station's time [µs]; ``num_joints``; per joint ``joint_position_measured`` [rad],
  ``joint_velocity_estimated`` [rad/s], ``joint_position_commanded`` [rad],
  ``joint_torque_commanded``, ``joint_torque_measured``, ``joint_torque_external`` [N m]
  (``joint_position_ipo`` unused, 0). Station: ``AddArmLcmStation``; controller:
  ``AddArmLcmController`` (+ ``ArmStatusWatchdog`` on its ``status_message``).
* Arm command, controller -> station: ``drake.lcmt_iiwa_command`` ("IIWA_COMMAND"), every
  ``control_period``: ``utime`` = the controller's time [µs]; ``num_joints`` and
  ``joint_position`` [rad] (position modes), ``num_torques`` and ``joint_torque`` [N m]
  (torque modes; the control mode is "position_only", "torque_only" or
  "position_and_torque", Drake's ``ParseIiwaControlMode``).
* Depth images, station -> controller: ``drake.lcmt_image_array`` holding one depth32F image
  ([m], inf where too far; zlib-compressed, lossless; pixel format, frame name and utime =
  the station's time as Drake's ``ImageToLcmImageArrayT`` writes them), at the camera's rate.
  Station: ``AddDepthImageLcmStation``; controller: ``AddDepthImageLcmController``.
  Compressed because Drake 1.51's ``LcmImageArrayToImages`` copies only width * height
  *bytes* of an uncompressed depth32F image (a quarter of it; the rest stays 0), which
  tests/test_lcm_io.py found.

Faults. Nothing received by the controller side raises inside a simulation step (a single
exception: ``ArmStatusWatchdog``'s first-message timeout, a start-up failure):

* ``LcmToSpheres`` turns a malformed sphere message into an empty, stale set (stamp
  ``NO_SAMPLE_STAMP``: the safety planner stops the arm on stale perception) with
  ``fault`` = 1 and the reason on its ``error`` port.
* A status message of the wrong joint count aborts the process in Drake 1.51's
  ``IiwaStatusReceiver`` (a failed DRAKE_DEMAND, not an exception), and NaN/inf values pass
  through it; ``AddArmLcmController`` puts an ``IiwaStatusGate`` before it, which passes
  well-formed messages on and holds the last well-formed one otherwise, so a malformed
  message looks like a lost one; the watchdog reports it (``ok`` = 0).

Known limit: on the station side a command of the wrong joint count makes Drake's
``IiwaCommandReceiver`` raise a RuntimeError ("IiwaCommandReceiver expected num_joints =
6, but received 7") from the station's simulation step: the station trusts its controller.
"""

from __future__ import annotations

import math

import drake
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.manipulation import (
    IiwaCommandReceiver,
    IiwaCommandSender,
    IiwaControlMode,
    IiwaStatusReceiver,
    IiwaStatusSender,
    ParseIiwaControlMode,
    kIiwaLcmStatusPeriod,
    position_enabled,
    torque_enabled,
)
from pydrake.systems.framework import (
    BasicVector,
    EventStatus,
    LeafSystem,
    ValueProducer,
)
from pydrake.systems.lcm import (
    LcmPublisherSystem,
    LcmSubscriberSystem,
    PySerializer,
    _Serializer_,
)
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Demultiplexer,
    Multiplexer,
    PassThrough,
)
from pydrake.systems.sensors import (
    ImageToLcmImageArrayT,
    LcmImageArrayToImages,
    PixelType,
)

from drake_safety.core.spheres import SphereSet
from drake_safety.hardware.sphere_messages import (
    DecodeSpheres,
    EncodeSpheres,
    SphereMessageError,
)
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP

#: Drake's default channel names (examples/hardware_sim, manipulation's hardware station).
STATUS_CHANNEL = "IIWA_STATUS"
COMMAND_CHANNEL = "IIWA_COMMAND"

_STATUS_ARRAYS = ("joint_position_measured", "joint_velocity_estimated",
                  "joint_position_commanded", "joint_position_ipo", "joint_torque_commanded",
                  "joint_torque_measured", "joint_torque_external")


# --- obstacle spheres ---------------------------------------------------------------------


class _TolerantSerializer(PySerializer):
    """A ``PySerializer`` that never raises on received bytes: bytes that do not decode as
    ``lcm_type`` (another type on the channel, garbage) become ``malformed(error)``, a message
    its consumer refuses (a fault), instead of an exception out of the simulation step."""

    def __init__(self, lcm_type, malformed):
        PySerializer.__init__(self, lcm_type)
        self._malformed = malformed

    def Deserialize(self, buffer, abstract_value):
        try:
            message = self._lcm_type.decode(buffer)
        except Exception as e:  # noqa: BLE001 - any decode failure is a malformed message
            message = self._malformed(f"{type(e).__name__}: {e}")
        abstract_value.set_value(message)


def _undecodable_point_cloud(error: str):
    msg = drake.lcmt_point_cloud()
    msg.frame_name = f"<undecodable: {error}>"  # DecodeSpheres refuses the frame name
    return msg


def _undecodable_status(error: str):
    msg = drake.lcmt_iiwa_status()
    msg.num_joints = -1  # IiwaStatusProblems refuses the joint count
    return msg


def TolerantSubscriber(channel: str, lcm_type, lcm,
                       wait_for_first_message_s: float = 0.0) -> LcmSubscriberSystem:
    """An ``LcmSubscriberSystem`` of the Python ``lcm_type`` (``lcmt_point_cloud`` or
    ``lcmt_iiwa_status``) on which undecodable bytes are a malformed message, not a crash.
    ``wait_for_first_message_s`` > 0: its initialization waits that long for a message and
    raises RuntimeError ("Timed out without receiving any message on channel ...") without
    one (Drake's ``wait_for_message_on_initialization_timeout``)."""
    malformed = {drake.lcmt_point_cloud: _undecodable_point_cloud,
                 drake.lcmt_iiwa_status: _undecodable_status}[lcm_type]
    return LcmSubscriberSystem(channel, _TolerantSerializer(lcm_type, malformed), lcm,
                               wait_for_message_on_initialization_timeout=float(
                                   wait_for_first_message_s))


class SpheresToLcm(LeafSystem):
    """A ``SphereSet`` as its ``lcmt_point_cloud`` message (``EncodeSpheres``), for an
    ``LcmPublisherSystem.Make(channel, drake.lcmt_point_cloud, lcm, publish_period=...)``
    (the Python serializer, the default).

    Input ports:
        spheres: ``SphereSet`` (abstract), e.g. a perception system's ``perceived_spheres``.

    Output ports:
        message: ``drake.lcmt_point_cloud`` (abstract), utime = the set's stamp [µs].
    """

    def __init__(self):
        super().__init__()
        self.spheres_input = self.DeclareAbstractInputPort(
            "spheres", AbstractValue.Make(SphereSet.empty(NO_SAMPLE_STAMP)))
        self.message_output = self.DeclareAbstractOutputPort(
            "message", lambda: AbstractValue.Make(drake.lcmt_point_cloud()), self._calc,
            prerequisites_of_calc={self.input_port_ticket(self.spheres_input.get_index())})

    def _calc(self, context, output):
        output.set_value(EncodeSpheres(self.spheres_input.Eval(context)))


class LcmToSpheres(LeafSystem):
    """The ``SphereSet`` of a received ``lcmt_point_cloud`` (``DecodeSpheres``), from an
    ``LcmSubscriberSystem.Make(channel, drake.lcmt_point_cloud, lcm)``.

    Never raises inside a simulation step and never outputs NaN:

    * before any message (the subscriber's default message: utime 0, no fields, no points)
      ``spheres`` is an empty set stamped ``NO_SAMPLE_STAMP`` (stale), ``fault`` 0;
    * for a malformed or invalid message (``SphereMessageError``) it is the same empty,
      stale set (built with validate=False), ``fault`` 1 and ``error`` the reason. A consumer
      that checks staleness (the safety planner) stops the arm on it.

    A malformed message identical to the default one (no fields, no points, utime 0) counts
    as "no message yet".

    Input ports:
        message: ``drake.lcmt_point_cloud`` (abstract).

    Output ports:
        spheres: ``SphereSet`` (abstract).
        fault: vector of size 1: 0 ok (or nothing received yet), 1 malformed message.
        error: ``str`` (abstract): why the message is malformed, "" when it is not.
    """

    def __init__(self):
        super().__init__()
        self.message_input = self.DeclareAbstractInputPort(
            "message", AbstractValue.Make(drake.lcmt_point_cloud()))
        self._decoded = self.DeclareCacheEntry(
            "decoded message (spheres, fault, error)",
            ValueProducer(allocate=lambda: AbstractValue.Make(
                (SphereSet.empty(NO_SAMPLE_STAMP), False, "")), calc=self._decode),
            {self.input_port_ticket(self.message_input.get_index())})
        ticket = {self._decoded.ticket()}
        self.spheres_output = self.DeclareAbstractOutputPort(
            "spheres", lambda: AbstractValue.Make(SphereSet.empty(NO_SAMPLE_STAMP)),
            lambda context, out: out.set_value(self._get(context)[0]),
            prerequisites_of_calc=ticket)
        self.fault_output = self.DeclareVectorOutputPort(
            "fault", 1, lambda context, out: out.SetAtIndex(0, float(self._get(context)[1])),
            prerequisites_of_calc=ticket)
        self.error_output = self.DeclareAbstractOutputPort(
            "error", lambda: AbstractValue.Make(""),
            lambda context, out: out.set_value(self._get(context)[2]),
            prerequisites_of_calc=ticket)

    def _get(self, context):
        return self._decoded.Eval(context)

    def error_message(self, context) -> str:
        """Why the message in ``context`` is malformed ("" when it is not)."""
        return self._get(context)[2]

    def _decode(self, context, value):
        msg = self.message_input.Eval(context)
        if msg.num_fields == 0 and not msg.fields and msg.width == 0 and msg.utime == 0 \
                and not msg.data and not msg.frame_name:
            value.set_value((SphereSet.empty(NO_SAMPLE_STAMP), False, ""))
            return
        try:
            value.set_value((DecodeSpheres(msg), False, ""))
        except SphereMessageError as e:
            empty = SphereSet(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)),
                              np.zeros(0, np.int64), NO_SAMPLE_STAMP, validate=False)
            value.set_value((empty, True, str(e)))


# --- arm status and command -----------------------------------------------------------------


def IiwaStatusProblems(msg: drake.lcmt_iiwa_status, num_joints: int) -> list[str]:
    """What makes a status message unusable for an arm of ``num_joints`` joints (empty:
    none): another ``num_joints``, an array of another length, NaN or inf values."""
    out = []
    if msg.num_joints != num_joints:
        out.append(f"lcmt_iiwa_status.num_joints is {msg.num_joints}, expected {num_joints}")
    for name in _STATUS_ARRAYS:
        values = np.asarray(getattr(msg, name), dtype=float)
        if values.shape != (num_joints,):
            out.append(f"lcmt_iiwa_status.{name} has {values.size} values, expected "
                       f"{num_joints}")
        elif not np.isfinite(values).all():
            out.append(f"lcmt_iiwa_status.{name} contains NaN or inf")
    return out


def _is_default_status(msg) -> bool:
    """The subscriber's message before anything was received (utime 0, no joints)."""
    return msg.utime == 0 and msg.num_joints == 0 and not msg.joint_position_measured


class IiwaStatusGate(LeafSystem):
    """Passes well-formed ``lcmt_iiwa_status`` messages on to Drake's ``IiwaStatusReceiver``
    (which aborts the process on a wrong joint count) and holds the last well-formed one
    otherwise.

    The input is the Python message (an ``LcmSubscriberSystem`` with the Python serializer,
    whose output the watchdog reads too); the output is the C++ ``lcmt_iiwa_status`` value
    the receiver takes. Before any well-formed message the output is the default message
    (``num_joints`` 0: the receiver outputs zeros). The held message is updated every
    ``period`` (and at initialization).

    Input ports:
        status: ``drake.lcmt_iiwa_status`` (abstract, Python).

    Output ports:
        status_cpp: the C++ ``drake::lcmt_iiwa_status`` (abstract).
    """

    def __init__(self, num_joints: int, period: float):
        super().__init__()
        _check_num_joints(num_joints)
        _check_period("IiwaStatusGate period", period)
        self._n = int(num_joints)
        self._serializer = _Serializer_[drake.lcmt_iiwa_status]()
        self.status_input = self.DeclareAbstractInputPort(
            "status", AbstractValue.Make(drake.lcmt_iiwa_status()))
        self._held = self.DeclareAbstractState(self._serializer.CreateDefaultValue())
        self.DeclareInitializationUnrestrictedUpdateEvent(self._hold)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._hold)
        self.status_output = self.DeclareAbstractOutputPort(
            "status_cpp", self._serializer.CreateDefaultValue, self._calc,
            prerequisites_of_calc={self.input_port_ticket(self.status_input.get_index()),
                                   self.abstract_state_ticket(self._held)})

    def _well_formed(self, context):
        msg = self.status_input.Eval(context)
        return msg if not IiwaStatusProblems(msg, self._n) else None

    def _hold(self, context, state):
        msg = self._well_formed(context)
        if msg is None:
            return EventStatus.DidNothing()
        self._serializer.Deserialize(msg.encode(), state.get_mutable_abstract_state(self._held))
        return EventStatus.Succeeded()

    def _calc(self, context, output):
        msg = self._well_formed(context)
        if msg is None:
            output.SetFrom(context.get_abstract_state(self._held))
        else:
            self._serializer.Deserialize(msg.encode(), output)


class ArmStatusWatchdog(LeafSystem):
    """Checks that the arm's ``lcmt_iiwa_status`` keeps coming, fresh and well-formed.

    Every ``period`` (a discrete update; also at initialization) it reads the status message
    and records the context time at which its ``utime`` last changed; the status's age is the
    time since then. The status is ok when a message has come, its age is at most
    ``max_age_s`` and it is well-formed (``IiwaStatusProblems``: ``num_joints`` joints,
    finite values). A stopped stream or a frozen ``utime`` thus turns to a fault at the first
    update more than ``max_age_s`` after the last change (with max_age_s a few periods, so a
    status period longer than the control period does not trip it); a malformed message at
    once. Faults are outputs, never exceptions.

    The one exception: no message at all (the subscriber's default message: utime 0, no
    joints) ``first_message_timeout_s`` of context time after initialization raises a
    RuntimeError naming the channel ("no lcmt_iiwa_status on channel X after N s") from the
    first update at or after the timeout; ``Simulator.AdvanceTo`` passes it on unchanged.
    That is a start-up failure (the station is not running, or on another channel or LCM
    URL), not a fault to ride through, so it stops the run. It is raised in the update, not
    by a Simulator monitor, so the watchdog works in any diagram without its builder
    installing a monitor; ``EventStatus.Failed`` (Drake's failure status, the other
    candidate) crashes pydrake 1.51 with a segmentation fault when a Python update returns
    it. Pass ``math.inf`` to wait forever.

    Input ports:
        status: ``drake.lcmt_iiwa_status`` (abstract, Python): an ``LcmSubscriberSystem``'s
            message (``AddArmLcmController``'s "status_message").

    Output ports:
        ok: vector of size 1: 1 ok, 0 fault (also before the first message).
        age_s: vector of size 1: time since the status's utime last changed [s] (since
            initialization before the first message), as of the last update.
    """

    # discrete state layout
    _UTIME, _CHANGED, _RECEIVED, _OK, _AGE, _START = range(6)

    def __init__(self, num_joints: int, period: float, max_age_s: float,
                 first_message_timeout_s: float, channel: str = STATUS_CHANNEL):
        """
        Args:
            num_joints: the arm's joint count (a message of another count is a fault).
            period: the update period, the control period [s], > 0.
            max_age_s: the largest age of an ok status [s], >= period (a few control
                periods, and more than the status period).
            first_message_timeout_s: how long to wait for the first message [s] (context
                time after initialization), > 0; ``math.inf``: forever.
            channel: the status channel's name (for the timeout's message).

        Raises:
            ValueError: a joint count < 1, or a period, age or timeout that is not as above.
        """
        super().__init__()
        _check_num_joints(num_joints)
        _check_period("ArmStatusWatchdog period", period)
        if not (math.isfinite(max_age_s) and max_age_s >= period):
            raise ValueError(f"ArmStatusWatchdog max_age_s must be finite and >= the period "
                             f"({period} s), got {max_age_s}")
        if not (first_message_timeout_s > 0):  # also refuses NaN
            raise ValueError(f"ArmStatusWatchdog first_message_timeout_s must be > 0, got "
                             f"{first_message_timeout_s}")
        self._n = int(num_joints)
        self._max_age = float(max_age_s)
        self._timeout = float(first_message_timeout_s)
        self._channel = channel
        self.status_input = self.DeclareAbstractInputPort(
            "status", AbstractValue.Make(drake.lcmt_iiwa_status()))
        self._state = self.DeclareDiscreteState(6)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self.ok_output = self.DeclareVectorOutputPort(
            "ok", 1, lambda context, out: self._copy(context, out, self._OK),
            prerequisites_of_calc=ticket)
        self.age_output = self.DeclareVectorOutputPort(
            "age_s", 1, lambda context, out: self._copy(context, out, self._AGE),
            prerequisites_of_calc=ticket)

    @property
    def channel(self) -> str:
        return self._channel

    def _copy(self, context, out: BasicVector, index: int):
        out.SetAtIndex(0, context.get_discrete_state(self._state).GetAtIndex(index))

    def problems(self, context) -> list[str]:
        """Why the status is not ok as of the last update, for reports (empty: it is ok):
        no message yet, the age, and the current message's problems."""
        x = context.get_discrete_state(self._state).value()
        if not x[self._RECEIVED]:
            return [f"no lcmt_iiwa_status on channel {self._channel} yet"]
        out = []
        if x[self._AGE] > self._max_age + 1e-9:
            out.append(f"lcmt_iiwa_status on channel {self._channel} is {x[self._AGE]:.4f} s "
                       f"old (utime {int(x[self._UTIME])} did not change; max_age_s "
                       f"{self._max_age})")
        return out + IiwaStatusProblems(self.status_input.Eval(context), self._n)

    def _initialize(self, context, discrete_state):
        x = discrete_state.get_mutable_vector(self._state)
        t = context.get_time()
        x.SetFromVector(np.array([0.0, t, 0.0, 0.0, 0.0, t]))
        return self._update(context, discrete_state)

    def _update(self, context, discrete_state):
        x = discrete_state.get_mutable_vector(self._state)
        t = context.get_time()
        msg = self.status_input.Eval(context)
        utime, changed, received, _, _, start = x.value()
        if not received and _is_default_status(msg):
            if t - start >= self._timeout - 1e-9:
                raise RuntimeError(
                    f"ArmStatusWatchdog: no lcmt_iiwa_status on channel {self._channel} after "
                    f"{t - start:g} s (first_message_timeout_s = {self._timeout:g}; is the "
                    f"station running, on this channel and LCM URL?)")
            x.SetAtIndex(self._OK, 0.0)
            x.SetAtIndex(self._AGE, t - start)
            return EventStatus.Succeeded()
        if not received or float(msg.utime) != utime:
            utime, changed = float(msg.utime), t
        age = t - changed
        ok = age <= self._max_age + 1e-9 and not IiwaStatusProblems(msg, self._n)
        x.SetFromVector(np.array([utime, changed, 1.0, float(ok), age, start]))
        return EventStatus.Succeeded()


def _check_num_joints(num_joints):
    if isinstance(num_joints, bool) or not isinstance(num_joints, (int, np.integer)) \
            or num_joints < 1:
        raise ValueError(f"num_joints must be an integer >= 1, got {num_joints!r}")


def _check_period(what, period):
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"{what} must be finite and > 0, got {period}")


def _control_mode(control_mode: str | IiwaControlMode) -> IiwaControlMode:
    if isinstance(control_mode, IiwaControlMode):
        return control_mode
    try:
        return ParseIiwaControlMode(control_mode)
    except Exception as e:  # Drake's message lists the valid names
        raise ValueError(f"unknown control_mode {control_mode!r}: {e}") from None


def AddArmLcmController(builder, lcm, num_joints: int, status_channel: str = STATUS_CHANNEL,
                        command_channel: str = COMMAND_CHANNEL,
                        control_period: float = kIiwaLcmStatusPeriod, *,
                        control_mode: str | IiwaControlMode = "position_and_torque",
                        name: str = "arm", wait_for_first_status_s: float = 0.0) -> dict:
    """The controller's side of the arm on LCM: status in, command out.

    Adds (systems named ``{name}_...``): an ``LcmSubscriberSystem`` on ``status_channel``
    (Python ``lcmt_iiwa_status``), an ``IiwaStatusGate``, Drake's
    ``IiwaStatusReceiver(num_joints)``, a Multiplexer of position and velocity; Drake's
    ``IiwaCommandSender(num_joints, control_mode)`` and an ``LcmPublisherSystem`` on
    ``command_channel`` every ``control_period``, the first one control period after the
    start (a publish at the start would carry the command decided before any status: the
    default, all-zero position); for position modes a Demultiplexer that splits
    ``desired_state``.

    Args:
        builder: the controller's DiagramBuilder.
        lcm: a DrakeLcmInterface or an LcmInterfaceSystem in ``builder``.
        num_joints: the arm's joint count (any, not only the iiwa's 7).
        status_channel, command_channel: the channels.
        control_period: the command's publish period [s].
        control_mode: "position_only", "torque_only", "position_and_torque" (or an
            IiwaControlMode).
        name: prefix of the systems' names (unique per arm in one diagram).

    Returns:
        The ports by name:

        * "state_estimated" (output, 2 num_joints): [q; v], the status's measured position
          [rad] and estimated velocity [rad/s]; zeros before the first well-formed status;
          the last well-formed status's values while a malformed one is received (use it
          only while the watchdog says ok).
        * "desired_state" (input, 2 num_joints; position modes): [q_d; v_d]; q_d is sent as
          ``joint_position`` [rad], v_d is dropped (lcmt_iiwa_command has no velocity: the
          station's own position controller differentiates or damps).
        * "torque" (input, num_joints; torque modes): ``joint_torque`` [N m].
        * "status_message" (output, abstract ``lcmt_iiwa_status``): the raw message, for an
          ``ArmStatusWatchdog``.
        * "time_measured" (output, 1): the status's utime [s].
        * "torque_measured", "torque_external" (outputs, num_joints) [N m].

    Raises:
        ValueError: num_joints < 1, control_period <= 0, an unknown control mode.
    """
    _check_num_joints(num_joints)
    _check_period("control_period", control_period)
    mode = _control_mode(control_mode)
    n = int(num_joints)
    subscriber = builder.AddNamedSystem(
        f"{name}_status_subscriber",
        TolerantSubscriber(status_channel, drake.lcmt_iiwa_status, lcm,
                           wait_for_first_status_s))
    gate = builder.AddNamedSystem(f"{name}_status_gate", IiwaStatusGate(n, control_period))
    receiver = builder.AddNamedSystem(f"{name}_status_receiver", IiwaStatusReceiver(n))
    builder.Connect(subscriber.get_output_port(), gate.get_input_port())
    builder.Connect(gate.get_output_port(), receiver.get_input_port())
    mux = builder.AddNamedSystem(f"{name}_state_estimated", Multiplexer([n, n]))
    builder.Connect(receiver.get_position_measured_output_port(), mux.get_input_port(0))
    builder.Connect(receiver.get_velocity_estimated_output_port(), mux.get_input_port(1))

    sender = builder.AddNamedSystem(f"{name}_command_sender", IiwaCommandSender(n, mode))
    publisher = builder.AddNamedSystem(
        f"{name}_command_publisher",
        LcmPublisherSystem.Make(command_channel, drake.lcmt_iiwa_command, lcm,
                                publish_period=control_period, publish_offset=control_period,
                                use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    ports = {
        "state_estimated": mux.get_output_port(),
        "status_message": subscriber.get_output_port(),
        "time_measured": receiver.get_time_measured_output_port(),
        "torque_measured": receiver.get_torque_measured_output_port(),
        "torque_external": receiver.get_torque_external_output_port(),
    }
    if position_enabled(mode):
        demux = builder.AddNamedSystem(f"{name}_desired_state", Demultiplexer([n, n]))
        builder.Connect(demux.get_output_port(0), sender.get_position_input_port())
        ports["desired_state"] = demux.get_input_port()
    if torque_enabled(mode):
        ports["torque"] = sender.get_torque_input_port()
    return ports


def AddArmLcmStation(builder, lcm, num_joints: int, command_channel: str = COMMAND_CHANNEL,
                     status_channel: str = STATUS_CHANNEL,
                     status_period: float = kIiwaLcmStatusPeriod, *,
                     control_mode: str | IiwaControlMode = "position_and_torque",
                     name: str = "arm") -> dict:
    """The station's side of the arm on LCM (what a simulated arm behind LCM uses): command
    in, status out.

    Adds (systems named ``{name}_...``): an ``LcmSubscriberSystem`` on ``command_channel``
    (C++ ``lcmt_iiwa_command``) and Drake's ``IiwaCommandReceiver(num_joints,
    control_mode)``; Drake's ``IiwaStatusSender(num_joints)`` and an ``LcmPublisherSystem``
    on ``status_channel`` every ``status_period``; a PassThrough that feeds the measured
    position to both (the receiver holds the measured position at initialization until the
    first command). The status's commanded position and torque are the receiver's (the
    measured position, zero torque, in a mode without them).

    Args:
        builder: the station's DiagramBuilder.
        lcm: a DrakeLcmInterface or an LcmInterfaceSystem in ``builder``.
        num_joints: the arm's joint count.
        command_channel, status_channel: the channels.
        status_period: the status's publish period [s] (Drake's 5 ms by default).
        control_mode: the command's mode (as ``AddArmLcmController``'s).
        name: prefix of the systems' names.

    Returns:
        The ports by name:

        * "position_commanded" (output, num_joints; position modes): the command's
          ``joint_position`` [rad] (the measured position at initialization before any).
        * "torque_commanded" (output, num_joints; torque modes): ``joint_torque`` [N m]
          (zeros before any command).
        * "position_measured" (input, num_joints) [rad]: required.
        * "velocity_estimated" (input, num_joints) [rad/s]; "torque_measured",
          "torque_external" (inputs, num_joints) [N m]: optional (zeros when unconnected).

    Raises:
        ValueError: num_joints < 1, status_period <= 0, an unknown control mode.
    """
    _check_num_joints(num_joints)
    _check_period("status_period", status_period)
    mode = _control_mode(control_mode)
    n = int(num_joints)
    subscriber = builder.AddNamedSystem(
        f"{name}_command_subscriber",
        LcmSubscriberSystem.Make(command_channel, drake.lcmt_iiwa_command, lcm,
                                 use_cpp_serializer=True))
    receiver = builder.AddNamedSystem(f"{name}_command_receiver", IiwaCommandReceiver(n, mode))
    builder.Connect(subscriber.get_output_port(), receiver.get_message_input_port())
    position = builder.AddNamedSystem(f"{name}_position_measured", PassThrough(n))
    builder.Connect(position.get_output_port(), receiver.get_position_measured_input_port())

    sender = builder.AddNamedSystem(f"{name}_status_sender", IiwaStatusSender(n))
    publisher = builder.AddNamedSystem(
        f"{name}_status_publisher",
        LcmPublisherSystem.Make(status_channel, drake.lcmt_iiwa_status, lcm,
                                publish_period=status_period, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    builder.Connect(position.get_output_port(), sender.get_position_measured_input_port())
    ports = {
        "position_measured": position.get_input_port(),
        "velocity_estimated": sender.get_velocity_estimated_input_port(),
        "torque_measured": sender.get_torque_measured_input_port(),
        "torque_external": sender.get_torque_external_input_port(),
    }
    if position_enabled(mode):
        builder.Connect(receiver.get_commanded_position_output_port(),
                        sender.get_position_commanded_input_port())
        ports["position_commanded"] = receiver.get_commanded_position_output_port()
    else:
        builder.Connect(position.get_output_port(), sender.get_position_commanded_input_port())
    if torque_enabled(mode):
        builder.Connect(receiver.get_commanded_torque_output_port(),
                        sender.get_torque_commanded_input_port())
        ports["torque_commanded"] = receiver.get_commanded_torque_output_port()
    else:
        zeros = builder.AddNamedSystem(f"{name}_zero_torque", ConstantVectorSource(np.zeros(n)))
        builder.Connect(zeros.get_output_port(), sender.get_torque_commanded_input_port())
    return ports


# --- depth images ---------------------------------------------------------------------------


def AddDepthImageLcmStation(builder, lcm, channel: str, publish_period: float, *,
                            name: str = "camera"):
    """The station's side of one depth camera on LCM: Drake's ``ImageToLcmImageArrayT``
    (zlib-compressed: see the module docstring) with one depth32F input, published on
    ``channel`` every ``publish_period`` [s] (the camera's frame period) as an
    ``lcmt_image_array``.

    Returns:
        The depth image input port (``ImageDepth32F``, depth [m]; connect a
        ``RgbdSensor``'s ``depth_image_32f``). Its name is ``name``; the systems are named
        ``{name}_image_to_lcm`` and ``{name}_image_publisher``.

    Raises:
        ValueError: publish_period <= 0.
    """
    _check_period("publish_period", publish_period)
    to_lcm = builder.AddNamedSystem(f"{name}_image_to_lcm", ImageToLcmImageArrayT(True))
    port = to_lcm.DeclareImageInputPort[PixelType.kDepth32F](name)
    publisher = builder.AddNamedSystem(
        f"{name}_image_publisher",
        LcmPublisherSystem.Make(channel, drake.lcmt_image_array, lcm,
                                publish_period=publish_period, use_cpp_serializer=True))
    builder.Connect(to_lcm.image_array_t_msg_output_port(), publisher.get_input_port())
    return port


def AddDepthImageLcmController(builder, lcm, channel: str, *, name: str = "camera"):
    """The controller's side of one depth camera on LCM: an ``LcmSubscriberSystem`` on
    ``channel`` (C++ ``lcmt_image_array``) and Drake's ``LcmImageArrayToImages``.

    Returns:
        The depth image output port (``ImageDepth32F``, depth [m]): the first depth image of
        the newest message; an empty (0 x 0) image before any message. The systems are named
        ``{name}_image_subscriber`` and ``{name}_lcm_to_image``.
    """
    subscriber = builder.AddNamedSystem(
        f"{name}_image_subscriber",
        LcmSubscriberSystem.Make(channel, drake.lcmt_image_array, lcm, use_cpp_serializer=True))
    to_images = builder.AddNamedSystem(f"{name}_lcm_to_image", LcmImageArrayToImages())
    builder.Connect(subscriber.get_output_port(), to_images.image_array_t_input_port())
    return to_images.depth_image_output_port()
