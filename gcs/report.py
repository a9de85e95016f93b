"""Figures (matplotlib, Agg) and the reproduction report. Numbers come from mission.studies;
this module only draws and writes."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on workers or CI, and no GUI backend warnings
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import FancyArrowPatch  # noqa: E402

from mission.fileio import write_atomic  # noqa: E402
from mission.optimise.positioning import PositioningOptions  # noqa: E402


def png_bytes(fig: Any, *, dpi: int = 110) -> bytes:
    """The figure as PNG bytes; closes it."""
    import io

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return buf.getvalue()


def _save(fig: Any, path: Path) -> Path:
    """Render to memory, then write atomically: no half-written PNG if drawing fails."""
    return write_atomic(path, png_bytes(fig))


# --- sweep summary ------------------------------------------------------------------------------------


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _ordinal(field: str, rows: Sequence[Mapping[str, str]]) -> bool:
    """Whether a swept field's values can stand on an x axis: numbers whose order means
    something. A seed is a number that only names a layout (seed 7 is no nearer seed 8 than
    seed 900), and a list or a word has no order at all."""
    key = field.rpartition(".")[2]
    if key == "seed" or key.endswith("_seed"):
        return False
    values = [r.get(field, "") for r in rows if r.get(field, "") != ""]
    return bool(values) and all(math.isfinite(_float(v)) for v in values)


def _run_label(row: Mapping[str, str], nominal: Sequence[str]) -> str:
    """What names a run on a per-run axis: its label, else its non-ordinal values (the seed)."""
    if row.get("label"):
        return row["label"]
    text = ", ".join(f"{f.rpartition('.')[2]} {row.get(f, '')}" for f in nominal)
    if not text:
        return f"run {row.get('index', '?')}"
    return text if len(text) <= 28 else text[:27] + "…"


_METRICS = (("min_data_bits", 1e-6, "min data (Mbit)"), ("mean_crlb_m2", 1.0, "mean CRLB (m$^2$)"))


def sweep_summary_figure(rows: Sequence[Mapping[str, str]], fields: Sequence[str], *, title: str = "sweep") -> Any:
    """Min data and mean CRLB against every ordinal swept field (ok runs; failed runs as
    crosses on the axis), or one bar per run when no swept field is ordinal (seeds, lists),
    and the run status counts."""
    ordinal = [f for f in fields if _ordinal(f, rows)][:4]
    nominal = [f for f in fields if not _ordinal(f, rows)]
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] != "ok"]
    per_run = min(max(len(rows) / 8.0, 1.0), 4.0)  # the per-run panel widens with the runs it labels
    ratios = [1.0] * len(ordinal) if ordinal else [per_run]
    ratios.append(1.0)
    fig, axes = plt.subplots(2, len(ratios), figsize=(3.6 * sum(ratios), 6.0), squeeze=False, gridspec_kw={"width_ratios": ratios})
    for j, f in enumerate(ordinal):
        others = [g for g in fields if g != f]
        for i, (col, scale, label) in enumerate(_METRICS):
            ax = axes[i, j]
            x = np.array([_float(r[f]) for r in ok])
            y = np.array([_float(r[col]) * scale for r in ok])
            # Runs that differ only in f (one seed's layout, say) are joined, so each one's trend
            # over f reads apart from the spread between layouts.
            groups: dict[tuple[str, ...], list[int]] = {}
            for k, r in enumerate(ok):
                groups.setdefault(tuple(r.get(g, "") for g in others), []).append(k)
            if others and any(len(g) > 1 for g in groups.values()) and len(groups) < len(ok):
                for idx in groups.values():
                    order = sorted(idx, key=lambda k: x[k])
                    ax.plot(x[order], y[order], "-", color="tab:blue", lw=0.6, alpha=0.3, zorder=1)
            ax.scatter(x, y, s=12, alpha=0.7, label="ok", zorder=2)
            if bad:
                xb = np.array([_float(r[f]) for r in bad])
                lo = np.nanmin(y) if np.isfinite(y).any() else 0.0
                ax.scatter(xb, np.full(xb.shape, lo), marker="x", color="tab:red", s=20, label="failed")
            ax.set_xlabel(f)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    if not ordinal:
        x = np.arange(len(rows))
        labels = [_run_label(r, nominal) for r in rows]
        step = max(1, math.ceil(len(rows) / 40))  # beyond ~40 ticks the labels overprint
        for i, (col, scale, label) in enumerate(_METRICS):
            ax = axes[i, 0]
            y = np.array([_float(r[col]) * scale if r["status"] == "ok" else math.nan for r in rows])
            ax.bar(x, np.nan_to_num(y, nan=0.0), width=0.7, color="tab:blue", alpha=0.8, label="ok")
            failed_at = [k for k, r in enumerate(rows) if r["status"] != "ok"]
            if failed_at:
                ax.scatter(failed_at, np.zeros(len(failed_at)), marker="x", color="tab:red", s=30, zorder=3, label="failed")
                ax.legend(fontsize=7)
            ax.set_xticks(x[::step])
            ax.set_xticklabels(labels[::step], rotation=60, ha="right", fontsize=7)
            ax.set_xlim(-0.6, len(rows) - 0.4)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3, axis="y")
        axes[1, 0].set_xlabel("run" + (f" ({', '.join(nominal)})" if nominal else ""))
    statuses = ["ok", "infeasible", "error"]
    counts = [sum(r["status"] == s for r in rows) for s in statuses]
    axes[0, -1].bar(statuses, counts, color=["tab:green", "tab:orange", "tab:red"])
    axes[0, -1].set_title("runs by status")
    solve = np.array([_float(r["solve_s"]) for r in rows])
    solve = solve[np.isfinite(solve)]
    if solve.size:
        axes[1, -1].hist(solve, bins=min(20, max(solve.size, 1)))
    axes[1, -1].set_xlabel("solve time per run (s)")
    fig.suptitle(f"{title}: {len(rows)} runs")
    fig.tight_layout()
    return fig


def plot_sweep_summary(rows: Sequence[Mapping[str, str]], fields: Sequence[str], path: Path, *, title: str = "sweep") -> Path:
    return _save(sweep_summary_figure(rows, fields, title=title), path)


# --- the reproduction ---------------------------------------------------------------------------------

from dataclasses import dataclass, field  # noqa: E402

from mission.claims import (  # noqa: E402

    Claim,

    window_starts,

)

from mission.studies import (  # noqa: E402

    BcdTrace,

    CollectionStudy,

    Convergence,

    DistanceStudy,

    FarSensorStudy,

    NoiseStudy,

    PositioningStudy,

    PowerCurve,

    PsoStudy,

    ReproductionSettings,

    SimpleCase,

)


@dataclass(frozen=True, kw_only=True)
class Reproduction:
    """Everything the report shows: the studies' numbers, the claims, the runs behind them."""

    settings: ReproductionSettings
    power: PowerCurve
    distance: DistanceStudy  # Fig. 3, auxiliaries re-placed at each distance
    distance_fixed: DistanceStudy  # Fig. 3, auxiliaries placed for the nearest distance and kept
    simple: SimpleCase
    deployments: tuple[CollectionStudy, ...]
    horizons: tuple[CollectionStudy, ...]
    energies: tuple[CollectionStudy, ...]
    failed_energies: tuple[tuple[float, str], ...]  # (E_max, error) of E_max runs that did not plan
    positioning: PositioningStudy
    convergence: Convergence
    noise: NoiseStudy
    pso_simple: PsoStudy  # Fig. 5's PSO from several seeds against the large-budget optimum
    pso_paper: PsoStudy | None  # the same on the paper scenario (Fig. 13); None when left out
    bcd: tuple[BcdTrace, ...]
    far: FarSensorStudy | None  # Fig. 14's far-sensor layout; None when it did not solve
    claims: tuple[Claim, ...]
    left_out: tuple[str, ...]  # the checks this run left out
    e_min_j: float
    rows: tuple[Mapping[str, str], ...]  # results rows of the sweep runs
    wall_s: float
    workers: str
    extra: Mapping[str, Any] = field(default_factory=dict)


