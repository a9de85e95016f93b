"""An independent reference for sub-problem 1: the paper's Algorithm 1 written from the paper and
the design's decisions on its gaps (below), sharing no code with `mission` (the scenario's
numbers are the only input taken from it).

Block coordinate descent between (sP1-1), the linear programme of the relaxed schedule for a
fixed trajectory (scipy's HiGHS), and (sP1-4), the successive convex approximation of UAV 1's
trajectory for a fixed schedule (cvxpy with Clarabel, one parametrised problem compiled once and
re-solved with new tangent points). Its start is the straight line from u_s to u_e at constant
speed (the paper names no other), and it stops at l_max = 30 iterations or when the max-min data
gains less than 1e-4 of itself in an iteration.

The worst case is the design's: a sensor's data rate is taken at the farthest point of its
uncertainty circle, horizontal distance ||u - s|| + r_u. Eq. 25 uses the affine lower bound of
||v||^2 at v^l (the norm product as printed is not convex), and (P6b) divides by I_min. Units
are scaled as the design's numerical lessons say: positions in 100 m, velocities over V_max,
energies in kJ.

It is what the planner's time is measured against (benchmarks/bench_paper_ratio.py), and what
its max-min data is weighed against: the planner's relaxed data should be no lower.

Run: python benchmarks/reference_sp1.py [--preset paper]
Prints one JSON line: the relaxed max-min data (Mbit), iterations, import and solve seconds.
"""

from __future__ import annotations

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402

import cvxpy as cp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import linprog  # noqa: E402
from scipy.sparse import coo_matrix, hstack, vstack  # noqa: E402

HM = 100.0  # metres per position unit


def rate_bps(d_h_m: np.ndarray, *, bandwidth_hz: float, c0: float, height_m: float, r_u_m: float) -> np.ndarray:
    """Eq. 16 at the circle's farthest point (alpha = 2)."""
    return bandwidth_hz * np.log2(1.0 + c0 / ((d_h_m + r_u_m) ** 2 + height_m**2))


def schedule_lp(rate: np.ndarray, tau_s: float, i_min_bits: float) -> tuple[np.ndarray, float]:
    """(sP1-1): max lambda s.t. sum_m x[m, w] <= 1, tau / I_min sum_w R x >= lambda, 0 <= x <= 1."""
    m, w = rate.shape
    n = m * w
    # Variables: x (row-major m, w), then lambda. linprog minimises, so -lambda.
    c = np.zeros(n + 1)
    c[-1] = -1.0
    rows = np.repeat(np.arange(w), m)
    cols = (np.arange(m)[None, :] * w + np.arange(w)[:, None]).ravel()
    slot_rows = coo_matrix((np.ones(n), (rows, cols)), shape=(w, n))
    data_rows = coo_matrix((-(tau_s / i_min_bits) * rate.ravel(), (np.repeat(np.arange(m), w), np.arange(n))), shape=(m, n))
    a_ub = vstack([hstack([slot_rows, coo_matrix((w, 1))]), hstack([data_rows, coo_matrix(np.ones((m, 1)))])]).tocsr()
    b_ub = np.concatenate([np.ones(w), np.zeros(m)])
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=[(0.0, 1.0)] * n + [(0.0, None)], method="highs")
    if res.status != 0:
        raise RuntimeError(f"schedule LP: {res.message}")
    return res.x[:n].reshape(m, w), float(res.x[-1])


