"""Sub-problem 1: schedule LP/MILP by hand, and every output constraint checked independently."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gcs.cli import main
from mission.errors import InfeasibleError
from mission.models import worst_case_rates_bps
from mission.scenario import default_scenario
from mission.optimise.collection import (
    TrajectoryStep,
    min_energy_j,
    schedule_binary,
    schedule_for_path,
    schedule_lp,
    solve_collection,
    visit_trajectory,
)


def _power_w(v: float) -> float:
    """Eq. 14 with the Zeng et al. constants, written out again for the tests."""
    induced = 88.63 * math.sqrt(math.sqrt(1 + v**4 / (4 * 4.03**4)) - v**2 / (2 * 4.03**2))
    return 79.86 * (1 + 3 * v * v / 120**2) + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * v**3 + induced


def _worst_rate_bps(u: np.ndarray, s: np.ndarray, r_u: float = 10.0) -> float:
    d = math.hypot(u[0] - s[0], u[1] - s[1]) + r_u
    return 1e6 * math.log2(1 + 1e7 / (d * d + 100.0**2))


def _data_bits(positions: np.ndarray, sensor_per_slot: np.ndarray, sensors: np.ndarray) -> np.ndarray:
    data = np.zeros(len(sensors))
    for w, m in enumerate(sensor_per_slot, start=1):
        if m:
            data[m - 1] += _worst_rate_bps(positions[w], sensors[m - 1])
    return data


@pytest.fixture(scope="module")
def paper_result(paper_scenario):
    return solve_collection(paper_scenario)


def test_lp_small_instance_by_hand() -> None:
    # Sensor 1 gets slot 1 and a quarter of slot 2: 2 + t = 3 (1 - t) -> t = 1/4, lambda = 2.25.
    x, lam = schedule_lp(np.array([[2.0, 1.0], [1.0, 3.0]]))
    assert lam == pytest.approx(2.25, abs=1e-9)
    assert np.allclose(x, [[1.0, 0.25], [0.0, 0.75]], atol=1e-9)


def test_binary_schedule_small_instance_by_hand() -> None:
    rates = np.array([[3.0, 3.0, 1.0], [1.0, 1.0, 3.0]])
    x_rel, lam = schedule_lp(rates)
    assert lam == pytest.approx(3.75)  # 3 + 3t = 1 - t + 3 -> t = 1/4
    x, how, gap = schedule_binary(rates, x_rel)
    assert set(np.unique(x)) <= {0.0, 1.0} and (x.sum(axis=0) <= 1).all()
    assert (rates * x).sum(axis=1).min() == pytest.approx(3.0)  # the best of the 2^3 integral choices
    assert how in ("milp", "lp-integral") and gap == 0.0


def test_a_binary_schedule_stopped_by_its_node_limit_states_its_gap_and_does_not_depend_on_the_clock() -> None:
    """Many sensors with close rates: the MILP cannot prove its optimum in 3 nodes. It says so,
    states a gap that brackets the LP's bound, and gives the same schedule every time."""
    rng = np.random.default_rng(7)
    m, w = 8, 160
    rates = rng.uniform(0.5, 1.5, (m, w)) * np.exp(-((np.arange(w)[None, :] - np.linspace(10, 150, m)[:, None]) / 40.0) ** 2)
    x_rel, lam = schedule_lp(rates)
    runs = [schedule_binary(rates, x_rel, node_limit=3) for _ in range(3)]
    x, how, gap = runs[0]
    assert how == "milp-node-limited" and 0.0 < gap < 1.0
    got = (rates * x).sum(axis=1).min()
    assert got <= lam * (1 + 1e-9)  # no binary schedule beats the relaxation
    assert got * (1 + gap) <= lam * (1 + 1e-6)  # the MILP's own bound is no looser than the LP's
    assert all(np.array_equal(r[0], x) and r[1:] == (how, gap) for r in runs[1:])
    # Given more nodes, it does no worse and its gap shrinks.
    x2, how2, gap2 = schedule_binary(rates, x_rel, node_limit=60)
    assert (rates * x2).sum(axis=1).min() >= got * (1 - 1e-9) and gap2 <= gap


