"""Sub-problem 2: POPs by PSO, dependability against a large-budget optimum, auxiliary trajectories
within every limit at every slot (checked here by code independent of the optimiser)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.errors import InfeasibleError
from mission.models import worst_case_crlb_m2
from mission.optimise.positioning import (
    TIMING_TAPER_S,
    PositioningOptions,
    _crlb_samples,
    check_trajectories,
    reference_positioning,
    solve_positioning,
    timing_shifts_m,
)
from mission.optimise.synthetic import synthetic_uav1_trajectory
from mission.scenario import Scenario, default_scenario

FAST = {"pso_particles": 40, "pso_iterations": 80, "pso_restarts": 2}


# --- an independent checker: nothing from mission.optimise ------------------------------------


def _power_w(v: np.ndarray, sc: Scenario) -> np.ndarray:
    p = sc.propulsion
    blade = p.blade_profile_w * (1 + 3 * v**2 / p.tip_speed_mps**2)
    induced = p.induced_w * np.sqrt(np.sqrt(1 + v**4 / (4 * p.induced_velocity_mps**4)) - v**2 / (2 * p.induced_velocity_mps**2))
    parasitic = 0.5 * p.fuselage_drag_ratio * p.air_density_kgpm3 * p.rotor_solidity * p.rotor_area_m2 * v**3
    return blade + induced + parasitic


def independent_violations(sc: Scenario, pos: np.ndarray, u1: np.ndarray) -> list[str]:
    u = sc.uavs
    bad = []
    n, w1, _ = pos.shape
    assert (n, w1) == (u.count, sc.time.slots + 1)
    if not np.array_equal(pos[0], u1):
        bad.append("UAV 1 changed")
    for k in range(n):
        if np.hypot(*(pos[k, 0] - sc.launch_points_m()[k])) > 1e-6:
            bad.append(f"launch {k}")
        if np.hypot(*(pos[k, -1] - sc.landing_points_m()[k])) > 1e-6:
            bad.append(f"landing {k}")
        step = np.hypot(np.diff(pos[k, :, 0]), np.diff(pos[k, :, 1])) / sc.time.slot_s
        if np.any(step > u.max_speed_mps + 1e-6):
            bad.append(f"speed {k}: {step.max()}")
        energy = sc.time.slot_s * _power_w(step, sc).sum()
        if energy > u.energy_budget_j:
            bad.append(f"energy {k}: {energy}")
        if k:
            r = np.hypot(*(pos[k] - pos[0]).T)
            if np.any(r > u.max_range_m + 1e-6):
                bad.append(f"range {k}: {r.max()}")
    for i, j in itertools.combinations(range(n), 2):
        d = np.hypot(*(pos[i] - pos[j]).T)
        if np.any(d < u.min_separation_m - 1e-6):
            bad.append(f"separation {i},{j}: {d.min()}")
    return bad


# --- known optimum ---------------------------------------------------------------------------


def _hover_case() -> tuple[Scenario, np.ndarray]:
    """UAV 1 flies to a point above the one sensor, hovers, flies on: every candidate POP has
    UAV 1 overhead, so the optimum is the hand-derived one of test_models_crlb."""
    sc = default_scenario().with_values(
        time={"slots": 20},
        sensors={"positions_m": [[100.0, 0.0]], "uncertainty_radius_m": 0.0},
        uavs={"start_m": [0.0, 0.0], "end_m": [200.0, 0.0]},
        optimiser={"pso_particles": 40, "pso_iterations": 150, "pso_restarts": 3},
    )
    w = np.arange(21)
    x = np.clip(w * 25.0, 0, 100.0)
    x = np.where(w >= 16, 100.0 + (w - 16) * 25.0, x)
    return sc, np.column_stack([x, np.zeros(21)])


def test_pso_alone_finds_known_optimum() -> None:
    sc, u1 = _hover_case()
    opts = PositioningOptions(polish=False, slot_search=False)
    res = solve_positioning(sc, u1, options=opts)
    d = sc.uavs.max_range_m - sc.uavs.tracking_margin_m - opts.margin_m
    want = 0.5 * (1 + 100.0**2 / d**2) * (2 + math.sqrt(3))
    assert res.mean_crlb_m2 == pytest.approx(want, rel=2e-3)
    pop = res.pops[0].positions_m
    off = pop[1:] - pop[0]
    assert_allclose(np.hypot(*off.T), d, atol=0.2)
    ang = abs(math.degrees(math.atan2(off[0, 1], off[0, 0]) - math.atan2(off[1, 1], off[1, 0]))) % 360
    assert min(ang, 360 - ang) == pytest.approx(74.457, abs=1.5)
    hist = res.diagnostics.pso_history_cost
    assert hist.shape == (3, 151)
    assert np.all(np.diff(hist, axis=1) <= 0)  # a global best never gets worse


def test_polished_result_hits_known_optimum_tightly() -> None:
    sc, u1 = _hover_case()
    res = solve_positioning(sc, u1)
    d = sc.uavs.max_range_m - sc.uavs.tracking_margin_m - PositioningOptions().margin_m
    assert res.mean_crlb_m2 == pytest.approx(0.5 * (1 + 100.0**2 / d**2) * (2 + math.sqrt(3)), rel=1e-6)


# --- dependability ---------------------------------------------------------------------------


def test_within_one_percent_of_large_budget_optimum() -> None:
    sc = default_scenario().with_values(
        time={"slots": 50},
        sensors={"positions_m": [[200.0, 80.0], [420.0, -60.0]]},
        uavs={"end_m": [600.0, 0.0]},
        optimiser=FAST,
    )
    u1 = synthetic_uav1_trajectory(sc, pass_offset_m=15.0)
    res = solve_positioning(sc, u1)
    ref = reference_positioning(sc, u1, popsize=15, maxiter=150)
    assert ref.certified
    assert res.mean_crlb_m2 <= 1.01 * ref.mean_crlb_m2
    assert res.mean_crlb_m2 >= ref.lower_bound_m2 * (1 - 1e-6)


def test_fast_crlb_matches_models() -> None:
    rng = np.random.default_rng(3)
    u = rng.normal(size=(4, 7, 3, 2)) * 40  # (particles, sensors, N, 2)
    centres = rng.normal(size=(3, 2)) * 20
    from mission.models import circle_samples_m

    smp = circle_samples_m(centres, 10.0)
    # positions (N, P, M) as the swarm lays them out
    p = np.transpose(u[:, :3], (2, 0, 1, 3))  # (N, P, M=3, 2)
    got = _crlb_samples(p[..., 0], p[..., 1], smp[..., 0], smp[..., 1], 1e4, 0.8).max(axis=-1)
    want = worst_case_crlb_m2(u[:, :3], centres, radius_m=10.0, height_diff_m=100.0, range_noise_std_m=0.8)
    assert_allclose(got, want, rtol=1e-9)


# --- every limit at every slot ------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 4, 5])
def test_paper_scenario_limits(n: int) -> None:
    sc = default_scenario().with_values(uavs={"count": n}, optimiser=FAST)
    u1 = synthetic_uav1_trajectory(sc, pass_offset_m=15.0)
    res = solve_positioning(sc, u1)
    pos = res.positions_m
    assert pos.shape == (n, 101, 2)
    assert independent_violations(sc, pos, u1) == []
    assert check_trajectories(sc, pos) == []
    slots = [p.slot for p in res.pops]
    assert len(set(slots)) == len(slots)
    for m, p in enumerate(res.pops):
        assert p.t_s == p.slot * sc.time.slot_s
        assert_allclose(p.positions_m, pos[:, p.slot])
    want = worst_case_crlb_m2(
        np.stack([p.positions_m for p in res.pops]),
        sc.sensor_positions_m(),
        radius_m=sc.sensors.uncertainty_radius_m,
        height_diff_m=sc.uavs.altitude_m,
        range_noise_std_m=sc.positioning.range_noise_std_m,
    )
    assert_allclose(res.crlb_m2, want, rtol=1e-9)
    assert res.mean_crlb_m2 == pytest.approx(want.mean())
    # More auxiliaries can only help: roughly 2 sigma^2 / (N a^2) scaling, where the reachable
    # radius a is R_max less the tracking margin.
    shrink = (sc.uavs.max_range_m / (sc.uavs.max_range_m - sc.uavs.tracking_margin_m)) ** 2
    assert res.mean_crlb_m2 < {3: 9.0, 4: 3.8, 5: 2.9}[n] * shrink
    assert_allclose(res.max_speed_mps, np.hypot(*np.diff(pos, axis=1).T).T.max(axis=1) / sc.time.slot_s)


def test_uav1_circling_at_full_speed() -> None:
    """UAV 1 never slows down and turns all the time (30 m/s on a 150 m circle): an auxiliary
    that keeps a body-frame offset on the outside would exceed V_max; ours must not."""
    w = 60
    phi = np.arange(w + 1) * 30.0 / 150.0
    u1 = np.column_stack([400 + 150 * np.cos(phi), 150 * np.sin(phi)])
    # Chord per slot is 2 R sin(0.1) < 30 m: just under V_max.
    sensors = [[400 + 165 * math.cos(a), 165 * math.sin(a)] for a in (2.0, 5.5)] + [[400 + 130 * math.cos(9.0), 130 * math.sin(9.0)]]
    sc = default_scenario().with_values(
        time={"slots": w},
        sensors={"positions_m": sensors},
        uavs={
            "launch_m": [list(u1[0]), list(u1[0] + [0, 15]), list(u1[0] + [0, -15])],
            "land_m": [list(u1[-1]), list(u1[-1] + [0, 15]), list(u1[-1] + [0, -15])],
        },
        optimiser=FAST,
    )
    res = solve_positioning(sc, u1)
    assert independent_violations(sc, res.positions_m, u1) == []


# --- infeasible -------------------------------------------------------------------------------


def test_two_uavs_is_infeasible() -> None:
    sc = default_scenario().with_values(uavs={"count": 2})
    with pytest.raises(InfeasibleError, match="3 UAVs"):
        solve_positioning(sc, synthetic_uav1_trajectory(sc))


def test_energy_budget_names_energy() -> None:
    sc = default_scenario().with_values(uavs={"energy_budget_j": 20e3}, optimiser=FAST)
    u1 = synthetic_uav1_trajectory(sc, pass_offset_m=15.0)  # UAV 1 alone needs about 27 kJ
    with pytest.raises(InfeasibleError, match="UAV 1.*energy"):
        solve_positioning(sc, u1)


def test_binding_energy_budget_is_met_or_named() -> None:
    """E_max just above UAV 1's need: the PSO's energy penalty is live (flying flat out for T
    would exceed it). Either every UAV fits, or the error names energy; never a violating plan."""
    sc0 = default_scenario().with_values(optimiser=FAST)
    u1 = synthetic_uav1_trajectory(sc0, pass_offset_m=15.0)
    from mission.models import trajectory_energy_j

    e1 = float(trajectory_energy_j(u1, 1.0, sc0.propulsion))
    sc = sc0.with_values(uavs={"energy_budget_j": e1 * 1.02})
    try:
        res = solve_positioning(sc, u1)
    except InfeasibleError as exc:
        assert "energy" in str(exc)
    else:
        assert independent_violations(sc, res.positions_m, u1) == []
        assert res.energy_j.max() <= sc.uavs.energy_budget_j


def test_wrong_trajectory_shape() -> None:
    sc = default_scenario()
    with pytest.raises(InfeasibleError, match="shape"):
        solve_positioning(sc, np.zeros((10, 2)))


def test_deterministic() -> None:
    sc, u1 = _hover_case()
    a = solve_positioning(sc, u1)
    b = solve_positioning(sc, u1)
    assert_allclose(a.positions_m, b.positions_m)
    assert a.mean_crlb_m2 == b.mean_crlb_m2


# --- the timing margin (copters run ahead of or behind their plan) -----------------------------


def _at(u1: np.ndarray, t_slots: np.ndarray) -> np.ndarray:
    w = np.arange(u1.shape[0], dtype=float)
    t = np.clip(t_slots, 0, w[-1])
    return np.stack([np.interp(t, w, u1[:, 0]), np.interp(t, w, u1[:, 1])], axis=-1)


def test_timing_shifts_bound_uav1_displaced_in_time() -> None:
    """The shifts give the farthest point of UAV 1's plan within the displacement window of each
    slot, as a brute-force search over a fine grid of displacements finds it (0.5 s slots)."""
    rng = np.random.default_rng(3)
    u1 = np.cumsum(rng.normal(0, 8, size=(31, 2)), axis=0)
    keys = np.array([0, 12, 30])
    margin_s, slot_s = 1.7, 0.5
    shifts = timing_shifts_m(u1, keys, margin_s, slot_s)
    for w in range(31):
        away_s = np.min(np.abs(w - keys)) * slot_s
        d = margin_s * min(1.0, away_s / TIMING_TAPER_S)
        for _ in range(5):
            p = u1[w] + rng.normal(0, 30, size=2)
            # A fine grid, and the slot boundaries inside the window (where the path bends).
            grid = np.concatenate([w + np.linspace(-d, d, 4001) / slot_s, np.arange(math.ceil(w - d / slot_s), math.floor(w + d / slot_s) + 1)])
            brute = np.linalg.norm(p - _at(u1, grid), axis=1).max()
            bound = max([np.linalg.norm(p - u1[w])] + [np.linalg.norm(p - u1[w] + sh[w]) for sh in shifts])
            assert bound == pytest.approx(brute, abs=1e-9)
    assert timing_shifts_m(u1, keys, 0.0, slot_s) == []


def test_timing_margin_tapers_at_the_key_slots() -> None:
    """UAV 1 at 8 m/s on a straight line, 0.5 s slots, a 2 s margin tapered over 5 s: the largest
    shift is 8 m/s times the window, 0 at a key slot, 8 * 2 * 0.5 / 5 = 1.6 m one slot (0.5 s)
    from it, 8 m 2.5 s from it, 16 m from 5 s on."""
    w = np.arange(61)
    u1 = np.column_stack([4.0 * w, np.zeros(61)])
    shifts = timing_shifts_m(u1, np.array([0, 30, 60]), 2.0, 0.5)
    largest = np.max([np.linalg.norm(sh, axis=1) for sh in shifts], axis=0)
    assert largest[30] == pytest.approx(0.0, abs=1e-12)
    assert largest[31] == pytest.approx(1.6)
    assert largest[35] == pytest.approx(8.0)
    assert largest[10:21] == pytest.approx(np.full(11, 16.0))


def _displaced_range_excess_m(sc: Scenario, pos: np.ndarray, keys: list[int], margin_s: float) -> float:
    """Largest distance beyond R_max - tracking margin from an auxiliary to UAV 1's plan displaced
    by up to margin_s, at slots at least TIMING_TAPER_S from every key slot (brute force)."""
    u1 = pos[0]
    worst = -np.inf
    d = np.linspace(-margin_s, margin_s, 81) / sc.time.slot_s
    for w in range(pos.shape[1]):
        if min(abs(w - k) for k in keys) * sc.time.slot_s < TIMING_TAPER_S:
            continue
        ring = _at(u1, w + d)
        for n in range(1, pos.shape[0]):
            worst = max(worst, float(np.linalg.norm(ring - pos[n, w], axis=1).max()))
    return worst - (sc.uavs.max_range_m - sc.uavs.tracking_margin_m)


def test_timing_margin_keeps_range_to_uav1_displaced_in_time() -> None:
    """On the arducopter preset's limits, auxiliaries planned with a 2 s timing margin stay (nearly)
    within range of UAV 1 running up to 2 s ahead of or behind its plan between the POPs; planned
    without it they are far off; the POPs and the CRLB are the same."""
    base = default_scenario("arducopter").with_values(time={"slots": 120}, sensors={"positions_m": [[150.0, 60.0], [420.0, -40.0]]}, uavs={"end_m": [600.0, 0.0]}, optimiser={**FAST, "speed_share": 1.0})
    u1 = synthetic_uav1_trajectory(base.with_values(uavs={"timing_margin_s": 0.0}), pass_offset_m=15.0)
    out = {}
    for margin in (0.0, 2.0):
        sc = base.with_values(uavs={"timing_margin_s": margin})
        res = solve_positioning(sc, u1)
        assert independent_violations(sc, res.positions_m, u1) == []
        keys = [0, sc.time.slots] + [p.slot for p in res.pops]
        out[margin] = (res, _displaced_range_excess_m(sc, res.positions_m, keys, 2.0))
    # Soft: where UAV 1 flies at V_max the auxiliary cannot always keep it, but most of the
    # excess goes (16 m -> 1.4 m here).
    assert out[0.0][1] > 5.0
    assert out[2.0][1] < 0.15 * out[0.0][1]
    assert [p.slot for p in out[2.0][0].pops] == [p.slot for p in out[0.0][0].pops]
    assert out[2.0][0].mean_crlb_m2 == pytest.approx(out[0.0][0].mean_crlb_m2, rel=1e-6)


def test_a_leg_repair_gives_room_on_that_leg_only_in_both_limits() -> None:
    """A repaired leg's extra allowance applies to the leg that holds the slot and no other, and
    it lengthens both the straight-flight time (beta ||do|| more) and the rest-to-rest time."""
    from mission.optimise import positioning as pos

    sc = default_scenario("arducopter").for_planning()
    u1 = np.linspace(sc.uavs.start_m, sc.uavs.end_m, sc.time.slots + 1)  # a steady pass: all of the acceleration is free
    st = pos._make_setup(sc, u1, PositioningOptions(), 0.15)
    ks = np.array([0, 40, 90, 150, sc.time.slots])
    st2, leg = pos._bump_leg(st, 60, ks, 0.15)
    assert leg == pytest.approx(2 * 0.15 + 0.25)
    extra = pos._leg_extra(st2, ks[:-1], ks[1:])
    assert_allclose(extra, [0.0, leg - 0.15, 0.0, 0.0])  # (40, 90] holds slot 60; its ends do not count twice
    assert pos._leg_extra(st2, np.array(90), np.array(150)) == 0.0
    # Hand-derived need for one offset change on UAV 1's straight pass: a 30 m sideways move while
    # UAV 1 flies du1, at step = V tau per slot, and rest to rest at the free acceleration b.
    du1, do = np.array([50.0, 0.0]), np.array([0.0, 30.0])
    step_m = sc.uavs.max_speed_mps * sc.time.slot_s  # sc is the planning scenario
    speed_slots = (np.hypot(50.0, 30.0) + 0.15 * 30.0) / step_m
    assert st.offset_accel_mps2 == pytest.approx(sc.uavs.max_accel_mps2)
    rest_slots = 2 * math.sqrt(30.0 / sc.uavs.max_accel_mps2) / sc.time.slot_s
    assert pos._need_slots(st, du1, do, 0.15) == pytest.approx(max(speed_slots, rest_slots))
    e = leg - 0.15
    bumped = max(speed_slots + e * 30.0 / step_m, (1 + e) * rest_slots)
    assert pos._need_slots(st, du1, do, 0.15, e) == pytest.approx(bumped)
    assert bumped > max(speed_slots, rest_slots)
    # A short move while UAV 1 barely moves: the rest-to-rest time binds, and the leg's extra
    # stretches it.
    du1, do = np.array([5.0, 0.0]), np.array([0.0, 10.0])
    rest_slots = 2 * math.sqrt(10.0 / sc.uavs.max_accel_mps2) / sc.time.slot_s
    assert (np.hypot(5.0, 10.0) + (0.15 + e) * 10.0) / step_m < rest_slots
    assert pos._need_slots(st, du1, do, 0.15) == pytest.approx(rest_slots)
    assert pos._need_slots(st, du1, do, 0.15, e) == pytest.approx((1 + e) * rest_slots)


def test_a_repeated_polish_is_answered_from_the_memo_and_the_answer_is_the_solvers(monkeypatch: pytest.MonkeyPatch) -> None:
    """The slot search and the repairs ask for the same polish again: the second ask runs no
    SLSQP and returns what a fresh set-up computes, and changing the returned array in place
    does not change what the memo returns next."""
    from scipy import optimize

    from mission.optimise import positioning as pos

    sc = default_scenario("arducopter").for_planning()
    u1 = np.linspace(sc.uavs.start_m, sc.uavs.end_m, sc.time.slots + 1)
    opts = PositioningOptions()
    st = pos._make_setup(sc, u1, opts, opts.detour)
    slots = np.array([int(c[0]) for c in st.cand])
    off = np.zeros((st.n_sensor, st.n_aux, 2))
    off[:, 0] = [0.5 * (st.d_lo + st.d_hi), 0.0]
    off[:, 1] = [-0.5 * (st.d_lo + st.d_hi), 0.0]
    calls = []
    real = optimize.minimize

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(pos.optimize, "minimize", counting)
    first = pos._polish_offsets(st, slots, off, opts.detour, sensors=np.array([1, 2]))
    assert len(calls) == 1
    assert not np.array_equal(first, off)  # the polish moved something, so the memo holds an answer
    first_copy = first.copy()
    first[:] = 0.0
    again = pos._polish_offsets(st, slots, off, opts.detour, sensors=np.array([1, 2]))
    assert len(calls) == 1
    assert_allclose(again, first_copy, rtol=0, atol=0)
    fresh = pos._polish_offsets(pos._make_setup(sc, u1, opts, opts.detour), slots, off, opts.detour, sensors=np.array([1, 2]))
    assert len(calls) == 2
    assert_allclose(fresh, first_copy, rtol=0, atol=0)
    # Another detour is another polish.
    pos._polish_offsets(st, slots, off, 2 * opts.detour, sensors=np.array([1, 2]))
    assert len(calls) == 3
    assert_allclose(off[:, 1, 0], -0.5 * (st.d_lo + st.d_hi))  # the input is never changed


@dataclass
class _TurnedPop:
    """The paper scenario on a straight pass, every POP's pair of auxiliaries opposite each other
    at mid range, and POP k (with a neighbour on each side in time) moved `gap` slots after the
    one before: turning POP k's pair makes its offsets differ from its neighbours', so the legs
    to and from it need time, more the more it turns."""

    sc: Scenario
    u1: np.ndarray
    st: object
    detour: float
    slots: np.ndarray
    base: np.ndarray
    order: np.ndarray
    k: int

    @classmethod
    def make(cls, gap: int, detour: float) -> "_TurnedPop":
        from mission.optimise import positioning as pos

        sc = default_scenario().for_planning()
        u1 = synthetic_uav1_trajectory(sc, pass_offset_m=15.0)
        st = pos._make_setup(sc, u1, PositioningOptions(), detour)
        slots = np.array([int(c[0]) for c in st.cand])
        r = 0.5 * (st.d_lo + st.d_hi)
        base = np.zeros((st.n_sensor, st.n_aux, 2))
        base[:, 0], base[:, 1] = [r, 0.0], [-r, 0.0]
        order = np.argsort(slots)
        k = int(order[2])
        slots[k] = slots[order[1]] + gap
        assert slots[order[1]] < slots[k] < slots[order[3]]
        return cls(sc=sc, u1=u1, st=st, detour=detour, slots=slots, base=base, order=order, k=k)

    def turned(self, angle: float) -> np.ndarray:
        o = self.base.copy()
        c, s = math.cos(angle), math.sin(angle)
        o[self.k] = o[self.k] @ np.array([[c, s], [-s, c]])
        return o

    def least_slack(self, o: np.ndarray) -> float:
        """The tightest leg's time to spare (slots), from the POP model alone."""
        from mission.optimise import positioning as pos

        ks, ko, _ = pos._keys(self.st, self.slots[None], o[None])
        return float(pos._time_slack(self.st, ks, ko, self.detour).min())

    def bisect(self, keeps: Callable[[float], bool], lo: float = 0.0, hi: float = math.pi) -> tuple[float, float]:
        """The angles (lo, hi), 200 halvings apart, between which the slack stops meeting `keeps`
        (true at lo, false at hi): independent of the code under test."""
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if keeps(self.least_slack(self.turned(mid))) else (lo, mid)
        return lo, hi


