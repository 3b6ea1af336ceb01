"""The drake-safety command line, as a user runs it."""

from __future__ import annotations

import base64
import json
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np

from drake_safety.cli import main


def test_console_script_help():
    exe = shutil.which("drake-safety") or str(pathlib.Path(sys.executable).parent
                                              / "drake-safety")
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, check=True).stdout
    for command in ("paper", "run", "diagram", "bench", "spheres"):
        assert command in out


def test_paper_writes_figures_and_numbers(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    for name in ("fig2_li_vs_di.png", "fig3_phase_portrait.png", "fig4_time_trajectory.png"):
        assert (tmp_path / name).stat().st_size > 20_000
    numbers = json.loads((tmp_path / "paper_1d.json").read_text())
    assert numbers["stability"]["equilibrium_d_m"] == 0.5
    assert numbers["fig3"]["any_contact"] is False
    assert numbers["fig3"]["max_final_error_m"] < 1e-3
    f2 = numbers["fig2"]
    assert f2["di_closest_approach_m"] > f2["li_closest_approach_m"]
    assert f2["di_peak_deceleration_mps2"] > f2["li_peak_deceleration_mps2"]


def test_run_writes_every_output_with_playback(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "planar_pass", "--out", str(out),
                 "--set", "simulation.duration_s=0.6"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "planar_pass" and summary["duration_s"] == 0.6
    html = (out / "playback.html").read_text()
    assert len(html) > 100_000 and "<html" in html.lower()
    # The page embeds Meshcat's commands as base64 msgpack: the recorded animation must be
    # there and animate the arm and the safety overlays.
    commands = b"".join(base64.b64decode(blob) for blob in
                        re.findall(r"base64,([A-Za-z0-9+/=]+)", html))
    assert b"set_animation" in commands
    assert b"/drake/visualizer/planar_3dof" in commands
    assert b"/drake/safety/" in commands
    with np.load(out / "log.npz", allow_pickle=False) as log:
        assert abs(log["t"][-1] - 0.6) < 2e-3
    for png in ("joints.png", "distance.png", "danger_index.png", "tool.png", "mode.png"):
        assert (out / png).exists()
    assert "playback.html" in capsys.readouterr().out


def test_run_no_safety_and_overrides(tmp_path):
    out = tmp_path / "ns"
    assert main(["run", "planar_blocked", "--no-safety", "--no-playback", "--out", str(out),
                 "--set", "simulation.duration_s=0.3", "--set", "safety.threshold=0.5"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["safety_enabled"] is False
    assert not (out / "playback.html").exists()


def test_run_bad_input_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("safety: {v_min: 0.5}\n")
    assert main(["run", str(bad), "--no-playback", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "safety.v_min" in err
    assert main(["run", "nope", "--no-playback"]) == 2
    assert "planar_clear" in capsys.readouterr().err


def test_diagram_writes_graphviz(tmp_path):
    assert main(["diagram", "planar_clear", "--out", str(tmp_path / "d.dot")]) == 0
    dot = (tmp_path / "d.dot").read_text()
    for name in ("safety_planner", "replanner", "human_bodies", "perception", "pid",
                 "feedforward", "planner_state_split"):
        assert name in dot
    assert main(["diagram", "planar_clear", "--out", str(tmp_path / "top.dot"),
                 "--depth", "1"]) == 0
    top = (tmp_path / "top.dot").read_text()
    assert "station" in top and "controller" in top and "safety_planner" not in top
    assert "planar_3dof.torque" in top  # the ports between them


def test_a_watched_run_says_when_it_cannot_keep_up():
    """RealTimeWatch (the --meshcat run's monitor) warns once when the simulation lags."""
    import io
    import time

    from drake_safety.run import RealTimeWatch

    class _Context:
        def __init__(self, t):
            self.t = t

        def get_time(self):
            return self.t

    stream = io.StringIO()
    # 2 s of wall time have passed but only 0.5 s were simulated: 0.25x real time.
    watch = RealTimeWatch(1.0, time.perf_counter() - 2.0, every=1, stream=stream)
    watch(_Context(0.5))
    watch(_Context(0.6))
    assert stream.getvalue().count("cannot keep up") == 1 and "0.25x" in stream.getvalue()
    keeping_up = io.StringIO()
    watch = RealTimeWatch(1.0, time.perf_counter() - 2.0, every=1, stream=keeping_up)
    watch(_Context(2.0))
    assert keeping_up.getvalue() == ""


def test_a_paced_run_keeps_to_the_wall_clock():
    import time

    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    t0 = time.perf_counter()
    result = SimulateScenario(LoadScenario("planar_pass"), duration=0.3, realtime_rate=1.0)
    assert time.perf_counter() - t0 >= 0.3  # paced: never faster than the wall clock
    assert result.summary["duration_s"] == 0.3
