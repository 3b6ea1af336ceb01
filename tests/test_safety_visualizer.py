"""SafetyVisualizer: Meshcat overlays of perceived spheres, critical points and the mode."""

from __future__ import annotations

import base64
import math
import re
import struct

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE1
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation, DangerReport
from drake_safety.planning.mode_machine import Mode
from drake_safety.resources import AddDrakeSafetyPackage
from drake_safety.systems.safety_visualizer import SafetyVisualizer, di_colour_index

Q = np.array([0.3, -0.4, 0.5])
V = np.array([0.4, 0.3, 0.2])
# Three obstacles: rows (link, obstacle) get DIs in all three colour bands at (Q, V).
OBSTACLES = SphereSet(
    p_WC=[[1.05, 0.0, 0.6], [1.5, 0.0, -1.0], [0.2, 0.0, 0.9]],
    radii=[0.1, 0.1, 0.15],
    v_WC=[[-0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -0.5]],
    obstacle_ids=[0, 1, 2],
)
NUM_PERCEIVED = 5  # > len(OBSTACLES): two slots stay hidden
NUM_LINKS = 3
NUM_CRITICAL = NUM_LINKS * 3


# ----------------------------------------------------------------- a minimal msgpack reader
# Meshcat messages are msgpack; the msgpack package is not a dependency of this project.


def _unpack(buf: bytes, i: int = 0):
    """Decodes one msgpack value at buf[i:]; returns (value, next index)."""
    b = buf[i]
    i += 1
    if b <= 0x7F:
        return b, i
    if b >= 0xE0:
        return b - 0x100, i
    if 0x80 <= b <= 0x8F:
        return _unpack_map(buf, i, b & 0x0F)
    if 0x90 <= b <= 0x9F:
        return _unpack_array(buf, i, b & 0x0F)
    if 0xA0 <= b <= 0xBF:
        n = b & 0x1F
        return buf[i:i + n].decode(), i + n
    simple = {0xC0: None, 0xC2: False, 0xC3: True}
    if b in simple:
        return simple[b], i
    fixed = {0xCA: ">f", 0xCB: ">d", 0xCC: ">B", 0xCD: ">H", 0xCE: ">I", 0xCF: ">Q",
             0xD0: ">b", 0xD1: ">h", 0xD2: ">i", 0xD3: ">q"}
    if b in fixed:
        fmt = fixed[b]
        return struct.unpack_from(fmt, buf, i)[0], i + struct.calcsize(fmt)
    sized = {0xD9: (">B", "str"), 0xDA: (">H", "str"), 0xDB: (">I", "str"),
             0xC4: (">B", "bin"), 0xC5: (">H", "bin"), 0xC6: (">I", "bin"),
             0xDC: (">H", "array"), 0xDD: (">I", "array"),
             0xDE: (">H", "map"), 0xDF: (">I", "map"),
             0xC7: (">B", "ext"), 0xC8: (">H", "ext"), 0xC9: (">I", "ext")}
    if b in sized:
        fmt, kind = sized[b]
        n = struct.unpack_from(fmt, buf, i)[0]
        i += struct.calcsize(fmt)
        if kind == "array":
            return _unpack_array(buf, i, n)
        if kind == "map":
            return _unpack_map(buf, i, n)
        if kind == "ext":
            i += 1  # the ext type byte
        data = buf[i:i + n]
        return (data.decode() if kind == "str" else bytes(data)), i + n
    if 0xD4 <= b <= 0xD8:  # fixext 1..16
        n = 1 << (b - 0xD4)
        return bytes(buf[i + 1:i + 1 + n]), i + 1 + n
    raise ValueError(f"unsupported msgpack byte 0x{b:02x} at {i - 1}")


def _unpack_array(buf, i, n):
    out = []
    for _ in range(n):
        v, i = _unpack(buf, i)
        out.append(v)
    return out, i


def _unpack_map(buf, i, n):
    out = {}
    for _ in range(n):
        k, i = _unpack(buf, i)
        v, i = _unpack(buf, i)
        out[k] = v
    return out, i


def _decode(packed: bytes):
    return _unpack(packed)[0]


def _abs(path: str) -> str:
    return path if path.startswith("/") else "/drake/" + path


def _visible(meshcat, path: str) -> bool:
    return _decode(meshcat._GetPackedProperty(_abs(path), "visible"))["value"]


def _scale(meshcat, path: str) -> np.ndarray:
    return np.array(_decode(meshcat._GetPackedProperty(_abs(path), "scale"))["value"])


def _translation(meshcat, path: str) -> np.ndarray:
    matrix = _decode(meshcat._GetPackedTransform(_abs(path)))["matrix"]
    return np.array(matrix).reshape(4, 4).T[:3, 3]  # column-major


