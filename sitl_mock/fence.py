"""The mock copter's geofence, kept as ArduCopter's AC_Fence keeps it: pure, no I/O, no clock.

What it holds: the polygons of the vehicle's FENCE mission (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_
INCLUSION / _EXCLUSION items, read as `mission.export.fence.polygons_of_items` reads them, then
put in the vehicle's local frame), the FENCE_* parameters (`FenceParams`), and the breach state.
`Fence.check(x, y, alt, t_ms)` is AC_Fence::check on one position; the autopilot
(sitl_mock.commands) calls it every physics tick while armed and turns what it returns into the
STATUSTEXTs, the FENCE_STATUS and the mode change ArduCopter's Copter::fence_check makes.

ArduCopter's semantics, as AC_Fence.cpp and ArduCopter/fence.cpp (4.7) have them:

- FENCE_ENABLE (default 0) switches the fences of FENCE_TYPE on (its minimum-altitude bit
  excepted, enabled only once that altitude is reached: not modelled, that fence is never
  checked). Only a change of FENCE_ENABLE (or a boot) derives the enabled fences from
  FENCE_TYPE; what is checked is those that FENCE_TYPE still configures. So a FENCE_TYPE set
  after FENCE_ENABLE 1 can take fences away but adds none until FENCE_ENABLE changes again (set
  FENCE_TYPE first). MAV_CMD_DO_FENCE_ENABLE switches them at run time without touching the
  parameter (`enable`).
- FENCE_TYPE (default 7) is a bitmask: 1 maximum altitude (FENCE_ALT_MAX, 100 m above home),
  2 circle around home (FENCE_RADIUS, 300 m), 4 the polygons (inclusion and exclusion), 8
  minimum altitude. A fence is *present* when configured, the polygon one only when the FENCE
  mission holds a polygon.
- A polygon breach is being outside an inclusion polygon (of every inclusion polygon there is:
  the intersection, ArduCopter's default) or inside an exclusion polygon. FENCE_MARGIN does not
  move that line: ArduCopter uses the margin for avoidance in pilot-controlled modes and for
  margin notifications (FENCE_OPTIONS bit 2), neither of which the mock has.
- The altitude and circle fences breach at or beyond their limit; once breached, a new breach
  comes only past a backup fence 20 m further out (AC_FENCE_*_BACKUP_DISTANCE).
- A breach is *new* when its fence type was not breached before: the polygon fence breached
  stays one breach while the vehicle goes from one polygon into another. Each new breach counts
  (breach_count, up to 65500); breach_time is when the first of the current breaches began.
  A type clears as soon as the position is back inside its limits.
- Pre-arm (`prearm_failure`, AC_Fence::pre_arm_check): "Fences enabled, but none selected"
  (enabled and nothing present), "Polygon fence(s) invalid" (a FENCE mission whose vertex
  counts do not add up), "Vehicle breaching <fences>". ArduPilot prefixes them "PreArm: ".

The polygon breached is what the autopilot's own GCS messages never say (ArduCopter reports the
fence type only); `FenceCheck.entered` names it by its index in the fence (the order of the
polygons in the FENCE mission, `FencePolygon.index`), which `mission.export.fence.fence_polygons`
maps back to the plan's site (index 0) and no-fly zones.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from mission.export.fence import FENCE_VERTEX_COMMANDS, polygons_of_items
from mission.items import MissionItem

# AC_Fence.h: FENCE_TYPE bits.
FENCE_TYPE_ALT_MAX = 1
FENCE_TYPE_CIRCLE = 2
FENCE_TYPE_POLYGON = 4
FENCE_TYPE_ALT_MIN = 8
#: The fences that are enabled with FENCE_ENABLE at once (AC_FENCE_ALL_FENCES less ALT_MIN).
_ARMING_FENCES = FENCE_TYPE_ALT_MAX | FENCE_TYPE_CIRCLE | FENCE_TYPE_POLYGON

# AC_Fence::Action, Copter's values of FENCE_ACTION.
ACTION_REPORT_ONLY = 0
ACTION_RTL_AND_LAND = 1
ACTION_ALWAYS_LAND = 2
ACTION_SMART_RTL = 3  # SmartRTL, else RTL, else land
ACTION_BRAKE = 4  # brake, else land
ACTION_SMART_RTL_OR_LAND = 5

#: AC_FENCE_GIVE_UP_DISTANCE: further than this beyond the fence at a new breach, Copter lands.
GIVE_UP_DISTANCE_M = 100.0
#: AC_FENCE_ALT_MAX_BACKUP_DISTANCE and Copter's AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE (m).
ALT_MAX_BACKUP_M = 20.0
CIRCLE_BACKUP_M = 20.0
#: AC_Fence::record_breach's cap on breach_count.
MAX_BREACH_COUNT = 65500

_FENCE_NAMES = ("Max Alt", "Circle", "Polygon", "Min Alt")


def fence_names(fences: int) -> str:
    """AC_Fence::get_fence_names: "Polygon fence", "Max Alt and Polygon fences",
    "Max Alt, Circle and Polygon fences" ("" for none)."""
    names = [name for bit, name in enumerate(_FENCE_NAMES) if fences & (1 << bit)]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


# --- geometry (one point at a time: the autopilot asks once per 0.02 s tick) ----------------


def point_in_ring(x: float, y: float, ring: Sequence[tuple[float, float]]) -> bool:
    """Even-odd test of (x, y) against a simple ring, as mission.geometry.points_in_polygon (a
    point on the boundary may go either way)."""
    inside = False
    x0, y0 = ring[-1]
    for x1, y1 in ring:
        if (y1 > y) != (y0 > y) and x < x1 + (y - y1) * (x0 - x1) / (y0 - y1):
            inside = not inside
        x0, y0 = x1, y1
    return inside


def distance_to_ring_m(x: float, y: float, ring: Sequence[tuple[float, float]]) -> float:
    """Distance from (x, y) to the ring's edges (unsigned)."""
    best = math.inf
    x0, y0 = ring[-1]
    for x1, y1 in ring:
        dx, dy = x1 - x0, y1 - y0
        den = dx * dx + dy * dy
        f = 0.0 if den <= 0.0 else min(max(((x - x0) * dx + (y - y0) * dy) / den, 0.0), 1.0)
        best = min(best, math.hypot(x - (x0 + f * dx), y - (y0 + f * dy)))
        x0, y0 = x1, y1
    return best


