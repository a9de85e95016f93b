"""TDoA estimator: exact without noise, noise model has covariance Q, unbiased and efficient
(RMSE within 5% of sqrt(CRLB) at range noise <= 1 m) at planned POPs, seeded Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.localise import (
    chan_estimate_m,
    estimate_position_m,
    monte_carlo,
    range_differences_m,
    simulate_range_differences_m,
)
from mission.optimise.positioning import solve_positioning
from mission.optimise.synthetic import synthetic_uav1_trajectory
from mission.scenario import default_scenario

H = 100.0


def _geometry(n: int) -> np.ndarray:
    """UAV 1 20 m off the sensor, auxiliaries 50 m around it (a POP like the planner's)."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)[1:] + 0.4
    u1 = np.array([320.0, -140.0])
    return np.vstack([u1, u1 + 50 * np.column_stack([np.cos(ang), np.sin(ang)])])


@pytest.mark.parametrize("n", [3, 4, 5])
def test_noise_free_is_exact(n: int) -> None:
    u = _geometry(n)
    s = np.array([[330.0, -160.0], [300.0, -120.0], [335.0, -139.0]])
    z = range_differences_m(u, s, height_diff_m=H)
    assert_allclose(chan_estimate_m(u, z, height_diff_m=H, prior_m=[320.0, -150.0]), s, atol=1e-6)
    assert_allclose(estimate_position_m(u, z, height_diff_m=H, range_noise_std_m=1.0, prior_m=[320.0, -150.0]), s, atol=1e-9)


def test_simulated_noise_has_covariance_q() -> None:
    u = _geometry(4)
    s = np.array([325.0, -150.0])
    sigma = 0.7
    z = simulate_range_differences_m(u, s, height_diff_m=H, range_noise_std_m=sigma, trials=200_000, rng=np.random.default_rng(0))
    e = z - range_differences_m(u, s, height_diff_m=H)
    q = sigma**2 / 2 * (np.eye(3) + np.ones((3, 3)))
    assert_allclose(np.cov(e.T), q, atol=0.01 * sigma**2)
    assert_allclose(np.diag(np.cov(e.T)), sigma**2, rtol=0.01)  # each difference has variance sigma^2


@pytest.fixture(scope="module")
def planned():
    sc = default_scenario().with_values(optimiser={"pso_particles": 40, "pso_iterations": 60, "pso_restarts": 2})
    u1 = synthetic_uav1_trajectory(sc, pass_offset_m=15.0)
    return sc, solve_positioning(sc, u1)


# 4000 trials: the RMSE estimate's relative standard error is below 1/sqrt(2 T) = 1.1%, so a 5%
# band is over 4 standard errors wide; the bias is tested against 4 standard errors of the mean.
@pytest.mark.parametrize("sigma", [0.1, 0.5, 1.0])
def test_efficient_and_unbiased_at_planned_pops(planned, sigma: float) -> None:
    sc, res = planned
    rng = np.random.default_rng(int(sigma * 1000))
    for m, pop in enumerate(res.pops):
        mc = monte_carlo(
            pop.positions_m,
            res.worst_point_m[m],
            height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m,
            range_noise_std_m=sigma,
            trials=4000,
            rng=rng,
            prior_m=sc.sensor_positions_m()[m],
        )
        # The CRLB scales with sigma^2; the plan's is at the scenario's sigma.
        assert mc.sqrt_crlb_m == pytest.approx(np.sqrt(res.crlb_m2[m]) * sigma / sc.positioning.range_noise_std_m, rel=1e-9)
        assert abs(mc.ratio - 1) <= 0.05, (m, mc)
        assert np.all(np.abs(mc.bias_m) <= 4 * mc.bias_stderr_m), (m, mc)


def test_chan_picks_root_near_prior() -> None:
    u = _geometry(3)
    s = np.array([310.0, -150.0])
    z = range_differences_m(u, s, height_diff_m=H)[None]
    assert_allclose(chan_estimate_m(u, z, height_diff_m=H, prior_m=s + [5.0, -5.0])[0], s, atol=1e-6)
