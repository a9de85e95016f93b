"""`gcs sweep`: a 6-run sweep on a local Dask cluster of 2 workers, failures recorded, resume."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.sweep import ResultsFile
from mission.errors import ScenarioError
from mission.sweep import columns, expand, load_sweep

# Small optimiser settings: the sweep machinery is under test here, not the optimiser.
SWEEP = """
[sweep]
name = "small"

[base.optimiser]
pso_restarts = 1
pso_iterations = 30
pso_particles = 20

[grid]
"time.slots" = [80, 100]
# 5 kJ is below the least energy of either period: infeasible, and recorded as such
"uavs.energy_budget_j" = [5e3, 20e3, 700e3]
"""


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int]:
    d = tmp_path_factory.mktemp("sweep")
    f = d / "small.toml"
    f.write_text(SWEEP)
    rc = main(["sweep", str(f), "-o", str(d / "out"), "--workers", "2", "-q"])
    return f, d / "out", rc


def test_rows_match_the_grid(swept: tuple[Path, Path, int]) -> None:
    f, out, rc = swept
    assert rc == 0
    rows = _rows(out / "results.csv")
    runs = expand(load_sweep(f))
    assert len(rows) == 6
    assert list(rows[0]) == list(columns(["time.slots", "uavs.energy_budget_j"]))
    by_id = {r["run_id"]: r for r in rows}
    assert set(by_id) == {r.run_id for r in runs}
    for run in runs:
        row = by_id[run.run_id]
        slots, budget = dict(run.values)["time.slots"], dict(run.values)["uavs.energy_budget_j"]
        assert int(row["time.slots"]) == slots and float(row["uavs.energy_budget_j"]) == budget
        assert int(row["index"]) == run.index
        if budget == 5e3:
            assert row["status"] == "infeasible"
            assert row["error"].startswith("energy:") and "uavs.energy_budget_j" in row["error"]
            assert row["min_data_bits"] == ""
        else:
            assert row["status"] == "ok", row["error"]
            assert float(row["min_data_bits"]) >= float(row["required_data_bits"]) == 20e6
            assert float(row["max_energy_j"]) <= budget * (1 + 1e-6)
            assert float(row["uav1_energy_j"]) <= float(row["max_energy_j"])
            assert float(row["mean_crlb_m2"]) > 0 and float(row["solve_s"]) > 0
            assert float(row["uav1_max_speed_mps"]) <= 30.0 + 1e-6
            assert ("energy" in row["active_constraints"]) == (budget == 20e3)
    png = (out / "summary.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


def test_resume_skips_done_runs_and_tolerates_a_truncated_line(swept: tuple[Path, Path, int], capsys: pytest.CaptureFixture[str]) -> None:
    f, out, _ = swept
    results = out / "results.csv"
    before = results.read_text()
    capsys.readouterr()
    assert main(["sweep", str(f), "-o", str(out), "--workers", "1", "-q", "--no-plots"]) == 0
    assert "0 run(s)" in capsys.readouterr().out and results.read_text() == before
    # Kill mid-write: a row lost, half of it left behind without a newline. (An infeasible run:
    # cheap to redo, the resume logic is the same for any row.)
    lines = before.splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if ",infeasible," in line)
    lost = next(csv.reader([lines[k]]))[0]
    results.write_text("".join(lines[:k] + lines[k + 1 :]) + lines[k][: len(lines[k]) // 2])
    assert main(["sweep", str(f), "-o", str(out), "--workers", "1", "-q", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "this time       1 run(s)" in text and "5 already done (skipped)" in text
    rows = _rows(results)
    assert len(rows) == 6 and sorted(r["run_id"] for r in rows) == sorted(r["run_id"] for r in _rows_from(before))
    assert [r["run_id"] for r in rows][-1] == lost
    assert results.read_text().endswith("\n")


def _rows_from(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_bad_sweep_is_one_line_exit_2_and_no_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[grid]\n"time.slots" = [50, 100]\n"uavs.energy_budget_j" = [20e3, -1.0]\n')
    assert main(["sweep", str(f), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uavs.energy_budget_j" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "out").exists()
    f.write_text('[grid]\n"time.slot" = [50]\n')
    assert main(["sweep", str(f), "-o", str(tmp_path / "out")]) == 2
    assert "unknown scenario field 'time.slot'; did you mean 'time.slots'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_results_file_refuses_another_sweeps_columns(tmp_path: Path) -> None:
    p = tmp_path / "results.csv"
    ResultsFile(p, columns(["time.slots"]))
    with pytest.raises(ScenarioError, match="differ from this sweep's"):
        ResultsFile(p, columns(["uavs.count"]))


def test_replayed_sweep_flies_each_plan_on_mock_vehicles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "rep.toml"
    f.write_text(
        '[sweep]\nreplay = true\n[base.optimiser]\npso_restarts = 1\npso_iterations = 20\npso_particles = 20\n'
        '[grid]\n"uavs.max_range_m" = [50.0]\n'
    )
    assert main(["sweep", str(f), "-o", str(tmp_path / "out"), "--workers", "1", "-q", "--no-plots", "--save-plans"]) == 0
    (row,) = _rows(tmp_path / "out" / "results.csv")
    assert row["status"] == "ok" and row["replay"] == "passed", row
    assert "replay          1 passed" in capsys.readouterr().out
    kept = tmp_path / "out" / "plans" / row["run_id"]
    assert (kept / "plan.json").is_file() and (kept / "replay.json").is_file()


def test_existing_scheduler(tmp_path: Path) -> None:
    from distributed import LocalCluster

    f = tmp_path / "cheap.toml"
    f.write_text('[grid]\n"uavs.energy_budget_j" = [5e3, 6e3]\n')  # infeasible at once: the cluster is under test
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0") as cluster:
        assert main(["sweep", str(f), "-o", str(tmp_path / "out"), "--scheduler", cluster.scheduler_address, "-q", "--no-plots"]) == 0
    rows = _rows(tmp_path / "out" / "results.csv")
    assert sorted(float(r["uavs.energy_budget_j"]) for r in rows) == [5e3, 6e3]
    assert all(r["status"] == "infeasible" for r in rows)