def test_a_pop_set_a_hair_short_of_the_time_between_pops_is_polished_to_feasible() -> None:
    """A configuration short of the flight time between two POPs by 1e-5 slots (where SLSQP can
    stop, just outside a binding constraint) is made feasible by the rescue polish, every leg
    with time to spare; one short by a whole slot after a large move stays as it was."""
    from mission.optimise import positioning as pos

    case = _TurnedPop.make(gap=2, detour=PositioningOptions().detour)
    st, slots, base, detour, least_slack = case.st, case.slots, case.base, case.detour, case.least_slack
    assert least_slack(base) > 0  # the same offsets everywhere: nothing to fly between POPs
    # Find the angle at which the tighter leg is 1e-5 slots short.
    assert least_slack(case.turned(math.pi)) < 0, "the slots are too far apart for this test's set-up"
    _, hi = case.bisect(lambda slack: slack > -1e-5)
    short = case.turned(hi)
    assert -2e-5 < least_slack(short) < -0.5e-5
    notes: list[str] = []
    s_out, fixed, pen = pos._rescued(st, slots, short, detour, notes)
    assert np.array_equal(s_out, slots)
    assert pen == 0.0 and least_slack(fixed) >= -1e-9
    assert notes and "polished to feasible" in notes[0]
    assert pos._cost_parts(st, slots[None], fixed[None], detour)[1][0] == 0.0
    # Already feasible: returned as it is, no note.
    _, same, pen = pos._rescued(st, slots, base, detour, notes)
    assert same is base and pen == 0.0 and len(notes) == 1


