"""The TDoA CRLB (eq. 4, Q of docs/design.md) against values derived by hand for symmetric geometries.

Derivation. With g_n = (u_n - s) / r_n (horizontal part of the unit vector to UAV n, r_n the 3D
range) and Q = sigma^2/2 (I + 1 1^T), the Fisher matrix of the N - 1 range differences is
F = (2 / sigma^2) sum_n (g_n - g_mean)(g_n - g_mean)^T.

1. UAV 1 right above the sensor (g_1 = 0), two auxiliaries at horizontal distance d, at angles
   +-phi/2: g_2,3 = a (cos(phi/2), +-sin(phi/2)), a = d / sqrt(d^2 + H^2). Then
   F = (2 a^2 / sigma^2) diag(2/3 c^2, 2 s^2) with c = cos(phi/2), s = sin(phi/2), so
   CRLB = tr F^-1 = (sigma^2 / (2 a^2)) (3 / (2 c^2) + 1 / (2 s^2)).
   Its minimum over phi is at c^2 = sqrt(3) / (1 + sqrt(3)) (phi = 74.46 deg) and equals
   (sigma^2 / (2 a^2)) (2 + sqrt(3)).  For d = 50 m, H = 100 m, sigma = 1 m: 9.3301 m^2.
2. N UAVs evenly on a circle of radius rho centred above the sensor: g_mean = 0 and
   sum g g^T = (N a^2 / 2) I, so CRLB = 2 sigma^2 / (N a^2), a^2 = rho^2 / (rho^2 + H^2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.models import tdoa_crlb_m2


def _overhead(d_m: float, phi_rad: float) -> np.ndarray:
    h = phi_rad / 2
    return np.array([[0.0, 0.0], [d_m * math.cos(h), d_m * math.sin(h)], [d_m * math.cos(h), -d_m * math.sin(h)]])


@pytest.mark.parametrize("phi_deg", [30.0, 74.457, 90.0, 120.0, 160.0])
@pytest.mark.parametrize("sigma_m", [0.3, 1.0])
def test_overhead_pair(phi_deg: float, sigma_m: float) -> None:
    d, hgt = 50.0, 100.0
    phi = math.radians(phi_deg)
    a2 = d**2 / (d**2 + hgt**2)
    c2, s2 = math.cos(phi / 2) ** 2, math.sin(phi / 2) ** 2
    want = sigma_m**2 / (2 * a2) * (3 / (2 * c2) + 1 / (2 * s2))
    got = tdoa_crlb_m2(_overhead(d, phi), np.zeros(2), height_diff_m=hgt, range_noise_std_m=sigma_m)
    assert_allclose(got, want, rtol=1e-9)


def test_overhead_pair_minimum() -> None:
    phis = np.radians(np.linspace(10, 170, 16001))
    u = np.stack([_overhead(50.0, p) for p in phis])
    c = tdoa_crlb_m2(u, np.zeros(2), height_diff_m=100.0, range_noise_std_m=1.0)
    assert_allclose(c.min(), 0.5 * 5.0 * (2 + math.sqrt(3)), rtol=1e-7)  # 9.3301 m^2
    assert_allclose(math.degrees(phis[np.argmin(c)]), math.degrees(2 * math.acos((math.sqrt(3) / (1 + math.sqrt(3))) ** 0.5)), atol=0.02)


@pytest.mark.parametrize("n", [3, 4, 5, 8])
def test_even_circle(n: int) -> None:
    rho, hgt, sigma = 28.0, 100.0, 0.7
    ang = 2 * np.pi * np.arange(n) / n + 0.3
    u = np.column_stack([rho * np.cos(ang), rho * np.sin(ang)]) + np.array([5.0, -3.0])
    a2 = rho**2 / (rho**2 + hgt**2)
    got = tdoa_crlb_m2(u, np.array([5.0, -3.0]), height_diff_m=hgt, range_noise_std_m=sigma)
    assert_allclose(got, 2 * sigma**2 / (n * a2), rtol=1e-9)