class TrajectorySca:
    """(sP1-4) as one parametrised problem: the tangent points and the schedule are parameters."""

    def __init__(self, sc: dict) -> None:
        self.sc = sc
        m, w = sc["sensors_m"].shape[0], sc["slots"]
        v, tau = sc["v_max_mps"], sc["tau_s"]
        self.u = cp.Variable((w + 1, 2))
        self.zeta = cp.Variable(w, pos=True)
        self.lam = cp.Variable()
        self.coef = cp.Parameter((m, w), nonneg=True)  # x A2, per 100 m squared
        self.const = cp.Parameter(m)  # sum_w x (A1 + A2 D^l), in bits / s
        self.zeta_l2 = cp.Parameter(w, nonneg=True)  # 2 zeta^l
        self.k_l = cp.Parameter(w)  # -zeta^l^2 - (V / v0)^2 ||v^l||^2
        self.g_l = cp.Parameter((w, 2))  # 2 (V / v0)^2 v^l
        s = sc["sensors_m"] / HM
        vn = (self.u[1:] - self.u[:-1]) * (HM / (tau * v))  # velocities over V_max
        speed = cp.norm(vn, axis=1)
        p = sc["prop"]
        ratio2 = (v / p["v0_mps"]) ** 2
        power_kw = (
            p["kb_w"] * (1 + 3 * v**2 / p["v_tip_mps"] ** 2 * cp.square(speed))
            + 0.5 * p["d0"] * p["rho"] * p["s"] * p["a_m2"] * v**3 * cp.power(speed, 3)
            + p["ki_w"] * self.zeta
        ) / 1000.0
        cons = [
            self.u[0] == np.asarray(sc["start_m"]) / HM,
            self.u[-1] == np.asarray(sc["end_m"]) / HM,
            speed <= 1.0,
            tau * cp.sum(power_kw) <= sc["e_max_j"] / 1000.0,
            # (P6a) with eq. 25's affine bound of ||v||^2.
            cp.power(self.zeta, -2) <= self.k_l + cp.multiply(self.zeta_l2, self.zeta) + cp.sum(cp.multiply(self.g_l, vn), axis=1),
        ]
        ratio = sc["r_u_m"] / HM
        for k in range(m):
            d2 = cp.square(cp.norm(self.u[1:] - s[k][None, :], axis=1) + ratio)  # (100 m)^2
            cons.append((sc["tau_s"] / sc["i_min_bits"]) * (self.const[k] - cp.sum(cp.multiply(self.coef[k], d2))) >= self.lam)
        self.ratio2 = ratio2
        self.prob = cp.Problem(cp.Maximize(self.lam), cons)
        assert self.prob.is_dpp()

    def solve(self, x: np.ndarray, u_l_m: np.ndarray) -> np.ndarray:
        sc = self.sc
        s = sc["sensors_m"]
        d_l = np.linalg.norm(u_l_m[1:][None] - s[:, None], axis=2) + sc["r_u_m"]  # (M, W) worst horizontal distance, m
        q = d_l**2 + sc["height_m"] ** 2
        c0, b = sc["c0"], sc["bandwidth_hz"]
        a1 = np.log2(1 + c0 / q)
        a2 = c0 * math.log2(math.e) / (q * (q + c0))  # per m^2 (alpha = 2)
        self.coef.value = np.maximum(x * a2 * b * HM**2, 0.0)
        self.const.value = (x * (b * a1 + b * a2 * d_l**2)).sum(axis=1)
        v = np.linalg.norm(np.diff(u_l_m, axis=0), axis=1) / sc["tau_s"]
        v0 = sc["prop"]["v0_mps"]
        zeta = np.sqrt(np.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
        vn_l = np.diff(u_l_m, axis=0) / (sc["tau_s"] * sc["v_max_mps"])
        self.zeta_l2.value = 2 * zeta
        self.k_l.value = -(zeta**2) - self.ratio2 * (vn_l**2).sum(axis=1)
        self.g_l.value = 2 * self.ratio2 * vn_l
        self.prob.solve(solver=cp.CLARABEL)
        if self.u.value is None:
            raise RuntimeError(f"trajectory SCA: {self.prob.status}")
        return self.u.value * HM


def bcd(sc: dict, *, l_max: int = 30, tol: float = 1e-4, progress=print) -> dict:
    w = sc["slots"]
    u = np.linspace(sc["start_m"], sc["end_m"], w + 1)
    sca = TrajectorySca(sc)

    def rates(u_m: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(u_m[1:][None] - sc["sensors_m"][:, None], axis=2)
        return rate_bps(d, bandwidth_hz=sc["bandwidth_hz"], c0=sc["c0"], height_m=sc["height_m"], r_u_m=sc["r_u_m"])

    best, it = -math.inf, 0
    for it in range(1, l_max + 1):
        x, lam = schedule_lp(rates(u), sc["tau_s"], sc["i_min_bits"])
        u = sca.solve(x, u)
        # The true max-min data of the new trajectory under the schedule that led to it.
        lam_true = float(((sc["tau_s"] / sc["i_min_bits"]) * (rates(u) * x).sum(axis=1)).min())
        progress(f"reference BCD {it}: LP {lam * sc['i_min_bits'] / 1e6:.3f} Mbit, after SCA {lam_true * sc['i_min_bits'] / 1e6:.3f} Mbit")
        gain = lam_true - best
        best = max(best, lam_true)
        if tol > 0 and gain < tol * abs(best):
            break
    x, lam = schedule_lp(rates(u), sc["tau_s"], sc["i_min_bits"])
    return {"min_data_mbit": max(best, lam) * sc["i_min_bits"] / 1e6, "iterations": it, "positions_m": u}


def paper_numbers(preset: str) -> dict:
    """The scenario's numbers (not its code paths): Table I, the energy constants and the layout."""
    from mission.scenario import default_scenario

    s = default_scenario(preset)
    p = s.propulsion
    return {
        "sensors_m": np.asarray(s.sensor_positions_m(), float),
        "slots": s.time.slots,
        "tau_s": s.time.slot_s,
        "v_max_mps": s.uavs.max_speed_mps,
        "height_m": s.uavs.altitude_m - float(np.mean(s.sensor_heights_m())),
        "r_u_m": float(np.max(s.sensor_radii_m())),
        "i_min_bits": float(s.sensors.min_data_bits),
        "start_m": list(s.uavs.start_m),
        "end_m": list(s.uavs.end_m),
        "e_max_j": s.uavs.energy_budget_j,
        # Table I: B0 = 1 MHz, beta0 = -60 dB, P_t = 0.1 W, sigma^2 = -110 dBm.
        "bandwidth_hz": 1e6,
        "c0": 0.1 * 1e-6 / 1e-14,
        "prop": {
            "kb_w": p.blade_profile_w, "ki_w": p.induced_w, "v_tip_mps": p.tip_speed_mps, "v0_mps": p.induced_velocity_mps,
            "d0": p.fuselage_drag_ratio, "rho": p.air_density_kgpm3, "s": p.rotor_solidity, "a_m2": p.rotor_area_m2,
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--tol", type=float, default=1e-4, help="stop when an iteration gains less than this fraction (0: run all l_max)")
    ap.add_argument("--l-max", type=int, default=30)
    args = ap.parse_args()
    t_imp = time.perf_counter() - T0
    sc = paper_numbers(args.preset)
    t1 = time.perf_counter()
    out = bcd(sc, l_max=args.l_max, tol=args.tol, progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    t_solve = time.perf_counter() - t1
    print(json.dumps({"min_data_mbit": out["min_data_mbit"], "iterations": out["iterations"], "imports_s": t_imp,
                      "solve_s": t_solve, "total_s": time.perf_counter() - T0}))


if __name__ == "__main__":
    main()
