"""`pip install .` (not only the editable install) ships the models and the scenarios."""

from __future__ import annotations

import pathlib
import subprocess
import sys
import zipfile

REPO = pathlib.Path(__file__).resolve().parents[1]

CHECK = """
import pathlib, sys
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
import drake_safety
from drake_safety.resources import AddDrakeSafetyPackage, available_scenarios, models_dir
from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.scenario import LoadScenario
target = pathlib.Path(sys.argv[1]).resolve()
assert target in pathlib.Path(drake_safety.__file__).resolve().parents, drake_safety.__file__
assert target in models_dir().resolve().parents, models_dir()
plant = MultibodyPlant(0.0)
parser = Parser(plant)
AddDrakeSafetyPackage(parser)
parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
plant.Finalize()
assert plant.num_positions() == 3
assert LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml").num_spheres == 15
assert {"planar_clear", "planar_pass", "planar_blocked"} <= set(available_scenarios())
LoadScenario("planar_pass")
print("ok")
"""


def test_wheel_ships_models_and_scenarios(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(wheels)], check=True,
                   capture_output=True)
    (wheel,) = wheels.glob("drake_safety-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("drake_safety/models/planar_3dof.sdf", "drake_safety/models/package.xml",
                 "drake_safety/models/planar_3dof.spheres.yaml",
                 "drake_safety/models/crs_a460.sdf", "drake_safety/models/crs_a460.spheres.yaml",
                 "drake_safety/models/table.sdf", "drake_safety/models/pedestal.sdf",
                 "drake_safety/diagrams/planar_clear.yaml",
                 "drake_safety/diagrams/planar_pass.yaml",
                 "drake_safety/diagrams/planar_blocked.yaml"):
        assert name in names, name
    # Every module of the source tree (the subpackages, e.g. drake_safety/bench/) is shipped.
    for path in sorted((REPO / "drake_safety").rglob("*.py")):
        name = path.relative_to(REPO).as_posix()
        assert name in names, name

    # Installed into a plain folder and imported from elsewhere, it finds its own files.
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(target), str(wheel)], check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-I", "-c",
                          f"import sys; sys.path.insert(0, {str(target)!r}); " + CHECK,
                          str(target)],
                         cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
