"""The plan: the one artefact every later step (export, upload, replay, reports) reads.

`plan.json` layout (documented in docs/formats.md):

    format, version
    scenario            the resolved scenario (TOML-shaped; random sensors written out)
    uavs[i]             id (1-based, UAV 1 first), role, positions_m (W + 1 points at slot
                        boundaries w = 0..W), altitude_m, energy_j, max_speed_mps, launch_m, land_m
    schedule            slot_s, sensor_per_slot (W entries: sensor served in slot w = 1..W while
                        UAV 1 is at positions_m[w], 1-based, 0 for none)
    sensors[j]          id, estimate_m, uncertainty_radius_m, data_bits (binary schedule),
                        data_bits_relaxed (LP schedule), pop {slot, t_s, positions_m} and crlb_m2
                        once sub-problem 2 has run
    summary             min_data_bits, solve_s, mean_crlb_m2, ... (free-form figures)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import PlanFileError, ScenarioError
from mission.fileio import write_atomic
from mission.scenario import Scenario, parse_scenario

PLAN_FORMAT = "wsn-mission-plan"
PLAN_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class UavPlan:
    """One UAV's planned horizontal path. positions_m: (W + 1, 2), slot boundaries w = 0..W."""

    id: int
    role: str  # "collector" (UAV 1) or "auxiliary"
    positions_m: np.ndarray
    altitude_m: float
    energy_j: float
    max_speed_mps: float

    @property
    def launch_m(self) -> np.ndarray:
        return self.positions_m[0]

    @property
    def land_m(self) -> np.ndarray:
        return self.positions_m[-1]


@dataclass(frozen=True, kw_only=True)
class Pop:
    """Positioning observation point: at slot boundary `slot` (time slot * tau), every UAV at
    positions_m[n] (shape (N, 2), UAV 1 first)."""

    slot: int
    t_s: float
    positions_m: np.ndarray


@dataclass(frozen=True, kw_only=True)
class SensorPlan:
    id: int
    estimate_m: np.ndarray  # (2,) rough position, centre of the uncertainty circle
    uncertainty_radius_m: float
    data_bits: float  # worst case, binary schedule
    data_bits_relaxed: float  # worst case, relaxed (LP) schedule
    pop: Pop | None = None
    crlb_m2: float | None = None  # trace of the 2x2 CRLB at the POP, worst case over the circle


