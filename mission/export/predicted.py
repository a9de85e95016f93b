"""What the copters will fly, from the exporter's own prediction (copter-timed paths): the
range and separation the validator checks, known before the flight (pure).

The copter law (mission.export.copter_legs) runs each UAV a few metres ahead of or behind its
plan between the POP holds (one speed per leg, its own ramps, slower corners), so limits the
plan keeps can be lost in flight; sitl_mock flies the same law, so these figures are what
`gcs replay --leg-model arducopter` measures, to a few metres."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.export.items import UavMission
from mission.plan import Plan


@dataclass(frozen=True, kw_only=True)
class PredictedFlight:
    """Largest predicted distance of each auxiliary to UAV 1 at the slot boundaries (m, in UAV
    order from UAV 2) and when (s); smallest distance between any two UAVs (m) and when (s)."""

    range_m: tuple[float, ...]
    range_t_s: tuple[float, ...]
    separation_m: float
    separation_t_s: float


def predicted_flight(plan: Plan, missions: Sequence[UavMission]) -> PredictedFlight | None:
    """The prediction's figures; None when the missions are not copter-timed (no prediction)."""
    if any(m.path.predicted_t_s is None for m in missions):
        return None
    times = plan.times_s()
    at = np.stack([m.path.predicted_at(times) for m in missions])  # (N, W + 1, 2)
    rng = np.linalg.norm(at[1:] - at[:1], axis=-1)
    sep, sep_t = np.inf, 0.0
    for i in range(at.shape[0]):
        for j in range(i + 1, at.shape[0]):
            d = np.linalg.norm(at[i] - at[j], axis=-1)
            w = int(np.argmin(d))
            if d[w] < sep:
                sep, sep_t = float(d[w]), float(times[w])
    return PredictedFlight(
        range_m=tuple(float(r.max()) for r in rng),
        range_t_s=tuple(float(times[int(np.argmax(r))]) for r in rng),
        separation_m=sep,
        separation_t_s=sep_t,
    )


__all__ = ["PredictedFlight", "predicted_flight"]