def test_a_separation_a_hair_short_at_the_pops_is_kept_not_rescued() -> None:
    """SLSQP stops within its tolerance of a binding separation at a POP: a pair of auxiliaries
    a few nanometres inside st.sep is no violation, and the rescue returns the POPs as they are
    (counted short, it sent a polished POP set to the uniform start); a millimetre inside is one."""
    from mission.optimise import positioning as pos

    case = _TurnedPop.make(gap=2, detour=PositioningOptions().detour)
    st, slots, detour = case.st, case.slots, case.detour
    r = 0.5 * (st.d_lo + st.d_hi)

    def pair_at(chord_m: float) -> np.ndarray:
        """Every POP's pair on the circle of radius r, chord_m apart: the same shape everywhere."""
        half = math.asin(chord_m / (2 * r))
        o = np.zeros((st.n_sensor, st.n_aux, 2))
        o[:, 0] = [r * math.cos(half), r * math.sin(half)]
        o[:, 1] = [r * math.cos(half), -r * math.sin(half)]
        assert np.linalg.norm(o[0, 0] - o[0, 1]) == pytest.approx(chord_m, abs=1e-12)
        return o

    hair = pair_at(st.sep - 1e-8)
    assert pos._cost_parts(st, slots[None], hair[None], detour)[1][0] == 0.0
    assert pos._violations(st, slots, hair, detour) == []
    notes: list[str] = []
    _, kept, pen = pos._rescued(st, slots, hair, detour, notes, uniform=True)
    assert kept is hair and pen == 0.0 and notes == []
    short = pair_at(st.sep - 1e-3)
    assert pos._cost_parts(st, slots[None], short[None], detour)[1][0] > 0
    assert pos._violations(st, slots, short, detour)[0].startswith("separation at a POP")


