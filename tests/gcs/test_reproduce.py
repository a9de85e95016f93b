"""`gcs reproduce --quick`: every figure, and a claim table whose numbers match a recomputation."""

from __future__ import annotations

import csv
import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.report import FIGURES
from mission.plan import Plan
from mission.scenario import default_scenario
from mission.studies import LINEAR_R2, fit_r2, reproduction_runs, reproduction_settings


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    out = tmp_path_factory.mktemp("reproduce")
    t0 = time.perf_counter()
    rc = main(["reproduce", "-o", str(out), "--quick", "--workers", "2", "-q"])
    assert rc == 0
    return out, time.perf_counter() - t0


def _claims(out: Path) -> dict[str, tuple[str, str]]:
    """The report's claim table: paper claim -> (measured, holds?)."""
    text = (out / "report.md").read_text()
    table = text.split("## Claims", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        assert len(cells) == 4, line
        rows[cells[1]] = (cells[2], cells[3])
    return rows


def _claim(out: Path, start: str) -> tuple[str, str]:
    hits = [v for k, v in _claims(out).items() if k.startswith(start)]
    assert len(hits) == 1, start
    return hits[0]


def _plan(out: Path, label: str) -> Plan:
    return Plan.load(out / "plans" / label / "plan.json")


def test_quick_is_quick_and_every_figure_is_drawn(reproduced: tuple[Path, float]) -> None:
    out, wall = reproduced
    assert wall < 60.0
    report = (out / "report.md").read_text()
    assert len(FIGURES) == 12
    for name, _ in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 15_000, name
        assert f"({name})" in report, name


def test_claim_table_is_filled_and_consistent_with_numbers_json(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    rows = _claims(out)
    numbers = json.loads((out / "numbers.json").read_text())
    assert len(rows) == len(numbers["claims"]) == 13
    for c in numbers["claims"]:
        measured, holds = rows[c["claim"].replace("|", "\\|")]
        assert measured == c["measured"] and re.search(r"\d", measured)
        assert holds.startswith({True: "**yes**", False: "**no**", None: "**conditional**"}[c["holds"]])
    for needle in ("UAV 1's trajectory approaches", "communication time", "larger T", "more energy E_max", "spread", "grows with the noise", "meter-level"):
        assert any(needle in k for k in rows), needle


def test_fig3_fit_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    f3 = json.loads((out / "numbers.json").read_text())["fig3"]
    d, rmse = np.array(f3["distance_m"]), np.array(f3["rmse_m"])
    assert d.tolist() == list(reproduction_settings(True).distances_m)
    lin, quad = fit_r2(d, rmse, 1)[1], fit_r2(d, rmse, 2)[1]
    measured, holds = _claim(out, "RMSE grows")
    assert f"linear R^2 = {lin:.4f}" in measured and f"quadratic R^2 = {quad:.4f}" in measured
    assert holds.startswith("**yes**" if lin >= LINEAR_R2 else "**no**")


def test_approach_and_service_recomputed_from_the_plans(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    measured, holds = _claim(out, "UAV 1's trajectory approaches")
    closer_all = True
    for label, name in (("deployment-1", "deployment 1"), ("deployment-2", "deployment 2")):
        plan = _plan(out, label)
        u = plan.uavs[0].positions_m
        s = plan.scenario.sensor_positions_m()
        closest = np.array([np.hypot(*(u - p).T).min() for p in s])
        # distance to the start-end segment (y = 0, x in [0, 1000] for the paper's start and end)
        straight = np.abs(s[:, 1])
        assert f"{name}: closest approach mean {closest.mean():.1f} m vs {straight.mean():.1f} m" in measured
        closer_all &= bool((closest < straight).all())
        slots = [int((plan.sensor_per_slot == j + 1).sum()) for j in range(len(s))]
        service, _ = _claim(out, "the communication time")
        assert f"{name}: slots per sensor {', '.join(map(str, slots))}" in service
    assert holds.startswith("**yes**" if closer_all else "**no**")


def test_horizon_claim_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    measured, holds = _claim(out, "with a larger T")
    means = []
    for t in (50, 100, 200):
        plan = _plan(out, f"T-{t}")
        assert plan.slots == t and len(plan.uavs) == 1
        u, sched = plan.uavs[0].positions_m, plan.sensor_per_slot
        s = plan.scenario.sensor_positions_m()
        per = [np.hypot(*(u[1:][sched == j + 1] - s[j]).T).mean() for j in range(len(s))]
        means.append(float(np.mean(per)))
        assert f"{means[-1]:.1f} m at T = {t} s" in measured
        data = np.array([sp.data_bits for sp in plan.sensors])
        assert f"{data.max() / data.min():.3f} at T = {t} s" in _claim(out, "the sensors close to the flight")[0]
    assert holds.startswith("**yes**" if means[0] > means[1] > means[2] else "**no**")


def test_energy_claims_recomputed_from_runs_csv(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    rows = {r["label"]: r for r in csv.DictReader(io.StringIO((out / "runs.csv").read_text()))}
    assert set(rows) == {r.label for r in reproduction_runs(default_scenario(), reproduction_settings(True))}
    assert all(r["status"] == "ok" for r in rows.values())
    free = rows["E-700kJ"]
    used_kj = float(free["uav1_energy_j"]) / 1e3
    measured, holds = _claim(out, "E_max = 500-700 kJ")
    assert f"uses {used_kj:.2f} kJ" in measured and used_kj < 40 and holds.startswith("**no**")
    assert "energy" not in free["active_constraints"]
    speeds = []
    for label, r in sorted(((k, v) for k, v in rows.items() if k.startswith("E-")), key=lambda kv: float(kv[1]["uavs.energy_budget_j"])):
        plan = _plan(out, label)
        v = np.linalg.norm(np.diff(plan.uavs[0].positions_m, axis=0), axis=1) / plan.slot_s
        speeds.append((float(r["uavs.energy_budget_j"]), v.mean(), "energy" in r["active_constraints"]))
    measured, holds = _claim(out, "with more energy E_max")
    for e, v, _ in speeds:
        assert f"{v:.2f} m/s" in measured and f"at {e / 1e3:.1f} kJ" in measured
    assert sum(b for _, _, b in speeds) >= 2  # the sweep covers budgets that bind
    v = [x for _, x, _ in speeds]
    k = int(np.argmax(v))
    if all(b >= a * (1 - 1e-3) for a, b in zip(v, v[1:])):
        assert holds.startswith("**yes**")
    elif k >= 1 and all(b >= a * (1 - 1e-3) for a, b in zip(v[: k + 1], v[1 : k + 1])):
        assert holds.startswith("**conditional**") and f"only up to E_max = {speeds[k][0] / 1e3:.1f} kJ" in holds
    else:
        assert holds.startswith("**no**")


def test_noise_and_meter_level_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    f14 = json.loads((out / "numbers.json").read_text())["fig14"]
    sig, mean = np.array(f14["noise_std_m"]), np.array(f14["mean_rmse_m"])
    assert np.allclose(mean, np.array(f14["rmse_m"]).mean(axis=1))
    sigma_1m = 1.0 / float((mean / sig).mean())
    measured, holds = _claim(out, '"meter-level')
    assert f"mean RMSE 1 m at sigma = {sigma_1m:.2f} m" in measured and holds.startswith("**conditional**")
    measured, holds = _claim(out, "the positioning error grows")
    for s, m in zip(sig, mean):
        assert f"{m:.3f} m at sigma {s:g} m" in measured
    assert holds.startswith("**yes**" if np.all(np.diff(mean) > 0) else "**no**")
    # at the default sigma of 1 m the error is metres, not "meter-level" (docs/design.md: about 3 m)
    assert 1.5 < float(np.interp(1.0, sig, mean)) < 5.0


def test_auxiliaries_at_range_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    plan = _plan(out, "deployment-1")
    d = np.array([np.linalg.norm(s.pop.positions_m[1:] - s.pop.positions_m[0], axis=1) for s in plan.sensors if s.pop])
    measured, holds = _claim(out, "auxiliary UAVs spread")
    assert f"{d.min():.1f}-{d.max():.1f} m" in measured
    usable = plan.scenario.uavs.max_range_m - plan.scenario.uavs.tracking_margin_m
    frac = float((d >= 0.95 * usable - 1e-6).mean())
    assert f"{100 * frac:.0f}% within 5% of that" in measured
    assert holds.startswith("**yes**" if frac >= 0.9 else "**no**")


def test_fig8_shows_every_period_when_their_paths_coincide() -> None:
    import itertools
    import sys

    import matplotlib.pyplot as plt

    from gcs.report import trajectories_figure
    from mission.studies import collection_study

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mission"))
    from export_plans import synthetic_plan  # a hand-built plan: no optimiser

    c = collection_study(synthetic_plan())
    labels = ["T = 50 s", "T = 100 s", "T = 200 s"]
    fig = trajectories_figure([c, c, c], labels, 10.0, "Fig. 8")  # the worst case: one path three times
    ax = fig.axes[0]
    lines = sorted((ln for ln in ax.get_lines() if ln.get_label() in labels), key=lambda ln: ln.get_zorder())
    assert [ln.get_label() for ln in lines] == labels
    styles = {(ln.get_linestyle(), ln.get_marker()) for ln in lines}
    assert len(styles) == len(lines)
    # each one drawn on top is narrower than every one beneath, so those still show round it
    for below, above in itertools.pairwise(lines):
        assert above.get_zorder() > below.get_zorder()
        assert above.get_linewidth() < below.get_linewidth()
    assert {t.get_text() for t in ax.get_legend().get_texts()} >= set(labels)
    plt.close(fig)


def test_fig14_draws_every_legend_entry_and_the_bound_is_not_hidden() -> None:
    import matplotlib.pyplot as plt

    from gcs.report import noise_figure
    from mission.studies import NoiseStudy

    sig = np.array([0.1, 0.3, 1.0, 3.0])
    bound = np.outer(sig, [3.0, 3.1, 2.9])
    rmse = bound * 1.002  # an efficient estimator: on its bound
    n = NoiseStudy(
        noise_std_m=sig, rmse_m=rmse, sqrt_crlb_m=bound, mean_rmse_m=rmse.mean(axis=1), trials=50,
        rmse_per_sigma=3.0, sigma_for_1m=1 / 3.0, linear_r2=1.0, log_variance_r2=0.9,
    )
    fig = noise_figure(n)
    ax = fig.axes[0]
    entries = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("CRLB" in e for e in entries) and any("RMSE" in e for e in entries)
    for e in entries:
        drawn = [ln for ln in ax.get_lines() if ln.get_label() == e and ln.get_visible()]
        assert drawn, e
        ln = drawn[0]
        assert np.isfinite(np.asarray(ln.get_ydata(), float)).sum() >= 2, e
        assert ln.get_linestyle() != "None" or ln.get_marker() not in ("None", "", None), e
    (bound_entry,) = [e for e in entries if "CRLB" in e]
    assert next(ln for ln in ax.get_lines() if ln.get_label() == bound_entry).get_linestyle() == "--"
    # no dashed bound lies under (or is swamped by) a solid line of its colour on the same data
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == bound.shape[1]
    for d in dashed:
        for s in ax.get_lines():
            if s.get_linestyle() == "-" and s.get_color() == d.get_color() and len(s.get_ydata()) == len(d.get_ydata()):
                assert not np.allclose(s.get_ydata(), d.get_ydata(), rtol=0.01) or s.get_linewidth() < d.get_linewidth()
    plt.close(fig)