def _z_axis(meshcat, path: str) -> np.ndarray:
    matrix = _decode(meshcat._GetPackedTransform(_abs(path)))["matrix"]
    return np.array(matrix).reshape(4, 4).T[:3, 2]


def _static_html_commands(html: str) -> list[dict]:
    """The Meshcat commands embedded in a StaticHtml page (base64 msgpack data URLs)."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [_decode(base64.b64decode(b)) for b in blobs]


# ---------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def meshcat():
    """One Meshcat server for the whole module (port 0: an ephemeral port)."""
    return Meshcat(port=0)


@pytest.fixture(scope="module")
def robot_spheres():
    return LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")


def _build(meshcat, robot_spheres, prefix, *, obstacles=OBSTACLES, report="evaluate",
           mode=Mode.EVASIVE, state=None, connect=True, publish_period=1 / 30):
    """A diagram: arm plant + SafetyVisualizer fed by constant sources."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    if isinstance(report, str):
        report = DangerEvaluation(plant, robot_spheres, TABLE1, 100.0).evaluate(Q, V, obstacles)
    vis = builder.AddSystem(SafetyVisualizer(
        meshcat, plant, robot_spheres, NUM_PERCEIVED, NUM_CRITICAL, TABLE1.threshold,
        publish_period=publish_period, prefix=prefix))
    if connect:
        x = np.concatenate([Q, V]) if state is None else np.asarray(state, float)
        sources = {
            vis.perceived_spheres_input: ConstantValueSource(AbstractValue.Make(obstacles)),
            vis.report_input: ConstantValueSource(AbstractValue.Make(report)),
            vis.mode_input: ConstantVectorSource([float(mode)]),
            vis.state_input: ConstantVectorSource(x),
        }
        for port, source in sources.items():
            builder.Connect(builder.AddSystem(source).get_output_port(0), port)
    diagram = builder.Build()
    return diagram, vis, plant, report


# ------------------------------------------------------------------------------------- tests


def test_di_colour_index():
    t = TABLE1.threshold
    assert di_colour_index(0.0, t) == 0
    assert di_colour_index(0.5 * t, t) == 0
    assert di_colour_index(np.nextafter(0.5 * t, 1.0), t) == 1
    assert di_colour_index(t, t) == 1
    assert di_colour_index(np.nextafter(t, 1.0), t) == 2
    assert di_colour_index(1e6, t) == 2
    assert di_colour_index(math.inf, t) == 2
    assert di_colour_index(math.nan, t) == 2  # unknown danger shows as the worst
    assert di_colour_index(np.float64(0.1), 1.0) == 0


def test_ports(meshcat, robot_spheres):
    _, vis, plant, _ = _build(meshcat, robot_spheres, "ports", connect=False)
    assert [vis.get_input_port(i).get_name() for i in range(vis.num_input_ports())] == [
        "perceived_spheres", "report", "mode", "state"]
    assert vis.num_output_ports() == 0
    assert vis.state_input.size() == plant.num_positions() + plant.num_velocities()
    assert vis.mode_input.size() == 1


