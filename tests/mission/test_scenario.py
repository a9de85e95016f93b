"""Scenario files: the paper default, round trips, and every kind of bad input."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from mission.errors import ScenarioError
from mission.scenario import default_scenario, load_scenario, parse_scenario, scenario_to_toml


def test_default_is_table_one(paper_scenario) -> None:
    s = paper_scenario
    assert s.area.side_m == 1000.0
    assert (s.uavs.count, s.uavs.altitude_m, s.uavs.max_speed_mps, s.uavs.max_range_m) == (3, 100.0, 30.0, 50.0)
    assert (s.time.slots, s.time.slot_s, s.time.duration_s) == (100, 1.0, 100.0)
    assert s.radio.bandwidth_hz == 1e6 and s.radio.path_loss_exponent == 2.0 and s.radio.max_links == 1
    assert s.sensor_count == 5 and s.sensors.uncertainty_radius_m == 10.0 and s.sensors.min_data_bits == 20e6
    assert s.uavs.start_m == (0.0, 0.0) and s.uavs.end_m == (1000.0, 0.0)
    # c0 = P_t beta_0 / sigma^2 = 0.1 W * 1e-6 / 1e-14 W
    assert s.radio.snr_ref == pytest.approx(1e7, rel=1e-12)
    # SITL's default home, so a mission loads where a stock SITL starts.
    assert (s.area.home.lat_deg, s.area.home.lon_deg, s.area.home.alt_m) == (-35.363261, 149.165230, 584.0)


def test_planning_speed_share_lowers_only_what_the_optimisers_see() -> None:
    ac = default_scenario("arducopter")
    assert ac.optimiser.speed_share == 0.66 and ac.planning_speed_mps == pytest.approx(6.6)
    seen = ac.for_planning()
    assert seen.uavs.max_speed_mps == pytest.approx(6.6) and seen.optimiser.speed_share == 1.0
    assert seen.for_planning() == seen  # idempotent: solvers may apply it again
    assert ac.uavs.max_speed_mps == 10.0  # the scenario (and the plan, and the replay) keep the limit
    paper = default_scenario()
    assert paper.for_planning() is paper


def test_launch_points_are_distinct_and_within_range(paper_scenario) -> None:
    pts = paper_scenario.launch_points_m()
    assert pts.shape == (3, 2)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    assert d[~np.eye(3, dtype=bool)].min() >= paper_scenario.uavs.min_separation_m
    assert np.linalg.norm(pts[1:] - pts[0], axis=1).max() <= paper_scenario.uavs.max_range_m


def test_toml_round_trip(tmp_path: Path) -> None:
    s = default_scenario().with_values(sensors={"count": 7, "seed": 3}, time={"slots": 60})
    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(s))
    back = load_scenario(path)
    assert np.array_equal(back.sensor_positions_m(), s.sensor_positions_m())
    assert back.time.slots == 60 and back.sensor_count == 7
    assert parse_scenario(tomllib.loads(scenario_to_toml(back)), name=back.name) == back


def test_random_sensors_inside_area_and_seeded() -> None:
    a = default_scenario().with_values(sensors={"count": 50, "seed": 1})
    b = default_scenario().with_values(sensors={"count": 50, "seed": 1})
    c = default_scenario().with_values(sensors={"count": 50, "seed": 2})
    pa = a.sensor_positions_m()
    assert np.array_equal(pa, b.sensor_positions_m()) and not np.array_equal(pa, c.sensor_positions_m())
    assert pa[:, 0].min() >= 0 and pa[:, 0].max() <= 1000 and np.abs(pa[:, 1]).max() <= 500


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[uavs]\nmax_sped_mps = 3.0\n", "did you mean 'max_speed_mps'"),
        ("[uav]\ncount = 3\n", "did you mean 'uavs'"),
        ("[uavs]\nmax_speed_mps = -3.0\n", "uavs.max_speed_mps: must be greater than 0"),
        ("[uavs]\nmax_speed_mps = 'fast'\n", "uavs.max_speed_mps: expected a number"),
        ("[time]\nslots = 0\n", "time.slots: must be at least 1"),
        ("[time]\nslots = 2.5\n", "time.slots: expected a whole number"),
        ("[uavs]\naltitude_m = nan\n", "uavs.altitude_m: must be a finite number"),
        (
            "[area]\nboundary_m = [[-50, -200], [1050, -200], [1050, 200], [-50, 200]]\n[sensors]\npositions_m = [[100.0, 900.0]]\n",
            "sensor '1' at (100.0, 900.0) m is outside the site",
        ),
        ("[sensors]\npositions_m = [[100.0]]\n", "sensors.positions_m[0]: expected a point"),
        ("[area]\nhome = { lat_deg = 95.0, lon_deg = 0.0, alt_m = 0.0 }\n", "area.home.lat_deg: must be at most 90"),
        ("[area]\nhome = { lat_deg = 1.0, lon_deg = 0.0 }\n", "area.home.alt_m: missing"),
        ("[uavs]\ncount = 3\nlaunch_m = [[0.0, 0.0], [0.0, 20.0]]\n", "uavs.launch_m: 2 points for uavs.count = 3"),
        ("[uavs]\naux_offset_m = 5.0\n", "below uavs.min_separation_m"),
        ("[uavs]\naux_offset_m = 60.0\n", "beyond uavs.max_range_m"),
        ("this is = = not toml", "not valid TOML"),
    ],
)
def test_bad_scenarios_name_the_field(tmp_path: Path, text: str, needle: str, capsys) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert needle in str(exc.value)
    # Through the CLI: one line on stderr, exit 2, no traceback, no output files.
    out = tmp_path / "out"
    assert main(["plan", str(path), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()


def test_missing_file_is_one_line(capsys, tmp_path: Path) -> None:
    assert main(["scenario", str(tmp_path / "nope.toml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_gcs_scenario_prints_loadable_toml(capsys, tmp_path: Path) -> None:
    assert main(["scenario"]) == 0
    text = capsys.readouterr().out
    assert "max_speed_mps = 30.0" in text
    path = tmp_path / "d.toml"
    path.write_text(text)
    assert load_scenario(path).to_dict() == default_scenario().to_dict()
    assert math.isclose(load_scenario(path).uavs.energy_budget_j, 700e3)


def test_example_scenarios_load() -> None:
    examples = sorted(p for p in (Path(__file__).parents[2] / "examples").glob("*.toml") if not p.name.startswith("sweep"))
    assert len(examples) >= 3
    for path in examples:
        load_scenario(path)
