"""Physical models of the paper, as pure vectorised functions of numpy arrays.

Shapes: a trailing axis of 2 is a horizontal point (x, y) in metres; leading axes broadcast.
"""

from __future__ import annotations

import numpy as np

from mission.scenario import Propulsion, Radio, Scenario

LOG2_E = 1.0 / np.log(2.0)


# --- ground-to-air channel (eqs. 7-10, 16) -----------------------------------------------


def rate_bps(
    horizontal_m: np.ndarray | float,
    *,
    height_diff_m: float | np.ndarray,
    snr_ref: float,
    bandwidth_hz: float,
    path_loss_exponent: float = 2.0,
) -> np.ndarray:
    """Achievable rate R = B log2(1 + c0 / d^alpha), d^2 = horizontal^2 + (H - h)^2 (eq. 16), bit/s.

    `snr_ref` is c0 = P_t beta_0 / sigma^2; one link per slot (K_max = 1), so B = B_0."""
    d2 = np.asarray(horizontal_m, dtype=float) ** 2 + height_diff_m**2
    return bandwidth_hz * np.log2(1.0 + snr_ref / d2 ** (path_loss_exponent / 2.0))


def worst_case_distance_m(uav_m: np.ndarray, centre_m: np.ndarray, radius_m: float | np.ndarray) -> np.ndarray:
    """Horizontal distance from a UAV to the farthest point of a sensor's uncertainty circle.

    uav_m (..., 2), centre_m (..., 2) broadcast; returns (...)."""
    return np.linalg.norm(np.asarray(uav_m) - np.asarray(centre_m), axis=-1) + radius_m


def worst_case_rates_bps(scenario: Scenario, uav1_m: np.ndarray) -> np.ndarray:
    """Worst-case rate of every sensor in every slot, shape (M, W) for uav1_m of shape (W, 2)
    (positions in slots 1..W, i.e. positions_m[1:])."""
    s = scenario.sensor_positions_m()
    d = worst_case_distance_m(uav1_m[None, :, :], s[:, None, :], scenario.sensor_radii_m()[:, None])
    return rate_bps(
        d,
        height_diff_m=(scenario.uavs.altitude_m - scenario.sensor_heights_m())[:, None],
        snr_ref=scenario.radio.snr_ref,
        bandwidth_hz=scenario.radio.bandwidth_hz,
        path_loss_exponent=scenario.radio.path_loss_exponent,
    )


def radio_rate_args(scenario: Scenario) -> dict[str, float]:
    """The keyword arguments of `rate_bps` for a scenario."""
    radio: Radio = scenario.radio
    return {
        "height_diff_m": scenario.uavs.altitude_m - scenario.sensors.height_m,
        "snr_ref": radio.snr_ref,
        "bandwidth_hz": radio.bandwidth_hz,
        "path_loss_exponent": radio.path_loss_exponent,
    }


# --- rotary-wing propulsion (eq. 14) ----------------------------------------------------------