def test_the_grouped_jacobian_is_the_variable_by_variable_one_bit_for_bit() -> None:
    """Rows that each see one variable of a group get, from one perturbation of the whole group,
    the entries a difference per variable gives; the row-by-row check refuses a wrong grouping."""
    from mission.optimise.positioning import _grouped_fd_jacobian

    rng = np.random.default_rng(4)
    n = 9

    def f(y: np.ndarray) -> np.ndarray:  # (B, 9) -> (B, 5): row r sees y[2r], y[2r+1] (and row 4 y[8])
        rows = [np.sin(y[:, 2 * r]) * y[:, 2 * r + 1] ** 2 + np.exp(0.1 * y[:, 2 * r]) for r in range(4)]
        return np.stack(rows + [np.cos(y[:, 8]) * y[:, 7]], axis=1)

    depends = np.zeros((5, n), bool)
    for r in range(4):
        depends[r, [2 * r, 2 * r + 1]] = True
    depends[4, [7, 8]] = True
    groups = [np.array([0, 2, 4, 6, 8]), np.array([1, 3, 5]), np.array([7])]
    for _ in range(5):
        y = rng.normal(scale=3.0, size=n)
        h = 1e-7 * np.maximum(1.0, np.abs(y))
        dense = np.stack([(f((y + h[v] * np.eye(n)[v])[None])[0] - f(y[None])[0]) / h[v] for v in range(n)], axis=1)
        assert np.array_equal(_grouped_fd_jacobian(f, y, groups, depends), dense)
        # And it is a derivative: close to the analytic one of row 0.
        assert dense[0, 0] == pytest.approx(math.cos(y[0]) * y[1] ** 2 + 0.1 * math.exp(0.1 * y[0]), rel=1e-5, abs=1e-6)


def _random_network(count: int, *, seed: int, slots: int, side_m: float) -> tuple[Scenario, np.ndarray]:
    """A random network on a square field, UAV 1 flying to its far corner on the synthetic path
    that passes each sensor 15 m off (the planning scenario and that path)."""
    sc = default_scenario().with_values(
        sensors={"count": count, "seed": seed}, time={"slots": slots}, area={"side_m": side_m}, uavs={"end_m": [side_m, 0.0]}
    ).for_planning()
    return sc, synthetic_uav1_trajectory(sc, pass_offset_m=15.0)


