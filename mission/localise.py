"""TDoA localisation of a sensor from the UAVs at a POP, and its Monte-Carlo check against the CRLB.

Model (eqs. 2-3, Q per docs/design.md): N UAVs at horizontal positions u_n (N, 2) and a common
altitude difference dh = H - h above the sensor, whose height is known; UAV 1 is the reference.
The measurements are the range differences z_n = r_n - r_1 + e_n (n = 2..N) with
cov(e) = Q = sigma^2 / 2 (I + 1 1^T), i.e. each range carries independent noise of variance
sigma^2 / 2 and the differences share UAV 1's. The unknown is the horizontal position s.

Estimator: Chan's closed form (the range-difference equations are linear in (s, r_1); solve
for s as an affine function of r_1 by weighted least squares, then put it into
r_1^2 = ||u_1 - s||^2 + dh^2, a quadratic in r_1), refined by Gauss-Newton on the maximum-
likelihood cost (z - f(s))^T Q^-1 (z - f(s)). Everything is vectorised over trials.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mission.models import tdoa_crlb_m2, tdoa_jacobian


def _q_inverse(n_uav: int, sigma_m: float) -> np.ndarray:
    """Q^-1 = (2 / sigma^2) (I - 1 1^T / N) for the N - 1 range differences."""
    k = n_uav - 1
    return (2.0 / sigma_m**2) * (np.eye(k) - np.ones((k, k)) / n_uav)


def range_differences_m(uavs_m: np.ndarray, sensor_m: np.ndarray, *, height_diff_m: float) -> np.ndarray:
    """Noise-free r_n - r_1 (n = 2..N) for uavs (N, 2) and sensor positions (..., 2); returns (..., N - 1)."""
    u = np.asarray(uavs_m, dtype=float)
    s = np.asarray(sensor_m, dtype=float)
    r = np.sqrt(((u - s[..., None, :]) ** 2).sum(axis=-1) + height_diff_m**2)  # (..., N)
    return r[..., 1:] - r[..., :1]


def simulate_range_differences_m(
    uavs_m: np.ndarray,
    sensor_m: np.ndarray,
    *,
    height_diff_m: float,
    range_noise_std_m: float,
    trials: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Noisy range differences (trials, N - 1) with covariance Q: independent N(0, sigma^2 / 2)
    per range, differenced against UAV 1's (which is what makes the differences correlated)."""
    n = np.asarray(uavs_m).shape[0]
    clean = range_differences_m(uavs_m, sensor_m, height_diff_m=height_diff_m)
    e = rng.normal(0.0, range_noise_std_m / np.sqrt(2.0), size=(trials, n))
    return clean[None, :] + e[:, 1:] - e[:, :1]


