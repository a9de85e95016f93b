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
from mission.claims import LINEAR_R2, STATUSES, fit_r2
from mission.plan import Plan
from mission.scenario import default_scenario
from mission.studies import left_out_checks, reproduction_runs, reproduction_settings


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    out = tmp_path_factory.mktemp("reproduce")
    t0 = time.perf_counter()
    rc = main(["reproduce", "-o", str(out), "--quick", "--workers", "2", "-q"])
    assert rc == 0
    return out, time.perf_counter() - t0


def _claims(out: Path) -> dict[str, tuple[str, str]]:
    """The report's claim table: paper claim -> (measured, verdict)."""
    text = (out / "report.md").read_text()
    table = text.split("## Claims", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.strip().splitlines():
        if not line.startswith("|"):
            continue  # the legend above the table
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        assert len(cells) == 4, line
        rows[cells[1]] = (cells[2], cells[3])
    del rows["paper claim"], rows["---"]
    return rows


def _numbers(out: Path) -> dict:
    return json.loads((out / "numbers.json").read_text())


def _by_key(out: Path) -> dict[str, dict]:
    return {c["key"]: c for c in _numbers(out)["claims"]}


def _claim(out: Path, key: str) -> tuple[str, str]:
    """(measured, verdict) of the report's row for a claim key, checked against numbers.json."""
    c = _by_key(out)[key]
    measured, verdict = _claims(out)[c["claim"].replace("|", "\\|")]
    assert measured == c["measured"].replace("|", "\\|") and verdict.startswith(f"**{c['status']}**")
    return measured, c["status"]


def _plan(out: Path, label: str) -> Plan:
    return Plan.load(out / "plans" / label / "plan.json")


def test_quick_draws_every_figure(reproduced: tuple[Path, float]) -> None:
    # How long --quick takes is a benchmark figure (benchmarks/bench_sweep.py), not a test: a
    # wall-time bound fails whenever the machine is busy.
    out, _wall = reproduced
    report = (out / "report.md").read_text()
    assert len(FIGURES) == 12
    for name, _ in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 15_000, name
        assert f"({name})" in report, name


CLAIM_KEYS = {
    "fig3_linear", "pop_rule", "approach", "nearest_scheduled", "sleep", "service", "link", "horizon", "data_T", "data_near",
    "energy_speed", "energy_binds", "energy_similar", "energy_faster", "spread", "pso_fig5", "pso_fig13", "bcd_monotone",
    "noise_bound", "noise_log", "far_sensor", "meter_level", "data_requirement", "coverage",
}


def test_claim_table_is_filled_and_consistent_with_numbers_json(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    rows = _claims(out)
    numbers = _numbers(out)
    assert len(rows) == len(numbers["claims"])
    assert {c["key"] for c in numbers["claims"]} == CLAIM_KEYS
    report = (out / "report.md").read_text()
    departures = report.split("## Where our reading departs from the paper", 1)[1].split("\n## ", 1)[0]
    for c in numbers["claims"]:
        measured, verdict = rows[c["claim"].replace("|", "\\|")]
        assert measured == c["measured"] and re.search(r"\d", measured), c["key"]
        assert c["status"] in STATUSES and verdict.startswith(f"**{c['status']}** (criterion: "), c["key"]
        assert c["holds"] == {"yes": True, "no": False}.get(c["status"])
        assert c["reading"] and f"(`{c['key']}`): {c['reading']}" in departures, c["key"]
    # the quick run says what it left out, in the table and in its own section
    left = left_out_checks(reproduction_settings(True))
    assert numbers["left_out"] == list(left)
    measured, status = _claim(out, "coverage")
    assert status == "no" and all(x in measured for x in left)
    section = report.split("## Checks this run left out", 1)[1].split("\n## ", 1)[0]
    assert all(f"- {x}" in section for x in left)
    assert _by_key(out)["pso_fig13"]["status"] == "not checked"  # its reference is one of them


def _r2_status(lin: list[float]) -> str:
    ok = [x >= LINEAR_R2 for x in lin]
    return "yes" if all(ok) else ("no" if not any(ok) else "ambiguous")


def test_fig3_both_setups_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    f3 = _numbers(out)["fig3"]
    assert set(f3) == {"re-placed", "fixed"}
    lins = []
    for setup in ("re-placed", "fixed"):
        d, rmse = np.array(f3[setup]["distance_m"]), np.array(f3[setup]["rmse_m"])
        assert d.tolist() == list(reproduction_settings(True).distances_m)
        lin, quad = fit_r2(d, rmse, 1)[1], fit_r2(d, rmse, 2)[1]
        lins.append(lin)
        measured, _ = _claim(out, "fig3_linear")
        assert f"linear R^2 = {lin:.4f}, quadratic R^2 = {quad:.4f}" in measured
    assert _claim(out, "fig3_linear")[1] == _r2_status(lins)
    # the POP rule: does the nearest distance give the lowest bound, in each setup?
    measured, status = _claim(out, "pop_rule")
    nearest_best = []
    for setup in ("re-placed", "fixed"):
        d, b = np.array(f3[setup]["distance_m"]), np.array(f3[setup]["sqrt_crlb_m"])
        k = int(np.argmin(b))
        assert f"lowest {b[k]:.3f} m at {d[k]:g} m" in measured
        nearest_best.append(bool(b[0] <= b[k] * (1 + 1e-3)))
    assert status == _r2_status([1.0 if x else 0.0 for x in nearest_best])
    plan = _plan(out, "deployment-1")
    pops = np.array([np.linalg.norm(s.pop.positions_m[0] - s.estimate_m) for s in plan.sensors])
    assert f"UAV 1's POPs are {pops.min():.1f}-{pops.max():.1f} m from their sensors" in measured


def test_approach_and_service_recomputed_from_the_plans(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    measured, status = _claim(out, "approach")
    closer = []
    nearest_measured, _ = _claim(out, "nearest_scheduled")
    for label, name in (("deployment-1", "deployment 1"), ("deployment-2", "deployment 2")):
        plan = _plan(out, label)
        u = plan.uavs[0].positions_m
        s = plan.scenario.sensor_positions_m()
        closest = np.array([np.hypot(*(u - p).T).min() for p in s])
        # distance to the start-end segment (y = 0, x in [0, 1000] for the paper's start and end)
        straight = np.abs(s[:, 1])
        assert f"{name}: closest approach mean {closest.mean():.1f} m vs {straight.mean():.1f} m" in measured
        closer.append(bool((closest < straight).all()))
        slots = [int((plan.sensor_per_slot == j + 1).sum()) for j in range(len(s))]
        service, _ = _claim(out, "service")
        assert f"{name}: slots per sensor {', '.join(map(str, slots))}" in service
        # slot w is served from u[w]: the served sensor against the nearest one
        sched = np.asarray(plan.sensor_per_slot)
        dist = np.linalg.norm(u[None, 1:] - s[:, None], axis=-1)
        served = sched > 0
        share = float((np.argmin(dist, axis=0)[served] + 1 == sched[served]).mean())
        assert f"{name}: the served sensor is the nearest in {100 * share:.0f}% of {int(served.sum())} served slots" in nearest_measured
    assert status == ("yes" if all(closer) else "no" if not any(closer) else "conditional")


def test_horizon_and_data_claims_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    measured, status = _claim(out, "horizon")
    near, _ = _claim(out, "data_near")
    means, mins = [], []
    for t in (50, 100, 200):
        plan = _plan(out, f"T-{t}")
        assert plan.slots == t and len(plan.uavs) == 1
        u, sched = plan.uavs[0].positions_m, plan.sensor_per_slot
        s = plan.scenario.sensor_positions_m()
        per = [np.hypot(*(u[1:][sched == j + 1] - s[j]).T).mean() for j in range(len(s))]
        means.append(float(np.mean(per)))
        assert f"{means[-1]:.1f} m at T = {t} s" in measured
        closest = np.array([np.hypot(*(u - p).T).min() for p in s])
        assert f"T = {t} s: path {closest.min():.0f}-{closest.max():.0f} m from the sensors" in near
        mins.append(min(sp.data_bits for sp in plan.sensors))
    assert status == ("yes" if means[0] > means[1] > means[2] else "no")
    measured, status = _claim(out, "data_T")
    assert f"x{mins[1] / mins[0]:.3f} for T x2, x{mins[2] / mins[1]:.3f} for T x2" in measured
    assert status == ("yes" if mins[1] >= 1.98 * mins[0] and mins[2] >= 1.98 * mins[1] else "no")


def test_energy_claims_recomputed_from_runs_csv(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    rows = {r["label"]: r for r in csv.DictReader(io.StringIO((out / "runs.csv").read_text()))}
    assert set(rows) == {r.label for r in reproduction_runs(default_scenario(), reproduction_settings(True))}
    assert all(r["status"] == "ok" for r in rows.values())
    measured, status = _claim(out, "energy_binds")
    active = []
    for label in ("E-500kJ", "E-700kJ"):
        used_kj = float(rows[label]["uav1_energy_j"]) / 1e3
        assert f"at {label[2:5]} kJ UAV 1 uses {used_kj:.2f} kJ" in measured
        active.append("energy" in rows[label]["active_constraints"])
    assert status == ("yes" if all(active) else "no" if not any(active) else "conditional")
    lo, hi = _plan(out, "E-500kJ"), _plan(out, "E-700kJ")
    gap = np.linalg.norm(lo.uavs[0].positions_m - hi.uavs[0].positions_m, axis=1)
    measured, _ = _claim(out, "energy_similar")
    assert f"slot positions {gap.mean():.2f} m apart on average (at most {gap.max():.2f} m)" in measured
    speeds = []
    for label, r in sorted(((k, v) for k, v in rows.items() if k.startswith("E-")), key=lambda kv: float(kv[1]["uavs.energy_budget_j"])):
        plan = _plan(out, label)
        v = np.linalg.norm(np.diff(plan.uavs[0].positions_m, axis=0), axis=1) / plan.slot_s
        speeds.append((float(r["uavs.energy_budget_j"]), v.mean(), "energy" in r["active_constraints"]))
    measured, status = _claim(out, "energy_speed")
    for e, v, _ in speeds:
        assert f"{v:.2f} m/s at {e / 1e3:.1f} kJ" in measured
    assert sum(b for _, _, b in speeds) >= 2  # the sweep covers budgets that bind
    v = [x for _, x, _ in speeds]
    k = int(np.argmax(v))
    if all(b >= a * (1 - 1e-3) for a, b in zip(v, v[1:])):
        assert status == "yes"
    elif k >= 1 and all(b >= a * (1 - 1e-3) for a, b in zip(v[: k + 1], v[1 : k + 1])):
        assert status == "conditional"
    else:
        assert status == "no"


def test_noise_meter_level_and_far_sensor_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    numbers = _numbers(out)
    f14 = numbers["fig14"]
    sig, mean = np.array(f14["noise_std_m"]), np.array(f14["mean_rmse_m"])
    assert np.allclose(mean, np.array(f14["rmse_m"]).mean(axis=1))
    measured, status = _claim(out, "meter_level")
    at1 = float(mean[list(sig).index(1.0)])
    assert f"mean RMSE {at1:.2f} m at sigma = 1 m" in measured
    assert status == ("yes" if at1 <= 1.0 else "ambiguous" if at1 <= 10.0 else "no")
    measured, status = _claim(out, "noise_bound")
    for s, m in zip(sig, mean):
        assert f"{m:.3f} m" in measured and f"at sigma {s:g} m" in measured
    # the paper's "logarithmic growth": against the variance, two readings
    measured, status = _claim(out, "noise_log")
    r2_log, r2_sqrt = fit_r2(np.log(sig**2), mean, 1)[1], fit_r2(sig, mean, 1)[1]
    assert f"R^2 {r2_log:.4f} against ln(sigma^2), {r2_sqrt:.4f} against sqrt(sigma^2)" in measured
    slopes = np.diff(mean) / np.diff(sig**2)
    concave = bool(np.all(np.diff(slopes) < 0) and np.all(slopes > 0))
    assert status == _r2_status([float(r2_log >= r2_sqrt), float(concave)])
    # the far-sensor layout: the paper's with one sensor moved 100 m from UAV 1's path
    far = numbers["fig14_far"]
    plan = _plan(out, "deployment-1")
    sensors = np.array(far["sensors_m"])
    moved = np.flatnonzero(np.any(np.abs(sensors - plan.scenario.sensor_positions_m()) > 1e-9, axis=1))
    assert moved.size == 1
    k = int(moved[0])
    u = plan.uavs[0].positions_m
    dense = np.vstack([np.linspace(a, b, 50) for a, b in zip(u[:-1], u[1:])])
    assert np.linalg.norm(dense - sensors[k], axis=1).min() == pytest.approx(100.0, abs=2.6)
    rmse, d = np.array(far["rmse_m"]), np.array(far["pop_distance_m"])
    others = np.delete(np.arange(d.size), k)
    ratio = rmse[:, k] / rmse[:, others].max(axis=1)
    measured, status = _claim(out, "far_sensor")
    assert int(np.argmax(d)) == k and d[k] - d[others].max() > 30.0
    assert all(f"{x:.2f} x the next at sigma {s:g} m" in measured for s, x in zip(far["noise_std_m"], ratio))
    assert status == ("yes" if np.all(ratio >= 1.2) else "no")


def test_pso_and_bcd_recomputed(reproduced: tuple[Path, float]) -> None:
    out, _ = reproduced
    numbers = _numbers(out)
    p = numbers["pso"]["simple case (Fig. 5)"]
    ratio = np.array(p["final_cost"]) / p["reference_mean_crlb_m2"]
    assert len(ratio) == len(reproduction_settings(True).pso_seeds) and np.all(ratio >= 1 - 1e-9)
    measured, status = _claim(out, "pso_fig5")
    assert f"the swarm ends at {ratio.min():.3f}-{ratio.max():.3f} x it" in measured
    assert status == ("yes" if np.all(ratio <= 1.05) else "no" if np.median(ratio) > 1.05 else "conditional")
    traces = numbers["bcd"]
    assert set(traces) == {f"{d} {s}" for d in ("deployment-1", "deployment-2") for s in ("visit", "straight")}
    drops = [float(np.max(1 - np.array(h) / np.maximum.accumulate(h))) for h in traces.values()]
    measured, status = _claim(out, "bcd_monotone")
    assert f"largest drop below the best so far {max(drops):.2e}" in measured
    assert status == ("yes" if max(drops) <= 1e-5 else "no")


def test_a_folder_that_cannot_be_made_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    t0 = time.perf_counter()
    assert main(["reproduce", "-o", str(blocker / "out"), "--quick", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gcs reproduce: error:") and "Traceback" not in err
    assert time.perf_counter() - t0 < 5.0  # refused before any planning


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
