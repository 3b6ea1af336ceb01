"""A smoke test of `drake-safety bench --quick`: it runs, prints its table and writes JSON with
the documented keys. Timings are never asserted (shared, noisy machines); only that they are
finite and positive, and that the sphere sets never over-estimate a distance."""

from __future__ import annotations

import json
import math

from drake_safety.cli import main

REQUIRED = {
    "safety_tick": ("scenario", "obstacle_spheres", "median_us", "p99_us", "fraction_of_tick"),
    "closed_loop": ("scenario", "wall_ratio_to_bare_loop", "real_time_factor"),
    "scaling": ("obstacle_spheres", "tick_us_by_spheres", "joints", "tick_us_by_joints",
                "us_per_sphere", "us_per_joint", "ratio_640_over_40", "ratio_24_over_6_joints"),
    "distances": ("speedup_vs_scenegraph", "over_estimates", "max_under_estimate_m"),
    "startup": ("cold_s", "warm_s"),
    "floor": ("empty_discrete_update_tick_us", "empty_unrestricted_update_tick_us",
              "evaluation"),
}

POSITIVE = {
    "safety_tick": ("median_us", "p99_us", "fraction_of_tick"),
    "closed_loop": ("wall_ratio_to_bare_loop", "real_time_factor"),
    "scaling": ("ratio_640_over_40", "ratio_24_over_6_joints"),
    "distances": ("speedup_vs_scenegraph", "max_under_estimate_m"),
    "startup": ("cold_s", "warm_s"),
}


def _positive(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def test_bench_quick_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    results = json.loads(out.read_text())

    for section, keys in REQUIRED.items():
        assert section in results, section
        for key in keys:
            assert key in results[section], f"{section}.{key}"
    for section in ("safety_tick", "closed_loop"):
        entries = results[section]["by_scenario"]
        assert {e["scenario"] for e in entries} == {"crs_two_people", "planar_clear"}
        assert results[section]["scenario"] == "crs_two_people"
        for e in entries:
            for key in POSITIVE[section]:
                assert _positive(e[key]), (section, e["scenario"], key, e[key])
    tick = results["safety_tick"]
    assert tick["obstacle_spheres"] == 76  # 2 people x 38 spheres
    assert tick["nominal"]["ticks"] > 0 and tick["evasive"]["ticks"] > 0
    for section in ("scaling", "distances", "startup"):
        for key in POSITIVE[section]:
            assert _positive(results[section][key]), (section, key, results[section][key])
    s = results["scaling"]
    assert s["obstacle_spheres"] == [10, 40, 160, 640] and s["joints"] == [3, 6, 12, 24]
    assert all(_positive(x) for x in s["tick_us_by_spheres"] + s["tick_us_by_joints"])
    assert results["distances"]["over_estimates"] == 0
    floor = results["floor"]
    assert _positive(floor["empty_discrete_update_tick_us"])
    assert _positive(floor["empty_unrestricted_update_tick_us"])
    assert floor["evaluation"]["obstacle_spheres"] == 76
    assert 0 < floor["evaluation"]["drake_calls_tight_loop_us"]
    assert 0 < floor["evaluation"]["tight_loop_us"]
    assert 0 < floor["evaluation"]["kernel_call_us"]
    assert math.isfinite(floor["loggers_tick_us"])  # a difference of two timings
    assert floor["evaluation_planar"]["obstacle_spheres"] == 2
    assert 0 < floor["evaluation_planar"]["kernel_call_us"]
    camera = results["camera"]["by_scenario"]
    assert set(camera) == {"crs_fig7_camera", "crs_two_people_camera"}
    for name, e in camera.items():
        assert e["frames"] == 30  # 1 s at 30 Hz (--quick), warm-up frames not counted
        assert 0 < e["median_ms"] <= e["p99_ms"] and e["median_spheres"] > 0, (name, e)

    lines = printed.strip().splitlines()
    assert lines[0].startswith("drake-safety bench --quick")
    for word in ("safety_tick", "closed_loop", "scaling", "distances", "startup", "micro",
                 "floor", "camera", "crs_two_people", "planar_clear", "crs_fig7_camera"):
        assert word in printed, word
    assert f"wrote {out}" in printed


def test_profile_prints_the_top_functions(capsys):
    assert main(["profile", "planar_pass", "--duration", "0.2", "--top", "5"]) == 0
    out = capsys.readouterr().out
    assert "planar_pass: 0.2 s simulated" in out and "tottime" in out
