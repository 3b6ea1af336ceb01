"""The scenario's ``hardware:`` section (station_config.HardwareConfig): one rule per field,
each error naming the file and the field; and the two LCM commands of the CLI."""

from __future__ import annotations

import pytest

from drake_safety.cli import main
from drake_safety.scenario import LoadScenario, ScenarioError


def test_the_defaults_load():
    hw = LoadScenario("planar_pass").hardware
    assert (hw.status_channel, hw.command_channel, hw.spheres_channel) == (
        "ARM_STATUS", "ARM_COMMAND", "PEOPLE_SPHERES")
    assert hw.status_max_age_s >= hw.status_period_s > 0


@pytest.mark.parametrize("override, field", [
    ("hardware.lcm_bus=nope", "hardware.lcm_bus must name one of lcm_buses"),
    ("hardware.status_channel='two words'", "hardware.status_channel must be a channel name"),
    ("hardware.command_channel=ARM_STATUS", "hardware channels must differ"),
    ("hardware.control_mode=velocity", "hardware.control_mode must be one of"),
    ("hardware.status_period_s=0", "hardware.status_period_s must be > 0"),
    ("hardware.first_message_timeout_s=-1", "hardware.first_message_timeout_s must be > 0"),
    ("hardware.status_max_age_s=0.0005", "hardware.status_max_age_s must be >= status_period_s"),
])
def test_each_rule_names_the_field(override, field):
    with pytest.raises(ScenarioError, match=r"planar_pass\.yaml: ") as e:
        LoadScenario("planar_pass", overrides=[override])
    assert field in str(e.value)


def test_run_hardware_with_nobody_on_the_bus_is_a_clear_error(capsys):
    rc = main(["run", "planar_pass", "--hardware", "--lcm", "memq://", "--duration", "0.01",
               "--set", "hardware.first_message_timeout_s=0.1"])
    captured = capsys.readouterr()
    assert rc == 2
    assert "subscribes ARM_STATUS" in captured.out  # it says what it listens to
    assert "no lcmt_iiwa_status on channel 'ARM_STATUS' after 0.1 s" in captured.err


def test_station_serves_and_says_what_it_publishes(capsys):
    assert main(["station", "planar_pass", "--lcm", "memq://", "--duration", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "publishes  ARM_STATUS" in out and "publishes  PEOPLE_SPHERES" in out
    assert "subscribes ARM_COMMAND" in out and "ran 0.05 s" in out
