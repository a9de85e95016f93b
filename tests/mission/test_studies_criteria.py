"""mission.studies' criteria: each fed one input that passes and one that fails, so no verdict of
the reproduction report is fixed in advance. Pure functions on synthetic figures: no optimiser."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.claims import (
    BCD_DROP_REL,
    FAR_FACTOR,
    LINEAR_R2,
    PSO_GAP,
    SERVICE_RATIO,
    Verdict,
    combine,
    judge_approach,
    judge_binds,
    judge_bcd,
    judge_coverage,
    judge_data_growth,
    judge_data_near,
    judge_data_requirement,
    judge_decreasing,
    judge_energy_speed,
    judge_far_sensor,
    judge_faster,
    judge_linear,
    judge_link,
    judge_meter_level,
    judge_nearest_best,
    judge_nearest_scheduled,
    judge_noise_bound,
    judge_noise_log,
    judge_pso,
    judge_service,
    judge_similar,
    judge_sleep,
    judge_spread,
    sigma_for_error_m,
    window_starts,
)
from mission.scenario import default_scenario
from mission.studies import far_point_m, left_out_checks, path_distance_m, reproduction_settings

D = np.linspace(10.0, 100.0, 10)


def test_combine_readings_and_cases() -> None:
    assert combine(["yes", "yes"]) == "yes" and combine(["no", "no"]) == "no"
    assert combine(["yes", "no"]) == "ambiguous"  # two readings that disagree
    assert combine(["yes", "no"], readings=False) == "conditional"  # two cases, one holds
    assert combine(["yes", "not checked"]) == "yes" and combine(["not checked"]) == "not checked"
    assert combine(["yes", "conditional"]) == "conditional"
    with pytest.raises(ValueError):
        Verdict(status="maybe", measured="", criterion="")


def test_linear_passes_a_line_and_fails_a_parabola() -> None:
    assert judge_linear(D, 2.0 + 0.02 * D).status == "yes"
    v = judge_linear(D, 2.9 + 2e-4 * (D - 25.0) ** 2)  # flat then steep, like Fig. 3's bound
    assert v.status == "no" and v.numbers["linear_r2"] < LINEAR_R2 < v.numbers["quadratic_r2"]
    assert f"{v.numbers['linear_r2']:.4f}" in v.criterion  # the cut-off at which it would flip


def test_nearest_best() -> None:
    assert judge_nearest_best(D, 2.0 + 0.02 * D).status == "yes"
    v = judge_nearest_best(D, 2.9 + 2e-4 * (D - 27.0) ** 2)
    assert v.status == "no" and v.numbers["best_m"] == 30.0  # the grid point nearest 27 m


def test_approach_and_service() -> None:
    assert judge_approach(np.array([0.0, 5.0]), np.array([100.0, 50.0])).status == "yes"
    assert judge_approach(np.array([0.0, 50.0]), np.array([100.0, 50.0])).status == "no"
    assert judge_service(np.array([20, 20, 19])).status == "yes"
    assert judge_service(np.array([30, 10, 20])).status == "no"
    assert judge_service(np.array([int(10 * SERVICE_RATIO), 10])).status == "yes"  # the bound itself passes


def _line_distances(sensors_x: np.ndarray, w: int) -> np.ndarray:
    """UAV 1 along the x axis at 10 m per slot; sensors on the axis: (M, W + 1)."""
    u = 10.0 * np.arange(w + 1)
    return np.abs(u[None, :] - np.asarray(sensors_x, float)[:, None])


def test_nearest_scheduled() -> None:
    d = _line_distances(np.array([20.0, 80.0]), 10)[:, 1:]  # slot w served from u[w]: x = 10 .. 100
    nearest = np.array([1, 1, 1, 1, 1, 2, 2, 2, 2, 2])
    assert judge_nearest_scheduled(d, nearest).status == "yes"
    assert judge_nearest_scheduled(d, nearest[::-1]).status == "no"
    assert judge_nearest_scheduled(d, np.zeros(10, int)).status == "no"


def test_window_starts() -> None:
    assert window_starts(np.array([0, 1, 1, 2, 2, 0, 1])) == [(0, 2), (1, 4), (0, 7)]


def test_sleep_both_readings_and_their_disagreement() -> None:
    d = _line_distances(np.array([30.0, 80.0]), 10)  # UAV 1 at x = 0, 10, ..., 100
    good = np.array([1, 1, 1, 1, 1, 2, 2, 2, 2, 2])  # S2 woken at x = 60, closing in and nearest
    assert judge_sleep(d, good).status == "yes"
    late = np.array([2, 2, 1, 1, 1, 1, 1, 1, 2, 2])  # S1 woken at x = 30, S2 again at x = 90, past it
    assert judge_sleep(d, late).status == "no"
    # closing in but not the nearest: S2 woken at x = 20, with S1 (at 30 m) nearer
    mixed = np.array([1, 2, 2, 2, 2, 2, 2, 2, 2, 2])
    v = judge_sleep(d, mixed)
    assert v.status == "ambiguous" and "closing in" in v.measured


def test_link() -> None:
    assert judge_link(np.array([1, 2, 2])).status == "yes"
    assert judge_link(np.array([1, 0, 2])).status == "no"


def test_decreasing() -> None:
    assert judge_decreasing(["a", "b", "c"], [100.0, 50.0, 25.0], what="d").status == "yes"
    assert judge_decreasing(["a", "b", "c"], [100.0, 50.0, 50.0], what="d").status == "no"


def test_data_growth_against_proportion() -> None:
    t = [50.0, 100.0, 200.0]
    assert judge_data_growth(t, [87e6, 187e6, 386e6]).status == "yes"
    v = judge_data_growth(t, [87e6, 150e6, 300e6])  # grows, but less than in proportion: a poor local optimum
    assert v.status == "no" and v.numbers["worst_gain_over_ratio"] == pytest.approx(150 / 174)


def test_data_near() -> None:
    near_more = judge_data_near([50.0], [np.array([5.0, 40.0, 80.0])], [np.array([30e6, 25e6, 21e6])], contrast_m=10.0)
    assert near_more.status == "yes"
    equal = judge_data_near([50.0], [np.array([5.0, 40.0, 80.0])], [np.array([25e6, 25e6, 25e6])], contrast_m=10.0)
    assert equal.status == "no"
    overflown = judge_data_near([100.0], [np.zeros(3)], [np.array([25e6, 25e6, 25e6])], contrast_m=10.0)
    assert overflown.status == "not checked"


def test_energy_speed() -> None:
    assert judge_energy_speed([1e4, 2e4, 3e4], [10.0, 12.0, 14.0]).status == "yes"
    v = judge_energy_speed([1e4, 2e4, 3e4], [10.0, 14.0, 12.0])
    assert v.status == "conditional" and "only up to E_max = 20.0 kJ" in v.criterion
    assert judge_energy_speed([1e4, 2e4, 3e4], [14.0, 12.0, 10.0]).status == "no"


def test_binds() -> None:
    assert judge_binds([5e5, 7e5], [5e5, 7e5], [True, True]).status == "yes"
    assert judge_binds([5e5, 7e5], [27e3, 27e3], [False, False]).status == "no"
    assert judge_binds([5e5, 7e5], [5e5, 27e3], [True, False]).status == "conditional"


def test_similar_and_faster() -> None:
    u = np.column_stack([np.linspace(0, 1000, 101), np.zeros(101)])
    v = np.full(100, 10.0)
    assert judge_similar(u, u + [0.0, 3.0], v, v * 1.05).status == "yes"
    assert judge_similar(u, u + [0.0, 30.0], v, v).status == "no"
    assert judge_similar(u, u, v, v * 1.3).status == "no"
    assert judge_faster((5e5, 18.0, 27e3), (7e5, 19.0, 29e3)).status == "yes"
    assert judge_faster((5e5, 18.0, 27e3), (7e5, 18.0, 27e3)).status == "no"


def test_spread() -> None:
    assert judge_spread(np.full((5, 2), 47.5), 47.5).status == "yes"
    assert judge_spread(np.r_[np.full(5, 47.5), np.full(5, 30.0)], 47.5).status == "no"


def _histories(final: np.ndarray) -> np.ndarray:
    """Best-cost histories from 100 down to `final`, one per seed, halving each iteration."""
    it = np.arange(201)
    return np.array([f + (100.0 - f) * 0.5**it for f in final])


def test_pso_against_the_optimum() -> None:
    ref = 10.0
    v = judge_pso(_histories(np.array([10.0, 10.1, 10.2])), ref)
    assert v.status == "yes" and v.numbers["seeds_within"] == 3
    assert judge_pso(_histories(np.array([11.1, 11.3, 10.9])), ref).status == "no"  # falls by 89%, yet 9-13% off
    assert judge_pso(_histories(np.array([10.0, 10.1, 11.0 + 10 * PSO_GAP])), ref).status == "conditional"
    assert judge_pso(_histories(np.array([10.0])), math.nan).status == "not checked"


def test_bcd() -> None:
    assert judge_bcd({"a": [100.0, 101.0, 101.0 * (1 - BCD_DROP_REL / 10)]}).status == "yes"
    v = judge_bcd({"a": [100.0, 101.0], "b": [90.0, 95.0, 94.0]})
    assert v.status == "no" and "b, iteration 2" in v.measured
    # steps each within round-off that add up to a real decline
    creeping = 100.0 * (1 - 0.6 * BCD_DROP_REL) ** np.arange(5)
    assert judge_bcd({"a": creeping}).status == "no"


def test_noise_bound() -> None:
    sig = np.array([0.1, 0.3, 1.0, 3.0])
    assert judge_noise_bound(sig, 3.0 * sig, 3.0 * sig).status == "yes"
    assert judge_noise_bound(sig, 3.0 * sig * np.array([1, 1, 1, 1.5]), 3.0 * sig).status == "no"  # breakdown at large noise


def test_noise_log_readings() -> None:
    sig = np.array([0.1, 0.3, 1.0, 3.0])
    proportional = judge_noise_log(sig, 3.0 * sig)  # concave in the variance, no logarithm
    assert proportional.status == "ambiguous"
    logarithmic = judge_noise_log(sig, 5.0 + np.log(sig**2))
    assert logarithmic.status == "yes"
    linear_in_variance = judge_noise_log(sig, 1.0 + 2.0 * sig**2)  # neither reading
    assert linear_in_variance.status == "no"


def test_sigma_for_error() -> None:
    sig, rmse = np.array([0.1, 0.3, 1.0, 3.0]), 3.0 * np.array([0.1, 0.3, 1.0, 3.0])
    assert sigma_for_error_m(sig, rmse, 1.0) == (pytest.approx(1 / 3), False)
    assert sigma_for_error_m(sig, rmse, 10.0) == (pytest.approx(10 / 3), True)


def test_meter_level_readings() -> None:
    sig = np.array([0.1, 0.3, 1.0, 3.0])
    assert judge_meter_level(sig, 0.5 * sig, 1.0).status == "yes"
    v = judge_meter_level(sig, 3.0 * sig, 1.0)
    assert v.status == "ambiguous" and v.numbers["rmse_at_plan_sigma_m"] == pytest.approx(3.0)
    assert judge_meter_level(sig, 30.0 * sig, 1.0).status == "no"


def test_far_sensor() -> None:
    sig = np.array([0.3, 1.0])
    d = np.array([10.0, 20.0, 100.0])
    assert judge_far_sensor(d, np.outer(sig, [3.0, 3.0, 3.0 * FAR_FACTOR * 1.1]), sig).status == "yes"
    assert judge_far_sensor(d, np.outer(sig, [3.0, 3.0, 3.1]), sig).status == "no"
    assert judge_far_sensor(np.array([10.0, 20.0, 25.0]), np.outer(sig, [3.0, 3.0, 9.0]), sig).status == "not checked"


def test_data_requirement() -> None:
    assert judge_data_requirement({"a": 25e6, "b": 180e6}, 20e6).status == "yes"
    assert judge_data_requirement({"a": 19e6}, 20e6).status == "no"
    assert judge_data_requirement({"a": 25e6}, 20e6, ["T-20"]).status == "no"


def test_coverage_of_quick_and_full() -> None:
    quick, full = left_out_checks(reproduction_settings(True)), left_out_checks(reproduction_settings(False))
    assert quick and not full
    assert judge_coverage(quick).status == "no" and judge_coverage(full).status == "yes"


def test_path_distance_and_far_point() -> None:
    path = np.array([[0.0, 0.0], [1000.0, 0.0]])
    d, seg = path_distance_m(np.array([[500.0, 30.0], [-40.0, 30.0]]), path)
    assert d == pytest.approx([30.0, 50.0]) and seg.tolist() == [0, 0]
    sc = default_scenario()
    u = np.column_stack([np.linspace(0.0, 1000.0, 101), np.zeros(101)])
    p = far_point_m(sc, u, 100.0)
    assert path_distance_m(p[None], u)[0][0] == pytest.approx(100.0, abs=2.5)
    assert np.linalg.norm(sc.sensor_positions_m() - p, axis=1).min() >= 100.0
    assert abs(p[0] - 500.0) <= 250.0  # mid-mission, where every UAV has time to reach its POP