def _circle(ax: Any, c: np.ndarray, r: float, **kw: Any) -> None:
    t = np.linspace(0, 2 * np.pi, 80)
    ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), **kw)


def _sensors(ax: Any, sensors: np.ndarray, r: float | np.ndarray, names: Sequence[str] | None = None) -> None:
    ax.scatter(sensors[:, 0], sensors[:, 1], marker="^", color="k", zorder=5, label="sensors")
    radii = np.broadcast_to(np.asarray(r, float), (len(sensors),))
    same = bool(np.all(radii == radii[0])) if len(radii) else True
    for j, s in enumerate(sensors):
        label = (f"uncertainty circles (r = {radii[0]:g} m)" if same else "uncertainty circles") if j == 0 else None
        _circle(ax, s, float(radii[j]), color="k", lw=0.6, alpha=0.5, label=label)
        ax.annotate(names[j] if names is not None else f"S{j + 1}", s, textcoords="offset points", xytext=(4, 4), fontsize=8)


def draw_site(ax: Any, site_m: np.ndarray, zones: Sequence[tuple[str, np.ndarray, float]]) -> None:
    """The site's boundary (dashed) and each no-fly zone (hatched) with its margin's outline."""
    from mission.geometry import convex_pieces, mitre_offset

    ring = np.vstack([site_m, site_m[:1]])
    ax.plot(ring[:, 0], ring[:, 1], "k--", lw=0.8, label="site boundary (inclusion fence)")
    for k, (name, poly, margin) in enumerate(zones):
        ax.fill(poly[:, 0], poly[:, 1], facecolor="0.75", edgecolor="k", hatch="//", lw=0.8, zorder=1, label="no-fly zones" if k == 0 else None)
        for i, piece in enumerate(convex_pieces(poly)):
            out = mitre_offset(piece, margin)
            out = np.vstack([out, out[:1]])
            ax.plot(out[:, 0], out[:, 1], color="0.4", lw=0.5, ls=":", label="zone margins" if k == 0 and i == 0 else None)
        c = poly.mean(axis=0)
        ax.annotate(name, c, ha="center", va="center", fontsize=8, zorder=2)


