"""Generated sphere sets envelop the collision geometry, checked against SceneGraph's exact
signed distances (``QueryObject.ComputeSignedDistanceToPoint``).

For a probe sphere (centre p_WP, radius ρ) and a body with geometry K and spheres S_i:

* exact = sd(p_WP, K) - ρ (exact for a ball against a convex shape when p_WP is outside K;
  negative when they overlap);
* spheres = min_i |p_WP - c_i| - R_i - ρ.

Envelopment guarantees ``spheres <= max(exact, 0)`` (only the sign of a penetration is kept, as
tests/test_models.py explains), and the excess bound E guarantees ``exact - spheres <= E`` for a
probe outside every sphere.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    HalfSpace,
    Mesh,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from drake_safety import cli
from drake_safety.bodies.chain_model import ChainSdfText, WriteChainSdf
from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.bodies.sphere_generation import (
    DEFAULT_MAX_EXCESS,
    DEFAULT_MAX_SPHERES_PER_GEOMETRY,
    CapsuleCover,
    CoverShape,
    CylinderCover,
    FormatRobotSpheresYaml,
    GenerateRobotSpheres,
    GenerateRobotSpheresForModel,
    LoadWeldedModel,
)
from drake_safety.cli import main
from drake_safety.resources import models_dir

CRS_URL = "package://drake_safety/crs_a460.sdf"
PLANAR_URL = "package://drake_safety/planar_3dof.sdf"
TOL = 1e-9


@dataclasses.dataclass
class Samples:
    exact: np.ndarray  # (P,) exact signed distance probe - body geometry
    spheres: np.ndarray  # (P,) sphere-set distance probe - body spheres
    bound: np.ndarray  # (P,) the body's excess bound
    num_configs: int


def _geometry_link(plant, inspector, spheres):
    """GeometryId -> index into spheres.body_names, for all collision geometries."""
    out = {}
    for k, name in enumerate(spheres.body_names):
        body = plant.GetBodyByName(name)
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            out[geometry_id] = k
    assert all(inspector.GetFrameId(g) for g in out)
    return out


def _sample(diagram, plant, scene_graph, spheres, bounds, num_configs, probes_per_config=3,
            seed=0, radius_scale=1.0):
    """Random configurations x probe spheres near the robot (module docstring)."""
    rng = np.random.default_rng(seed)
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    link_of = _geometry_link(plant, inspector, spheres)
    bodies = [plant.GetBodyByName(name) for name in spheres.body_names]
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    lower = np.where(np.isfinite(lower), lower, -np.pi)
    upper = np.where(np.isfinite(upper), upper, np.pi)
    radii = spheres.radii * radius_scale
    num_links = len(bodies)
    exact, sph, bnd = [], [], []
    for _ in range(num_configs):
        if plant.num_positions():
            plant.SetPositions(plant_context, rng.uniform(lower, upper))
        X = [plant.EvalBodyPoseInWorld(plant_context, b) for b in bodies]
        p_WS = np.empty_like(spheres.p_BS)
        for k, X_WB in enumerate(X):
            idx = spheres.link_of_sphere == k
            p_WS[idx] = X_WB.multiply(spheres.p_BS[idx].T).T
        # Probes: near a random sphere's surface (both sides, mostly close), or anywhere near.
        i = rng.integers(spheres.num_spheres, size=probes_per_config)
        rho = rng.uniform(0.0, 0.15, size=probes_per_config)
        direction = rng.normal(size=(probes_per_config, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        offset = radii[i] + rho + rng.uniform(-0.06, 0.08, size=probes_per_config)
        p_WP = p_WS[i] + offset[:, None] * direction
        far = rng.uniform(size=probes_per_config) < 0.2
        lo, hi = p_WS.min(0) - 0.3, p_WS.max(0) + 0.3
        p_WP[far] = rng.uniform(lo, hi, size=(np.count_nonzero(far), 3))
        query = scene_graph.get_query_output_port().Eval(sg_context)
        for p, r in zip(p_WP, rho, strict=True):
            e = np.full(num_links, np.inf)
            for result in query.ComputeSignedDistanceToPoint(p, 100.0):
                k = link_of.get(result.id_G)
                if k is not None:
                    e[k] = min(e[k], result.distance)
            d = np.linalg.norm(p_WS - p, axis=1) - radii
            per_link = np.full(num_links, np.inf)
            np.minimum.at(per_link, spheres.link_of_sphere, d)
            exact.append(e - r)
            sph.append(per_link - r)
            bnd.append(bounds)
    return Samples(np.concatenate(exact), np.concatenate(sph), np.concatenate(bnd), num_configs)


def _check(samples):
    """Asserts envelopment and the excess bound; returns (max over-estimate, max excess)."""
    over = samples.spheres - np.maximum(samples.exact, 0.0)
    assert np.max(over) <= TOL, np.max(over)
    outside = samples.spheres > 0
    excess = samples.exact[outside] - samples.spheres[outside]
    assert np.all(excess <= samples.bound[outside] + TOL), np.max(excess - samples.bound[outside])
    return float(np.max(over)), float(np.max(excess))


def _robot(url_or_file, max_excess=DEFAULT_MAX_EXCESS):
    diagram, plant, scene_graph, _ = LoadWeldedModel(url_or_file)
    generated = GenerateRobotSpheres(plant, scene_graph, max_excess=max_excess)
    return diagram, plant, scene_graph, generated


@pytest.fixture(scope="module")
def chain7(tmp_path_factory):
    return WriteChainSdf(tmp_path_factory.mktemp("chain") / "chain7.sdf", 7)


# ---------------------------------------------------------------- robots


@pytest.mark.parametrize("which", ["crs", "planar", "chain7"])
def test_robot_spheres_are_conservative(which, chain7):
    url = {"crs": CRS_URL, "planar": PLANAR_URL, "chain7": chain7}[which]
    diagram, plant, scene_graph, generated = _robot(url)
    spheres = generated.to_robot_spheres()
    bounds = np.array([link.excess for link in generated.links])
    assert np.all(bounds <= DEFAULT_MAX_EXCESS)
    samples = _sample(diagram, plant, scene_graph, spheres, bounds, num_configs=1000, seed=1)
    assert samples.exact.size == 1000 * 3 * len(spheres.body_names)
    # The probes exercise both sides of contact, close to the surface.
    assert np.count_nonzero(samples.exact < 0) > 100
    assert np.count_nonzero((samples.exact > 0) & (samples.exact < 0.03)) > 100
    over, excess = _check(samples)
    assert over <= 0.0 + TOL
    # The bound is nearly attained: it is not a loose guess.
    assert excess >= 0.6 * np.max(bounds)


def test_shipped_planar_file_is_conservative_with_its_bound():
    diagram, plant, scene_graph, _ = _robot(PLANAR_URL)
    spheres = LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")
    bounds = np.full(3, 0.065 - 0.04)  # R - r, as its header says
    samples = _sample(diagram, plant, scene_graph, spheres, bounds, num_configs=1000, seed=2)
    _check(samples)


def test_the_check_catches_too_small_spheres():
    diagram, plant, scene_graph, generated = _robot(CRS_URL)
    bounds = np.array([link.excess for link in generated.links])
    samples = _sample(diagram, plant, scene_graph, generated.to_robot_spheres(), bounds,
                      num_configs=200, seed=3, radius_scale=0.9)
    assert np.max(samples.spheres - np.maximum(samples.exact, 0.0)) > 1e-3


def test_crs_counts():
    generated = GenerateRobotSpheresForModel(CRS_URL)
    counts = {link.body_name: link.num_spheres for link in generated.links}
    assert counts == {"link1": 2, "link2": 4, "link3": 3, "link4": 4, "link5": 1, "link6": 3}
    assert generated.worst_excess <= DEFAULT_MAX_EXCESS
    kinds = {link.body_name: link.geometry_kinds for link in generated.links}
    assert kinds["link5"] == ("sphere",) and kinds["link6"] == ("cylinder",)


def test_planar_tool_output_is_equivalent_to_the_shipped_file():
    # The shipped planar set (radius 0.065 = R - r of 0.025 m, rounded up) predates the tool. At
    # the same bound the tool puts its spheres at the same centres with radius
    # sqrt(0.04² + 0.05²) = 0.064031 <= 0.065: each shipped sphere contains the tool's, so the
    # shipped set envelops too, and both stay within 0.025 m of the capsules.
    shipped = LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")
    generated = GenerateRobotSpheresForModel(PLANAR_URL, max_excess=0.025)
    tool = generated.to_robot_spheres()
    assert tool.body_names == shipped.body_names and tool.model_name == shipped.model_name
    np.testing.assert_allclose(tool.p_BS, shipped.p_BS, atol=1e-12)
    np.testing.assert_array_equal(tool.link_of_sphere, shipped.link_of_sphere)
    assert np.all(tool.radii <= shipped.radii)
    np.testing.assert_allclose(tool.radii, math.hypot(0.04, 0.05), atol=1e-6)
    assert all(link.excess <= 0.025 for link in generated.links)
    assert np.max(shipped.radii) - 0.04 <= 0.025 + 1e-12


def test_weld_floating_root(chain7):
    _, plant, _, (model,) = LoadWeldedModel(chain7)
    assert plant.num_positions() == 7  # the free root got welded, not a 7-position free joint
    assert not plant.GetBodyByName("base", model).is_floating_base_body()


# ---------------------------------------------------------------- shapes one by one


def _write_obj(path):
    """A hexagonal prism (radius 0.05, height 0.2) with a pyramid on top: a convex mesh."""
    angles = np.arange(6) * np.pi / 3
    ring = np.column_stack([0.05 * np.cos(angles), 0.05 * np.sin(angles)])
    verts = [(x, y, -0.1) for x, y in ring] + [(x, y, 0.1) for x, y in ring] + [(0, 0, 0.14)]
    faces = [(1, 3, 2), (1, 4, 3), (1, 5, 4), (1, 6, 5)]  # bottom (reversed order)
    for k in range(6):
        a, b = k + 1, (k + 1) % 6 + 1
        faces += [(a, b, b + 6), (a, b + 6, a + 6)]
        faces.append((a + 6, b + 6, 13))
    text = "".join(f"v {x} {y} {z}\n" for x, y, z in verts)
    text += "".join(f"f {a} {b} {c}\n" for a, b, c in faces)
    path.write_text(text)
    return str(path)


SHAPES = {
    "sphere": lambda tmp: Sphere(0.07),
    "capsule": lambda tmp: Capsule(0.05, 0.3),
    "cylinder_slender": lambda tmp: Cylinder(0.03, 0.4),
    "cylinder_fat": lambda tmp: Cylinder(0.08, 0.2),
    "cylinder_disc": lambda tmp: Cylinder(0.12, 0.03),  # the cell fallback
    "box": lambda tmp: Box(0.3, 0.08, 0.05),
    "ellipsoid": lambda tmp: Ellipsoid(0.05, 0.2, 0.04),
    "convex": lambda tmp: Convex(_write_obj(tmp / "prism.obj")),
    "mesh": lambda tmp: Mesh(_write_obj(tmp / "prism.obj"), 0.9),
}


@pytest.mark.parametrize("kind", sorted(SHAPES))
def test_each_shape_kind_is_covered_conservatively(kind, tmp_path):
    shape = SHAPES[kind](tmp_path)
    max_excess = 0.03 if kind == "cylinder_disc" else DEFAULT_MAX_EXCESS
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    model = plant.AddModelInstance("thing")
    body = plant.AddRigidBody("body", model, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    X_BG = RigidTransform(RollPitchYaw(0.3, -0.7, 1.1), [0.05, -0.02, 0.1])
    plant.RegisterCollisionGeometry(body, X_BG, shape, "shape", ProximityProperties())
    plant.WeldFrames(plant.world_frame(), body.body_frame(),
                     RigidTransform(RollPitchYaw(-0.4, 0.2, 0.9), [0.3, 0.1, 0.5]))
    plant.Finalize()
    diagram = builder.Build()
    generated = GenerateRobotSpheres(plant, scene_graph, max_excess=max_excess)
    (link,) = generated.links
    assert link.body_name == "body" and generated.model_name == "thing"
    assert link.excess <= max_excess
    if kind == "sphere":
        assert link.num_spheres == 1 and link.excess == pytest.approx(0.0, abs=2e-6)
    samples = _sample(diagram, plant, scene_graph, generated.to_robot_spheres(),
                      np.array([link.excess]), num_configs=1, probes_per_config=3000, seed=5)
    _, excess = _check(samples)
    assert np.count_nonzero(samples.exact < 0) > 300
    assert np.count_nonzero(samples.spheres > 0) > 1000
    if kind in ("capsule", "box", "cylinder_slender"):  # tight bounds
        assert excess >= 0.8 * link.excess


def test_capsule_and_cylinder_counts():
    # Capsule r 0.04, L 0.4 at 0.025 m: 5 spheres 0.1 m apart, R = sqrt(0.04² + 0.05²).
    cover = CapsuleCover(0.04, 0.4, 0.025)
    assert cover.num_spheres == 5 and cover.excess == pytest.approx(math.hypot(0.04, 0.05) - 0.04)
    assert CapsuleCover(0.04, 0.01, 0.02).num_spheres == 1
    # A fat cylinder needs sectors: on-axis spheres cannot reach (sqrt(2) - 1) r < 0.02 m.
    fat = CylinderCover(0.08, 0.2, 0.02)
    assert fat.excess <= 0.02
    assert np.max(np.hypot(fat.p_GS[:, 0], fat.p_GS[:, 1])) > 0.01
    assert CylinderCover(0.03, 0.5, 0.02).num_spheres <= 8


# ---------------------------------------------------------------- CLI and files


def test_cli_writes_a_loadable_file(tmp_path, capsys, chain7):
    out = tmp_path / "chain7.spheres.yaml"
    assert main(["spheres", str(chain7), "--out", str(out), "--max-excess", "0.02"]) == 0
    printed = capsys.readouterr().out
    assert "link7" in printed and "worst excess" in printed and str(out) in printed
    spheres = LoadRobotSpheres(out)
    assert spheres.model_name == "chain_7dof"
    assert spheres.body_names == tuple(f"link{i}" for i in range(1, 8))
    text = out.read_text()
    assert f"drake-safety spheres {chain7} --out {out} --max-excess 0.02" in text
    assert "max excess: 0.02 m; spheres: 21;" in text
    assert cli._DEFAULT_MAX_SPHERES == DEFAULT_MAX_SPHERES_PER_GEOMETRY


def test_shipped_crs_file_is_what_the_tool_makes_now(tmp_path, capsys):
    shipped = models_dir() / "crs_a460.spheres.yaml"
    out = tmp_path / "crs_a460.spheres.yaml"
    assert main(["spheres", CRS_URL, "--out", str(out), "--max-excess", "0.02"]) == 0
    fresh_lines = out.read_text().splitlines()
    shipped_lines = shipped.read_text().splitlines()
    command = "#   drake-safety spheres package://drake_safety/crs_a460.sdf --out "
    assert shipped_lines[2] == command + "models/crs_a460.spheres.yaml --max-excess 0.02"
    assert fresh_lines[2] == command + f"{out} --max-excess 0.02"
    assert fresh_lines[:2] + fresh_lines[3:] == shipped_lines[:2] + shipped_lines[3:], (
        "models/crs_a460.spheres.yaml is stale: regenerate it with the command in its header")


def test_format_round_trips(tmp_path):
    generated = GenerateRobotSpheresForModel(CRS_URL)
    path = tmp_path / "s.yaml"
    path.write_text(FormatRobotSpheresYaml(generated, "cmd"))
    loaded, direct = LoadRobotSpheres(path), generated.to_robot_spheres()
    np.testing.assert_array_equal(loaded.p_BS, direct.p_BS)
    np.testing.assert_array_equal(loaded.radii, direct.radii)
    assert loaded.body_names == direct.body_names


# ---------------------------------------------------------------- errors


def test_no_collision_geometry_is_an_error(tmp_path, capsys):
    path = tmp_path / "bare.sdf"
    path.write_text(re.sub(r"\s*<collision.*?</collision>", "", ChainSdfText(2), flags=re.S))
    with pytest.raises(ValueError, match="no body carries collision geometry"):
        GenerateRobotSpheresForModel(path)
    assert main(["spheres", str(path), "--out", str(tmp_path / "x.yaml")]) == 2
    assert "no body carries collision geometry" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()


def test_unsupported_shape_names_body_and_geometry():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    model = plant.AddModelInstance("thing")
    body = plant.AddRigidBody("plate", model, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.RegisterCollisionGeometry(body, RigidTransform(), HalfSpace(), "floor",
                                    ProximityProperties())
    plant.Finalize()
    with pytest.raises(ValueError, match=r"body 'plate', geometry '.*floor'.*HalfSpace"):
        GenerateRobotSpheres(plant, scene_graph)
    with pytest.raises(ValueError, match="unsupported collision shape HalfSpace"):
        CoverShape(HalfSpace())


def test_other_errors(tmp_path, capsys):
    with pytest.raises(ValueError, match="max_excess"):
        CoverShape(Sphere(0.1), 0.0)
    with pytest.raises(ValueError, match="cannot be covered"):
        CoverShape(Box(1.0, 1.0, 0.01), 0.005, max_spheres=16)
    with pytest.raises(FileNotFoundError):
        GenerateRobotSpheresForModel(tmp_path / "nope.sdf")
    with pytest.raises(FileNotFoundError):
        GenerateRobotSpheresForModel("package://drake_safety/nope.sdf")
    bad = tmp_path / "bad.sdf"
    bad.write_text("<sdf version='1.9'><model name='m'><link name='a'></model></sdf>")
    with pytest.raises(ValueError, match="could not load"):
        GenerateRobotSpheresForModel(bad)
    assert main(["spheres", str(tmp_path / "nope.sdf"), "--out", str(tmp_path / "o.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
