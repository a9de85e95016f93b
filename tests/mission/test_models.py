"""Physical models against values derived by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.models import (
    propulsion_parts_w,
    propulsion_power_w,
    rate_bps,
    tdoa_crlb_m2,
    trajectory_energy_j,
    worst_case_crlb_m2,
    worst_case_distance_m,
    worst_case_rates_bps,
)


def test_hover_power_is_blade_plus_induced(paper_scenario) -> None:
    p = paper_scenario.propulsion
    assert propulsion_power_w(0.0, p) == pytest.approx(79.86 + 88.63, rel=1e-12)


def test_power_at_30_mps_by_hand(paper_scenario) -> None:
    p = paper_scenario.propulsion
    v = 30.0
    blade = 79.86 * (1 + 3 * 900 / 120**2)  # 94.834
    parasitic = 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * v**3  # 249.6
    x = v**2 / (2 * 4.03**2)
    induced = 88.63 * math.sqrt(math.sqrt(1 + x * x) - x)
    parts = propulsion_parts_w(v, p)
    assert_allclose(parts, [blade, parasitic, induced], rtol=1e-7)
    assert float(propulsion_power_w(v, p)) == pytest.approx(356.29, abs=0.01)


def test_power_dips_below_hover_then_rises(paper_scenario) -> None:
    v = np.linspace(0, 30, 301)
    pw = propulsion_power_w(v, paper_scenario.propulsion)
    assert pw.argmin() not in (0, 300) and pw.min() < pw[0] < pw[-1]


def test_energy_of_hover_and_constant_speed(paper_scenario) -> None:
    p = paper_scenario.propulsion
    hover = np.zeros((101, 2))
    assert float(trajectory_energy_j(hover, 1.0, p)) == pytest.approx(168.49 * 100, rel=1e-12)
    line = np.column_stack([np.linspace(0, 1000, 101), np.zeros(101)])  # 10 m/s for 100 s
    assert float(trajectory_energy_j(line, 1.0, p)) == pytest.approx(100 * float(propulsion_power_w(10.0, p)), rel=1e-12)


def test_rate_overhead(paper_scenario) -> None:
    # Straight overhead: B log2(1 + c0 / H^alpha), c0 = 1e7, H = 100 m, alpha = 2.
    r = rate_bps(0.0, height_diff_m=100.0, snr_ref=1e7, bandwidth_hz=1e6, path_loss_exponent=2.0)
    assert float(r) == pytest.approx(1e6 * math.log2(1 + 1e7 / 100.0**2), rel=1e-12)
    # alpha = 3 at 100 m slant range
    r3 = rate_bps(60.0, height_diff_m=80.0, snr_ref=1e9, bandwidth_hz=2e6, path_loss_exponent=3.0)
    assert float(r3) == pytest.approx(2e6 * math.log2(1 + 1e9 / 100.0**3), rel=1e-12)


def test_worst_case_point_is_the_far_side_of_the_circle(paper_scenario) -> None:
    u = np.array([30.0, 40.0])
    s = np.array([0.0, 0.0])
    assert float(worst_case_distance_m(u, s, 10.0)) == pytest.approx(60.0)
    # The far point of the circle, (-6, -8), gives exactly that distance and the smallest rate.
    ang = np.linspace(0, 2 * np.pi, 3601)
    circle = np.column_stack([10 * np.cos(ang), 10 * np.sin(ang)])
    d = np.linalg.norm(u - circle, axis=1)
    assert d.max() == pytest.approx(60.0, abs=1e-5)
    s2 = paper_scenario.with_values(sensors={"positions_m": [[0.0, 0.0]]})
    r = worst_case_rates_bps(s2, u[None, :])
    assert float(r[0, 0]) == pytest.approx(1e6 * math.log2(1 + 1e7 / (60.0**2 + 100.0**2)), rel=1e-12)


def test_crlb_symmetric_geometry_by_hand() -> None:
    # UAV 1 over the sensor, UAV 2 at (a, 0), UAV 3 at (0, a): H = -(a / rho) I, and with
    # Q = sigma^2 / 2 [[2, 1], [1, 2]] the bound is (sigma^2 / 2) (rho / a)^2 [[2, 1], [1, 2]],
    # whose trace is 2 sigma^2 (rho / a)^2, rho^2 = a^2 + h^2.
    a, h, sigma = 30.0, 100.0, 1.5
    uavs = np.array([[0.0, 0.0], [a, 0.0], [0.0, a]])
    crlb = tdoa_crlb_m2(uavs, np.zeros(2), height_diff_m=h, range_noise_std_m=sigma)
    assert float(crlb) == pytest.approx(2 * sigma**2 * (a * a + h * h) / a**2, rel=1e-12)


def test_crlb_against_generic_matrix_formula() -> None:
    rng = np.random.default_rng(0)
    for n in (3, 4, 5):
        uavs = rng.uniform(-60, 60, (n, 2))
        s = rng.uniform(-20, 20, 2)
        h, sigma = 95.0, 0.7
        r = np.sqrt(((uavs - s) ** 2).sum(1) + h * h)
        grad = (s - uavs) / r[:, None]  # d r_n / d s
        jac = (grad[1:] - grad[0]).T  # 2 x (N - 1)
        q = sigma**2 / 2 * (np.eye(n - 1) + np.ones((n - 1, n - 1)))
        expect = np.trace(np.linalg.inv(jac @ np.linalg.inv(q) @ jac.T))
        got = float(tdoa_crlb_m2(uavs, s, height_diff_m=h, range_noise_std_m=sigma))
        assert got == pytest.approx(expect, rel=1e-9)


def test_crlb_degenerate_geometry_is_infinite() -> None:
    uavs = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])  # collinear with the sensor on the line
    assert np.isinf(tdoa_crlb_m2(uavs, np.array([5.0, 0.0]), height_diff_m=0.0, range_noise_std_m=1.0))


def test_worst_case_crlb_is_max_over_samples() -> None:
    uavs = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 40.0]])
    c = np.array([5.0, 5.0])
    worst = float(worst_case_crlb_m2(uavs, c, radius_m=10.0, height_diff_m=100.0, range_noise_std_m=1.0))
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    pts = c + np.column_stack([10 * np.cos(ang), 10 * np.sin(ang)])
    dense = tdoa_crlb_m2(uavs[None], pts, height_diff_m=100.0, range_noise_std_m=1.0)
    assert worst >= float(tdoa_crlb_m2(uavs, c, height_diff_m=100.0, range_noise_std_m=1.0))
    assert worst == pytest.approx(dense.max(), rel=0.02)
