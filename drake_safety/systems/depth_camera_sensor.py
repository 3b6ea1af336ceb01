"""DepthCameraSensor: what a simulated depth camera delivers, after its noise and faults
(issue #16: the station side of the camera; ``CameraPerception`` is the controller side).

A real stereo depth camera delivers depth images, each with its capture time; the algorithm
that turns them into person spheres (systems/camera_perception.py) needs nothing else. This
system is that camera in simulation: the rendered depth (an ``RgbdSensor``'s
``depth_image_32f``, perception/depth_camera.py) in, the frame the camera delivers out.

One frame at every tick of the camera's rate (tick k at k / fps; a periodic unrestricted
update), made from the render at the tick (``PerceptionConfig`` fault injection, the camera
at index ``camera_index`` of ``config.cameras``):

1. Inside a ``dropouts`` window, or with probability ``drop_probability``
   (``np.random.default_rng([seed, frame_index, 1 + camera_index])``), the frame is lost
   ("dropped"): no new frame is delivered, the outputs keep the last one and its capture time
   (the time does not advance), and nothing is rendered.
2. Otherwise, inside a ``frozen`` window the camera delivers its last frame again (the same
   content, the new capture time: a hung driver repeating its buffer; the algorithm detects it
   by content). Inside a ``zero_frames`` window the frame is all zeros.
3. Otherwise the render gets ``apply_stereo_noise`` (camera_model.py; frame_index = k + W,
   the warm-up count below, so the noise indices start at 0); inside an ``invalid`` window NaN
   and +inf are written into the frame (a grid of pixels).

Output ports (``<name>`` the camera's name):
    <name>.depth_image: ``ImageDepth32F`` (abstract): the newest frame delivered (an
        all-zero image before the first).
    <name>.frame_time: 1-vector: its capture time [s]; ``NO_FRAME_TIME`` (-inf) before the
        first. A new frame is one whose capture time is later than the last seen one (over
        LCM: ``lcmt_image_array``'s ``header.utime``, which ``ImageToLcmImageArrayT`` stamps
        with the publishing context's time, the capture time when published at the tick).
    <name>.warmup_frames: (abstract) the ``CameraFrame``s delivered before t = 0, oldest
        first (simulated cameras only; a real camera has no such port, and the perception
        then starts stale).

The frame at tick k is on the outputs from t_k on: the output is computed from the render at
the current time when the tick has not yet been stored (the state holds the last delivered
frame, for ``frozen`` and ``dropped``), so a consumer's update at the same tick (the
perception's) sees the new frame, not the previous one; this system's own update at t_k stores
it (one render: both read the same cache entry).

Warm-up: the camera runs before the simulation starts. The world is at rest before t = 0 (the
arm at its initial state, people and obstacles hold still before their first keyframe), so a
frame captured at t < 0 shows the scene at t = 0: at t = 0, before any frame is stored, the
frames of ticks -W .. 0 (W = ``WarmupFrameCount``: ceil(latency fps) + 1, so that the frame
of tick -W + 1 is at least the pipeline's latency old at t = 0) are made from one render of
the scene at t = 0, with the faults of their (negative) times; those before t = 0 are
``<name>.warmup_frames``, the last is the frame at t = 0. The perception's initialization
processes them all, and its output is fresh at t = 0 instead of a fault at every start.

What is not here: the pipeline's processing latency (``pipeline.latency_s``) and the
``latency_spikes`` are the perception's delivery queue (CameraPerception): a spike delays the
delivery of a frame's spheres, not the image (a port showing the newest image cannot show a
late frame after a newer one).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F

from drake_safety.perception.camera_model import apply_stereo_noise
from drake_safety.perception.config import PerceptionConfig
from drake_safety.perception.depth_camera import CameraIntrinsicsOf
from drake_safety.perception.fault_windows import FaultWindows

#: The capture time on ``<name>.frame_time`` before the camera delivered any frame [s].
NO_FRAME_TIME = -math.inf

#: The output ports of a camera named ``name``.
IMAGE_PORT = "{}.depth_image"
FRAME_TIME_PORT = "{}.frame_time"
WARMUP_PORT = "{}.warmup_frames"


def CameraPortNames(name: str) -> tuple[str, str, str]:
    """(depth image, frame time, warm-up frames) port names of the camera ``name``."""
    return IMAGE_PORT.format(name), FRAME_TIME_PORT.format(name), WARMUP_PORT.format(name)


def WarmupFrameCount(config: PerceptionConfig) -> int:
    """W = ceil(pipeline.latency_s fps) + 1: the frames a camera delivers before t = 0 (module
    docstring); all cameras share one fps."""
    fps = float(config.cameras[0].fps)
    return math.ceil(float(config.pipeline.latency_s) * fps - 1e-9) + 1


@dataclasses.dataclass(frozen=True, eq=False)
class CameraFrame:
    """A delivered frame (immutable).

    Attributes:
        time: its capture time [s].
        depth: float32 (H, W) depth [m] (read-only), as the camera reports it: 0 no return,
            NaN / +inf only inside an ``invalid`` window.
    """

    time: float
    depth: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class SensorState:
    """The abstract state of ``DepthCameraSensor`` (immutable; contexts may share it).

    Attributes:
        tick: the last tick processed (None before the first).
        frame: the last frame delivered (None before the first).
        warmup: the frames delivered before t = 0, oldest first.
    """

    tick: int | None = None
    frame: CameraFrame | None = None
    warmup: tuple[CameraFrame, ...] = ()

    def __deepcopy__(self, memo):
        return self


def _check_config(config: PerceptionConfig, camera_index: int) -> None:
    """The config's own rules (``PerceptionConfig.Validate``: one fps, latency, drop
    probability, windows) and that ``camera_index`` names one of its cameras."""
    config.Validate("DepthCameraSensor")
    cameras = list(config.cameras)
    if not 0 <= camera_index < len(cameras):
        raise ValueError(f"camera_index {camera_index} is not one of perception.cameras "
                         f"(0 .. {len(cameras) - 1})")


class DepthCameraSensor(LeafSystem):
    """A rendered depth image -> the frame a stereo camera delivers (module docstring).

    Input ports:
        rendered_depth: ``ImageDepth32F`` (abstract): the noise-free render (an
            ``RgbdSensor``'s ``depth_image_32f``), evaluated only at a frame that needs it.

    Output ports:
        <name>.depth_image, <name>.frame_time, <name>.warmup_frames (module docstring).

    Args:
        config: the perception config (kind "camera"): its cameras, the fault windows,
            ``drop_probability`` and ``seed``, and ``pipeline.latency_s`` (the warm-up count).
        camera_index: which of ``config.cameras`` this is (the drop draws' stream).

    Raises:
        ValueError: a bad camera index, cameras with different fps, a bad latency or
            probability, malformed fault windows.
    """

    def __init__(self, config: PerceptionConfig, camera_index: int):
        super().__init__()
        _check_config(config, camera_index)
        camera = config.cameras[camera_index]
        self._config = config
        self._camera = camera
        self._index = int(camera_index)
        self._intrinsics = CameraIntrinsicsOf(camera)
        self._fps = float(camera.fps)
        self._period = 1.0 / self._fps
        self._drop_probability = float(config.drop_probability)
        self._windows = FaultWindows.FromConfig(config)
        self._warmup = WarmupFrameCount(config)
        image_name, time_name, warmup_name = CameraPortNames(camera.name)

        self.rendered_depth_input = self.DeclareAbstractInputPort(
            "rendered_depth", AbstractValue.Make(ImageDepth32F(camera.width, camera.height)))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(SensorState()))
        self._current = self.DeclareCacheEntry(
            "the frame delivered at the current time",
            ValueProducer(allocate=lambda: AbstractValue.Make(SensorState()),
                          calc=self._calc_current),
            {self.time_ticket(), self.abstract_state_ticket(self._state_index),
             self.input_port_ticket(self.rendered_depth_input.get_index())})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._store)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._store)
        # Manual stepping without a Simulator: context.SetTime(t); ExecuteForcedEvents(context).
        self.DeclareForcedUnrestrictedUpdateEvent(self._store)
        prerequisites = {self._current.ticket()}
        self.depth_image_output = self.DeclareAbstractOutputPort(
            image_name, lambda: AbstractValue.Make(ImageDepth32F(camera.width, camera.height)),
            self._calc_image, prerequisites_of_calc=prerequisites)
        self.frame_time_output = self.DeclareVectorOutputPort(
            time_name, BasicVector([NO_FRAME_TIME]), self._calc_time,
            prerequisites_of_calc=prerequisites)
        self.warmup_frames_output = self.DeclareAbstractOutputPort(
            warmup_name, lambda: AbstractValue.Make(()), self._calc_warmup,
            prerequisites_of_calc=prerequisites)

    # ------------------------------------------------------------------------- properties

    @property
    def camera(self):
        """The camera's ``DepthCameraConfig``."""
        return self._camera

    @property
    def warmup_frames(self) -> int:
        """Frames made before t = 0 (module docstring)."""
        return self._warmup

    def get_state(self, context) -> SensorState:
        return context.get_abstract_state(self._state_index).get_value()

    def current(self, context) -> SensorState:
        """The state with the frame delivered at the context's time (the outputs' source)."""
        return self._current.Eval(context)

    # ---------------------------------------------------------------------------- frames

    def _tick(self, t: float) -> int:
        return math.floor(t * self._fps + 1e-6)

    def _dropped(self, tick: int, t: float) -> bool:
        if self._windows.holds("dropouts", t):
            return True
        if self._drop_probability <= 0.0:
            return False
        rng = np.random.default_rng([int(self._config.seed), tick + self._warmup,
                                     1 + self._index])
        return bool(rng.random() < self._drop_probability)

    def _frame(self, last: CameraFrame | None, tick: int, t: float, raw) -> CameraFrame | None:
        """The frame captured at tick (time t) after the fault injection; None: dropped."""
        if self._dropped(tick, t):
            return None
        if last is not None and self._windows.holds("frozen", t):
            return CameraFrame(t, last.depth)
        if self._windows.holds("zero_frames", t):
            depth = np.zeros(self._intrinsics.shape, np.float32)
        else:
            camera = self._camera
            depth = apply_stereo_noise(raw(), self._intrinsics, camera.noise,
                                       tick + self._warmup, camera.min_depth_m,
                                       camera.max_depth_m)
            if self._windows.holds("invalid", t):
                depth[::7, ::5] = np.nan
                depth[3::7, 2::5] = np.inf
        depth.setflags(write=False)
        return CameraFrame(t, depth)

    def _calc_current(self, context, value):
        old = self.get_state(context)
        t = context.get_time()
        tick = self._tick(t)
        if old.tick is not None and tick <= old.tick:
            value.set_value(old)
            return
        rendered = []

        def raw():  # one render, only when a frame needs it
            if not rendered:
                image = self.rendered_depth_input.Eval(context)
                rendered.append(np.array(image.data, np.float32)[:, :, 0])
            return rendered[0]

        if old.tick is None and t == 0.0:  # the warm-up: ticks -W .. 0 from the render at 0
            ticks = [(k, k * self._period) for k in range(-self._warmup, 1)]
        else:  # a tick (or initialised later: no warm-up, the world moves)
            ticks = [(tick, t)]
        last, warmup = old.frame, list(old.warmup)
        for k, t_k in ticks:
            frame = self._frame(last, k, t_k, raw)
            if frame is not None:
                last = frame
                if k < 0:
                    warmup.append(frame)
        value.set_value(SensorState(tick, last, tuple(warmup)))

    def _store(self, context, state):
        new = self._current.Eval(context)
        if new is self.get_state(context):
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    # --------------------------------------------------------------------------- outputs

    def _calc_image(self, context, output):
        frame = self._current.Eval(context).frame
        image = output.get_mutable_value()
        if frame is None:
            image.mutable_data[:] = 0.0
        else:
            image.mutable_data[:, :, 0] = frame.depth

    def _calc_time(self, context, output):
        frame = self._current.Eval(context).frame
        output.SetAtIndex(0, NO_FRAME_TIME if frame is None else frame.time)

    def _calc_warmup(self, context, output):
        output.set_value(self._current.Eval(context).warmup)


def AddCameraSensors(builder, scenario, scene_graph) -> dict:
    """The cameras of ``scenario.perception``: per camera an ``RgbdSensor`` rendering
    ``scene_graph`` (``AddDepthCameras``: named ``camera_<name>``) and a ``DepthCameraSensor``
    named ``camera_<name>_sensor`` reading it, in ``builder``.

    The people must be registered with ``scene_graph`` (``HumanBodies(..., scene_graph)``) for
    the cameras to see them.

    Returns:
        port name -> output port: ``<name>.depth_image``, ``<name>.frame_time`` and
        ``<name>.warmup_frames`` of every camera (``CameraPortNames``), in camera order.
    """
    from drake_safety.perception.depth_camera import AddDepthCameras

    config = scenario.perception
    ports = {}
    renders = AddDepthCameras(builder, scene_graph, config.cameras)
    for i, (camera, render) in enumerate(zip(config.cameras, renders, strict=True)):
        sensor = DepthCameraSensor(config, i)
        sensor.set_name(f"camera_{camera.name}_sensor")
        builder.AddSystem(sensor)
        builder.Connect(render.depth_image_32F_output_port(), sensor.rendered_depth_input)
        image, frame_time, warmup = CameraPortNames(camera.name)
        ports[image] = sensor.depth_image_output
        ports[frame_time] = sensor.frame_time_output
        ports[warmup] = sensor.warmup_frames_output
    return ports
