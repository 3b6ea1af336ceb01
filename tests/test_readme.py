"""The README's "Protect your own arm" scenario is a valid scenario file."""

from __future__ import annotations

import pathlib
import re

from drake_safety.scenario import LoadScenario

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_the_own_arm_example_loads():
    text = README.read_text()
    section = text[text.index("## Protect your own arm"):]
    (block,) = re.findall(r"```yaml\n(.*?)```", section[:section.index("## From Python")],
                          flags=re.S)
    scenario = LoadScenario(data=block)
    assert scenario.name == "my_arm_demo"
    assert len(scenario.robot.initial_q) == 7 and scenario.controller.kp == []
    assert scenario.people[0].motions[0].action == "raise_hands"