@dataclass(frozen=True, kw_only=True)
class FencePolygon:
    """One polygon of the fence in the vehicle's local frame (x east, y north of home, m).

    index: its place among the fence's polygons (0 first); first_item: the seq of its first
    vertex item in the FENCE mission."""

    index: int
    inclusion: bool
    vertices_m: tuple[tuple[float, float], ...]
    first_item: int

    def contains(self, x_m: float, y_m: float) -> bool:
        return point_in_ring(x_m, y_m, self.vertices_m)

    def breached_by(self, x_m: float, y_m: float) -> bool:
        """Outside an inclusion polygon, or inside an exclusion polygon."""
        return self.contains(x_m, y_m) != self.inclusion

    def edge_distance_m(self, x_m: float, y_m: float) -> float:
        return distance_to_ring_m(x_m, y_m, self.vertices_m)

    @property
    def label(self) -> str:
        """"polygon 1 (exclusion, items 4-7)"."""
        last = self.first_item + len(self.vertices_m) - 1
        return f"polygon {self.index} ({'inclusion' if self.inclusion else 'exclusion'}, items {self.first_item}-{last})"


def polygons_from_items(items: Sequence[MissionItem], to_local_m: Callable[[float, float], tuple[float, float]]) -> tuple[FencePolygon, ...]:
    """The polygons of a FENCE mission, through the vehicle's frame (lat, lon degrees -> local
    metres). Items that are not polygon vertices (circles, a return point) are skipped, as
    polygons_of_items skips them. ValueError when the vertex counts do not add up."""
    items = list(items)
    polys = polygons_of_items(items)
    firsts: list[int] = []
    k = 0
    while k < len(items):
        if items[k].command not in FENCE_VERTEX_COMMANDS:
            k += 1
            continue
        firsts.append(k)
        k += int(round(items[k].param1))
    return tuple(
        FencePolygon(
            index=i,
            inclusion=inclusion,
            vertices_m=tuple((float(x), float(y)) for x, y in (to_local_m(float(lat), float(lon)) for lat, lon in latlon)),
            first_item=first,
        )
        for i, ((inclusion, latlon), first) in enumerate(zip(polys, firsts))
    )


# --- the fence ------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FenceParams:
    """The FENCE_* parameters, in ArduCopter's units (m), with its stock defaults."""

    enable: bool = False
    types: int = _ARMING_FENCES  # FENCE_TYPE: 7
    action: int = ACTION_RTL_AND_LAND
    margin_m: float = 2.0
    alt_max_m: float = 100.0
    radius_m: float = 300.0


@dataclass(frozen=True, kw_only=True)
class FenceCheck:
    """What one check found. new_breaches: the fence types newly breached (AC_Fence::check's
    return); entered: the polygons newly breached (indices), whether or not their type is new;
    cleared: every breach ended at this check; distance_m: how far beyond the fence the new
    breaches are (AC_Fence::get_breach_distance)."""

    new_breaches: int = 0
    entered: tuple[int, ...] = ()
    cleared: bool = False
    distance_m: float = 0.0

    @property
    def anything(self) -> bool:
        return bool(self.new_breaches or self.entered or self.cleared)


