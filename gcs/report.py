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

from mission.fileio import write_atomic  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    """Render to memory, then write atomically: no half-written PNG if drawing fails."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, buf.getvalue())


# --- sweep summary ------------------------------------------------------------------------------------


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def plot_sweep_summary(rows: Sequence[Mapping[str, str]], fields: Sequence[str], path: Path, *, title: str = "sweep") -> Path:
    """Min data and mean CRLB against every numeric swept field (ok runs; failed runs as
    crosses on the axis), and the run status counts."""
    numeric = [f for f in fields if any(math.isfinite(_float(r.get(f, ""))) for r in rows)][:4]
    ncol = max(len(numeric), 1) + 1
    fig, axes = plt.subplots(2, ncol, figsize=(3.6 * ncol, 6.0), squeeze=False)
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] != "ok"]
    for j, f in enumerate(numeric):
        for i, (col, scale, label) in enumerate((("min_data_bits", 1e-6, "min data (Mbit)"), ("mean_crlb_m2", 1.0, "mean CRLB (m$^2$)"))):
            ax = axes[i, j]
            x = np.array([_float(r[f]) for r in ok])
            y = np.array([_float(r[col]) * scale for r in ok])
            ax.scatter(x, y, s=12, alpha=0.7, label="ok")
            if bad:
                xb = np.array([_float(r[f]) for r in bad])
                lo = np.nanmin(y) if np.isfinite(y).any() else 0.0
                ax.scatter(xb, np.full(xb.shape, lo), marker="x", color="tab:red", s=20, label="failed")
            ax.set_xlabel(f)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    if not numeric:
        for i in range(2):
            axes[i, 0].text(0.5, 0.5, "no numeric swept field", ha="center", va="center", transform=axes[i, 0].transAxes)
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
    return _save(fig, path)