def test_the_warm_started_schedule_lp_finds_the_lps_own_optimum_along_a_descent() -> None:
    """BCD's schedule LP above 3000 cells re-solves from the last basis. Along a sequence of
    slowly changing rates (as BCD makes them), with unequal weights, each answer is the cold LP's
    optimum: the same max-min value, a schedule within the slot and bound constraints, and the
    cold LP's vertex (the total-data reward makes it unique)."""
    from mission.optimise.collection import WarmScheduleLP

    rng = np.random.default_rng(3)
    m, w = 8, 400
    centres = np.linspace(20, 380, m)
    weights = np.array([1.0, 1.0, 1.5, 1.0, 0.5, 1.0, 2.0, 1.0])
    warm = WarmScheduleLP(weights)
    for k in range(4):
        shift = 3.0 * k
        rates = rng.uniform(0.9, 1.1, (m, w)) * np.exp(-((np.arange(w)[None, :] - centres[:, None] - shift) / 30.0) ** 2)
        x_cold, lam_cold = schedule_lp(rates, weights)
        x, lam = warm.solve(rates)
        assert lam == pytest.approx(lam_cold, rel=1e-9)
        assert x.min() >= 0.0 and x.max() <= 1.0 and x.sum(axis=0).max() <= 1.0 + 1e-9
        assert ((rates * x).sum(axis=1) / weights).min() == pytest.approx(lam, rel=1e-12)
        assert np.abs(x - x_cold).max() <= 1e-7


def test_trajectory_step_is_dpp_and_built_once(paper_scenario) -> None:
    s = paper_scenario
    step = TrajectoryStep(s)
    u = visit_trajectory(s)
    x, _ = schedule_lp(worst_case_rates_bps(s, u[1:]))
    u1 = step.solve(u, x)
    assert step._problem.is_dcp(dpp=True)
    x1, _ = schedule_lp(worst_case_rates_bps(s, u1[1:]))
    step.solve(u1, x1)  # new tangents and schedule: re-solved, not rebuilt
    assert (step.solves, step.builds) == (2, 1)


def test_output_constraints_hold_exactly(paper_scenario, paper_result) -> None:
    s, r = paper_scenario, paper_result
    u = r.positions_m
    assert u.shape == (101, 2)
    assert tuple(u[0]) == s.uavs.start_m and tuple(u[-1]) == s.uavs.end_m
    speeds = [math.hypot(*(u[w] - u[w - 1])) / 1.0 for w in range(1, 101)]
    assert max(speeds) <= 30.0
    energy = sum(_power_w(v) for v in speeds)
    assert energy <= s.uavs.energy_budget_j
    assert r.energy_j == pytest.approx(energy, rel=1e-9)
    assert r.max_speed_mps == pytest.approx(max(speeds), rel=1e-12)
    sched = r.sensor_per_slot
    assert sched.shape == (100,) and sched.min() >= 0 and sched.max() <= 5
    data = _data_bits(u, sched, s.sensor_positions_m())
    assert np.allclose(data, r.data_bits, rtol=1e-9)
    assert data.min() >= s.sensors.min_data_bits
    # Every sensor is served; the paper's claim: service time per sensor roughly equal.
    counts = np.bincount(sched, minlength=6)[1:]
    assert counts.min() >= 1 and counts.max() <= 1.5 * counts.min()


def test_bcd_is_monotone_and_beats_its_starts(paper_scenario) -> None:
    s = paper_scenario.with_values(sensors={"count": 5, "seed": 1})
    r = solve_collection(s)
    h = np.array(r.history_bits)
    assert len(h) >= 3
    assert (np.diff(h) >= 0).all()
    # The visit start (shortest sensor order) is the better start here, as docs/design.md notes.
    assert r.starts["visit"] > r.starts["straight"]
    assert r.initial == "visit"
    # Rounding loses at most one slot's worth of data for the worst sensor.
    assert r.min_data_bits >= r.data_bits_relaxed.min() - 1e6 * math.log2(1 + 1e7 / (110.0**2))