def test_forced_publish_draws_everything(meshcat, robot_spheres):
    diagram, vis, plant, report = _build(meshcat, robot_spheres, "forced")
    context = diagram.CreateDefaultContext()
    context.SetTime(0.25)
    diagram.ForcedPublish(context)

    # The objects exist.
    for i in range(NUM_PERCEIVED):
        assert meshcat.HasPath(vis.perceived_sphere_path(i) + "/sphere")
    for k in range(NUM_CRITICAL):
        for c in range(3):
            assert meshcat.HasPath(vis.critical_path(k, c))
    for mode in Mode:
        for name in robot_spheres.body_names:
            assert meshcat.HasPath(vis.arm_link_path(mode, name) + "/0")

    # Perceived spheres: placed and scaled; unused slots hidden.
    for i in range(NUM_PERCEIVED):
        path = vis.perceived_sphere_path(i)
        assert _visible(meshcat, path) == (i < len(OBSTACLES))
        if i < len(OBSTACLES):
            np.testing.assert_allclose(_translation(meshcat, path), OBSTACLES.p_WC[i])
            np.testing.assert_allclose(_scale(meshcat, path + "/sphere"), [OBSTACLES.radii[i]] * 3)

    # Critical points: every colour band occurs; each slot shows its DI's colour from p_r to p_h.
    assert len(report) == NUM_CRITICAL and report.valid
    colours = [di_colour_index(d, TABLE1.threshold) for d in report.di]
    assert set(colours) == {0, 1, 2}
    for k in range(NUM_CRITICAL):
        path = vis.critical_path(k)
        assert _visible(meshcat, path)
        for c in range(3):
            assert _visible(meshcat, vis.critical_path(k, c)) == (c == colours[k])
        p_r, p_h = report.p_robot[k], report.p_obstacle[k]
        np.testing.assert_allclose(_translation(meshcat, path), 0.5 * (p_r + p_h), atol=1e-12)
        length = np.linalg.norm(p_h - p_r)
        np.testing.assert_allclose(_z_axis(meshcat, path), (p_h - p_r) / length, atol=1e-12)
        np.testing.assert_allclose(_scale(meshcat, vis.critical_path(k, colours[k])),
                                   [1.0, 1.0, length])

    # Arm: only the evasive group shows; its link nodes sit at X_WB.
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, Q)
    for mode in Mode:
        assert _visible(meshcat, vis.arm_mode_path(mode)) == (mode == Mode.EVASIVE)
    for name in robot_spheres.body_names:
        X_WB = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(name))
        np.testing.assert_allclose(
            _translation(meshcat, vis.arm_link_path(Mode.EVASIVE, name)), X_WB.translation(),
            atol=1e-12)
        # A robot sphere's world centre is X_WB * p_BS: its node is fixed at p_BS in the link.
        j = robot_spheres.sphere_indices(name)[-1]
        np.testing.assert_allclose(
            _translation(meshcat, vis.arm_link_path(Mode.EVASIVE, name) + "/4"),
            robot_spheres.p_BS[j])


@pytest.mark.parametrize("mode", list(Mode))
def test_mode_selects_group(meshcat, robot_spheres, mode):
    diagram, vis, _, _ = _build(meshcat, robot_spheres, f"mode{int(mode)}", mode=mode)
    diagram.ForcedPublish(diagram.CreateDefaultContext())
    for m in Mode:
        assert _visible(meshcat, vis.arm_mode_path(m)) == (m == mode)


def _assert_all_hidden(meshcat, vis, arm_hidden=True):
    for i in range(NUM_PERCEIVED):
        assert not _visible(meshcat, vis.perceived_sphere_path(i))
    for k in range(NUM_CRITICAL):
        assert not _visible(meshcat, vis.critical_path(k))
    if arm_hidden:
        for m in Mode:
            assert not _visible(meshcat, vis.arm_mode_path(m))


def test_empty_and_invalid_inputs_hide_everything(meshcat, robot_spheres):
    bad_spheres = SphereSet([[math.nan, 0.0, 0.0]], [0.1], [[0.0, 0.0, 0.0]], [0],
                            validate=False)
    cases = {
        "empty": dict(obstacles=SphereSet.empty(), report=DangerReport.empty(3)),
        "invalid": dict(obstacles=bad_spheres,
                        report=DangerReport.empty(3, problems=("robot state contains NaN",)),
                        state=[math.nan] * 6),
    }
    for name, kwargs in cases.items():
        diagram, vis, _, _ = _build(meshcat, robot_spheres, f"hidden_{name}", **kwargs)
        context = diagram.CreateDefaultContext()
        diagram.ForcedPublish(context)
        _assert_all_hidden(meshcat, vis, arm_hidden=name == "invalid")
    # With a valid state the arm is still drawn (no obstacles is a normal situation).
    assert _visible(meshcat, vis.arm_mode_path(Mode.EVASIVE)) is False
    assert _visible(meshcat, "hidden_empty/arm/evasive") is True


def test_bad_mode_value_shows_fault(meshcat, robot_spheres):
    for k, value in enumerate([math.nan, 7.0, 1.5, -1.0]):
        diagram, vis, _, _ = _build(meshcat, robot_spheres, f"badmode{k}", mode=value)
        diagram.ForcedPublish(diagram.CreateDefaultContext())
        for m in Mode:
            assert _visible(meshcat, vis.arm_mode_path(m)) == (m == Mode.FAULT)


def test_unconnected_inputs_do_not_crash(meshcat, robot_spheres):
    diagram, vis, _, _ = _build(meshcat, robot_spheres, "unconnected", connect=False)
    diagram.ForcedPublish(diagram.CreateDefaultContext())
    _assert_all_hidden(meshcat, vis)


