"""The vehicle's flight log: its own truth, one JSON object per line (JSONL).

Lines, each with a "type":

    header    format, version, sysid, home {lat_deg, lon_deg, alt_m}, speedup, params, idle_sample_s
    mission   t_s, items [MissionItem fields]      a mission the vehicle accepted (whole)
    sample    t_s, lat_deg, lon_deg, alt_m, x_m, y_m, speed_mps, vz_mps, energy_j, seq, phase
    event     t_s, kind, seq, params, x_m, y_m, alt_m, detail   (sitl_mock.flight event kinds,
              plus "armed", "disarmed", "mode", the scripts' and the geofence's "fence_loaded",
              "fence_breach" (params: fence type bit, polygon index in the fence or -1,
              inclusion 1 / exclusion 0, metres beyond it) and "fence_cleared" from the
              command layer, sitl_mock.commands)

t_s is the vehicle's simulated clock (s since the process started); x_m, y_m are metres east and
north of the vehicle's home (its start point). Every line is flushed as written, so a vehicle
killed mid-flight leaves a log that reads back up to its last whole line.

Samples come at the autopilot's rate (every 0.1 s of simulated time) while the vehicle is armed
or anything in them changes. Disarmed and still, one sample per IDLE_SAMPLE_S of simulated time
is kept: a vehicle left waiting at --speedup 50 would otherwise write about 300 MB an hour of
identical lines. The last still sample is written before whatever ends the stillness (a change,
an event, a mission, the end of the log), so interpolating between samples stays exact.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from mission.errors import PlanFileError
from mission.fileio import read_text
from mission.items import MissionItem
from sitl_mock.flight import EV_MISSION_START, FlightEvent, FlightState

LOG_FORMAT = "sitl-mock-flight-log"
LOG_VERSION = 1

_SAMPLE_FIELDS = ("t_s", "lat_deg", "lon_deg", "alt_m", "x_m", "y_m", "speed_mps", "vz_mps", "energy_j")

#: Simulated seconds between the samples kept while the vehicle is disarmed and nothing changes.
IDLE_SAMPLE_S = 10.0

# The command layer's arming events (sitl_mock.commands.EV_ARMED, EV_DISARMED; that module
# imports this one): the writer learns from them whether the vehicle is armed.
_EV_ARMED, _EV_DISARMED = "armed", "disarmed"


@dataclass(frozen=True, kw_only=True)
class FlightLog:
    """A flight log read back. Sample arrays share one shape (K,), in time order."""

    sysid: int
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    speedup: float
    params: dict[str, Any] = field(default_factory=dict)
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    speed_mps: np.ndarray
    vz_mps: np.ndarray
    energy_j: np.ndarray
    seq: np.ndarray  # (K,) int: the current mission item
    phase: tuple[str, ...]
    events: tuple[FlightEvent, ...]
    missions: tuple[tuple[float, tuple[MissionItem, ...]], ...]  # (t_s accepted, items)

    def events_of(self, kind: str) -> list[FlightEvent]:
        return [e for e in self.events if e.kind == kind]

    @property
    def mission_start_s(self) -> float | None:
        """Simulated time of the last mission start (the synchronised moment of a replay)."""
        starts = self.events_of(EV_MISSION_START)
        return starts[-1].t_s if starts else None

    def mission_at(self, t_s: float) -> tuple[MissionItem, ...]:
        """The mission the vehicle held at time t_s (the last one accepted before it)."""
        held: tuple[MissionItem, ...] = ()
        for t, items in self.missions:
            if t <= t_s:
                held = items
        return held

    def interp(self, name: str, t_s: np.ndarray | float) -> np.ndarray:
        """A sample field linearly interpolated at times t_s (clamped to the logged span)."""
        return np.interp(t_s, self.t_s, getattr(self, name))


class FlightLogWriter:
    """Append-only JSONL writer. Use as a context manager, or call close()."""

    def __init__(
        self,
        path: str | Path,
        *,
        sysid: int,
        home: tuple[float, float, float],
        speedup: float,
        params: dict[str, Any],
        idle_sample_s: float = IDLE_SAMPLE_S,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] | None = self.path.open("w", encoding="utf-8")
        self.idle_sample_s = idle_sample_s
        self._armed = False
        self._last_key: tuple[Any, ...] | None = None  # the last written sample without its time
        self._last_t = -math.inf
        self._held: dict[str, Any] | None = None  # the newest still sample not written (yet)
        self._line(
            {
                "type": "header",
                "format": LOG_FORMAT,
                "version": LOG_VERSION,
                "sysid": sysid,
                "home": {"lat_deg": home[0], "lon_deg": home[1], "alt_m": home[2]},
                "speedup": speedup,
                "params": params,
                "idle_sample_s": idle_sample_s,
            }
        )

    def _line(self, obj: dict[str, Any]) -> None:
        if self._fh is None:
            return
        self._fh.write(json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n")
        self._fh.flush()

    def _flush_held(self) -> None:
        if self._held is not None:
            self._line(self._held)
            self._held = None

    def sample(self, state: FlightState, lat_deg: float, lon_deg: float) -> None:
        """Log the vehicle's state; while it is disarmed and unchanged, only every idle_sample_s."""
        line = {
            "type": "sample",
            "t_s": round(state.t_s, 6),
            "lat_deg": lat_deg,
            "lon_deg": lon_deg,
            "alt_m": round(state.alt_m, 4),
            "x_m": round(state.x_m, 4),
            "y_m": round(state.y_m, 4),
            "speed_mps": round(state.speed_mps, 5),
            "vz_mps": round(state.vz_mps, 5),
            "energy_j": round(state.energy_j, 4),
            "seq": state.current_seq,
            "phase": state.phase,
        }
        key = tuple(v for k, v in line.items() if k != "t_s")  # as rounded for the file: what a reader sees
        if not self._armed and key == self._last_key and line["t_s"] - self._last_t < self.idle_sample_s:
            self._held = line
            return
        if key == self._last_key:
            self._held = None  # this line, as still and newer, stands in for it
        else:
            self._flush_held()  # the last still moment, then the change: no slope between them
        self._line(line)
        self._last_key, self._last_t = key, line["t_s"]

    def event(self, ev: FlightEvent) -> None:
        self._flush_held()
        self._line({"type": "event", **{k: v for k, v in asdict(ev).items()}, "params": list(ev.params)})
        if ev.kind == _EV_ARMED:
            self._armed = True
        elif ev.kind == _EV_DISARMED:
            self._armed = False

    def mission(self, t_s: float, items: tuple[MissionItem, ...] | list[MissionItem]) -> None:
        self._flush_held()
        self._line({"type": "mission", "t_s": t_s, "items": [asdict(it) for it in items]})

    def close(self) -> None:
        self._flush_held()  # the log covers the vehicle's whole run
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a JSONL flight log. A cut-off last line (a vehicle killed mid-write) is ignored;
    anything else malformed raises PlanFileError naming the line."""
    p = Path(path)
    lines = read_text(p, "flight log").split("\n")
    header: dict[str, Any] | None = None
    cols: dict[str, list[float]] = {k: [] for k in _SAMPLE_FIELDS}
    seqs: list[int] = []
    phases: list[str] = []
    events: list[FlightEvent] = []
    missions: list[tuple[float, tuple[MissionItem, ...]]] = []
    last = len(lines) - 1
    for n, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except json.JSONDecodeError:
            if n - 1 == last:  # the final line without its newline: cut off by a kill
                break
            raise PlanFileError(f"{p}:{n}: not a JSON line") from None
        try:
            kind = obj["type"]
            if kind == "header":
                if obj.get("format") != LOG_FORMAT or obj.get("version") != LOG_VERSION:
                    raise PlanFileError(f"{p}:{n}: not a {LOG_FORMAT} v{LOG_VERSION} log")
                header = obj
            elif header is None:
                raise PlanFileError(f"{p}:{n}: data before the header line")
            elif kind == "sample":
                for k in _SAMPLE_FIELDS:
                    cols[k].append(float(obj[k]))
                seqs.append(int(obj["seq"]))
                phases.append(str(obj["phase"]))
            elif kind == "event":
                events.append(
                    FlightEvent(
                        t_s=float(obj["t_s"]),
                        kind=str(obj["kind"]),
                        seq=None if obj.get("seq") is None else int(obj["seq"]),
                        params=tuple(float(v) for v in obj.get("params", ())),
                        x_m=float(obj.get("x_m", 0.0)),
                        y_m=float(obj.get("y_m", 0.0)),
                        alt_m=float(obj.get("alt_m", 0.0)),
                        detail=str(obj.get("detail", "")),
                    )
                )
            elif kind == "mission":
                missions.append((float(obj["t_s"]), tuple(MissionItem(**it) for it in obj["items"])))
            else:
                raise PlanFileError(f"{p}:{n}: unknown line type {kind!r}")
        except PlanFileError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFileError(f"{p}:{n}: malformed {obj.get('type', 'line') if isinstance(obj, dict) else 'line'}: {exc}") from None
    if header is None:
        raise PlanFileError(f"{p}: empty flight log (no header line)")
    arrays = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    if arrays["t_s"].size and not np.all(np.diff(arrays["t_s"]) >= 0):
        raise PlanFileError(f"{p}: samples are not in time order")
    for k, a in arrays.items():
        if not np.all(np.isfinite(a)):
            raise PlanFileError(f"{p}: non-finite {k} in a sample")
    home = header["home"]
    speedup = float(header.get("speedup", 1.0))
    return FlightLog(
        sysid=int(header["sysid"]),
        home_lat_deg=float(home["lat_deg"]),
        home_lon_deg=float(home["lon_deg"]),
        home_alt_m=float(home["alt_m"]),
        speedup=speedup if math.isfinite(speedup) else 1.0,
        params=dict(header.get("params", {})),
        seq=np.asarray(seqs, dtype=int),
        phase=tuple(phases),
        events=tuple(events),
        missions=tuple(missions),
        **arrays,
    )
