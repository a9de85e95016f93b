"""mission.export.copter_thinning: kept points for ArduCopter's leg law."""

from __future__ import annotations

import numpy as np

from mission.export.copter_legs import CopterLegs, leg_peak_mps
from mission.export.copter_thinning import copter_kept_points


def test_the_kept_point_of_an_arc_splits_it_into_long_legs() -> None:
    # 208 m of a 676 m radius arc at 8 m/s (26 slots). Its chord's sagitta is 208^2 / 8R = 8 m,
    # half of it 2 m: one kept point is needed at 5 m. Greedy thinning reaches as far as the
    # tolerance allows (sqrt(5 x 8 x 676) = 164 m, boundary 20) and leaves a 48 m leg, which a
    # copter flies at 0.95 x its rest-to-rest peak, 7.5 m/s < 8; the split in the middle leaves
    # two 104 m legs, flown at speed.
    model = CopterLegs()
    assert 0.95 * leg_peak_mps(48.0, 2.5, 1.0) < 8.0 < 0.95 * leg_peak_mps(104.0, 2.5, 1.0)
    r = 676.0
    phi = 8.0 * np.arange(27) / r
    pts = np.column_stack([r * np.sin(phi), r * (1 - np.cos(phi))])
    t = np.arange(27, dtype=float)
    keep = copter_kept_points(pts, t, {0, 26}, {}, position_m=5.0, model=model, cap_mps=10.0)
    assert len(keep) == 1
    (k,) = keep
    legs = [np.linalg.norm(pts[k] - pts[0]), np.linalg.norm(pts[26] - pts[k])]
    assert min(legs) > 60.0
    for a, b in ((0, k), (k, 26)):  # every planned point within 5 m of its leg
        d = pts[b] - pts[a]
        for p in pts[a + 1 : b]:
            s = np.clip((p - pts[a]) @ d / (d @ d), 0.0, 1.0)
            assert np.linalg.norm(p - pts[a] - s * d) <= 5.0 + 1e-9


def test_a_sharp_corner_is_kept_and_legs_stay_long() -> None:
    # An L: 200 m east then 200 m north at 8 m/s; the corner cannot be cut by 5 m.
    t = np.arange(51, dtype=float)
    pts = np.where(t[:, None] <= 25, np.column_stack([8.0 * t, 0 * t]), np.column_stack([np.full(51, 200.0), 8.0 * (t - 25)]))
    keep = copter_kept_points(pts, t, {0, 50}, {}, position_m=5.0, model=CopterLegs(), cap_mps=10.0)
    assert keep == {25}
