"""Protect your own arm: a 7-joint chain the test writes, its spheres from the sphere tool, a
person approaching, all through the same MakeSafetySimulation (nothing CRS- or planar-specific)."""

from __future__ import annotations

import numpy as np

from drake_safety.bodies.chain_model import WriteChainSdf
from drake_safety.cli import main
from drake_safety.planning.mode_machine import Mode
from drake_safety.run import SimulateScenario
from drake_safety.scenario import LoadScenario


def test_a_generated_7_joint_chain_is_protected(tmp_path, capsys):
    model = WriteChainSdf(tmp_path / "chain7.sdf", 7)
    spheres = tmp_path / "chain7.spheres.yaml"
    assert main(["spheres", str(model), "--out", str(spheres)]) == 0
    capsys.readouterr()
    q0 = [0.0] * 7
    goal = [0.0, 0.9, 0.0, 0.6, 0.0, 0.3, 0.0]
    scenario = LoadScenario(data=f"""
name: chain7
robot: {{model_url: "{model}", spheres_url: "{spheres}", initial_q: {q0}}}
task: {{waypoints: [{q0}, {goal}], times: [0.0, 3.0]}}
people:
  - name: visitor
    position: [1.6, 0.0]
    heading_deg: 180
    motions:
      - {{action: walk, start: 0.5, duration: 1.5, to: [0.9, 0.0], face_deg: 180}}
      - {{action: raise_hands, start: 1.0, duration: 1.0, target: [0.5, 0.0, 0.8]}}
safety: {{d_min: 0.6, d_max: 1.0, v_min: -0.5, v_max: 0.5, threshold: 0.3}}
simulation: {{duration_s: 3.0}}
""")
    r = SimulateScenario(scenario)
    s, log = r.summary, r.log
    assert log["measured_state"].shape[1] == 14 and log["virtual_forces"].shape[1] == 7
    for key in ("commanded_state", "virtual_forces", "effort", "ee_position"):
        assert np.isfinite(log[key]).all(), key
    assert (log["mode"][:, 0].round() == Mode.EVASIVE).any()
    assert not s["collision"] and s["max_effort_fraction"] <= 1.0
    # The chain names a tool frame at the tip: at q = 0 it is 7 x 0.15 m above the base.
    np.testing.assert_allclose(log["ee_position"][0], [0.0, 0.0, 7 * 0.15], atol=1e-9)