def test_at_least_as_good_as_a_hand_built_path(paper_scenario) -> None:
    # One sensor on the line at x = 500: fly at V_max to it, hover, fly on at V_max.
    s = paper_scenario.with_values(sensors={"positions_m": [[500.0, 0.0]]})
    r = solve_collection(s)
    t = np.arange(101.0)
    dwell = 100 - 1000 / 30
    x = np.clip(30 * t, 0, 500) + np.clip(30 * (t - 500 / 30 - dwell), 0, 500)
    hand = np.column_stack([x, np.zeros(101)])
    hand_bits = sum(_worst_rate_bps(hand[w], np.array([500.0, 0.0])) for w in range(1, 101))
    assert r.min_data_bits >= 0.999 * hand_bits
    assert (r.sensor_per_slot == 1).all()


def test_energy_budget_binds_and_holds(paper_scenario) -> None:
    s = paper_scenario.with_values(uavs={"energy_budget_j": 25e3})
    r = solve_collection(s)
    assert r.energy_j <= 25e3
    assert "energy" in r.active_constraints
    assert r.energy_slack_j == pytest.approx(25e3 - r.energy_j)


@pytest.mark.parametrize(
    ("values", "needle"),
    [
        ({"uavs": {"end_m": [4000.0, 0.0]}}, "speed: start-to-end distance 4000.0 m exceeds V_max T"),
        ({"uavs": {"energy_budget_j": 10e3}}, "energy: flying start to end in 100 s needs at least"),
        ({"sensors": {"min_data_bits": 500e6}}, "data: the best plan uploads"),
    ],
)
def test_infeasible_scenarios_name_the_constraint(paper_scenario, values, needle) -> None:
    s = paper_scenario.with_values(**values)
    with pytest.raises(InfeasibleError, match=needle.split(":")[0]) as exc:
        solve_collection(s)
    assert needle in str(exc.value)


def test_min_energy_is_below_any_straight_constant_speed_flight(paper_scenario) -> None:
    e = min_energy_j(paper_scenario)
    assert e <= 100 * _power_w(10.0) * (1 + 1e-6)
    assert e > 100 * 120.0  # no speed needs less than about 120 W (the curve's minimum is above it)