def _arrows(ax: Any, xy: np.ndarray, colour: Any, count: int = 3) -> None:
    """Arrow heads at evenly spaced distances along a path, pointing the way it is flown."""
    xy = np.asarray(xy, float)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    if arc[-1] <= 0.0:
        return
    for f in (np.arange(count) + 0.5) / count:
        at = f * arc[-1]
        i = int(np.clip(np.searchsorted(arc, at), 1, xy.shape[0] - 1))  # arc[i - 1] < at <= arc[i]: a moving segment
        d = (xy[i] - xy[i - 1]) / (arc[i] - arc[i - 1])
        p = xy[i - 1] + d * (at - arc[i - 1])
        # A head only, sized in points: a segment of 1/1000 of the path is just its direction.
        eps = 1e-3 * arc[-1]
        ax.add_patch(FancyArrowPatch(p - d * eps, p + d * eps, arrowstyle="-|>", mutation_scale=13, color=colour, lw=0.8, zorder=6, shrinkA=0, shrinkB=0))


def _ends(ax: Any, paths: Sequence[np.ndarray], colours: Sequence[Any]) -> None:
    """Start (circle) and end (square) of every path, each in its path's colour."""
    for k, marker, name in ((0, "o", "start"), (-1, "s", "end")):
        pts = np.array([np.asarray(xy)[k] for xy in paths])
        ax.scatter(pts[:, 0], pts[:, 1], marker=marker, s=45, c=list(colours), edgecolors="k", linewidths=0.8, zorder=7, label=name)


def _neutral_handles(legend: Any, labels: Sequence[str]) -> None:
    """Grey legend keys for entries drawn in every path's colour: the first path's colour alone
    would read as "that UAV only"."""
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        if text.get_text() in labels and handle is not None:
            if hasattr(handle, "set_facecolor"):
                handle.set_facecolor("0.85")
            else:
                handle.set_color("0.4")