def test_rows_beyond_slots_are_ignored(meshcat, robot_spheres):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    report = DangerEvaluation(plant, robot_spheres, TABLE1, 100.0).evaluate(Q, V, OBSTACLES)
    vis = builder.AddSystem(SafetyVisualizer(meshcat, plant, robot_spheres, 1, 2,
                                             TABLE1.threshold, prefix="few_slots"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    vis.perceived_spheres_input.FixValue(vis.GetMyContextFromRoot(context),
                                        AbstractValue.Make(OBSTACLES))
    vis.report_input.FixValue(vis.GetMyContextFromRoot(context), AbstractValue.Make(report))
    diagram.ForcedPublish(context)
    assert _visible(meshcat, vis.perceived_sphere_path(0))
    assert not meshcat.HasPath(vis.perceived_sphere_path(1))
    assert _visible(meshcat, vis.critical_path(1))
    assert not meshcat.HasPath(vis.critical_path(2))


def test_recreates_deleted_objects(meshcat, robot_spheres):
    diagram, vis, _, _ = _build(meshcat, robot_spheres, "deleted")
    meshcat.Delete(vis.prefix)
    assert not meshcat.HasPath(vis.critical_path(0, 0))
    diagram.ForcedPublish(diagram.CreateDefaultContext())
    assert meshcat.HasPath(vis.critical_path(0, 0))
    assert _visible(meshcat, vis.critical_path(0))


def test_constructor_rejects_bad_arguments(meshcat, robot_spheres):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    with pytest.raises(ValueError, match="finalized"):
        SafetyVisualizer(meshcat, plant, robot_spheres, 1, 1, 0.3, prefix="bad")
    plant.Finalize()
    for kwargs in (dict(num_perceived_spheres=-1), dict(num_critical_slots=1.5),
                   dict(threshold=0.0), dict(threshold=math.nan), dict(publish_period=0.0),
                   dict(prefix="/")):
        args = dict(num_perceived_spheres=1, num_critical_slots=1, threshold=0.3) | kwargs
        with pytest.raises(ValueError):
            SafetyVisualizer(meshcat, plant, robot_spheres, **args)


def test_recording_replays_overlays(meshcat, robot_spheres):
    """A recorded simulation: publishes at 30 Hz (not 1 kHz), all keyed into the animation."""
    diagram, vis, _, _ = _build(meshcat, robot_spheres, "recorded")
    times = []
    draw_arm = vis._draw_arm

    def spy(context, t):
        times.append(t)
        draw_arm(context, t)

    vis._draw_arm = spy
    simulator = Simulator(diagram)
    meshcat.DeleteRecording()
    meshcat.StartRecording()
    simulator.AdvanceTo(0.2)
    meshcat.StopRecording()
    meshcat.PublishRecording()

    # Initialization publish + periodic publishes at k / 30 s, nothing at the 1 ms plant steps.
    assert times[0] == 0.0
    periodic = np.array(times[1:])
    np.testing.assert_allclose(periodic, np.arange(len(periodic)) / 30, atol=1e-12)
    assert len(periodic) == 7  # t = 0, 1/30, ..., 6/30 (= 0.2 up to rounding)

    html = meshcat.StaticHtml()
    assert isinstance(html, str) and html
    commands = _static_html_commands(html)
    assert any(c.get("type") == "set_object" and c.get("path") == _abs(vis.critical_path(0, 2))
               for c in commands)
    animations = [c for c in commands if c.get("type") == "set_animation"]
    assert len(animations) == 1
    tracks = {a["path"]: {t["name"]: t["keys"] for t in a["clip"]["tracks"]}
              for a in animations[0]["animations"]}
    expected = {
        _abs(vis.perceived_sphere_path(0)): [".position", ".quaternion", ".visible"],
        _abs(vis.perceived_sphere_path(0) + "/sphere"): [".scale"],
        _abs(vis.perceived_sphere_path(NUM_PERCEIVED - 1)): [".visible"],
        _abs(vis.critical_path(0)): [".position", ".quaternion", ".visible"],
        _abs(vis.critical_path(0, 1)): [".visible", ".scale"],
        _abs(vis.arm_mode_path(Mode.FAULT)): [".visible"],
        _abs(vis.arm_link_path(Mode.EVASIVE, "link3")): [".position", ".quaternion"],
    }
    for path, names in expected.items():
        assert path in tracks, path
        for name in names:
            assert name in tracks[path], (path, name)
            # One keyframe per publish (the frame numbers at 64 fps of t = k / 30).
            assert len(tracks[path][name]) == len(periodic), (path, name)
    # The perceived sphere 0 stays at its centre; slot 4 is hidden throughout.
    assert all(k["value"] is False
               for k in tracks[_abs(vis.perceived_sphere_path(NUM_PERCEIVED - 1))][".visible"])
    np.testing.assert_allclose(
        tracks[_abs(vis.perceived_sphere_path(0))][".position"][-1]["value"], OBSTACLES.p_WC[0])
    meshcat.DeleteRecording()