def chan_estimate_m(
    uavs_m: np.ndarray,
    rd_m: np.ndarray,
    *,
    height_diff_m: float,
    range_noise_std_m: float = 1.0,
    prior_m: np.ndarray | None = None,
) -> np.ndarray:
    """Chan's closed-form estimate for range differences rd_m (T, N - 1); returns (T, 2).

    2 (u_n - u_1) . s + 2 z_n r_1 = |u_n|^2 - |u_1|^2 - z_n^2 gives s = a + b r_1 (WLS with
    Q^-1: the equation errors are about 2 r_n e_n and the r_n are nearly equal here), and
    r_1^2 = |u_1 - s|^2 + dh^2 then fixes r_1. Of two admissible roots the one whose s is
    nearer `prior_m` (the rough position; default the UAVs' centroid) is kept."""
    u = np.asarray(uavs_m, dtype=float)
    z = np.atleast_2d(np.asarray(rd_m, dtype=float))
    n = u.shape[0]
    if n < 3:
        raise ValueError("2D TDoA needs at least 3 UAVs")
    prior = u.mean(axis=0) if prior_m is None else np.asarray(prior_m, dtype=float)
    a_mat = 2.0 * (u[1:] - u[0])  # (K, 2)
    w = _q_inverse(n, range_noise_std_m)
    g = np.linalg.solve(a_mat.T @ w @ a_mat, a_mat.T @ w)  # (2, K)
    c = (u[1:] ** 2).sum(axis=1) - (u[0] ** 2).sum() - z**2  # (T, K)
    d = 2.0 * z
    a = c @ g.T  # (T, 2)
    b = -(d @ g.T)
    wv = u[0] - a
    alpha = (b * b).sum(axis=1) - 1.0
    beta = -2.0 * (b * wv).sum(axis=1)
    gamma = (wv * wv).sum(axis=1) + height_diff_m**2
    disc = np.maximum(beta * beta - 4.0 * alpha * gamma, 0.0)  # noise can push it below 0: take the tangent point
    sq = np.sqrt(disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(np.abs(alpha) > 1e-12, alpha, np.nan)
        roots = np.stack([(-beta + sq) / (2 * safe), (-beta - sq) / (2 * safe)], axis=1)  # (T, 2)
        linear = -gamma / np.where(np.abs(beta) > 1e-300, beta, np.nan)
    roots = np.where(np.isfinite(roots), roots, linear[:, None])
    cand = a[:, None, :] + b[:, None, :] * roots[..., None]  # (T, 2 roots, 2)
    # Admissible: r_1 at least the height difference (r_1 is a 3D range).
    bad = ~(roots >= abs(height_diff_m) * (1 - 1e-9)) | ~np.isfinite(roots)
    dist = np.linalg.norm(cand - prior, axis=-1)
    dist = np.where(bad, np.inf, dist)
    pick = np.argmin(dist, axis=1)
    out = cand[np.arange(z.shape[0]), pick]
    # No admissible root (very large noise): fall back to the prior, Gauss-Newton starts from there.
    none = ~np.isfinite(dist.min(axis=1))
    out[none] = prior
    return out


def gauss_newton_m(
    uavs_m: np.ndarray,
    rd_m: np.ndarray,
    start_m: np.ndarray,
    *,
    height_diff_m: float,
    range_noise_std_m: float,
    iterations: int = 10,
) -> np.ndarray:
    """Maximum-likelihood refinement: Gauss-Newton on (z - f(s))^T Q^-1 (z - f(s)) from start
    (T, 2); a step is halved (up to 4 times) where it would raise the cost. Returns (T, 2)."""
    u = np.asarray(uavs_m, dtype=float)
    z = np.atleast_2d(np.asarray(rd_m, dtype=float))
    w = _q_inverse(u.shape[0], range_noise_std_m)
    s = np.array(start_m, dtype=float, copy=True)

    def cost(pos: np.ndarray) -> np.ndarray:
        res = z - range_differences_m(u, pos, height_diff_m=height_diff_m)
        return np.einsum("ti,ij,tj->t", res, w, res)

    c = cost(s)
    for _ in range(iterations):
        res = z - range_differences_m(u, s, height_diff_m=height_diff_m)  # (T, K)
        jac = np.swapaxes(tdoa_jacobian(np.broadcast_to(u, (s.shape[0],) + u.shape), s, height_diff_m), -1, -2)  # (T, K, 2)
        jw = np.einsum("tki,kl->til", jac, w)  # (T, 2, K)
        normal = np.einsum("tik,tkj->tij", jw, jac)
        rhs = np.einsum("tik,tk->ti", jw, res)
        step = np.linalg.solve(normal + 1e-12 * np.eye(2), rhs[..., None])[..., 0]
        scale = np.ones(s.shape[0])
        new = s + step
        c_new = cost(new)
        for _ in range(4):
            worse = c_new > c
            if not worse.any():
                break
            scale = np.where(worse, scale * 0.5, scale)
            new = np.where(worse[:, None], s + scale[:, None] * step, new)
            c_new = np.where(worse, cost(new), c_new)
        keep = c_new <= c
        s = np.where(keep[:, None], new, s)
        c = np.where(keep, c_new, c)
    return s


def estimate_position_m(
    uavs_m: np.ndarray,
    rd_m: np.ndarray,
    *,
    height_diff_m: float,
    range_noise_std_m: float,
    prior_m: np.ndarray | None = None,
    iterations: int = 10,
) -> np.ndarray:
    """Chan's closed form refined by Gauss-Newton ML. rd_m (T, N - 1); returns (T, 2)."""
    start = chan_estimate_m(uavs_m, rd_m, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m, prior_m=prior_m)
    return gauss_newton_m(
        uavs_m, rd_m, start, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m, iterations=iterations
    )


@dataclass(frozen=True, kw_only=True)
class MonteCarloResult:
    """Monte-Carlo error of the estimator for one geometry and noise level."""

    range_noise_std_m: float
    trials: int
    rmse_m: float  # sqrt(mean ||s_hat - s||^2)
    sqrt_crlb_m: float  # sqrt(trace CRLB) at the true position
    ratio: float  # rmse / sqrt_crlb
    bias_m: np.ndarray  # (2,) mean error
    bias_stderr_m: np.ndarray  # (2,) standard error of the mean error


def monte_carlo(
    uavs_m: np.ndarray,
    sensor_m: np.ndarray,
    *,
    height_diff_m: float,
    range_noise_std_m: float,
    trials: int,
    rng: np.random.Generator,
    prior_m: np.ndarray | None = None,
) -> MonteCarloResult:
    """RMSE of `estimate_position_m` over `trials` seeded noise draws against sqrt(CRLB)."""
    s = np.asarray(sensor_m, dtype=float)
    z = simulate_range_differences_m(
        uavs_m, s, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m, trials=trials, rng=rng
    )
    est = estimate_position_m(
        uavs_m, z, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m, prior_m=prior_m
    )
    err = est - s
    rmse = float(np.sqrt(np.mean((err**2).sum(axis=1))))
    crlb = float(tdoa_crlb_m2(np.asarray(uavs_m, dtype=float), s, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m))
    return MonteCarloResult(
        range_noise_std_m=range_noise_std_m,
        trials=trials,
        rmse_m=rmse,
        sqrt_crlb_m=float(np.sqrt(crlb)),
        ratio=rmse / float(np.sqrt(crlb)),
        bias_m=err.mean(axis=0),
        bias_stderr_m=err.std(axis=0, ddof=1) / np.sqrt(trials),
    )


__all__ = [
    "range_differences_m",
    "simulate_range_differences_m",
    "chan_estimate_m",
    "gauss_newton_m",
    "estimate_position_m",
    "MonteCarloResult",
    "monte_carlo",
]