def test_cli_infeasible_writes_nothing(tmp_path: Path, capsys) -> None:
    scen = tmp_path / "tight.toml"
    scen.write_text("[uavs]\nenergy_budget_j = 10e3\n")
    out = tmp_path / "out"
    assert main(["plan", str(scen), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "energy" in err and "Traceback" not in err
    assert not (out / "plan.json").exists()


def test_acceleration_limit_holds_and_costs_data(paper_scenario, paper_result) -> None:
    s = paper_scenario.with_values(uavs={"max_accel_mps2": 2.5})
    r = solve_collection(s)
    u = r.positions_m
    v = [(u[w] - u[w - 1]) / 1.0 for w in range(1, 101)]
    dv = [math.hypot(*(v[k] - v[k - 1])) for k in range(1, 100)]
    assert max(dv) <= 2.5 * 1.0
    # At rest before the first slot and after the last: half a slot of acceleration at most.
    assert math.hypot(*v[0]) <= 1.25 and math.hypot(*v[-1]) <= 1.25
    assert max(math.hypot(*x) for x in v) <= 30.0
    # A limit can only cost data, and the paper's 0 -> 30 m/s in one slot is now out of reach.
    assert r.min_data_bits < paper_result.min_data_bits
    assert r.min_data_bits >= s.sensors.min_data_bits


def _linearised_min(s, u_from: np.ndarray, u_to: np.ndarray, x: np.ndarray) -> float:
    """The SCA step's objective at u_to: each sensor's data under the tangents taken at u_from
    (in B tau units, over its weight), the smallest; the tangent's slope by central differences."""
    from mission.models import worst_case_rates_bps as rate

    q_from = ((u_from[None, 1:] - s.sensor_positions_m()[:, None]) ** 2).sum(axis=-1)
    q_to = ((u_to[None, 1:] - s.sensor_positions_m()[:, None]) ** 2).sum(axis=-1)
    f = rate(s, u_from[1:]) / s.radio.bandwidth_hz
    # The rate as a function of q alone: move each point along its sensor's radius to q +- h.
    h = 1.0
    def at_q(q):  # noqa: ANN001, ANN202
        out = np.empty_like(q)
        for k, sensor in enumerate(s.sensor_positions_m()):
            d = u_from[1:] - sensor
            scale = np.sqrt(np.maximum(q[k], 0.0)) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
            out[k] = rate(s, sensor + d * scale[:, None])[k] / s.radio.bandwidth_hz
        return out
    slope = (at_q(q_from + h) - at_q(q_from - h)) / (2 * h)
    data = (x * (f + slope * (q_to - q_from))).sum(axis=1)
    wts = s.sensor_weights()
    return float((data[wts > 0] / wts[wts > 0]).min())


def test_the_directly_assembled_step_is_cvxpys_programme(paper_scenario) -> None:
    """Above the DPP sizes each SCA step is assembled straight into Clarabel. Against cvxpy's
    formulation of the same step, with every constraint family in play (a no-fly zone, the site,
    an acceleration limit, unequal requirements): the same optimum, and every limit held."""
    from mission.geometry import path_clearance_m
    from mission.optimise.collection import straight_trajectory
    from mission.optimise.keepout import collector_keepout

    farm = [[420, -80], [580, -80], [580, 80], [420, 80]]
    s = paper_scenario.with_values(
        area={"nofly": [{"name": "farm", "vertices_m": farm, "margin_m": 10.0}]},
        uavs={"max_accel_mps2": 2.5},
        sensors={"min_data_bits_each": [20e6, 20e6, 30e6, 20e6, 25e6]},
    ).for_planning()
    u0 = straight_trajectory(s)
    x, _ = schedule_lp(worst_case_rates_bps(s, u0[1:]) / s.radio.bandwidth_hz, s.sensor_weights())
    ref, conic = TrajectoryStep(s, how="rebuild"), TrajectoryStep(s, how="conic")
    u_ref, u, u_bar = ref.solve(u0, x), conic.solve(u0, x, exact=True), conic.solve(u0, x)
    assert (conic.solves, conic.builds, ref.builds) == (2, 0, 1)
    start = _linearised_min(s, u0, u0, x)
    best_ref, best, barred = (_linearised_min(s, u0, v, x) for v in (u_ref, u, u_bar))
    assert best > start * 1.01  # the step moved somewhere better
    assert best == pytest.approx(best_ref, rel=1e-6)
    # With the data rows' barrier: a little of the optimum traded for every row's margin.
    assert start < barred < best and barred > best * 0.98
    want = float(collector_keepout(s).clearance_m[0])
    for path in (u, u_bar):
        assert tuple(path[0]) == s.uavs.start_m and tuple(path[-1]) == s.uavs.end_m
        v = np.diff(path, axis=0)  # tau = 1 s
        speeds = np.hypot(v[:, 0], v[:, 1])
        assert speeds.max() <= 30.0 * (1 + 1e-7)
        a = 2.5 * s.optimiser.collector_accel_share
        assert np.hypot(*np.diff(v, axis=0).T).max() <= a * (1 + 1e-6)
        assert max(math.hypot(*v[0]), math.hypot(*v[-1])) <= a / 2 * (1 + 1e-6)
        assert sum(_power_w(sp) for sp in speeds) <= s.uavs.energy_budget_j * (1 + 1e-7)
        assert path_clearance_m(path, np.array(farm, float))[0] >= want - 1e-4


def test_the_descent_climbs_where_the_step_maximising_lam_alone_stops(monkeypatch) -> None:
    """10 sensors over 400 slots (seed 3, 1 Mbit each): with steps that maximise the min data
    alone BCD stops after two iterations, where neither block moves the other; with the data
    rows kept off their bound it climbs on, past that and past cvxpy's steps (whose less exact
    answers move it on for a while)."""
    from mission.optimise import collection as col

    s = default_scenario().with_values(
        time={"slots": 400}, area={"side_m": 1400.0}, uavs={"end_m": [1400.0, 0.0]},
        sensors={"count": 10, "seed": 3, "min_data_bits": 1e6},
    )
    assert TrajectoryStep(s.for_planning()).how == "conic"
    barred = solve_collection(s)
    rebuilt = solve_collection(s, how="rebuild")
    monkeypatch.setattr(col, "BARRIER_WEIGHT", 0.0)
    exact = solve_collection(s)
    assert exact.iterations < barred.iterations
    best = lambda r: float(r.data_bits_relaxed.min())  # noqa: E731
    assert best(barred) > 1.005 * best(exact) and best(barred) > 1.005 * best(rebuilt)
    assert barred.data_bits.min() > exact.data_bits.min()


def test_a_directly_assembled_step_that_stalls_is_solved_again_with_shorter_steps(paper_scenario, monkeypatch) -> None:
    """Clarabel can stop on InsufficientProgress at an iterate far from the optimum (100 sensors
    over 400 slots, 12 % off); the step is then solved once more with a more cautious step
    fraction, and that answer is the step's. Here the first solve is made to stall."""
    import clarabel

    from mission.optimise import collector_step as cs

    s = paper_scenario.for_planning()
    u0 = visit_trajectory(s)
    x, _ = schedule_lp(worst_case_rates_bps(s, u0[1:]) / s.radio.bandwidth_hz)
    plain = TrajectoryStep(s, how="conic").solve(u0, x)
    real = clarabel.DefaultSolver
    fractions: list[float] = []

    class Stalling:
        def __init__(self, p, q, a, b, cones, settings) -> None:  # noqa: ANN001
            fractions.append(settings.max_step_fraction)
            self.inner, self.stall = real(p, q, a, b, cones, settings), settings.max_step_fraction > 0.98

        def solve(self):  # noqa: ANN202
            sol = self.inner.solve()
            if not self.stall:
                return sol
            class Stalled:  # the real answer's fields, with the status of a stall
                status, x = "InsufficientProgress", np.zeros(len(sol.x))
            return Stalled()

    monkeypatch.setattr(clarabel, "DefaultSolver", Stalling)
    step = TrajectoryStep(s, how="conic")
    again = step.solve(u0, x)
    assert fractions == list(cs.RETRY_STEP_FRACTIONS) and fractions[1] < fractions[0]
    assert step.failures == 0
    assert _linearised_min(s, u0, again, x) == pytest.approx(_linearised_min(s, u0, plain, x), rel=1e-6)


def test_a_large_network_assembles_its_steps_and_a_failed_one_keeps_a_feasible_plan(paper_scenario, monkeypatch) -> None:
    from mission.optimise import collection as col
    from mission.optimise.collector_step import CollectorStepSolution

    big = paper_scenario.with_values(time={"slots": 700})  # 5 x 700 cells: past the DPP sizes
    assert TrajectoryStep(big).how == "conic" and TrajectoryStep(paper_scenario).how == "dpp"

    def fail(prob, *args, **kwargs):
        return CollectorStepSolution(positions_u=np.full((prob.slots + 1, 2), np.nan), status="InsufficientProgress", usable=False)

    monkeypatch.setattr(col, "solve_collector_step", fail)
    r = solve_collection(paper_scenario, how="conic")
    assert r.sca_failures == r.sca_steps >= 2 and r.iterations == 0 and r.sca_builds == 0
    u = r.positions_m
    assert np.isfinite(u).all()
    assert max(math.hypot(*(u[w] - u[w - 1])) for w in range(1, 101)) <= 30.0
    assert r.min_data_bits >= paper_scenario.sensors.min_data_bits


def test_acceleration_reach_is_checked_up_front(paper_scenario) -> None:
    # From rest to rest at 0.3 m/s^2 in 100 s a UAV covers at most a T^2 / 4 = 750 m < 1000 m
    # (UAV 1 alone: with auxiliaries it keeps only its share of the limit).
    s = paper_scenario.with_values(uavs={"max_accel_mps2": 0.3, "count": 1})
    with pytest.raises(InfeasibleError, match="acceleration: .* covers 750.0 m"):
        solve_collection(s)


def test_a_failing_conic_solver_leaves_a_feasible_plan(paper_scenario, monkeypatch) -> None:
    # Clarabel fails now and then (1 of 40 sweep runs); the initial paths are feasible, so the
    # plan falls back to the best of them instead of failing, and says how often it happened.
    import cvxpy as cp

    def fail(self, *args, **kwargs):
        raise cp.error.SolverError("injected")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    r = solve_collection(paper_scenario)
    assert r.sca_failures == r.sca_steps >= 2 and r.iterations == 0
    u = r.positions_m
    assert tuple(u[0]) == paper_scenario.uavs.start_m and tuple(u[-1]) == paper_scenario.uavs.end_m
    assert max(math.hypot(*(u[w] - u[w - 1])) for w in range(1, 101)) <= 30.0
    assert r.min_data_bits >= paper_scenario.sensors.min_data_bits


def test_a_start_behind_the_best_and_losing_ground_stops_and_the_plan_is_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    """Six sensors off UAV 1's line: the straight start trails the visit start and its gains
    shrink, so it stops early, saying why. Run to the end it would indeed have lost, and the
    plan is the same bit for bit with fewer trajectory solves."""
    from mission.optimise import collection as col

    sc = default_scenario().with_values(
        time={"slots": 100}, area={"side_m": 1200.0}, uavs={"end_m": [1200.0, 0.0]}, sensors={"count": 6, "seed": 1, "min_data_bits": 1e6}
    )
    seen: list = []
    bounded = solve_collection(sc, progress=seen.append)
    stops = [p for p in seen if p.stage == "bcd" and "cannot reach the best start" in p.stopped]
    assert len(stops) == 1 and "start straight" in stops[0].message and stops[0].step < sc.optimiser.bcd_iterations
    run = col._run_bcd
    monkeypatch.setattr(col, "_run_bcd", lambda scenario, step, init, label, progress, beat=None: run(scenario, step, init, label, progress))
    full = solve_collection(sc)
    assert full.initial == bounded.initial == "visit"
    assert bounded.starts["straight"] <= full.starts["straight"] < bounded.starts["visit"]
    assert np.array_equal(bounded.positions_m, full.positions_m)
    assert np.array_equal(bounded.sensor_per_slot, full.sensor_per_slot)
    assert bounded.sca_steps < full.sca_steps


def test_the_schedule_for_a_re_timed_path_is_solved_again_when_that_serves_the_poorest_better() -> None:
    """UAV 1 hovers over sensor 1 for five slots, then over sensor 2 (1 km away) for five. A
    schedule carried along from another timing gives sensor 1 only two of its slots: solved
    again, each sensor has the five slots over it, 5 tau B log2(1 + c0 / H^2) each by hand (the
    other sensor's rate, 1 km off, is 0.1 % of it). An optimal schedule is kept as it is."""
    sc = default_scenario().with_values(
        time={"slots": 10}, sensors={"positions_m": [[0.0, 0.0], [1000.0, 0.0]], "uncertainty_radius_m": 0.0}
    )
    path = np.array([[0.0, 0.0]] * 6 + [[1000.0, 0.0]] * 5)  # positions_m[1..5] over sensor 1, [6..10] over 2
    carried = np.array([1, 1, 2, 2, 2, 2, 2, 2, 2, 2])
    sched, new = schedule_for_path(sc, path, carried)
    assert new
    assert list(sched) == [1] * 5 + [2] * 5
    over_bps = 1e6 * math.log2(1 + 1e7 / 100.0**2)
    far_bps = 1e6 * math.log2(1 + 1e7 / (1000.0**2 + 100.0**2))
    tau = sc.time.slot_s
    data_bits = tau * np.array([sum(over_bps if (m == 1) == (w < 5) else far_bps for w, m in enumerate(sched) if m == k) for k in (1, 2)])
    assert_allclose(data_bits, 5 * tau * over_bps, rtol=1e-12)
    assert data_bits.min() > tau * (2 * over_bps + 8 * far_bps)  # above the carried schedule's poorest sensor
    kept, new = schedule_for_path(sc, path, sched)
    assert not new and list(kept) == list(sched)