def propulsion_parts_w(speed_mps: np.ndarray | float, p: Propulsion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blade profile, parasitic and induced power (W) at horizontal speed V (eq. 14)."""
    v = np.asarray(speed_mps, dtype=float)
    blade = p.blade_profile_w * (1.0 + 3.0 * v**2 / p.tip_speed_mps**2)
    parasitic = 0.5 * p.fuselage_drag_ratio * p.air_density_kgpm3 * p.rotor_solidity * p.rotor_area_m2 * v**3
    x = v**2 / (2.0 * p.induced_velocity_mps**2)
    # sqrt(1 + x^2) - x loses every digit at high speed; 1 / (sqrt(1 + x^2) + x) is the same number.
    induced = p.induced_w * np.sqrt(1.0 / (np.sqrt(1.0 + x**2) + x))
    return blade, parasitic, induced


def propulsion_power_w(speed_mps: np.ndarray | float, p: Propulsion) -> np.ndarray:
    """Total propulsion power P(V), W (eq. 14). Hover: P_0 + P_i."""
    blade, parasitic, induced = propulsion_parts_w(speed_mps, p)
    return blade + parasitic + induced


def track_at_m(t_s: np.ndarray | float, knots_t_s: np.ndarray, knots_xy_m: np.ndarray) -> np.ndarray:
    """Positions (..., 2) at times t_s on the track through knots (K,) -> (K, 2), linear
    between knots and held at either end."""
    t = np.asarray(t_s, dtype=float)
    return np.stack([np.interp(t, knots_t_s, knots_xy_m[:, 0]), np.interp(t, knots_t_s, knots_xy_m[:, 1])], axis=-1)


def slot_speeds_mps(positions_m: np.ndarray, slot_s: float) -> np.ndarray:
    """Speed in every slot: ||u[w] - u[w-1]|| / tau for positions (..., W + 1, 2); returns (..., W)."""
    return np.linalg.norm(np.diff(positions_m, axis=-2), axis=-1) / slot_s


def trajectory_energy_j(positions_m: np.ndarray, slot_s: float, p: Propulsion) -> np.ndarray:
    """Propulsion energy tau sum_w P(||v[w]||) of trajectories (..., W + 1, 2) (eq. 19a), J."""
    return slot_s * propulsion_power_w(slot_speeds_mps(positions_m, slot_s), p).sum(axis=-1)


# --- TDoA positioning (eqs. 4-6) -------------------------------------------------------------


def tdoa_jacobian(uavs_m: np.ndarray, sensor_m: np.ndarray, height_diff_m: float | np.ndarray) -> np.ndarray:
    """Jacobian H of the range differences r_n - r_1 (n = 2..N) with respect to the sensor's
    horizontal position (eqs. 5-6). uavs_m (..., N, 2), sensor_m (..., 2); returns (..., 2, N - 1).

    Ranges are 3D (altitude difference included); the derivative is taken in x, y only."""
    diff = np.asarray(uavs_m, dtype=float) - np.asarray(sensor_m, dtype=float)[..., None, :]  # (..., N, 2)
    r = np.sqrt((diff**2).sum(axis=-1) + height_diff_m**2)  # (..., N)
    unit = diff / r[..., None]  # (u_n - s) / r_n
    # d(r_n - r_1)/ds = -(u_n - s)/r_n + (u_1 - s)/r_1
    h = unit[..., :1, :] - unit[..., 1:, :]  # (..., N - 1, 2)
    return np.swapaxes(h, -1, -2)


def tdoa_crlb_m2(uavs_m: np.ndarray, sensor_m: np.ndarray, *, height_diff_m: float | np.ndarray, range_noise_std_m: float) -> np.ndarray:
    """Trace of the CRLB of the sensor's horizontal position, m^2 (eq. 4, Q per docs/design.md).

    Each range difference has variance sigma^2 and UAV 1 is the common reference, so
    Q = sigma^2 / 2 (I + 1 1^T), whose inverse is (2 / sigma^2) (I - 1 1^T / N).
    uavs_m (..., N, 2), sensor_m (..., 2); returns (...). Degenerate geometry gives inf."""
    h = tdoa_jacobian(uavs_m, sensor_m, height_diff_m)  # (..., 2, K)
    k = h.shape[-1]
    hs = h.sum(axis=-1)  # (..., 2)
    # F = H Q^-1 H^T = (2 / sigma^2) (H H^T - (H 1)(H 1)^T / (K + 1))
    f = np.einsum("...ik,...jk->...ij", h, h) - hs[..., :, None] * hs[..., None, :] / (k + 1)
    f *= 2.0 / range_noise_std_m**2
    det = f[..., 0, 0] * f[..., 1, 1] - f[..., 0, 1] * f[..., 1, 0]
    trace = f[..., 0, 0] + f[..., 1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det > 1e-12 * np.maximum(trace, 1e-300) ** 2, trace / det, np.inf)
    return out


def circle_samples_m(centre_m: np.ndarray, radius_m: float | np.ndarray, rings: int = 2, per_ring: int = 8) -> np.ndarray:
    """Sample points of uncertainty circles: the centre and `rings` rings of `per_ring` points.

    centre_m (..., 2), radius_m a number or one per circle (...); returns (..., 1 + rings *
    per_ring, 2) (only the centre when every radius is 0)."""
    c = np.asarray(centre_m, dtype=float)
    r = np.broadcast_to(np.asarray(radius_m, dtype=float), c.shape[:-1])
    pts = [np.zeros(c.shape[:-1] + (1, 2))]
    if np.any(r > 0):
        for ring in range(1, rings + 1):
            ang = 2 * np.pi * (np.arange(per_ring) + 0.5 * (ring % 2)) / per_ring
            rr = (r * ring / rings)[..., None]  # in this order: bit for bit the scalar radius's samples
            pts.append(np.stack([rr * np.cos(ang), rr * np.sin(ang)], axis=-1))
    return c[..., None, :] + np.concatenate(pts, axis=-2)


def worst_case_crlb_m2(
    uavs_m: np.ndarray,
    centre_m: np.ndarray,
    *,
    radius_m: float | np.ndarray,
    height_diff_m: float | np.ndarray,
    range_noise_std_m: float,
    rings: int = 2,
    per_ring: int = 8,
) -> np.ndarray:
    """Largest CRLB over sample points of the uncertainty circle. uavs_m (..., N, 2),
    centre_m (..., 2); returns (...)."""
    samples = circle_samples_m(centre_m, radius_m, rings, per_ring)  # (..., S, 2)
    crlb = tdoa_crlb_m2(
        np.asarray(uavs_m)[..., None, :, :], samples, height_diff_m=height_diff_m, range_noise_std_m=range_noise_std_m
    )
    return crlb.max(axis=-1)
