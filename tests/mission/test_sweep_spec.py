"""mission.sweep: SWEEP.toml parsing and validation, expansion, stable run ids, result rows."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.errors import InfeasibleError, ScenarioError
from mission.scenario import default_scenario
from mission.sweep import RESULT_COLUMNS, columns, error_row, expand, load_sweep, make_run, parse_sweep, run_id


def test_grid_expands_to_every_combination_in_order() -> None:
    spec = parse_sweep({"grid": {"time.slots": [50, 100, 200], "uavs.energy_budget_j": [15e3, 700e3]}})
    runs = expand(spec)
    assert spec.size == 6 and len(runs) == 6
    assert [dict(r.values) for r in runs] == [
        {"time.slots": t, "uavs.energy_budget_j": e} for t in (50, 100, 200) for e in (15e3, 700e3)
    ]
    for r in runs:
        assert r.scenario.time.slots == dict(r.values)["time.slots"]
        assert r.scenario.uavs.energy_budget_j == dict(r.values)["uavs.energy_budget_j"]
    assert len({r.run_id for r in runs}) == 6
    assert spec.fields == ("time.slots", "uavs.energy_budget_j")


def test_run_id_is_a_hash_of_the_resolved_scenario() -> None:
    base = default_scenario()
    a = make_run(0, base, [("time.slots", 100)])  # the default value: the same scenario
    assert a.run_id == run_id(base)
    assert make_run(3, base, [("time.slots", 101)]).run_id != a.run_id
    # the name is a label, not part of the plan
    assert run_id(base.with_values()) == run_id(base)


def test_random_draws_are_seeded_and_stable_when_more_are_added() -> None:
    def spec(draws: int, seed: int = 7) -> list:
        data = {
            "sweep": {"draws": draws, "seed": seed},
            "random": {"sensors.seed": {"integers": [0, 1000]}, "uavs.max_range_m": {"uniform": [40.0, 60.0]}},
            "grid": {"time.slots": [80, 100]},
        }
        return list(expand(parse_sweep(data)))

    three, five = spec(3), spec(5)
    assert len(three) == 6 and len(five) == 10
    assert [r.run_id for r in five[:6]] == [r.run_id for r in three]
    assert [r.run_id for r in spec(3, seed=8)] != [r.run_id for r in three]
    for r in five:
        v = dict(r.values)
        assert 0 <= v["sensors.seed"] <= 1000 and isinstance(v["sensors.seed"], int)
        assert 40.0 <= v["uavs.max_range_m"] <= 60.0
        # a drawn sensors.seed gives a random layout (the default's fixed positions are dropped)
        assert r.scenario.sensors.positions_m is None and r.scenario.sensors.seed == v["sensors.seed"]


def test_inline_base_and_base_file(tmp_path: Path) -> None:
    (tmp_path / "sc.toml").write_text("[time]\nslots = 80\n[uavs]\nmax_range_m = 40.0\n")
    (tmp_path / "sw.toml").write_text('[sweep]\nbase = "sc.toml"\n[base.uavs]\nmax_range_m = 45.0\n[grid]\n"uavs.count" = [3, 4]\n')
    spec = load_sweep(tmp_path / "sw.toml")
    assert spec.name == "sw" and spec.base.time.slots == 80 and spec.base.uavs.max_range_m == 45.0
    assert [r.scenario.uavs.count for r in expand(spec)] == [3, 4]


def test_duplicate_runs_are_kept_once() -> None:
    runs = expand(parse_sweep({"grid": {"time.slots": [100, 100, 90]}}))
    assert [dict(r.values)["time.slots"] for r in runs] == [100, 90]


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"grid": {"uavs.energy_budgt_j": [1.0]}}, "unknown scenario field 'uavs.energy_budgt_j'; did you mean 'uavs.energy_budget_j'"),
        ({"grid": {"time.slots": []}}, '[grid] "time.slots": expected a non-empty list'),
        ({"grid": {"time.slots": 5}}, '[grid] "time.slots": expected a non-empty list'),
        ({"sweep": {"draws": 2}, "random": {"uavs.max_range_m": {"normal": [1, 2]}}}, "unknown distribution 'normal'"),
        ({"sweep": {"draws": 2}, "random": {"uavs.max_range_m": {"uniform": [2, 1]}}}, "needs lo <= hi"),
        ({"random": {"uavs.max_range_m": {"uniform": [1, 2]}}}, "[sweep] draws: [random] fields need draws >= 1"),
        ({"sweep": {"drawz": 2}}, "[sweep]: unknown key 'drawz'"),
        ({"sweeps": {}}, "unknown table [sweeps]"),
        ({"base": {"uavs": {"cout": 3}}}, "[base]: [uavs]: unknown key 'cout'"),
        ({"sweep": {"draws": -1}}, "[sweep] draws: expected a whole number >= 0"),
    ],
)
def test_bad_sweeps_name_the_field(data: dict, needle: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_sweep(data)
    assert needle in str(err.value)


def test_a_bad_value_names_the_run_and_the_field() -> None:
    spec = parse_sweep({"grid": {"time.slots": [100], "uavs.energy_budget_j": [20e3, -1.0]}})
    with pytest.raises(ScenarioError, match=r"run 2 \(time.slots = 100, uavs.energy_budget_j = -1.0\): uavs.energy_budget_j: must be greater than 0"):
        expand(spec)


def test_load_sweep_prefixes_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[grid\n")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_sweep(p)
    with pytest.raises(ScenarioError, match="no such sweep file"):
        load_sweep(tmp_path / "missing.toml")


def test_error_rows_are_one_line_and_classified() -> None:
    run = make_run(0, default_scenario(), [("time.slots", 90)])
    row = error_row(run, InfeasibleError("energy: needs\nmore"), solve_s=0.5)
    assert row["status"] == "infeasible" and row["error"] == "energy: needs more"
    row = error_row(run, ValueError("boom"), solve_s=0.5)
    assert row["status"] == "error" and row["error"] == "ValueError: boom"
    assert set(columns(["time.slots"])) >= set(row) and columns(["time.slots"])[-len(RESULT_COLUMNS):] == RESULT_COLUMNS
