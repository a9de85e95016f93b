"""`gcs reproduce -o DIR [--quick]`: the paper's figures from our code, and a report of its claims.

The multi-run figures (two deployments, T, E_max) are sweep runs on Dask (gcs.sweep), and the
single studies (Fig. 3's Monte Carlo in two setups, Fig. 5's simple case and its PSO from several
seeds against the large-budget optimum, Fig. 13's convergence, Fig. 14's far-sensor layout, the
BCD traces) are tasks on the same cluster. mission.studies judges every claim from them. Writes DIR/fig*.png, DIR/report.md, DIR/numbers.json (the numbers behind
the claims), DIR/runs.csv (one row per sweep run) and DIR/plans/<label>/plan.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs.commands.sweep import add_cluster_options
from gcs.sweep import ProgressBar, RunOutcome, csv_line, dask_client, submit_runs
from mission.errors import PlannerError
from mission.fileio import write_atomic
from mission.sweep import columns, run_fields


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's figures as PNGs and DIR/report.md with its claims checked")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument("--quick", action="store_true", help="fewer Monte Carlo trials and grid points, and no check that needs minutes (the report lists them; about 30 s on 2 cores)")
    add_cluster_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, float) and not np.isfinite(x):
        return None  # JSON has no NaN or infinity
    if isinstance(x, (np.floating, np.integer)):
        return _jsonable(x.item())
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _claim_dict(c: Any) -> dict[str, Any]:
    """A mission.studies.Claim as JSON."""
    return {
        "key": c.key,
        "figure": c.figure,
        "kind": c.kind,
        "claim": c.claim,
        "reading": c.reading,
        "measured": c.measured,
        "status": c.status,
        "holds": c.holds,
        "criterion": c.criterion,
        "numbers": _jsonable(dict(c.numbers)),
    }


_SHORT = {"yes": "yes", "no": "no", "conditional": "cond", "ambiguous": "ambig", "not checked": "skip"}


def _result(future: Any, what: str, say: Any) -> Any:
    """A study's result, or None (said on stderr) when it raised: the report then marks the
    claims that needed it as not checked instead of losing every other figure."""
    try:
        return future.result()
    except PlannerError as exc:
        say(f"{what} failed: {exc}")
        return None


def run(args: argparse.Namespace) -> int:
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)  # a folder that cannot be made fails now, not after minutes of work
    # The studies import the optimiser (cvxpy) and the report matplotlib: only when running,
    # so `gcs reproduce --help` stays quick.
    from gcs.report import FIGURES, Reproduction, draw_figures, report_markdown
    from mission.optimise.collection import min_energy_j
    from mission.plan import Plan
    from mission.scenario import default_scenario
    from mission.studies import (
        LayoutStudy,
        bcd_trace,
        claims,
        collection_study,
        convergence,
        distance_study,
        far_sensor_study,
        left_out_checks,
        noise_study,
        positioning_study,
        power_curve,
        pso_study,
        reproduction_runs,
        reproduction_settings,
        simple_case,
        simple_pso_study,
    )

    def say(message: str) -> None:
        if not args.quiet:
            print(f"[reproduce] {message}", file=sys.stderr, flush=True)

    settings = reproduction_settings(args.quick)
    base = default_scenario()
    runs = reproduction_runs(base, settings)
    # Equal scenarios (T = 100 s and E_max = 700 kJ are the same UAV 1 plan) are planned once.
    unique: dict[str, Any] = {}
    for r in runs:
        unique.setdefault(r.run_id, r)
    t0 = time.perf_counter()
    by_id: dict[str, RunOutcome] = {}
    with dask_client(workers=args.workers, scheduler=args.scheduler) as client:
        workers = len(client.scheduler_info().get("workers", {}))
        say(f"{len(unique)} plans and the single studies on {workers} Dask worker(s)")
        simple_f = client.submit(simple_case, base, pure=False, key="fig5-simple-case")
        dist_f = {
            setup: client.submit(
                distance_study, base, settings.distances_m, trials=settings.distance_trials, seed=settings.seed,
                angle_step_deg=settings.angle_step_deg, setup=setup, pure=False, key=f"fig3-distance-{setup}",
            )
            for setup in ("re-placed", "fixed")
        }
        pso5_f = client.submit(simple_pso_study, base, settings.pso_seeds, pure=False, key="fig5-pso-seeds")
        bcd_f = [
            client.submit(bcd_trace, r.scenario, iterations=settings.bcd_trace_iterations, label=r.label, pure=False, key=f"bcd-trace-{r.label}")
            for r in runs[:2]
        ]
        first = runs[0]  # deployment 1: the paper scenario, behind Figs. 12-14
        later: dict[str, Any] = {}
        bar = ProgressBar(len(unique), quiet=args.quiet)

        def on_done(o: RunOutcome) -> None:
            by_id[o.run_id] = o
            bar(o)
            if o.run_id == first.run_id and o.plan is not None:
                # These need the paper plan's UAV 1 path; they run while the other plans do.
                # Fig. 13 needs the PSO history, which make_plan does not keep: sub-problem 2 again
                # on this path (same seed, same swarms).
                u1 = o.plan.uavs[0].positions_m
                later["conv"] = client.submit(convergence, o.plan.scenario, u1, pure=False, key="fig13-convergence")
                later["far"] = client.submit(
                    far_sensor_study, o.plan, settings.noise_std_m, distance_m=settings.far_sensor_m, trials=settings.noise_trials,
                    seed=settings.seed, pure=False, key="fig14-far-sensor",
                )
                if settings.pso_reference_paper:
                    later["pso13"] = client.submit(
                        pso_study, o.plan.scenario, u1, settings.pso_seeds, label="paper scenario (Fig. 13)", pure=False, key="fig13-pso-reference",
                    )

        submit_runs(client, list(unique.values()), keep_plan=True, on_done=on_done)
        plans: dict[str, Plan] = {}
        outcomes: dict[str, RunOutcome] = {}
        for r in runs:
            o = by_id[r.run_id]
            outcomes[r.label] = o
            if o.plan is not None:
                plans[r.label] = o.plan
        needed = ["deployment-1", "deployment-2"] + [r.label for r in runs if r.label.startswith("T-")]  # the figures need these
        for label in needed:
            if label not in plans:
                raise PlannerError(f"reproduce: run {label} did not plan: {outcomes[label].row['error']}")
        plan1 = plans["deployment-1"]
        say("Monte Carlo of Fig. 14 at the POPs")
        noise = noise_study(plan1, settings.noise_std_m, trials=settings.noise_trials, seed=settings.seed)
        say("waiting for the single studies (Figs. 3, 5, 13, 14 and the BCD traces)")
        simple = simple_f.result()
        dist = {k: f.result() for k, f in dist_f.items()}
        pso5 = pso5_f.result()
        bcd = [t for t in (_result(f, "BCD trace", say) for f in bcd_f) if t is not None]
        conv = later["conv"].result()
        far = _result(later["far"], "Fig. 14's far-sensor layout", say)
        pso13 = None
        if "pso13" in later:
            say("waiting for the large-budget PSO reference on the paper scenario (about a minute)")
            pso13 = _result(later["pso13"], "Fig. 13's large-budget reference", say)
    say("judging the claims")
    deployments = (collection_study(plans["deployment-1"], "deployment 1"), collection_study(plans["deployment-2"], "deployment 2"))
    horizons = tuple(collection_study(plans[r.label], r.label) for r in runs if r.label.startswith("T-"))
    e_runs = sorted((r for r in runs if r.label.startswith("E-")), key=lambda r: r.scenario.uavs.energy_budget_j)
    energies = tuple(collection_study(plans[r.label], r.label) for r in e_runs if r.label in plans)
    failed_e = tuple((r.scenario.uavs.energy_budget_j, outcomes[r.label].row["error"]) for r in e_runs if r.label not in plans)
    pos = positioning_study(plan1)
    layouts = []
    left_out = list(left_out_checks(settings))
    for seed in settings.robustness_seeds:
        labels = [f"layout-{seed}"] + [f"layout-{seed}-T-{t:g}" for t in settings.horizons_s]
        if all(lab in plans for lab in labels):
            layouts.append(
                LayoutStudy(
                    label=f"layout {seed}",
                    collection=collection_study(plans[labels[0]], labels[0]),
                    positioning=positioning_study(plans[labels[0]]),
                    horizons=tuple(collection_study(plans[lab], lab) for lab in labels[1:]),
                )
            )
        else:  # listed in runs.csv with its error; the claims are not checked on it
            left_out.append(f"random layout {seed}: a run did not plan")
    if far is None:
        left_out.append("Fig. 14's far-sensor layout: sub-problem 2 did not solve it")
    if settings.pso_reference_paper and pso13 is None:
        left_out.append("Fig. 13: the large-budget reference did not solve")
    refused = [r.label for r in runs if outcomes[r.label].plan is None and str(outcomes[r.label].row.get("error", "")).startswith("data:")]
    cl = claims(
        distance=dist["re-placed"], distance_fixed=dist["fixed"], deployments=deployments, horizons=horizons, energies=energies,
        positioning=pos, simple=simple, conv=conv, noise=noise, pso_simple=pso5, pso_paper=pso13, bcd=bcd, far=far,
        paper_budgets_j=settings.energy_paper_j, refused_for_data=refused, left_out=left_out, layouts=layouts,
    )
    # A shared outcome (T = 100 s is E_max = 700 kJ) is listed under each run with that run's own fields.
    fields = sorted({f for r in runs for f, _ in r.values})
    rows = tuple({**{k: v for k, v in outcomes[r.label].row.items() if k not in fields}, **run_fields(r)} for r in runs)
    wall = time.perf_counter() - t0
    rep = Reproduction(
        settings=settings,
        power=power_curve(base),
        distance=dist["re-placed"],
        distance_fixed=dist["fixed"],
        simple=simple,
        deployments=deployments,
        horizons=horizons,
        energies=energies,
        failed_energies=failed_e,
        positioning=pos,
        convergence=conv,
        noise=noise,
        pso_simple=pso5,
        pso_paper=pso13,
        bcd=tuple(bcd),
        far=far,
        claims=cl,
        left_out=tuple(left_out),
        e_min_j=min_energy_j(base),
        rows=rows,
        wall_s=wall,
        workers=f"{workers} Dask worker(s)" + (f" at {args.scheduler}" if args.scheduler else " (local cluster)"),
    )
    say("drawing figures")
    paths = draw_figures(rep, out, base.sensors.uncertainty_radius_m)
    cols = columns(fields)
    paths.append(write_atomic(out / "runs.csv", "".join(csv_line(cols, row) for row in [{c: c for c in cols}, *rows])))
    for label, plan in plans.items():
        paths.append(plan.save(out / "plans" / label / "plan.json"))
    numbers = {
        "mode": "quick" if args.quick else "full",
        "wall_s": wall,
        "workers": workers,
        "claims": [_claim_dict(c) for c in cl],
        "left_out": left_out,
        "fig2": {"hover_w": rep.power.hover_w, "min_power_w": rep.power.min_power_w, "min_power_speed_mps": rep.power.min_power_speed_mps, "power_at_vmax_w": rep.power.power_at_vmax_w},
        "fig3": {
            d.setup: {"distance_m": d.distance_m, "rmse_m": d.rmse_m, "sqrt_crlb_m": d.sqrt_crlb_m, "linear_r2": d.linear_r2, "quadratic_r2": d.quadratic_r2, "trials": d.trials}
            for d in dist.values()
        },
        "fig5": {"pops_m": simple.pops_m, "crlb_m2": simple.crlb_m2, "history_cost": simple.history_cost},
        "pso": {
            p.label: {"seeds": p.seeds, "final_cost": p.history_cost[:, -1], "planner_mean_crlb_m2": p.planner_mean_crlb_m2, "reference_mean_crlb_m2": p.reference_mean_crlb_m2}
            for p in (pso5, pso13) if p is not None
        },
        "bcd": {f"{t.label} {k}": h for t in bcd for k, h in t.history_bits.items()},
        "fig13": {"history_cost": conv.history_cost, "best_restart": conv.best_restart, "final_mean_crlb_m2": conv.final_mean_crlb_m2},
        "fig14": {"noise_std_m": noise.noise_std_m, "rmse_m": noise.rmse_m, "sqrt_crlb_m": noise.sqrt_crlb_m, "mean_rmse_m": noise.mean_rmse_m, "sigma_for_1m": noise.sigma_for_1m, "trials": noise.trials},
        "fig14_far": None if far is None else {"sensors_m": far.sensors_m, "far_index": far.far_index, "moved_from_m": far.moved_from_m, "pop_distance_m": far.pop_distance_m, "path_distance_m": far.path_distance_m, "rmse_m": far.rmse_m, "noise_std_m": far.noise_std_m},
        "e_min_j": rep.e_min_j,
        "figures": [name for name, _ in FIGURES],
    }
    paths.append(write_atomic(out / "numbers.json", json.dumps(_jsonable(numbers), indent=1, allow_nan=False) + "\n"))
    paths.append(write_atomic(out / "report.md", report_markdown(rep)))
    print(f"reproduced      {len(FIGURES)} figures, {len(unique)} plans, {len(cl)} claims in {wall:.1f} s ({'quick' if args.quick else 'full'})")
    for c in cl:
        print(f"claim           [{_SHORT[c.status]:>5}] {c.where}: {c.claim}")
    for path in paths:
        if path.suffix != ".json" or path.name == "numbers.json":
            print(f"wrote           {path}")
    return 0