def test_a_local_polish_in_a_large_network_does_not_see_far_pops() -> None:
    """From LOCAL_POLISH_MIN_SENSORS sensors, polishing some POPs depends on them and their
    neighbours in time only: moving a POP far away in time changes nothing in the answer."""
    from mission.optimise import positioning as pos

    sc, u1 = _random_network(pos.LOCAL_POLISH_MIN_SENSORS + 2, seed=2, slots=300, side_m=1500.0)
    opts = PositioningOptions()
    st = pos._make_setup(sc, u1, opts, opts.detour)
    slots = np.array([int(c[0]) for c in st.cand])
    order = np.argsort(slots)
    r = 0.5 * (st.d_lo + st.d_hi)
    rng = np.random.default_rng(0)
    ang = rng.uniform(-math.pi, math.pi, st.n_sensor)
    off = np.stack([np.stack([r * np.cos(ang), r * np.sin(ang)], -1), np.stack([-r * np.cos(ang), -r * np.sin(ang)], -1)], axis=1)
    moving = order[[3, 4]]
    far = order[-1]
    assert abs(int(np.flatnonzero(order == far)[0]) - 4) > 2
    a = pos._polish_offsets(st, slots, off, opts.detour, sensors=moving)
    off2 = off.copy()
    off2[far] = -off2[far]
    st2 = pos._make_setup(sc, u1, opts, opts.detour)  # a fresh memo: the second answer is computed, not recalled
    b = pos._polish_offsets(st2, slots, off2, opts.detour, sensors=moving)
    assert not np.array_equal(a[moving], off[moving])  # the polish did move them
    assert np.array_equal(a[moving], b[moving])


def test_a_polish_of_every_pop_in_a_very_large_network_sweeps_windows_and_never_goes_backwards(monkeypatch) -> None:
    """From BLOCK_POLISH_MIN_SENSORS sensors a polish of every POP is a sweep of local polishes
    over windows of POPs consecutive in time: no SLSQP sees more than a window, the whole set's
    cost falls without its penalty rising, every POP can move, and what the full polish would
    reach the sweep reaches too (here with the threshold lowered to a 12-sensor network)."""
    from mission.optimise import positioning as pos

    sc, u1 = _random_network(12, seed=2, slots=300, side_m=1500.0)
    opts = PositioningOptions()
    slots_st = pos._make_setup(sc, u1, opts, opts.detour)
    slots = np.array([int(c[0]) for c in slots_st.cand])
    r = 0.5 * (slots_st.d_lo + slots_st.d_hi)
    ang = np.random.default_rng(0).uniform(-math.pi, math.pi, slots_st.n_sensor)
    turn = ang + 2 * math.pi / 3  # a triangle with UAV 1 at every POP, turned at random: 40-58 m^2
    off = np.stack([np.stack([r * np.cos(ang), r * np.sin(ang)], -1), np.stack([r * np.cos(turn), r * np.sin(turn)], -1)], axis=1)

    def cost(st, o):  # noqa: ANN001, ANN202
        c, p = pos._cost_parts(st, slots[None], o[None], opts.detour)
        return float(c[0]), float(p[0])

    full = pos._polish_offsets(pos._make_setup(sc, u1, opts, opts.detour), slots, off, opts.detour)
    seen: list[int] = []
    real = pos._polish_slsqp

    def spy(st, slots_, off_, detour, move, *args):  # noqa: ANN001, ANN202
        seen.append(move.size)
        return real(st, slots_, off_, detour, move, *args)

    monkeypatch.setattr(pos, "BLOCK_POLISH_MIN_SENSORS", 10)
    monkeypatch.setattr(pos, "_polish_slsqp", spy)
    st = pos._make_setup(sc, u1, opts, opts.detour)
    swept = pos._polish_offsets(st, slots, off, opts.detour)
    assert seen and max(seen) <= pos.BLOCK_POLISH_WINDOW
    c0, p0 = cost(st, off)
    c1, p1 = cost(st, swept)
    cf, _ = cost(st, full)
    assert p1 <= p0 and c1 + p1 < c0 + p0
    assert np.all(np.any(swept != off, axis=(1, 2)))  # every window moved its POPs
    assert c1 <= 0.3 * c0 and c1 <= cf * 1.01


def test_in_a_dense_network_an_auxiliary_is_given_the_time_uav1_spends_turning() -> None:
    """UAV 1 flies an L at V_max between two keys: 10 slots east, 10 north (600 m of path, a
    424 m chord). An auxiliary that keeps its offset follows it and needs all 20 slots, which the
    chord alone (14.1 slots) does not say. From BEND_MIN_SENSORS sensors the time model counts
    the turn; below, it keeps the chord."""
    from mission.optimise import positioning as pos

    w = 40
    steps = np.zeros((w, 2))
    steps[:10, 0] = 30.0
    steps[10:20, 1] = 30.0
    steps[20:, 0] = 30.0
    u1 = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
    for count, want_bend in ((pos.BEND_MIN_SENSORS, 600.0 - math.hypot(300.0, 300.0)), (pos.BEND_MIN_SENSORS - 1, 0.0)):
        sc = default_scenario().with_values(
            sensors={"count": count, "seed": 1}, time={"slots": w}, area={"side_m": 1500.0}, uavs={"end_m": [float(u1[-1, 0]), float(u1[-1, 1])]}
        ).for_planning()
        st = pos._make_setup(sc, u1, PositioningOptions(), 0.15)
        assert st.step == pytest.approx(30.0)
        assert float(pos._bend_m(st, np.array(0), np.array(20))) == pytest.approx(want_bend, rel=1e-12)
        assert float(pos._bend_m(st, np.array(20), np.array(40))) == pytest.approx(0.0, abs=1e-9)  # straight: no turn
        keep = np.zeros(2)
        need = pos._need_slots(st, u1[20] - u1[0], keep, 0.15, 0.0, pos._bend_m(st, np.array(0), np.array(20)))
        assert float(need) == pytest.approx(20.0 if want_bend else math.hypot(300.0, 300.0) / 30.0, rel=1e-12)
        # The time slack of the POP search sees it: a POP pair at slots 0 -> 20 with no offset change.
        ks = np.array([[0, 20, w]])
        ko = np.zeros((1, 3, st.n_aux, 2))
        slack = pos._time_slack(st, ks, ko, 0.15)[0]
        assert slack[0] == pytest.approx(np.zeros(st.n_aux) if want_bend else np.full(st.n_aux, 20.0 - math.hypot(300.0, 300.0) / 30.0), abs=1e-9)


def test_the_uniform_start_is_feasible_between_pops_in_a_large_network() -> None:
    """The same offsets at every POP on distinct slots: no auxiliary changes its offset from UAV 1
    between POPs, so every leg between two POPs has time to spare (UAV 1 keeps the speed limit),
    the separation and range hold at every POP, and no two POPs share a slot."""
    from mission.optimise import positioning as pos

    sc, u1 = _random_network(30, seed=5, slots=500, side_m=2000.0)
    opts = PositioningOptions()
    st = pos._make_setup(sc, u1, opts, opts.detour)
    nearest = np.array([int(c[0]) for c in st.cand])
    slots, off = pos._uniform_start(st, nearest, opts.detour)
    assert np.unique(slots).size == slots.size
    assert all(1 <= k < sc.time.slots for k in slots)
    assert np.array_equal(off, np.broadcast_to(off[0], off.shape))
    ks, ko, _ = pos._keys(st, slots[None], off[None])
    slack = pos._time_slack(st, ks, ko, opts.detour)[0]  # (M + 1, A): legs from launch, between POPs, to landing
    assert slack[1:-1].min() >= -1e-9
    d = np.linalg.norm(off[0], axis=-1)
    assert np.all((d >= st.d_lo - 1e-9) & (d <= st.d_hi + 1e-9))
    assert np.linalg.norm(off[0, 0] - off[0, 1]) >= st.sep