@dataclass(frozen=True, kw_only=True)
class WakeWindow:
    """A run of consecutive slots in which UAV 1 serves one sensor.

    Slot w covers t in [(w - 1) tau, w tau], so the window opens when UAV 1 is at positions_m[first_slot - 1]."""

    sensor: int
    first_slot: int
    last_slot: int
    start_s: float
    end_s: float

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True, kw_only=True)
class Plan:
    scenario: Scenario
    uavs: tuple[UavPlan, ...]
    sensor_per_slot: np.ndarray  # (W,) int, 1-based sensor or 0
    sensors: tuple[SensorPlan, ...]
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def slot_s(self) -> float:
        return self.scenario.time.slot_s

    @property
    def slots(self) -> int:
        return self.scenario.time.slots

    def times_s(self) -> np.ndarray:
        """Time of every slot boundary w = 0..W, s from mission start. Shape (W + 1,)."""
        return np.arange(self.slots + 1) * self.slot_s

    def positions_m(self) -> np.ndarray:
        """All UAV paths, shape (N, W + 1, 2)."""
        return np.stack([u.positions_m for u in self.uavs])

    def wake_windows(self) -> list[WakeWindow]:
        """The schedule as windows, in time order."""
        return [
            WakeWindow(sensor=m, first_slot=a + 1, last_slot=b + 1, start_s=a * self.slot_s, end_s=(b + 1) * self.slot_s)
            for m, a, b in schedule_runs(self.sensor_per_slot)
        ]

    # --- JSON -----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "scenario": _json_infinities(self.scenario.to_dict()),
            "uavs": [
                {
                    "id": u.id,
                    "role": u.role,
                    "positions_m": np.round(u.positions_m, 6).tolist(),
                    "altitude_m": u.altitude_m,
                    "energy_j": u.energy_j,
                    "max_speed_mps": u.max_speed_mps,
                    "launch_m": np.round(u.launch_m, 6).tolist(),
                    "land_m": np.round(u.land_m, 6).tolist(),
                }
                for u in self.uavs
            ],
            "schedule": {
                "slot_s": self.slot_s,
                "sensor_per_slot": [int(v) for v in self.sensor_per_slot],
            },
            "sensors": [
                {
                    "id": s.id,
                    "estimate_m": np.asarray(s.estimate_m).tolist(),
                    "uncertainty_radius_m": s.uncertainty_radius_m,
                    "data_bits": s.data_bits,
                    "data_bits_relaxed": s.data_bits_relaxed,
                    **(
                        {
                            "pop": {
                                "slot": s.pop.slot,
                                "t_s": s.pop.t_s,
                                "positions_m": np.round(s.pop.positions_m, 6).tolist(),
                            }
                        }
                        if s.pop is not None
                        else {}
                    ),
                    **({"crlb_m2": s.crlb_m2} if s.crlb_m2 is not None else {}),
                }
                for s in self.sensors
            ],
            "summary": _jsonable(self.summary),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write plan.json atomically."""
        return write_atomic(path, self.to_json())

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "plan") -> Plan:
        try:
            if data.get("format") != PLAN_FORMAT:
                raise PlanFileError(f"{source}: not a plan file (format is {data.get('format')!r}, expected {PLAN_FORMAT!r})")
            if data.get("version") != PLAN_VERSION:
                raise PlanFileError(f"{source}: plan version {data.get('version')!r} is not supported (expected {PLAN_VERSION})")
            try:
                scenario = parse_scenario(data["scenario"], name=str(data.get("name", "plan")))
            except ScenarioError as exc:
                raise PlanFileError(f"{source}: scenario: {exc}") from None
            w = scenario.time.slots
            uavs = []
            for i, u in enumerate(data["uavs"]):
                pos = np.asarray(u["positions_m"], dtype=float)
                if pos.shape != (w + 1, 2):
                    raise PlanFileError(f"{source}: uavs[{i}].positions_m has shape {pos.shape}, expected ({w + 1}, 2)")
                if not np.all(np.isfinite(pos)):
                    raise PlanFileError(f"{source}: uavs[{i}].positions_m has a non-finite value")
                uavs.append(
                    UavPlan(
                        id=int(u["id"]),
                        role=str(u["role"]),
                        positions_m=pos,
                        altitude_m=float(u["altitude_m"]),
                        energy_j=float(u["energy_j"]),
                        max_speed_mps=float(u["max_speed_mps"]),
                    )
                )
            sched = np.asarray(data["schedule"]["sensor_per_slot"], dtype=int)
            if sched.shape != (w,):
                raise PlanFileError(f"{source}: schedule.sensor_per_slot has {sched.size} entries, expected {w}")
            sensors = []
            for s in data["sensors"]:
                pop = None
                if "pop" in s:
                    pop = Pop(
                        slot=int(s["pop"]["slot"]),
                        t_s=float(s["pop"]["t_s"]),
                        positions_m=np.asarray(s["pop"]["positions_m"], dtype=float),
                    )
                sensors.append(
                    SensorPlan(
                        id=int(s["id"]),
                        estimate_m=np.asarray(s["estimate_m"], dtype=float),
                        uncertainty_radius_m=float(s["uncertainty_radius_m"]),
                        data_bits=float(s["data_bits"]),
                        data_bits_relaxed=float(s["data_bits_relaxed"]),
                        pop=pop,
                        crlb_m2=float(s["crlb_m2"]) if "crlb_m2" in s else None,
                    )
                )
            if sched.size and (sched.min() < 0 or sched.max() > len(sensors)):
                raise PlanFileError(f"{source}: schedule.sensor_per_slot names a sensor outside 0..{len(sensors)}")
            return cls(
                scenario=scenario,
                uavs=tuple(uavs),
                sensor_per_slot=sched,
                sensors=tuple(sensors),
                summary=dict(data.get("summary", {})),
            )
        except PlanFileError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise PlanFileError(f"{source}: malformed plan ({type(exc).__name__}: {exc})") from None

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        p = Path(path)
        if p.is_dir():
            p = p / "plan.json"
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise PlanFileError(f"{p}: no such plan file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PlanFileError(f"{p}: cannot read plan: {exc}") from None
        if not isinstance(data, dict):
            raise PlanFileError(f"{p}: not a plan file")
        return cls.from_dict(data, source=str(p))


def schedule_runs(schedule: np.ndarray) -> list[tuple[int, int, int]]:
    """(sensor, first slot index, last slot index) of every run of one sensor in a schedule (W,)
    of 1-based sensors or 0 (0-based slot indices, idle slots left out), in time order."""
    sched = np.asarray(schedule)
    out: list[tuple[int, int, int]] = []
    w = 0
    while w < sched.size:
        end = w
        while end + 1 < sched.size and sched[end + 1] == sched[w]:
            end += 1
        if sched[w] != 0:
            out.append((int(sched[w]), w, end))
        w = end + 1
    return out


def _json_infinities(value: Any) -> Any:
    """JSON has no infinity; scenario fields that allow one ("no limit") are written as "inf"."""
    if isinstance(value, dict):
        return {k: _json_infinities(v) for k, v in value.items()}
    if isinstance(value, float) and value == math.inf:
        return "inf"
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value