def fig_power(p: PowerCurve, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(p.speed_mps, p.total_w, "k", lw=2, label="total")
    ax.plot(p.speed_mps, p.blade_w, label="blade profile")
    ax.plot(p.speed_mps, p.induced_w, label="induced")
    ax.plot(p.speed_mps, p.parasitic_w, label="parasitic")
    ax.scatter([p.min_power_speed_mps], [p.min_power_w], color="k", zorder=5)
    ax.set_xlabel("speed V (m/s)")
    ax.set_ylabel("power (W)")
    ax.set_title("Fig. 2: propulsion power")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def distance_figure(studies: Sequence[DistanceStudy]) -> Any:
    """Fig. 3 for each setup: RMSE (markers and line), sqrt(CRLB) (dashed) and the linear fit
    (dotted), one colour per setup."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for d, marker in zip(studies, "o^s"):
        line, = ax.plot(d.distance_m, d.rmse_m, marker + "-", label=f"RMSE, auxiliaries {d.setup} ({d.trials} trials)")
        ax.plot(d.distance_m, d.sqrt_crlb_m, "--", color=line.get_color(), label=f"sqrt(CRLB), {d.setup}")
        x = np.linspace(d.distance_m.min(), d.distance_m.max(), 100)
        ax.plot(x, np.polyval(d.linear_coef, x), ":", color=line.get_color(), label=f"linear fit, {d.setup}: R$^2$ = {d.linear_r2:.3f} (quadratic {d.quadratic_r2:.3f})")
    ax.set_xlabel("horizontal distance UAV 1 - sensor (m)")
    ax.set_ylabel("positioning error (m)")
    ax.set_title(f"Fig. 3: RMSE vs distance (sigma = {studies[0].range_noise_std_m:g} m)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def fig_distance(studies: Sequence[DistanceStudy], path: Path) -> Path:
    return _save(distance_figure(studies), path)


def fig_simple(s: SimpleCase, r_u: float, path: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5))
    _circle(a, s.uav1_m, s.max_range_m, color="tab:blue", ls="--", lw=0.8, label="R_max around UAV 1")
    if s.usable_range_m < s.max_range_m:
        _circle(a, s.uav1_m, s.usable_range_m, color="tab:blue", ls=":", lw=0.6, label="less the tracking margin")
    _circle(a, s.sensor_m, r_u, color="k", lw=0.8)
    a.scatter(*s.sensor_m, marker="^", color="k", label="sensor")
    a.scatter(*s.pops_m[0], s=60, color="tab:blue", label="UAV 1 POP")
    a.scatter(s.pops_m[1:, 0], s.pops_m[1:, 1], s=60, color="tab:orange", label="auxiliary POPs")
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title(f"Fig. 5(a): optimal POPs, CRLB {s.crlb_m2:.2f} m$^2$")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    b.plot(np.arange(s.history_cost.size), s.history_cost)
    b.set_xlabel("PSO iteration")
    b.set_ylabel("best cost: worst-case CRLB (m$^2$)")
    b.set_title("Fig. 5(b): convergence")
    b.grid(alpha=0.3)
    return _save(fig, path)


def deployment_figure(c: CollectionStudy, r_u: float, number: int) -> Any:
    fig, (a, b, r) = plt.subplots(1, 3, figsize=(16, 4.5))
    u = c.positions_m
    line, = a.plot(u[:, 0], u[:, 1], ".-", ms=3, label="UAV 1")
    a.plot([u[0, 0], u[-1, 0]], [u[0, 1], u[-1, 1]], ":", color="gray", label="straight line")
    _arrows(a, u, line.get_color())
    _ends(a, [u], [line.get_color()])
    _sensors(a, c.sensors_m, r_u)
    a.set_aspect("equal")
    a.set_title(f"Fig. {number}(a): UAV 1 trajectory ({c.label})")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    # Below the panel: the equal-aspect map is short, and any corner of it holds path or sensors.
    _neutral_handles(a.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.35), ncol=3), ("start", "end"))
    t = (np.arange(c.sensor_per_slot.size) + 0.5) * c.slot_s
    b.step(t, c.sensor_per_slot, where="mid")
    b.set_yticks(range(0, c.sensors_m.shape[0] + 1))
    b.set_yticklabels(["none"] + [f"S{j + 1}" for j in range(c.sensors_m.shape[0])])
    b.set_xlabel("t (s)")
    b.set_title(f"Fig. {number}(b): schedule (slots: {', '.join(str(int(x)) for x in c.slots_per_sensor)})")
    b.grid(alpha=0.3)
    for j in range(c.rates_bps.shape[0]):
        r.plot(t, c.rates_bps[j] / 1e6, lw=0.7, alpha=0.5, label=f"S{j + 1} (if served)")
    r.plot(t, c.rate_bps / 1e6, "k", lw=1.5, label="served")
    r.set_xlabel("t (s)")
    r.set_ylabel("worst-case rate (Mbit/s)")
    r.set_title(f"Fig. {number}(c): instantaneous rate")
    r.legend(fontsize=7)
    r.grid(alpha=0.3)
    return fig


def fig_deployment(c: CollectionStudy, r_u: float, number: int, path: Path) -> Path:
    return _save(deployment_figure(c, r_u, number), path)


TRAJECTORY_STYLES = (("-", "o"), ("--", "s"), ("-", "^"), ("-.", "D"))


def trajectories_figure(studies: Sequence[CollectionStudy], labels: Sequence[str], r_u: float, title: str) -> Any:
    fig, ax = plt.subplots(figsize=(8, 5))
    n = len(studies)
    for k, (c, lab) in enumerate(zip(studies, labels)):
        ls, marker = TRAJECTORY_STYLES[k % len(TRAJECTORY_STYLES)]
        # Runs often share a path (T = 100 and 200 s overfly the same sensors): each later one is
        # narrower and drawn on top, the one beneath pale and wide enough to show round it.
        wider = n - 1 - k
        ax.plot(
            c.positions_m[:, 0],
            c.positions_m[:, 1],
            ls=ls,
            marker=marker,
            markevery=max(1, c.positions_m.shape[0] // 12),
            ms=3.5 + 2.0 * wider,
            lw=1.3 + 1.8 * wider,
            alpha=0.45 if wider == n - 1 and n > 1 else 0.9,
            zorder=2 + k,
            label=lab,
        )
    if studies:
        _sensors(ax, studies[0].sensors_m, r_u)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # inside, it covered a sensor's loop
    ax.grid(alpha=0.3)
    return fig


def fig_trajectories(studies: Sequence[CollectionStudy], labels: Sequence[str], r_u: float, title: str, path: Path) -> Path:
    return _save(trajectories_figure(studies, labels, r_u, title), path)


def fig_data(horizons: Sequence[CollectionStudy], labels: Sequence[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    m = horizons[0].data_bits.size if horizons else 0
    width = 0.8 / max(len(horizons), 1)
    for k, (c, lab) in enumerate(zip(horizons, labels)):
        x = np.arange(m) + (k - (len(horizons) - 1) / 2) * width
        bars = ax.bar(x, c.data_bits / 1e6, width, label=f"{lab} (mean {c.data_bits.mean() / 1e6:.0f})")
        ax.axhline(c.data_bits.mean() / 1e6, color=bars.patches[0].get_facecolor(), ls="--", lw=0.8)
    ax.set_xticks(np.arange(m))
    ax.set_xticklabels([f"S{j + 1}" for j in range(m)])
    ax.set_ylabel("data uploaded (Mbit, worst case)")
    ax.set_title("Fig. 9: data per sensor and the mean (dashed)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig_speeds(energies: Sequence[CollectionStudy], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4))
    for c in energies:
        t = (np.arange(c.speeds_mps.size) + 0.5) * c.slot_s
        ax.plot(t, c.speeds_mps, label=f"E_max {c.energy_budget_j / 1e3:.1f} kJ (mean {c.mean_speed_mps:.1f} m/s)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("UAV 1 speed (m/s)")
    ax.set_title("Fig. 11: UAV 1 speed for different E_max")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def all_uavs_figure(
    p: PositioningStudy,
    r_u: float | np.ndarray,
    *,
    title: str,
    names: Sequence[str] | None = None,
    site: tuple[np.ndarray, Sequence[tuple[str, np.ndarray, float]]] | None = None,
) -> Any:
    fig, ax = plt.subplots(figsize=(9, 5.5))
    colours = []
    for n in range(p.positions_m.shape[0]):
        line, = ax.plot(p.positions_m[n, :, 0], p.positions_m[n, :, 1], lw=1, label=f"UAV {n + 1}")
        colours.append(line.get_color())
        _arrows(ax, p.positions_m[n], line.get_color())
    _ends(ax, list(p.positions_m), colours)
    for m in range(p.pops_m.shape[0]):
        pts = p.pops_m[m]
        ax.plot(np.append(pts[:, 0], pts[0, 0]), np.append(pts[:, 1], pts[0, 1]), "k-", lw=0.6)
        ax.scatter(pts[:, 0], pts[:, 1], s=25, color="red", zorder=6, label="POPs (one triangle per sensor)" if m == 0 else None)
    _sensors(ax, p.sensors_m, r_u, names)
    if site is not None:
        draw_site(ax, *site)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    # Outside the axes: eight entries inside would cover a path wherever they went.
    _neutral_handles(ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0)), ("start", "end"))
    ax.grid(alpha=0.3)
    return fig


def fig_all_uavs(p: PositioningStudy, r_u: float, path: Path, *, title: str = "Fig. 12: trajectories and POPs") -> Path:
    return _save(all_uavs_figure(p, r_u, title=f"{title} (mean CRLB {p.mean_crlb_m2:.2f} m$^2$)"), path)


def fig_convergence(c: Convergence, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for r, h in enumerate(c.history_cost):
        ax.plot(h, lw=2 if r == c.best_restart else 0.8, label=f"swarm {r + 1}" + (" (best)" if r == c.best_restart else ""))
    ax.axhline(c.final_mean_crlb_m2, color="k", ls="--", lw=0.8, label=f"after polish {c.final_mean_crlb_m2:.2f}")
    ax.set_yscale("log")
    ax.set_xlabel("PSO iteration")
    ax.set_ylabel("best cost: mean CRLB + penalties (m$^2$)")
    ax.set_title("Fig. 13: convergence of sub-problem 2")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def noise_figure(n: NoiseStudy) -> Any:
    fig, ax = plt.subplots(figsize=(7, 4))
    # The estimator meets the bound, so RMSE and sqrt(CRLB) coincide: the RMSE as markers on the
    # dashed bound shows both, where two lines would hide one under the other.
    ax.plot(n.noise_std_m, n.mean_rmse_m, "k-", lw=5, alpha=0.25, zorder=1, label="mean RMSE")
    points = [ax.plot(n.noise_std_m, n.rmse_m[:, j], "o", ms=5, zorder=3, label=f"S{j + 1} RMSE")[0] for j in range(n.rmse_m.shape[1])]
    for j, pt in enumerate(points):
        ax.plot(n.noise_std_m, n.sqrt_crlb_m[:, j], "--", lw=1.2, color=pt.get_color(), zorder=4, label="sqrt(CRLB), per sensor" if j == 0 else None)
    ax.axhline(1.0, color="gray", ls=":", label="1 m")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("range-difference noise sigma (m)")
    ax.set_ylabel("positioning error (m)")
    ax.set_title(f"Fig. 14: error vs noise ({n.trials} trials)")
    _neutral_handles(ax.legend(fontsize=8), ("sqrt(CRLB), per sensor",))
    ax.grid(alpha=0.3, which="both")
    return fig


def fig_noise(n: NoiseStudy, path: Path) -> Path:
    return _save(noise_figure(n), path)


FIGURES: tuple[tuple[str, str], ...] = (
    ("fig02_power.png", "Fig. 2: propulsion power and its three parts against speed"),
    ("fig03_rmse_distance.png", "Fig. 3: RMSE and sqrt(CRLB) against the UAV 1-sensor distance"),
    ("fig05_simple_case.png", "Fig. 5: simple case, optimal POPs and PSO convergence"),
    ("fig06_deployment1.png", "Fig. 6: deployment 1, trajectory, schedule, rate"),
    ("fig07_deployment2.png", "Fig. 7: deployment 2, trajectory, schedule, rate"),
    ("fig08_trajectories_T.png", "Fig. 8: UAV 1 trajectories for T = 50, 100, 200 s"),
    ("fig09_data_T.png", "Fig. 9: data per sensor and the mean for each T"),
    ("fig10_trajectories_Emax.png", "Fig. 10: UAV 1 trajectories for different E_max"),
    ("fig11_speed_Emax.png", "Fig. 11: UAV 1 speed for different E_max"),
    ("fig12_all_uavs.png", "Fig. 12: all UAVs' trajectories and POPs"),
    ("fig13_convergence.png", "Fig. 13: PSO convergence on the paper scenario"),
    ("fig14_error_noise.png", "Fig. 14: positioning error against noise"),
)


def draw_figures(r: Reproduction, out: Path, r_u: float) -> list[Path]:
    t_labels = [f"T = {c.duration_s:g} s" for c in r.horizons]
    e_labels = [f"E_max {c.energy_budget_j / 1e3:.1f} kJ" + (" (binds)" if c.energy_active else "") for c in r.energies]
    names = [n for n, _ in FIGURES]
    return [
        fig_power(r.power, out / names[0]),
        fig_distance([r.distance, r.distance_fixed], out / names[1]),
        fig_simple(r.simple, r_u, out / names[2]),
        fig_deployment(r.deployments[0], r_u, 6, out / names[3]),
        fig_deployment(r.deployments[1], r_u, 7, out / names[4]),
        fig_trajectories(r.horizons, t_labels, r_u, "Fig. 8: UAV 1 trajectories with different T", out / names[5]),
        fig_data(r.horizons, t_labels, out / names[6]),
        fig_trajectories(r.energies, e_labels, r_u, "Fig. 10: UAV 1 trajectories for different E_max", out / names[7]),
        fig_speeds(r.energies, out / names[8]),
        fig_all_uavs(r.positioning, r_u, out / names[9]),
        fig_convergence(r.convergence, out / names[10]),
        fig_noise(r.noise, out / names[11]),
    ]


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    esc = lambda x: str(x).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(esc(x) for x in row) + " |" for row in rows]
    return lines


def _holds(c: Claim) -> str:
    return c.status


def _f(x: float, fmt: str = ".3f") -> str:
    return "-" if not np.isfinite(x) else format(x, fmt)


def _departures(r: Reproduction) -> list[str]:
    """Where the setup itself departs from the paper (the per-claim readings follow)."""
    top = max(r.energies, key=lambda c: c.energy_budget_j) if r.energies else None
    pos = r.positioning
    out = [
        "- Propulsion constants: the paper gives none; we use Zeng et al. (2019). With them UAV 1 needs at least "
        f"{r.e_min_j / 1e3:.2f} kJ for T = {r.deployments[0].duration_s:g} s"
        + (f" and uses {top.energy_j / 1e3:.2f} kJ at E_max = {top.energy_budget_j / 1e3:g} kJ ({'binds' if top.energy_active else 'does not bind'})" if top else "")
        + ", so the paper's 500-700 kJ budgets do not shape our trajectories; the E_max sweep starts just above the least feasible energy.",
        f"- TDoA noise: the paper gives no sigma; the plans use sigma = {pos.range_noise_std_m:g} m of range-difference noise, and every "
        "error level (Figs. 3, 14, \"meter-level\") scales with it.",
        "- Uncertain sensor positions: the CRLB of a plan is the worst case over sample points of the uncertainty circle "
        f"(centre and {PositioningOptions().rings} rings), "
        "the rate the worst case at the circle's far side; Figs. 3 and 14's Monte Carlo put the true sensor at its rough position.",
        "- UAV 1's POP: the paper takes the trajectory point nearest the sensor; our planner searches the points within "
        f"{PositioningOptions().pop_search_m:g} m of it (see the pop_rule row).",
        f"- Range: the auxiliaries may go to {pos.usable_range_m:g} m of R_max = {pos.max_range_m:g} m (a tracking margin for flown paths).",
        "- Sub-problem 2: the paper's single swarm is followed by restarts, a local polish and a slot search; the auxiliaries' paths come from "
        "convex programmes between their POPs (least acceleration within every limit) rather than the paper's splines. Sub-problem 1: both a sensor-visiting and a straight initial path, the best kept; the binary schedule "
        "by an exact MILP; a BCD step that does not gain ends the descent.",
        "- UAVs launch and land at distinct points, and keep a minimum separation; Figs. 8-11 plan UAV 1 alone (its path does not depend on the "
        "auxiliaries).",
    ]
    return out


def distance_table(studies: Sequence[DistanceStudy]) -> list[str]:
    head = ["d (m)"] + [f"{k} ({d.setup})" for d in studies for k in ("RMSE (m)", "sqrt(CRLB) (m)")]
    rows = []
    for i, x in enumerate(studies[0].distance_m):
        rows.append([f"{x:g}"] + [f"{v:.3f}" for d in studies for v in (d.rmse_m[i], d.sqrt_crlb_m[i])])
    return _md_table(head, rows)


def _pso_lines(p: PsoStudy) -> list[str]:
    ref = p.reference_mean_crlb_m2
    L = [
        f"{p.label}: the paper's Algorithm 2 (one swarm of {p.particles} particles, {p.iterations} iterations) from {p.seeds.size} seeds, against the "
        + (f"large-budget optimum {ref:.4f} m^2" + ("" if p.reference_certified else " (not certified)") if np.isfinite(ref) else "no large-budget optimum (not computed in this run)")
        + ".",
        "",
    ]
    L += _md_table(
        ["seed", "first best cost (m^2)", "final best cost (m^2)", "/ optimum", "planner after polish (m^2)"],
        [
            (int(s), f"{h[0]:.4g}", f"{h[-1]:.4f}", _f(h[-1] / ref, ".4f") if np.isfinite(ref) else "-", f"{f:.4f}")
            for s, h, f in zip(p.seeds, p.history_cost, p.planner_mean_crlb_m2)
        ],
    )
    return L


def report_markdown(r: Reproduction) -> str:
    s = r.settings
    L: list[str] = [
        "# Reproduction of the paper's figures",
        "",
        f"Mode: {'quick' if s.quick else 'full'}; wall time {r.wall_s:.1f} s on {r.workers}. "
        "Every number below is measured by this run (`gcs reproduce`); the figures are the PNGs beside this file.",
        "Scenario: the built-in paper preset (`gcs scenario`): Table I with the project's decisions on the paper's gaps (docs/design.md: Zeng et al.'s "
        "propulsion constants, range-difference noise sigma = 1 m, uncertainty radius 10 m, distinct launch points) and the "
        "planner's own margins.",
        "",
        "## Claims",
        "",
        "Each verdict comes from a criterion computed from this run's figures, stated beside it: **yes** / **no**; **conditional** (holds "
        "only in part, e.g. on the figures' layouts but not on every random one); **ambiguous** (the paper's words admit two readings and "
        "they disagree); **not checked** (this run lacks what the criterion needs). Rows marked (implied) follow from the paper's text, "
        "(sanity check) test our own numbers, (coverage) says what the run left out.",
        "",
    ]
    L += _md_table(
        ["fig.", "paper claim", "what we measured", "holds?"],
        [(c.figure, c.claim, c.measured, f"**{c.status}** (criterion: {c.criterion})") for c in r.claims],
    )
    L += ["", "## Where our reading departs from the paper", "", "The setup:", ""]
    L += _departures(r)
    L += ["", "How each claim is read:", ""]
    L += [f"- {c.where}, *{c.claim}* (`{c.key}`): {c.reading}" for c in r.claims]
    L += ["", "## Checks this run left out", ""]
    L += [f"- {x}" for x in r.left_out] if r.left_out else ["None."]
    p = r.power
    d, df = r.distance, r.distance_fixed
    L += [
        "",
        "## Fig. 2: propulsion power",
        "",
        "![Fig. 2](fig02_power.png)",
        "",
        f"Hover {p.hover_w:.2f} W; least power {p.min_power_w:.2f} W at {p.min_power_speed_mps:.1f} m/s; "
        f"{p.power_at_vmax_w:.2f} W at V_max = {p.speed_mps.max():g} m/s.",
        "",
        "## Fig. 3: RMSE against the UAV 1-sensor distance",
        "",
        "![Fig. 3](fig03_rmse_distance.png)",
        "",
        f"UAV 1 at the origin, the sensor at (d, 0), the two auxiliaries at R_max; sigma = {d.range_noise_std_m:g} m, {d.trials} trials per point, "
        "Chan + Gauss-Newton ML estimator. The paper does not say where the auxiliaries are, so two setups: **re-placed** at the angles "
        f"(a {s.angle_step_deg:g} degree grid) that minimise the CRLB for each d, and **fixed** at the angles best for the nearest d, kept as "
        "the sensor moves out.",
        "",
    ]
    L += _md_table(
        ["setup", "linear R^2", "quadratic R^2", "lowest sqrt(CRLB) at", "nearest d's sqrt(CRLB)"],
        [
            (x.setup, f"{x.linear_r2:.4f}", f"{x.quadratic_r2:.4f}", f"{x.distance_m[int(np.argmin(x.sqrt_crlb_m))]:g} m ({x.sqrt_crlb_m.min():.3f} m)", f"{x.sqrt_crlb_m[0]:.3f} m")
            for x in (d, df)
        ],
    )
    L += [""]
    L += distance_table([d, df])
    sc = r.simple
    L += [
        "",
        "## Fig. 5: the simple case",
        "",
        "![Fig. 5](fig05_simple_case.png)",
        "",
        f"u1 = (0, 0), s = (20, 100), N = 3, R_max = {sc.max_range_m:g} m (usable {sc.usable_range_m:g} m), the sensor's uncertainty radius as in Table I. "
        f"Auxiliary POPs: {', '.join(f'({x:.1f}, {y:.1f})' for x, y in sc.pops_m[1:])} m, at {', '.join(f'{x:.2f}' for x in sc.aux_distance_m)} m "
        f"from UAV 1. PSO best cost {sc.first_cost:.3g} -> {sc.history_cost[-1]:.3g} m^2; worst-case CRLB after polish {sc.crlb_m2:.3f} m^2.",
        "",
    ]
    L += _pso_lines(r.pso_simple)
    L += [""]
    for k, (c, num) in enumerate(zip(r.deployments, (6, 7))):
        dist = c.distances_m()
        wakes: dict[int, list[str]] = {}
        for j, w in window_starts(c.sensor_per_slot):
            wakes.setdefault(j, []).append(f"{w}: {dist[j, w]:.0f} m")
        L += [
            f"## Fig. {num}: deployment {k + 1}",
            "",
            f"![Fig. {num}](fig0{num}_deployment{k + 1}.png)",
            "",
        ]
        L += _md_table(
            ["sensor", "position (m)", "closest approach (m)", "from straight line (m)", "slots", "wake-ups (slot: distance)", "data (Mbit)"],
            [
                (
                    f"S{j + 1}", f"({c.sensors_m[j, 0]:.0f}, {c.sensors_m[j, 1]:.0f})", f"{c.closest_m[j]:.1f}", f"{c.straight_m[j]:.1f}",
                    int(c.slots_per_sensor[j]), ", ".join(wakes.get(j, [])) or "-", f"{c.data_bits[j] / 1e6:.1f}",
                )
                for j in range(c.sensors_m.shape[0])
            ],
        )
        L += ["", f"UAV 1 energy {c.energy_j / 1e3:.2f} kJ of {c.energy_budget_j / 1e3:.0f} kJ, mean speed {c.mean_speed_mps:.2f} m/s.", ""]
    L += [
        "## Figs. 8-9: mission period T",
        "",
        "![Fig. 8](fig08_trajectories_T.png)",
        "",
        "![Fig. 9](fig09_data_T.png)",
        "",
        "These runs (and those of Figs. 10-11) plan UAV 1 only (`uavs.count = 1`: sub-problem 1); its path does not depend on "
        "the auxiliaries.",
        "",
    ]
    L += _md_table(
        ["T (s)", "mean distance while serving (m)", "mean closest approach (m)", "min data (Mbit)", "mean data (Mbit)", "energy (kJ)"],
        [(f"{c.duration_s:g}", f"{np.nanmean(c.service_m):.1f}", f"{c.closest_m.mean():.1f}", f"{c.data_bits.min() / 1e6:.1f}", f"{c.data_bits.mean() / 1e6:.1f}", f"{c.energy_j / 1e3:.2f}") for c in r.horizons],
    )
    binding = [c for c in r.energies if c.energy_active]
    free = [c for c in r.energies if not c.energy_active]
    L += [
        "",
        "## Figs. 10-11: energy budget E_max",
        "",
        "![Fig. 10](fig10_trajectories_Emax.png)",
        "",
        "![Fig. 11](fig11_speed_Emax.png)",
        "",
        f"With Zeng et al.'s constants UAV 1 needs at least {r.e_min_j / 1e3:.2f} kJ to fly start to end in "
        f"{r.energies[0].duration_s:g} s (min_energy_j). In this run E_max binds in {len(binding)} of {len(r.energies)} runs"
        + (f", up to {max(c.energy_budget_j for c in binding) / 1e3:.1f} kJ" if binding else "")
        + (f"; from {min(c.energy_budget_j for c in free) / 1e3:.1f} kJ on it does not (UAV 1 uses at most {max(c.energy_j for c in free) / 1e3:.2f} kJ)" if free else "")
        + ".",
        "",
    ]
    L += _md_table(
        ["E_max (kJ)", "binds", "used (kJ)", "mean speed (m/s)", "path (m)", "min data (Mbit)"],
        [(f"{c.energy_budget_j / 1e3:.1f}", "yes" if c.energy_active else "no", f"{c.energy_j / 1e3:.2f}", f"{c.mean_speed_mps:.2f}", f"{c.path_length_m:.0f}", f"{c.data_bits.min() / 1e6:.1f}") for c in r.energies],
    )
    for e, err in r.failed_energies:
        L.append(f"| {e / 1e3:.1f} | - | infeasible: {err} | | | |")
    pos, n = r.positioning, r.noise
    L += [
        "",
        "## Figs. 12-14: positioning",
        "",
        "![Fig. 12](fig12_all_uavs.png)",
        "",
        "![Fig. 13](fig13_convergence.png)",
        "",
        "![Fig. 14](fig14_error_noise.png)",
        "",
        f"Mean worst-case CRLB {pos.mean_crlb_m2:.3f} m^2 at sigma = {pos.range_noise_std_m:g} m. Auxiliary-UAV 1 distances at the POPs "
        f"{pos.aux_distance_m.min():.2f}-{pos.aux_distance_m.max():.2f} m (R_max {pos.max_range_m:g} m; the planner keeps "
        f"uavs.tracking_margin_m inside it, so {pos.usable_range_m:g} m is as far as it goes). UAV 1's POPs are "
        + ", ".join(f"{x:.1f}" for x in np.linalg.norm(pos.pops_m[:, 0] - pos.sensors_m, axis=1))
        + " m from their sensors. "
        f"Fig. 14 puts the true sensor at its rough position and draws {n.trials} noise realisations per sigma at the plan's POPs; "
        f"RMSE = {n.rmse_per_sigma:.3f} sigma, so 1 m needs sigma <= {n.sigma_for_1m:.2f} m.",
        "",
    ]
    if r.pso_paper is not None:
        L += _pso_lines(r.pso_paper) + [""]
    L += _md_table(
        ["sigma (m)", *[f"S{j + 1} RMSE (m)" for j in range(n.rmse_m.shape[1])], "mean (m)"],
        [(f"{s_:g}", *[f"{x:.3f}" for x in n.rmse_m[k]], f"{n.mean_rmse_m[k]:.3f}") for k, s_ in enumerate(n.noise_std_m)],
    )
    f = r.far
    if f is not None:
        j = f.far_index
        L += [
            "",
            f"Far-sensor layout: the paper's, with S{j + 1} moved from ({f.moved_from_m[0]:.0f}, {f.moved_from_m[1]:.0f}) to "
            f"({f.sensors_m[j, 0]:.0f}, {f.sensors_m[j, 1]:.0f}), {f.path_distance_m[j]:.0f} m from the paper plan's UAV 1 path; sub-problem 2 "
            "placed every POP again on that path. UAV 1's POPs are "
            + ", ".join(f"{x:.1f}" for x in f.pop_distance_m)
            + " m from their sensors.",
            "",
        ]
        L += _md_table(
            ["sigma (m)", *[f"S{k + 1} RMSE (m)" for k in range(f.rmse_m.shape[1])]],
            [(f"{s_:g}", *[f"{x:.3f}" for x in f.rmse_m[k]]) for k, s_ in enumerate(f.noise_std_m)],
        )
    L += ["", "## BCD (Algorithm 1), traced", ""]
    if r.bcd:
        L += [
            "Max-min data (relaxed schedule) after each iteration, from each of the planner's initial paths, without the planner's stop at a "
            "step that does not gain:",
            "",
        ]
        L += _md_table(
            ["deployment, start", "Mbit per iteration", "ended early"],
            [(f"{t.label}, {k}", ", ".join(f"{x / 1e6:.4f}" for x in h), t.stopped[k] or "-") for t in r.bcd for k, h in t.history_bits.items()],
        )
    else:
        L.append("No BCD trace ran.")
    L += ["", "## Runs", "", "The sweep runs behind Figs. 6-13 (also in runs.csv; plans in plans/<label>/plan.json):", ""]
    L += _md_table(
        ["label", "run id", "status", "min data (Mbit)", "mean CRLB (m^2)", "UAV 1 energy (kJ)", "solve (s)"],
        [
            (
                row["label"],
                row["run_id"],
                row["status"],
                f"{_float(row['min_data_bits']) / 1e6:.1f}",
                row["mean_crlb_m2"] and f"{_float(row['mean_crlb_m2']):.3f}",
                f"{_float(row['uav1_energy_j']) / 1e3:.2f}",
                f"{_float(row['solve_s']):.1f}",
            )
            for row in r.rows
        ],
    )
    L.append("")
    return "\n".join(L)