_NOTHING = FenceCheck()


class Fence:
    """The vehicle's fence: polygons, parameters, breach state (see the module doc)."""

    def __init__(self, params: FenceParams = FenceParams()) -> None:
        self.params = params
        self.polygons: tuple[FencePolygon, ...] = ()
        self.invalid: str | None = None  # why the FENCE mission could not be read, if it could not
        self._enabled = self._enabled_from(params)
        self.breaches = 0  # fence types breached now
        self.breached_polygons: tuple[int, ...] = ()
        self.breach_count = 0
        self.breach_time_ms = 0
        self._distance: dict[int, float] = {}  # fence type -> how far beyond it, at the last check
        self._alt_backup_m = 0.0
        self._circle_backup_m = 0.0

    @staticmethod
    def _enabled_from(params: FenceParams) -> int:
        return (int(params.types) & ~FENCE_TYPE_ALT_MIN) if params.enable else 0

    # --- configuration ------------------------------------------------------------------

    def set_params(self, params: FenceParams) -> None:
        """New FENCE_* values. A change of FENCE_ENABLE enables (or disables) the configured
        fences anew, as AC_Fence::update does; the other parameters apply from the next check."""
        if params.enable != self.params.enable:
            self._set_enabled(self._enabled_from(params))
        self.params = params

    def reboot(self) -> None:
        """A boot: the enabled fences are FENCE_ENABLE's again, no breach is known."""
        self._set_enabled(self._enabled_from(self.params))
        self.breaches, self.breached_polygons, self.breach_count, self.breach_time_ms = 0, (), 0, 0

    def enable(self, value: bool) -> bool:
        """MAV_CMD_DO_FENCE_ENABLE (param1 1 or 0), not saved: False when enabling with no fence
        present (ArduPilot answers FAILED)."""
        if value:
            if not self.present():
                return False
            self._set_enabled(self._enabled | (int(self.params.types) & _ARMING_FENCES))
        else:
            self._set_enabled(0)
        return True

    def _set_enabled(self, fences: int) -> None:
        off = self._enabled & ~fences
        self._enabled = fences
        if off:  # AC_Fence::enable(false, ...) clears the breaches of what it disables
            self._clear(off)

    def load(self, items: Sequence[MissionItem], to_local_m: Callable[[float, float], tuple[float, float]]) -> None:
        """A FENCE mission accepted (or cleared: no items). A mission whose vertex counts do not
        add up leaves no polygon and makes the pre-arm check fail, as ArduPilot's loader does."""
        try:
            self.polygons, self.invalid = polygons_from_items(items, to_local_m), None
        except ValueError as exc:
            self.polygons, self.invalid = (), str(exc)
        self._clear(FENCE_TYPE_POLYGON)

    # --- state ----------------------------------------------------------------------------

    def present(self) -> int:
        """AC_Fence::present: the configured fences that exist (the polygon one with a polygon)."""
        mask = FENCE_TYPE_CIRCLE | FENCE_TYPE_ALT_MIN | FENCE_TYPE_ALT_MAX
        if self.polygons or self.invalid is not None:  # stored, whether or not it could be read
            mask |= FENCE_TYPE_POLYGON
        return int(self.params.types) & mask

    def enabled_fences(self) -> int:
        """The fences checked now (AC_Fence::get_enabled_fences; the minimum altitude's never)."""
        return self._enabled & self.present() & ~FENCE_TYPE_ALT_MIN

    @property
    def enabled(self) -> bool:
        """AC_Fence::enabled: any fence switched on (FENCE_STATUS is sent only then)."""
        return self._enabled != 0

    def sys_status(self) -> tuple[bool, bool, bool]:
        """SYS_STATUS's geofence sensor as ArduPilot reports it: present, enabled (not when
        FENCE_ACTION only reports), healthy (present and nothing breached)."""
        present = self.present() != 0
        enabled = present and self.enabled and self.params.action != ACTION_REPORT_ONLY
        return present, enabled, present and self.breaches == 0

    def breach_type(self) -> int:
        """FENCE_STATUS.breach_type (FENCE_BREACH): 3 boundary (circle, polygon), 2 max
        altitude, 1 min altitude, 0 none; the boundary wins, as in GCS_MAVLINK::send_fence_status."""
        if self.breaches & (FENCE_TYPE_CIRCLE | FENCE_TYPE_POLYGON):
            return 3
        if self.breaches & FENCE_TYPE_ALT_MAX:
            return 2
        if self.breaches & FENCE_TYPE_ALT_MIN:
            return 1
        return 0

    def polygons_breached(self, x_m: float, y_m: float) -> tuple[int, ...]:
        """The polygons (indices) the position breaches: inclusions it is outside, exclusions it is inside."""
        return tuple(p.index for p in self.polygons if p.breached_by(x_m, y_m))

    def prearm_failure(self, x_m: float, y_m: float, alt_m: float) -> str | None:
        """Why the fence refuses arming here (the text after "PreArm: "), or None."""
        if self.params.enable and not self.present():
            return "Fences enabled, but none selected"
        if not self.enabled or not self.params.types:
            return None
        if self.params.types & FENCE_TYPE_POLYGON and self.invalid is not None:
            return "Polygon fence(s) invalid"
        breached = self._breaching(x_m, y_m, alt_m)
        if breached:
            return f"Vehicle breaching {fence_names(breached)}"
        return None

    def _breaching(self, x_m: float, y_m: float, alt_m: float) -> int:
        """The enabled fences the position is beyond (no state kept)."""
        en = self.enabled_fences()
        out = 0
        if en & FENCE_TYPE_ALT_MAX and alt_m >= self.params.alt_max_m:
            out |= FENCE_TYPE_ALT_MAX
        if en & FENCE_TYPE_CIRCLE and math.hypot(x_m, y_m) >= self.params.radius_m:
            out |= FENCE_TYPE_CIRCLE
        if en & FENCE_TYPE_POLYGON and self.polygons_breached(x_m, y_m):
            out |= FENCE_TYPE_POLYGON
        return out | (self.breaches & en)

    # --- the check ------------------------------------------------------------------------

    def check(self, x_m: float, y_m: float, alt_m: float, t_ms: int) -> FenceCheck:
        """AC_Fence::check at the position (local m, altitude above home) and time (ms of the
        vehicle's clock, for breach_time)."""
        en = self.enabled_fences()
        self._clear(self.breaches & ~en)
        if not en:
            self.breached_polygons = ()
            return _NOTHING
        before = self.breaches
        new = 0
        p = self.params
        if en & FENCE_TYPE_ALT_MAX:
            self._distance[FENCE_TYPE_ALT_MAX] = alt_m - p.alt_max_m
            if alt_m >= p.alt_max_m:
                if not self.breaches & FENCE_TYPE_ALT_MAX or (self._alt_backup_m and alt_m >= self._alt_backup_m):
                    new |= self._record(FENCE_TYPE_ALT_MAX, t_ms)
                    self._alt_backup_m = alt_m + ALT_MAX_BACKUP_M
            elif self.breaches & FENCE_TYPE_ALT_MAX:
                self._clear(FENCE_TYPE_ALT_MAX)
                self._alt_backup_m = 0.0
        if en & FENCE_TYPE_CIRCLE:
            home_m = math.hypot(x_m, y_m)
            self._distance[FENCE_TYPE_CIRCLE] = home_m - p.radius_m
            if home_m >= p.radius_m:
                if not self.breaches & FENCE_TYPE_CIRCLE or (self._circle_backup_m and home_m >= self._circle_backup_m):
                    new |= self._record(FENCE_TYPE_CIRCLE, t_ms)
                    self._circle_backup_m = home_m + CIRCLE_BACKUP_M
            elif self.breaches & FENCE_TYPE_CIRCLE:
                self._clear(FENCE_TYPE_CIRCLE)
                self._circle_backup_m = 0.0
        entered: tuple[int, ...] = ()
        if en & FENCE_TYPE_POLYGON:
            now = self.polygons_breached(x_m, y_m)
            entered = tuple(i for i in now if i not in self.breached_polygons)
            self.breached_polygons = now
            if now:
                self._distance[FENCE_TYPE_POLYGON] = max(self.polygons[i].edge_distance_m(x_m, y_m) for i in now)
                if not self.breaches & FENCE_TYPE_POLYGON:
                    new |= self._record(FENCE_TYPE_POLYGON, t_ms)
            elif self.breaches & FENCE_TYPE_POLYGON:
                self._clear(FENCE_TYPE_POLYGON)
        else:
            self.breached_polygons = ()
        if not (new or entered or (before and not self.breaches)):
            return _NOTHING
        distance = max((self._distance.get(bit, 0.0) for bit in (1, 2, 4) if new & bit), default=0.0)
        return FenceCheck(new_breaches=new, entered=entered, cleared=bool(before) and not self.breaches and not new, distance_m=distance)

    def _record(self, fence_type: int, t_ms: int) -> int:
        """AC_Fence::record_breach."""
        if not self.breaches:
            self.breach_time_ms = int(t_ms) & 0xFFFFFFFF
        self.breach_count = min(self.breach_count + 1, MAX_BREACH_COUNT)
        self.breaches |= fence_type
        return fence_type

    def _clear(self, fences: int) -> None:
        self.breaches &= ~fences
        if fences & FENCE_TYPE_POLYGON:
            self.breached_polygons = ()