def test_the_uniform_start_takes_a_feasible_shape_over_a_cheaper_infeasible_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """A shape in line with UAV 1 can have a CRLB (up to 1e9 m^2) above any penalty: the uniform
    start picks among the feasible shapes first. Here every feasible shape is made to look far
    dearer than any infeasible one, and the pick is still feasible."""
    from mission.optimise import positioning as pos

    sc, u1 = _random_network(30, seed=5, slots=500, side_m=2000.0)
    st = pos._make_setup(sc, u1, PositioningOptions(), 0.15)
    nearest = np.array([int(c[0]) for c in st.cand])
    real = pos._cost_parts
    batches = []

    def dear_when_feasible(st_, slots, off, detour):  # noqa: ANN001, ANN202
        c, p = real(st_, slots, off, detour)
        batches.append(p)
        return c + 1e15 * (p == 0), p

    monkeypatch.setattr(pos, "_cost_parts", dear_when_feasible)
    slots, off = pos._uniform_start(st, nearest, 0.15)
    shapes_p = max(batches, key=len)
    assert (shapes_p > 0).any() and (shapes_p == 0).any()  # infeasible shapes were there, and cheaper
    monkeypatch.setattr(pos, "_cost_parts", real)
    assert real(st, slots[None], off[None], 0.15)[1][0] == 0
    ks, ko, _ = pos._keys(st, slots[None], off[None])
    assert pos._time_slack(st, ks, ko, 0.15)[0].min() >= -1e-9


def test_in_a_dense_network_the_whole_set_strategy_runs_only_when_the_leg_strategy_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    """A plan whose leg strategy succeeds with leg repairs: below WHOLE_SET_FALLBACK_MIN_SENSORS
    the whole-set strategy runs beside it and the better is kept (the other as the alternative);
    from it (here lowered to this two-sensor case) it does not run, and the plan is the leg
    strategy's, bit for bit."""
    from mission.optimise import positioning as pos
    from mission.optimise.collection import solve_collection

    s = default_scenario("arducopter").with_values(
        sensors={"positions_m": [[300.0, 60.0], [650.0, -50.0]]}, time={"slots": 160}, positioning={"pop_hold_s": 0.0}
    )
    u1 = solve_collection(s).positions_m
    seen: list = []
    from mission.optimise import beside

    monkeypatch.setattr(beside, "_core_free", lambda probe=None: True)  # the suite's other worker keeps the load up
    starts: list[tuple[str, bool]] = []
    real_start = beside.Beside.start

    def start(cls, fn, probe=None):  # noqa: ANN001, ANN202
        run = real_start(fn, probe)
        starts.append((fn.__qualname__, run is not None))
        return run

    monkeypatch.setattr(beside.Beside, "start", classmethod(start))
    both = pos.solve_positioning(s, u1, progress=seen.append)
    # The candidate table started beside from the swarm's reports, and the whole-set strategy too.
    assert [ok for name, ok in starts if "make_table" in name] == [True] and len(starts) == 2
    assert both.alternative is not None
    assert any("whole-set repairs" in p.message for p in seen)
    # The whole-set strategy ran in a process beside the leg strategy (where a fork and a second
    # core are there): the same plans and the same reports, in the same order, as run one after
    # the other.
    told = list(seen)
    seen.clear()
    after = pos.solve_positioning(s, u1, progress=seen.append, options=pos.PositioningOptions(beside=False))
    for a, b in ((both, after), (both.alternative, after.alternative)):
        assert a is not None and b is not None
        assert np.array_equal(a.positions_m, b.positions_m) and a.mean_crlb_m2 == b.mean_crlb_m2
        assert a.diagnostics.repair_actions == b.diagnostics.repair_actions
    assert seen == told
    monkeypatch.setattr(pos, "WHOLE_SET_FALLBACK_MIN_SENSORS", 2)
    seen.clear()
    legs = pos.solve_positioning(s, u1, progress=seen.append)
    assert legs.alternative is None
    assert not any("whole-set repairs" in p.message for p in seen)
    assert legs.diagnostics.repair_actions and any(n.startswith("trajectory needed slack") for n in legs.diagnostics.repair_actions)
    kept = [r for r in (both, both.alternative) if np.array_equal(r.positions_m, legs.positions_m)]
    assert len(kept) == 1


