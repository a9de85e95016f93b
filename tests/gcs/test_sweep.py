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


def _summary_row(i: int, status: str = "ok", **fields: str) -> dict[str, str]:
    ok = status == "ok"
    return {
        "run_id": f"run{i}",
        "index": str(i),
        "label": "",
        **fields,
        "status": status,
        "min_data_bits": repr(1e8 + 1e6 * i) if ok else "",
        "mean_crlb_m2": repr(9.0 + 0.1 * i) if ok else "",
        "solve_s": "2.5",
    }


def _metric_axes(fig):
    return [ax for ax in fig.axes if ax.get_ylabel() in ("min data (Mbit)", "mean CRLB (m$^2$)")]


def test_summary_of_a_seed_sweep_has_one_bar_per_run_named_by_its_seed() -> None:
    import matplotlib.pyplot as plt

    from gcs.report import sweep_summary_figure

    seeds = ["850625", "12", "503843", "7"]
    rows = [_summary_row(i, **{"sensors.seed": s}) for i, s in enumerate(seeds)] + [_summary_row(4, "infeasible", **{"sensors.seed": "99"})]
    fig = sweep_summary_figure(rows, ["sensors.seed"])
    axes = _metric_axes(fig)
    assert len(axes) == 2
    for ax in fig.axes:
        assert ax.get_xlabel() != "sensors.seed"  # a seed's number is no axis
    data = axes[0]
    assert [t.get_text() for t in data.get_xticklabels()] == [f"seed {s}" for s in [*seeds, "99"]]
    heights = [p.get_height() for p in data.patches]
    assert heights[:4] == pytest.approx([float(r["min_data_bits"]) / 1e6 for r in rows[:4]]) and heights[4] == 0
    (failed,) = [c for c in data.collections if c.get_label() == "failed"]
    assert failed.get_offsets().tolist() == [[4.0, 0.0]]
    plt.close(fig)


def test_summary_plots_against_the_ordinal_field_and_joins_each_seeds_runs() -> None:
    import matplotlib.pyplot as plt

    from gcs.report import sweep_summary_figure

    rows = [_summary_row(2 * d + k, **{"sensors.seed": str(1000 + d), "time.slots": slots}) for d in range(3) for k, slots in enumerate(("80", "100"))]
    fig = sweep_summary_figure(rows, ["sensors.seed", "time.slots"])
    axes = _metric_axes(fig)
    assert [ax.get_xlabel() for ax in axes] == ["time.slots", "time.slots"]
    (ok,) = [c for c in axes[0].collections if c.get_label() == "ok"]
    assert sorted(ok.get_offsets()[:, 0]) == [80, 80, 80, 100, 100, 100]
    joined = [ln for ln in axes[0].get_lines() if len(ln.get_xdata()) == 2]
    assert len(joined) == 3  # one per seed, across its two periods
    plt.close(fig)


def test_summary_of_numeric_fields_keeps_them_on_the_x_axis() -> None:
    import matplotlib.pyplot as plt

    from gcs.report import sweep_summary_figure

    rows = [_summary_row(i, **{"uavs.energy_budget_j": e}) for i, e in enumerate(("15000.0", "20000.0", "700000.0"))]
    fig = sweep_summary_figure(rows, ["uavs.energy_budget_j"])
    axes = _metric_axes(fig)
    assert [ax.get_xlabel() for ax in axes] == ["uavs.energy_budget_j"] * 2
    (ok,) = [c for c in axes[1].collections if c.get_label() == "ok"]
    assert ok.get_offsets()[:, 0].tolist() == [15e3, 20e3, 700e3]
    assert ok.get_offsets()[:, 1].tolist() == pytest.approx([9.0, 9.1, 9.2])
    plt.close(fig)
