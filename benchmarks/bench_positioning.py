"""Sub-problem 2 on the paper scenario: time, quality against the large-budget optimum, estimator RMSE.

For each UAV 1 trajectory (sub-problem 1's real one when it solves, and the synthetic detour):
- time of solve_positioning (PSO restarts + polish + candidate table + trajectories), cvxpy
  imported beforehand (gcs plan has imported it for sub-problem 1 already);
- mean CRLB against reference_positioning (differential evolution per sensor and slot, branch
  and bound over slot combinations): ratio, goal <= 1.01;
- Monte-Carlo RMSE / sqrt(CRLB) at the planned POPs, sensor at its worst-case sample point,
  for range noise 0.1, 0.5, 1, 2, 5 m (goal <= 1.05 up to 2 m).

Run: python benchmarks/bench_positioning.py [--trials 4000] [--no-reference] [--uavs 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from mission.localise import monte_carlo
from mission.optimise.positioning import reference_positioning, solve_positioning
from mission.optimise.synthetic import synthetic_uav1_trajectory
from mission.scenario import default_scenario


def trajectories(scenario) -> list[tuple[str, np.ndarray]]:
    out = []
    try:
        from mission.optimise.collection import solve_collection

        t0 = time.perf_counter()
        u1 = solve_collection(scenario).positions_m
        out.append((f"sub-problem 1 ({time.perf_counter() - t0:.1f} s)", u1))
    except ImportError:
        pass
    out.append(("synthetic", synthetic_uav1_trajectory(scenario, pass_offset_m=15.0)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=4000)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--uavs", type=int, default=3)
    args = ap.parse_args()
    import cvxpy  # noqa: F401  (import cost is sub-problem 1's, not ours)

    sc = default_scenario().with_values(uavs={"count": args.uavs})
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores shared)")
    for name, u1 in trajectories(sc):
        t0 = time.perf_counter()
        res = solve_positioning(sc, u1)
        t_solve = time.perf_counter() - t0
        d = res.diagnostics
        print(f"\n== UAV 1: {name}, N = {args.uavs}")
        print(f"solve_positioning {t_solve:.2f} s   mean CRLB {res.mean_crlb_m2:.4f} m^2   per sensor {np.round(res.crlb_m2, 3)}")
        print(
            f"  PSO best {d.pso_mean_crlb_m2:.4f} (swarms {np.round(d.pso_restart_cost, 3)})  after polish/slot search "
            f"{d.polished_mean_crlb_m2:.4f} (gain {100 * d.polish_gain:.2f}%)  POP slots {[p.slot for p in res.pops]}"
        )
        print(f"  repairs/notes: {list(d.repair_actions)}  trajectory solves {d.trajectory_solves}")
        print(f"  energy {np.round(res.energy_j / 1e3, 2)} kJ  max speed {np.round(res.max_speed_mps, 3)} m/s")
        if not args.no_reference:
            t0 = time.perf_counter()
            ref = reference_positioning(sc, u1)
            t_ref = time.perf_counter() - t0
            print(
                f"  reference {ref.mean_crlb_m2:.4f} m^2 ({t_ref:.0f} s, certified {ref.certified}, {ref.combinations} combinations, "
                f"lower bound {ref.lower_bound_m2:.4f}, uncoupled {ref.uncoupled_mean_crlb_m2:.4f})  ratio {res.mean_crlb_m2 / ref.mean_crlb_m2:.4f}"
            )
        rng = np.random.default_rng(2024)
        for sigma in (0.1, 0.5, 1.0, 2.0, 5.0):
            ratios = []
            for m, pop in enumerate(res.pops):
                mc = monte_carlo(
                    pop.positions_m,
                    res.worst_point_m[m],
                    height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m,
                    range_noise_std_m=sigma,
                    trials=args.trials,
                    rng=rng,
                    prior_m=sc.sensor_positions_m()[m],
                )
                ratios.append(mc.ratio)
            print(f"  noise {sigma:4.1f} m: RMSE / sqrt(CRLB) per sensor {np.round(ratios, 3)}  max {max(ratios):.3f}")


if __name__ == "__main__":
    main()