def test_a_leg_at_exactly_the_speed_limit_is_flown_and_one_short_of_it_is_not(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two POPs one slot apart whose offsets make the auxiliary fly exactly V_max between them
    (the POPs' time constraint binding, as a polish leaves it): the trajectory programme, which
    aims a hair below V_max, cannot fly it; solved at the limit itself it is flown within every
    limit (checked independently). A leg short by 1e-3 of a slot still fails, naming the speed."""
    from mission.optimise import positioning as pos

    case = _TurnedPop.make(gap=1, detour=0.0)  # no detour allowance: a straight leg
    sc, u1, st, slots, order, k = case.sc, case.u1, case.st, case.slots, case.order, case.k
    assert case.least_slack(case.turned(math.pi)) < -1e-3
    lo, _ = case.bisect(lambda slack: slack >= 0)
    tight = case.turned(lo)
    assert 0.0 <= case.least_slack(tight) < 1e-9
    # Hand-derived: the auxiliary's step between the two POPs is V_max tau.
    a, b = slots[order[1]], slots[k]
    steps = np.linalg.norm((u1[b] + tight[k]) - (u1[a] + tight[order[1]]), axis=-1)
    assert steps.max() == pytest.approx(sc.uavs.max_speed_mps * sc.time.slot_s, rel=1e-9)

    monkeypatch.setattr(pos, "_HAIR_RETRY", 0.0)
    with pytest.raises(pos._TrajectoryFailure) as failed:
        pos._solve_trajectories(st, slots, tight, 6)
    assert failed.value.constraint == "speed"
    monkeypatch.undo()
    seen: list = []
    positions, _ = pos._solve_trajectories(st, slots, tight, 6, seen.append)
    assert independent_violations(sc, positions, u1) == []
    # Said, as a one-step run of its own after the solves that needed the slack ended theirs.
    assert seen[-1].final and seen[-1].message.endswith("at V_max itself: within every limit")
    assert seen[-2].final and "still beyond a limit" in seen[-2].message
    assert_allclose(positions[1:, slots], u1[slots][None] + np.moveaxis(tight, 1, 0), atol=1e-9)

    short, _ = case.bisect(lambda slack: slack >= -1e-3, lo=lo)  # the same leg 1e-3 of a slot short
    with pytest.raises(pos._TrajectoryFailure) as failed:
        pos._solve_trajectories(st, slots, case.turned(short), 6)
    assert failed.value.constraint == "speed"


def test_a_leg_short_of_the_speed_limit_is_flown_with_its_pop_moved_by_the_shortfall() -> None:
    """The leg 1e-3 of a slot short at V_max (above), with the POPs free to move: the
    trajectories keep every limit (checked independently), and the POPs move by the shortfall
    in all, 1e-3 V_max tau and the hair below V_max the programme aims at."""
    from mission.optimise import positioning as pos

    case = _TurnedPop.make(gap=1, detour=0.0)
    lo, _ = case.bisect(lambda slack: slack >= 0)
    short, _ = case.bisect(lambda slack: slack >= -1e-3, lo=lo)
    o = case.turned(short)
    positions, _ = pos._solve_trajectories(case.st, case.slots, o, 6, movable_pops=True)
    assert independent_violations(case.sc, positions, case.u1) == []
    planned = case.u1[case.slots][None] + np.moveaxis(o, 1, 0)  # (A, M, 2)
    moved = np.linalg.norm(positions[1:, case.slots] - planned, axis=-1)
    step = case.sc.uavs.max_speed_mps * case.sc.time.slot_s
    assert moved.sum() == pytest.approx((1e-3 + 1e-6) * step, rel=1e-3)


def _accel_excess_mps2(sc: Scenario, pos: np.ndarray) -> float:
    """The largest slot-to-slot speed change beyond the acceleration limit (m/s^2, <= 0 within)."""
    tau = sc.time.slot_s
    d2 = pos[:, 2:] - 2 * pos[:, 1:-1] + pos[:, :-2]
    return float(np.linalg.norm(d2, axis=-1).max() / tau**2 - sc.uavs.max_accel_mps2)


def test_the_trajectories_nearest_the_pops_are_kept_only_where_they_cost_less(monkeypatch: pytest.MonkeyPatch) -> None:
    """The two-sensor copter case's first POPs need slack. Flown with the POPs free to move and
    the repairs run as well, the plan's mean CRLB is the lower of the two, so never above the
    repairs' alone; kept at once, no allowance is raised and the trajectories keep every limit,
    acceleration included (checked independently)."""
    from mission.optimise import positioning as pos
    from mission.optimise.collection import solve_collection

    s = default_scenario("arducopter").with_values(
        sensors={"positions_m": [[300.0, 60.0], [650.0, -50.0]]}, time={"slots": 160}, positioning={"pop_hold_s": 0.0}
    )
    u1 = solve_collection(s).positions_m
    plain = pos.PositioningOptions(beside=False)
    repairs_only = pos.solve_positioning(s, u1, options=replace(plain, movable_pops=False))
    assert any(n.startswith("trajectory needed slack") for n in repairs_only.diagnostics.repair_actions), "no repair: nothing tested"
    monkeypatch.setattr(pos, "MOVABLE_KEEP", -1.0)
    both = pos.solve_positioning(s, u1, options=plain)
    assert any("POPs moved at most" in n for n in both.diagnostics.repair_actions)
    assert both.mean_crlb_m2 <= repairs_only.mean_crlb_m2 * (1 + 1e-12)
    monkeypatch.setattr(pos, "MOVABLE_KEEP", math.inf)
    kept = pos.solve_positioning(s, u1, options=plain)
    notes = kept.diagnostics.repair_actions
    assert any("POPs moved at most" in n for n in notes)
    assert not any("detour" in n or "re-optimised" in n for n in notes)
    sc = s.for_planning()
    assert independent_violations(sc, kept.positions_m, u1) == []
    assert _accel_excess_mps2(sc, kept.positions_m[1:]) <= 1e-6
    for p in kept.pops:
        assert_allclose(p.positions_m, kept.positions_m[:, p.slot])


def test_a_trajectory_solve_without_a_usable_answer_is_repaired_like_a_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Clarabel stopping short (InsufficientProgress) on the first POPs is a failure of those
    POPs: the repairs pose a new programme and the plan is flown within every limit, where it
    used to end the plan with a solver error whatever the other strategy would have found."""
    from mission.optimise import positioning as pos

    sc = default_scenario().with_values(optimiser=FAST)
    u1 = synthetic_uav1_trajectory(sc.for_planning(), pass_offset_m=15.0)
    real = pos.solve_aux_paths
    calls = []

    def stalls_first(*args, **kw):
        got = real(*args, **kw)
        calls.append(got.status)
        return replace(got, status="InsufficientProgress") if len(calls) == 1 else got

    monkeypatch.setattr(pos, "solve_aux_paths", stalls_first)
    res = pos.solve_positioning(sc, u1, options=pos.PositioningOptions(beside=False))
    said = "trajectory solve failed (the convex solve ended with status InsufficientProgress)"
    assert any(n.startswith(said) for n in res.diagnostics.repair_actions)
    assert independent_violations(sc.for_planning(), res.positions_m, u1) == []
    assert len(calls) > 1


def test_the_time_chain_search_takes_either_pass_where_uav1_passes_a_sensor_twice() -> None:
    """UAV 1 flies out over sensors A, B and C and back 20 m beside B and A: A and B have two
    passes each, and one of them lies on the far side of C's in time. The time chain is the
    cheapest feasible choice of one candidate table entry per sensor, here counted out over
    every combination (each auxiliary labelling included) and judged by the swarm's own cost
    and penalties."""
    from mission.optimise import positioning as pos

    corners = np.array([[0.0, 0.0], [480.0, 0.0], [480.0, 20.0], [100.0, 20.0]])
    legs = [np.linspace(a, b, int(round(np.linalg.norm(b - a) / 20.0)) + 1)[:-1] for a, b in zip(corners[:-1], corners[1:])]
    u1 = np.vstack(legs + [corners[-1:]])
    sc = default_scenario().with_values(
        time={"slots": u1.shape[0] - 1},
        sensors={"positions_m": [[150.0, 0.0], [300.0, 0.0], [450.0, 10.0]]},
        uavs={"end_m": corners[-1].tolist()},
    )
    opts = PositioningOptions(max_candidates=8)
    st = pos._make_setup(sc, u1, opts, opts.detour)
    passes = [pos._windows(c) for c in st.cand]
    assert [len(p) for p in passes] == [2, 2, 1]
    # B's second pass comes after C's: the sensors' candidate slots do not follow one another.
    assert st.cand[1].max() > st.cand[2].max()
    table = pos._candidate_table(st, opts, seed=1)

    perms = list(itertools.permutations(range(st.n_aux)))
    entries = [
        [(int(st.cand[m][j]), table.off[m, j][list(p)]) for j in range(int(st.n_cand[m])) if np.isfinite(table.crlb_m2[m, j]) for p in perms]
        for m in range(st.n_sensor)
    ]
    combos = list(itertools.product(*entries))
    slots = np.array([[e[0] for e in c] for c in combos])
    off = np.array([[e[1] for e in c] for c in combos])
    crlb, pen = pos._cost_parts(st, slots, off, opts.detour)
    ok = (pen == 0) & np.array([len(set(s)) == len(s) for s in slots])
    assert ok.any() and not ok.all()  # the time between POPs rules some combinations out

    got = pos._chain_dp(st, table, opts.detour)
    assert got is not None
    c_got, p_got = pos._cost_parts(st, got[0][None], got[1][None], opts.detour)
    assert p_got[0] == 0
    assert c_got[0] == pytest.approx(crlb[ok].min(), rel=1e-9)


def test_a_leg_repaired_on_speed_counts_uav1s_turn_on_that_leg_only() -> None:
    """Below BEND_MIN_SENSORS the POPs' time model takes UAV 1's chord between POPs; a leg that
    falls short of speed is given UAV 1's turn on it: path less chord, 400 - 200 sqrt(2) m for
    ten 20 m steps east and ten north, and so many more slots at V_max tau a slot."""
    from mission.optimise import positioning as pos

    w = np.arange(21)
    u1 = np.column_stack([np.minimum(w, 10) * 20.0, np.maximum(w - 10, 0) * 20.0])
    sc = default_scenario().with_values(
        time={"slots": 20}, sensors={"positions_m": [[100.0, 0.0], [200.0, 100.0]]}, uavs={"end_m": [200.0, 200.0]}
    )
    st = pos._make_setup(sc, u1, PositioningOptions(), 0.15)
    ka, kb = np.array([0, 5, 15]), np.array([5, 15, 20])
    assert np.all(pos._bend_m(st, ka, kb) == 0.0)
    counted = replace(st, bend_at=np.array([12.0]))
    turn = 400.0 - 200.0 * math.sqrt(2.0)
    assert_allclose(pos._bend_m(counted, ka, kb), [0.0, 100.0 + 100.0 - 100.0 * math.sqrt(2.0), 0.0], atol=1e-9)
    assert_allclose(pos._bend_m(counted, np.array(0), np.array(20)), turn, atol=1e-9)
    du1, do = u1[15] - u1[5], np.array([3.0, -4.0])
    extra_slots = pos._need_slots(st, du1, do, 0.15, bend=pos._bend_m(counted, 5, 15)) - pos._need_slots(st, du1, do, 0.15)
    assert extra_slots == pytest.approx((200.0 - 100.0 * math.sqrt(2.0)) / (sc.uavs.max_speed_mps * sc.time.slot_s))


def _recorded(name: str) -> dict:
    """A recorded case of tests/data/positioning."""
    import json
    from pathlib import Path

    return json.loads((Path(__file__).parents[1] / "data" / "positioning" / name).read_text())


def _short_way(sc: Scenario, data: dict, detour: float):  # type: ignore[no-untyped-def]
    """The planning scenario, set-up, UAV 1's path, POP slots and offsets of a recorded case, and
    the failure its trajectories end in held the shorter way round UAV 1 (none: the test fails)."""
    from mission.optimise import positioning as pos

    plan_sc = sc.for_planning()
    u1 = np.array(data["uav1_positions_m"])
    slots, off = np.array(data["pop_slots"]), np.array(data["pop_offsets_m"])
    st = pos._make_setup(plan_sc, u1, PositioningOptions(), detour)
    with pytest.raises(pos._TrajectoryFailure) as short_way:
        pos._solve_wound(st, slots, off, 6, lambda p: None, "", False)
    return plan_sc, st, u1, slots, off, short_way.value


def test_an_auxiliary_that_cannot_come_round_the_back_of_uav1_in_time_is_flown_the_other_way_round() -> None:
    """The separation lines keep an auxiliary on the side of UAV 1 its reference path takes. In
    this recorded case (UAV 1's path and the first POPs of the arducopter preset with two
    sensors) the shorter way round UAV 1 from the last POP to the landing offset needs
    acceleration slack however often it is re-linearised; flown the other way round on that
    leg, every limit holds, checked here independently."""
    from mission.optimise import positioning as pos

    data = _recorded("other_way_round.json")
    sc = default_scenario("arducopter").with_values(sensors=data["sensors"])
    plan_sc, st, u1, slots, off, short_way = _short_way(sc, data, 0.15)
    assert short_way.constraint == "acceleration" and short_way.slot == sc.time.slots
    seen: list[str] = []
    positions, _ = pos._solve_trajectories(st, slots, off, 6, lambda p: seen.append(p.message))
    assert any(f"auxiliary {short_way.aux + 2} the other way round UAV 1 from slot {slots.max()} to {sc.time.slots}" in m for m in seen)
    assert independent_violations(plan_sc, positions, u1) == []
    steps = np.diff(positions, axis=1)  # m per slot
    accel = np.linalg.norm(np.diff(steps, axis=1), axis=-1) / sc.time.slot_s**2
    assert accel.max() <= sc.uavs.max_accel_mps2 * (1 + 1e-6)
    assert_allclose(positions[1:, slots], u1[slots][None] + np.moveaxis(off, 0, 1), atol=1e-9)  # through the POPs


def test_an_auxiliary_short_of_separation_from_uav1_the_shorter_way_is_flown_the_other_way_round() -> None:
    """Recorded: 20 sensors over 400 slots, the POPs the time-chain search found. Held on the
    side of UAV 1 its shorter way takes from slot 323 to 345, an auxiliary needs separation
    slack from UAV 1 however often the lines are re-linearised (these POPs are the first repair's,
    every leg's detour allowance raised to 0.55; a second raise to 1.35 flew, at a mean CRLB 0.5 %
    higher); the other way round on that leg, every limit holds, checked here independently."""
    from mission.optimise import positioning as pos

    data = _recorded("other_way_separation.json")
    plan_sc, st, u1, slots, off, short_way = _short_way(default_scenario().with_values(**data["scenario"]), data, 0.55)
    assert short_way.constraint == "separation from UAV 1" and 323 < short_way.slot < 345
    seen: list[str] = []
    positions, _ = pos._solve_trajectories(st, slots, off, 6, lambda p: seen.append(p.message))
    assert any(f"auxiliary {short_way.aux + 2} the other way round UAV 1 from slot 323 to 345" in m for m in seen)
    assert independent_violations(plan_sc, positions, u1) == []
    assert_allclose(positions[1:, slots], u1[slots][None] + np.moveaxis(off, 0, 1), atol=1e-9)  # through the POPs


def test_the_time_chain_search_tries_each_shape_turned_and_mirrored_where_the_circle_is_symmetric() -> None:
    """The worst case over the circle's samples (centre, 8 points on each of 2 rings, the rings
    half a step apart) is unchanged by a turn of 45 degrees about the centre and by a mirror in
    any line through the centre and a sample. So with UAV 1 over the sensor every turned shape,
    and every turned mirror, is a variant with the entry's CRLB, and with UAV 1 20 m east of it the mirror in the east-west
    line is; of the shape's eight turns, each mirrored, exactly those within the tolerance of
    the entry's CRLB are variants, and every variant keeps the entry's separation."""
    from mission.optimise import positioning as pos

    sc = default_scenario().with_values(
        time={"slots": 20}, sensors={"positions_m": [[100.0, 0.0]], "uncertainty_radius_m": 5.0}, uavs={"start_m": [0.0, 0.0], "end_m": [200.0, 0.0]}
    ).for_planning()
    u1 = np.column_stack([np.linspace(0.0, 200.0, 21), np.zeros(21)])  # slot 10 over the sensor, slot 12 20 m east
    st = pos._make_setup(sc, u1, PositioningOptions(), 0.15)
    shape = np.array([[-45.0, 12.0], [10.0, 45.0]])  # two auxiliaries within range, 63.8 m apart

    def crlb_at(slot: int, o: np.ndarray) -> float:
        return float(pos._pop_crlb(st, np.array([[slot]]), o[None, None])[0, 0])

    def turned(o: np.ndarray, deg: float) -> np.ndarray:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return o @ np.array([[c, s], [-s, c]])

    over = crlb_at(10, shape)
    ks, vs, cs = pos._shape_variants(st, 0, np.array([10]), shape[None], np.array([over]))
    assert (ks == 10).all() and len(vs) == 16
    assert_allclose(cs, over, rtol=1e-9)
    for deg in range(0, 360, 45):
        for o in (turned(shape, deg), turned(shape * [1.0, -1.0], deg)):
            assert crlb_at(10, o) == pytest.approx(over, rel=1e-9)
            assert np.isclose(vs, o, atol=1e-9).all(axis=(1, 2)).any()

    east = crlb_at(12, shape)
    ks, vs, cs = pos._shape_variants(st, 0, np.array([12]), shape[None], np.array([east]))
    assert_allclose(vs[0], shape)
    mirrored = shape * [1.0, -1.0]
    assert crlb_at(12, mirrored) == pytest.approx(east, rel=1e-9)
    assert np.isclose(vs, mirrored, atol=1e-9).all(axis=(1, 2)).any()
    by_hand = [o for deg in range(0, 360, 45) for o in (turned(shape, deg), turned(mirrored, deg))]
    within = [o for o in by_hand if crlb_at(12, o) <= pos._VARIANT_TOLERANCE * east]
    assert 2 <= len(within) < len(by_hand)  # some turns serve the sensor worse
    assert len(vs) == len(within)
    for o in within:
        assert np.isclose(vs, o, atol=1e-9).all(axis=(1, 2)).any()
    assert_allclose(cs, [crlb_at(12, v) for v in vs], rtol=1e-9)  # each its own CRLB
    assert_allclose(np.hypot(*(vs[:, 0] - vs[:, 1]).T), np.hypot(*(shape[0] - shape[1])), rtol=1e-12)
