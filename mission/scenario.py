"""Scenario: every input of a plan, validated, in SI units.

The built-in default is the paper's Table I plus the decisions of docs/design.md (Decisions). One
table, `SPEC`, is the single source of every field: its type, default, range and meaning. It
drives validation, the defaults, and the commented TOML that `gcs scenario` prints.

Frame: x east, y north, metres, origin at the home point. The area is the square
x in [0, side_m], y in [-side_m / 2, side_m / 2], so the paper's start (0, 0) and end (1000, 0)
run through its middle.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import ScenarioError
from mission.profile import PROFILES, VehicleProfile, vehicle_profile
from mission.fileio import read_toml

# The paper gives no sensor layout (Figs. 6-7 show two); this one spreads five sensors on both
# sides of the start-end line, so UAV 1 has to detour to each.
PAPER_SENSORS_M: tuple[tuple[float, float], ...] = (
    (150.0, 120.0),
    (320.0, -160.0),
    (500.0, 200.0),
    (700.0, -120.0),
    (860.0, 140.0),
)


@dataclass(frozen=True)
class _F:
    """One scenario field: kind is "float", "int", "point" (x, y), "points" (list of x, y),
    "points?" (optional list), "home" (inline table), "choice" (one of `choices`)."""

    kind: str
    default: Any
    doc: str
    lo: float | None = None  # inclusive lower bound
    hi: float | None = None  # inclusive upper bound
    gt: float | None = None  # exclusive lower bound
    allow_inf: bool = False  # +inf means "no limit"
    choices: tuple[str, ...] = ()


SPEC: dict[str, dict[str, _F]] = {
    "area": {
        "side_m": _F(
            "float", 1000.0, "side L of the square a random sensor layout is drawn in (x in [0, L], y in [-L/2, L/2])", gt=0
        ),
        "home": _F(
            "home",
            {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_m": 584.0},
            "origin of the local frame, altitude AMSL (default: UAV 1's launch point when that is given in lat/lon, "
            "else ArduPilot SITL's home)",
        ),
        "boundary_m": _F(
            "points?",
            None,
            "the site every UAV keeps inside: a polygon [[x, y], ...] (or boundary_deg [[lat, lon], ...], or "
            "boundary_file, a GeoJSON Polygon); default: the box around the sensors, launch and landing points "
            "widened by site_margin_m",
        ),
        "site_margin_m": _F("float", 100.0, "margin of the inferred site around the sensors, launch and landing points", gt=0),
        "nofly": _F(
            "zones",
            [],
            "no-fly zones: [[area.nofly]] tables {name, vertices_m = [[x, y], ...] or vertices_deg = [[lat, lon], ...], "
            "margin_m}, and nofly_file, a GeoJSON FeatureCollection of Polygons",
        ),
        "fence_margin_m": _F(
            "float",
            5.0,
            "planned paths keep this far from the site boundary and from a no-fly zone without its own margin_m "
            "(on top of uavs.tracking_margin_m)",
            lo=0,
        ),
    },
    "time": {
        "slots": _F("int", 100, "number of time slots W", lo=1, hi=100_000),
        "slot_s": _F("float", 1.0, "slot length tau, s", gt=0),
    },
    "uavs": {
        "profile": _F(
            "choice",
            "paper",
            "the vehicle that flies the plan (mission.profile): paper (flies as written) or arducopter "
            "(ArduCopter in AUTO, keeping the plan's time onboard with the exported time-keeper script)",
            choices=tuple(PROFILES),
        ),
        "count": _F("int", 3, "number of UAVs N (UAV 1 collects; N >= 3 for 2D TDoA)", lo=1, hi=16),
        "altitude_m": _F("float", 100.0, "flight altitude H above home", gt=0),
        "max_speed_mps": _F("float", 30.0, "maximum horizontal speed V_max", gt=0),
        "max_accel_mps2": _F(
            "float",
            math.inf,
            "maximum horizontal acceleration between slots (inf: none, as the paper; ArduCopter: 2.5)",
            gt=0,
            allow_inf=True,
        ),
        "max_jerk_mps3": _F(
            "float",
            math.inf,
            "maximum horizontal jerk of the flown missions (inf: none, as the paper; ArduCopter's WPNAV_JERK: 1)",
            gt=0,
            allow_inf=True,
        ),
        "design_wind_mps": _F(
            "float",
            0.0,
            "the steady wind the missions are set up to fly in: the copters' lean limit (ANGLE_MAX) is set for "
            "their top speed into it (0: calm air, as the paper; arducopter: 5)",
            lo=0,
            hi=30,
        ),
        "max_range_m": _F("float", 50.0, "maximum distance R_max of an auxiliary UAV to UAV 1", gt=0),
        "energy_budget_j": _F("float", 700e3, "propulsion energy budget E_max per UAV", gt=0),
        "min_separation_m": _F("float", 10.0, "minimum horizontal distance between any two UAVs", lo=0),
        "tracking_margin_m": _F(
            "float",
            2.5,
            "planned paths keep this far inside the range and separation limits, for waypoint thinning "
            "(1 m per UAV) and tracking errors of the flown missions",
            lo=0,
        ),
        "timing_margin_s": _F(
            "float",
            0.0,
            "planned auxiliary paths keep the range limit to UAV 1's plan displaced up to this much "
            "earlier or later, in plan time before the POP-hold warp (tapered to 0 over 5 s at the POPs, "
            "launch and landing; soft), for copters that run ahead of or behind their plan mid-leg "
            "(0: none, as the paper; arducopter: 2; at most the 5 s taper)",
            lo=0,
            hi=5.0,
        ),
        "start_m": _F("point", [0.0, 0.0], "UAV 1 launch point u_s"),
        "end_m": _F("point", [1000.0, 0.0], "UAV 1 landing point u_e"),
        "aux_offset_m": _F(
            "float", 15.0, "auxiliary launch/landing points: offset north/south of UAV 1's, by this step", gt=0
        ),
        "launch_m": _F("points?", None, "explicit launch point of every UAV (overrides start_m and offsets)"),
        "land_m": _F("points?", None, "explicit landing point of every UAV (overrides end_m and offsets)"),
    },
    "radio": {
        "bandwidth_hz": _F("float", 1e6, "channel bandwidth B_0", gt=0),
        "ref_gain_db": _F("float", -60.0, "channel power gain beta_0 at 1 m", lo=-200, hi=0),
        "path_loss_exponent": _F("float", 2.0, "path loss exponent alpha", lo=2.0, hi=6.0),
        "noise_dbm": _F("float", -110.0, "noise power sigma^2", lo=-250, hi=0),
        "tx_power_w": _F("float", 0.1, "sensor transmit power P_t", gt=0),
        "max_links": _F("int", 1, "sensors served per slot K_max (only 1 is supported)", lo=1, hi=1),
    },
    "sensors": {
        "positions_m": _F("points?", [list(p) for p in PAPER_SENSORS_M], "rough sensor positions (centres)"),
        "count": _F("int", 5, "number of random sensors, used when positions_m is not given", lo=1, hi=1000),
        "seed": _F("int", 0, "seed of the random sensor layout", lo=0),
        "height_m": _F("float", 0.0, "sensor height h_m above home", lo=0),
        "uncertainty_radius_m": _F("float", 10.0, "radius r_u of the circle the sensor lies in", lo=0),
        "min_data_bits": _F("float", 20e6, "data I_min every sensor must upload", lo=0),
        "ids": _F("strings?", None, "each sensor's name (default 1, 2, ...)"),
        "heights_m": _F("floats?", None, "each sensor's own height (default height_m)"),
        "uncertainty_radii_m": _F("floats?", None, "each sensor's own uncertainty radius (default uncertainty_radius_m)"),
        "min_data_bits_each": _F(
            "floats?",
            None,
            "each sensor's own data requirement (default min_data_bits); the plan maximises the least share of "
            "its requirement any sensor uploads",
        ),
    },
    "positioning": {
        "range_noise_std_m": _F("float", 1.0, "std sigma of each range difference r_n - r_1", gt=0),
        "pop_hold_s": _F(
            "float",
            0.0,
            "every UAV holds this long (whole slots) at each POP, the plan re-timed around the holds "
            "(0: pass through, as the paper; arducopter: 2, so copters meet at the POPs)",
            lo=0,
        ),
    },
    "propulsion": {
        # Zeng, Xu, Zhang 2019, "Energy minimization for wireless communication with rotary-wing UAV".
        "blade_profile_w": _F("float", 79.86, "blade profile power in hover P_0 (k_b)", lo=0),
        "induced_w": _F("float", 88.63, "induced power in hover P_i (k_i)", lo=0),
        "tip_speed_mps": _F("float", 120.0, "rotor blade tip speed U_tip (v_t)", gt=0),
        "induced_velocity_mps": _F("float", 4.03, "mean rotor induced velocity in hover v_0", gt=0),
        "fuselage_drag_ratio": _F("float", 0.6, "fuselage drag ratio d_0 (d_r)", lo=0),
        "air_density_kgpm3": _F("float", 1.225, "air density rho", gt=0),
        "rotor_solidity": _F("float", 0.05, "rotor solidity s", gt=0),
        "rotor_area_m2": _F("float", 0.503, "rotor disc area A", gt=0),
    },
    "optimiser": {
        "bcd_iterations": _F("int", 30, "maximum BCD iterations l_max", lo=1, hi=10_000),
        "bcd_tolerance": _F("float", 1e-4, "stop BCD when the relative gain of an iteration is below this", lo=0),
        "collector_accel_share": _F(
            "float",
            0.6,
            "share of uavs.max_accel_mps2 UAV 1's plan may use; the rest lets auxiliaries move between POPs",
            gt=0,
            hi=1,
        ),
        "speed_share": _F(
            "float",
            1.0,
            "share of uavs.max_speed_mps the plan flies; a copter (finite max_accel_mps2) uses the rest to "
            "catch up after its jerk-limited ramps and corners, and to win back the POP holds (arducopter: 0.7)",
            gt=0,
            hi=1,
        ),
        "pso_particles": _F("int", 50, "PSO population N_p", lo=2, hi=100_000),
        "pso_iterations": _F("int", 200, "PSO iterations r_max", lo=1, hi=100_000),
        "pso_restarts": _F("int", 4, "independent PSO runs; the best is polished locally", lo=1, hi=1000),
        "seed": _F("int", 0, "seed of every random choice of the optimiser", lo=0),
        "max_memory_mb": _F(
            "float",
            4096.0,
            "planning refuses a scenario whose estimated peak resident memory is above this, and stops when it holds "
            "more (inf: no bound)",
            gt=0,
            allow_inf=True,
        ),
    },
}

_SECTION_ORDER = tuple(SPEC)

#: Named starting points; a scenario file picks one with a top-level `preset = "NAME"` and
#: overrides any field. "paper" is Table I as the paper has it (30 m/s, no acceleration limit),
#: which no stock copter can fly; "arducopter" is a stock ArduCopter quad (WPNAV_SPEED near its
#: 10 m/s airframe cap, WPNAV_ACCEL 2.5 m/s^2) with a mission period long enough at that speed.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    "arducopter": {
        "uavs": {"profile": "arducopter", "max_speed_mps": 10.0, "max_accel_mps2": 2.5, "max_jerk_mps3": 1.0, "timing_margin_s": 2.0, "design_wind_mps": 5.0},
        "time": {"slots": 250},
        "optimiser": {"speed_share": 0.66},
        "positioning": {"pop_hold_s": 2.0},
    },
}


@dataclass(frozen=True, kw_only=True)
class Home:
    """Origin of the local frame: WGS84 latitude/longitude (deg) and altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class NoFlyZone:
    """A polygon no UAV may enter, in local metres (open ring), with the clearance planned paths
    keep from it (None: area.fence_margin_m)."""

    name: str
    vertices_m: tuple[tuple[float, float], ...]
    margin_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class Area:
    side_m: float
    home: Home
    boundary_m: tuple[tuple[float, float], ...] | None
    site_margin_m: float
    nofly: tuple[NoFlyZone, ...]
    fence_margin_m: float


@dataclass(frozen=True, kw_only=True)
class TimeGrid:
    slots: int
    slot_s: float

    @property
    def duration_s(self) -> float:
        """Mission period T = W tau, s."""
        return self.slots * self.slot_s


@dataclass(frozen=True, kw_only=True)
class Uavs:
    profile: str
    count: int
    altitude_m: float
    max_speed_mps: float
    max_accel_mps2: float
    max_jerk_mps3: float
    design_wind_mps: float
    max_range_m: float
    energy_budget_j: float
    min_separation_m: float
    tracking_margin_m: float
    timing_margin_s: float
    start_m: tuple[float, float]
    end_m: tuple[float, float]
    aux_offset_m: float
    launch_m: tuple[tuple[float, float], ...] | None
    land_m: tuple[tuple[float, float], ...] | None


@dataclass(frozen=True, kw_only=True)
class Radio:
    bandwidth_hz: float
    ref_gain_db: float
    path_loss_exponent: float
    noise_dbm: float
    tx_power_w: float
    max_links: int

    @property
    def snr_ref(self) -> float:
        """c_0 = P_t beta_0 / sigma^2 (dimensionless, at 1 m), eq. 16."""
        beta0 = 10.0 ** (self.ref_gain_db / 10.0)
        noise_w = 10.0 ** ((self.noise_dbm - 30.0) / 10.0)
        return self.tx_power_w * beta0 / noise_w


@dataclass(frozen=True, kw_only=True)
class Sensors:
    positions_m: tuple[tuple[float, float], ...] | None
    count: int
    seed: int
    height_m: float
    uncertainty_radius_m: float
    min_data_bits: float
    ids: tuple[str, ...] | None
    heights_m: tuple[float, ...] | None
    uncertainty_radii_m: tuple[float, ...] | None
    min_data_bits_each: tuple[float, ...] | None


@dataclass(frozen=True, kw_only=True)
class Positioning:
    range_noise_std_m: float
    pop_hold_s: float


@dataclass(frozen=True, kw_only=True)
class Propulsion:
    blade_profile_w: float
    induced_w: float
    tip_speed_mps: float
    induced_velocity_mps: float
    fuselage_drag_ratio: float
    air_density_kgpm3: float
    rotor_solidity: float
    rotor_area_m2: float


@dataclass(frozen=True, kw_only=True)
class Optimiser:
    bcd_iterations: int
    bcd_tolerance: float
    collector_accel_share: float
    speed_share: float
    pso_particles: int
    pso_iterations: int
    pso_restarts: int
    seed: int
    max_memory_mb: float


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A validated scenario. Build one with `load_scenario`, `parse_scenario` or `default_scenario`."""

    area: Area
    time: TimeGrid
    uavs: Uavs
    radio: Radio
    sensors: Sensors
    positioning: Positioning
    propulsion: Propulsion
    optimiser: Optimiser
    name: str = field(default="paper")

    # Derived arrays. Computed on use: they are cheap, and storing them would let them disagree.
    def sensor_positions_m(self) -> np.ndarray:
        """Rough sensor positions (centres of the uncertainty circles), shape (M, 2)."""
        if self.sensors.positions_m is not None:
            return np.asarray(self.sensors.positions_m, dtype=float).reshape(-1, 2)
        rng = np.random.default_rng(self.sensors.seed)
        if self.area.boundary_m is not None or self.area.nofly:
            return self._random_in_site(rng)
        side = self.area.side_m
        r = self.sensors.uncertainty_radius_m
        # Keep the whole uncertainty circle inside the area when the area allows it.
        margin = min(r, side / 4)
        x = rng.uniform(margin, side - margin, self.sensors.count)
        y = rng.uniform(-side / 2 + margin, side / 2 - margin, self.sensors.count)
        return np.column_stack([x, y])

    def _random_in_site(self, rng: np.random.Generator) -> np.ndarray:
        """A random layout inside the given site (or the side_m square) and outside every zone,
        each circle whole where the site allows, by rejection."""
        from mission.geometry import distance_to_polygon_m, points_in_polygon

        side = self.area.side_m
        site = (
            np.asarray(self.area.boundary_m, float)
            if self.area.boundary_m is not None
            else np.array([[0.0, -side / 2], [side, -side / 2], [side, side / 2], [0.0, side / 2]])
        )
        lo, hi = site.min(axis=0), site.max(axis=0)
        r = self.sensors.uncertainty_radius_m
        out = np.zeros((0, 2))
        for _ in range(1000):
            cand = rng.uniform(lo, hi, (4 * self.sensors.count, 2))
            ok = points_in_polygon(cand, site) & (-distance_to_polygon_m(cand, site) >= min(r, float(np.min(hi - lo)) / 4))
            for z in self.area.nofly:
                ok &= distance_to_polygon_m(cand, np.asarray(z.vertices_m, float)) > r
            out = np.vstack([out, cand[ok]])
            if len(out) >= self.sensors.count:
                return out[: self.sensors.count]
        raise ScenarioError("sensors.count: no room for a random layout in the site outside the no-fly zones; give positions_m")

    @property
    def sensor_count(self) -> int:
        return self.sensor_positions_m().shape[0]

    def _per_sensor(self, values: tuple[float, ...] | None, default: float) -> np.ndarray:
        if values is not None:
            return np.asarray(values, dtype=float)
        return np.full(self.sensor_count, float(default))

    def sensor_ids(self) -> tuple[str, ...]:
        """Each sensor's name (M,): sensors.ids, or 1, 2, ..."""
        return self.sensors.ids if self.sensors.ids is not None else tuple(str(j + 1) for j in range(self.sensor_count))

    def sensor_heights_m(self) -> np.ndarray:
        """Each sensor's height h_m above home (M,)."""
        return self._per_sensor(self.sensors.heights_m, self.sensors.height_m)

    def sensor_radii_m(self) -> np.ndarray:
        """Each sensor's uncertainty radius r_u (M,)."""
        return self._per_sensor(self.sensors.uncertainty_radii_m, self.sensors.uncertainty_radius_m)

    def sensor_min_data_bits(self) -> np.ndarray:
        """Each sensor's data requirement I_min (M,), bits."""
        return self._per_sensor(self.sensors.min_data_bits_each, self.sensors.min_data_bits)

    def sensor_weights(self) -> np.ndarray:
        """What the max-min objective divides each sensor's data by (M,): its requirement over the
        largest one, so the plan maximises the least share of its own requirement any sensor gets
        (equal requirements: the paper's max-min data, unchanged). A sensor that requires nothing
        has weight 0 and no say; when none requires anything, all weigh 1."""
        need = self.sensor_min_data_bits()
        top = float(need.max(initial=0.0))
        return need / top if top > 0 else np.ones_like(need)

    def site_polygon_m(self) -> np.ndarray:
        """The site every UAV keeps inside, counter-clockwise (K, 2): area.boundary_m, or the box
        around the sensors' circles, launch and landing points widened by area.site_margin_m."""
        from mission.geometry import as_ccw

        if self.area.boundary_m is not None:
            return as_ccw(np.asarray(self.area.boundary_m, dtype=float))
        r = self.sensor_radii_m()[:, None]
        s = self.sensor_positions_m()
        pts = np.vstack([s - r, s + r, self.launch_points_m(), self.landing_points_m()])
        lo = pts.min(axis=0) - self.area.site_margin_m
        hi = pts.max(axis=0) + self.area.site_margin_m
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    def nofly_zones(self) -> tuple[NoFlyZone, ...]:
        """The no-fly zones, counter-clockwise, each with its margin resolved."""
        from mission.geometry import as_ccw

        return tuple(
            NoFlyZone(
                name=z.name,
                vertices_m=tuple(map(tuple, as_ccw(np.asarray(z.vertices_m, float)).tolist())),
                margin_m=self.area.fence_margin_m if z.margin_m is None else z.margin_m,
            )
            for z in self.area.nofly
        )

    def launch_points_m(self) -> np.ndarray:
        """Launch point of every UAV, UAV 1 first, shape (N, 2)."""
        if self.uavs.launch_m is not None:
            return np.asarray(self.uavs.launch_m, dtype=float)
        return _offset_points(self.uavs.start_m, self.uavs.count, self.uavs.aux_offset_m)

    def landing_points_m(self) -> np.ndarray:
        """Landing point of every UAV, UAV 1 first, shape (N, 2)."""
        if self.uavs.land_m is not None:
            return np.asarray(self.uavs.land_m, dtype=float)
        return _offset_points(self.uavs.end_m, self.uavs.count, self.uavs.aux_offset_m)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as TOML-shaped plain data (lists, floats, ints), resolved: random sensors
        are written out, so the dict alone reproduces the plan."""
        out: dict[str, Any] = {}
        for section in _SECTION_ORDER:
            obj = getattr(self, section)
            sec: dict[str, Any] = {}
            for key in SPEC[section]:
                value = getattr(obj, key)
                if isinstance(value, Home):
                    value = {"lat_deg": value.lat_deg, "lon_deg": value.lon_deg, "alt_m": value.alt_m}
                elif key == "nofly":
                    value = [
                        {"name": z.name, "vertices_m": [list(v) for v in z.vertices_m], **({} if z.margin_m is None else {"margin_m": z.margin_m})}
                        for z in value
                    ]
                elif isinstance(value, tuple):
                    value = [list(v) if isinstance(v, tuple) else v for v in value]
                if value is not None:
                    sec[key] = value
            out[section] = sec
        out["sensors"]["positions_m"] = self.sensor_positions_m().tolist()
        out["sensors"]["count"] = self.sensor_count
        return out

    @property
    def vehicle(self) -> VehicleProfile:
        """The vehicle profile the plan is made for (uavs.profile)."""
        return vehicle_profile(self.uavs.profile)

    @property
    def planning_speed_mps(self) -> float:
        """The speed limit the plan is optimised for: optimiser.speed_share x uavs.max_speed_mps."""
        return self.optimiser.speed_share * self.uavs.max_speed_mps

    def for_planning(self) -> Scenario:
        """The scenario the optimisers see: max_speed_mps lowered to planning_speed_mps (and the share
        set to 1, so applying it twice changes nothing). The plan keeps the scenario as given: the
        missions may be flown up to max_speed_mps, and the replay checks that limit."""
        if self.optimiser.speed_share >= 1.0:
            return self
        return replace(
            self,
            uavs=replace(self.uavs, max_speed_mps=self.planning_speed_mps),
            optimiser=replace(self.optimiser, speed_share=1.0),
        )

    def with_values(self, **sections: Mapping[str, Any]) -> Scenario:
        """A copy with fields changed, validated like a file: `with_values(time={"slots": 50})`."""
        data = self.to_dict()
        for section, values in sections.items():
            if section not in SPEC:
                raise ScenarioError(_unknown("section", section, SPEC))
            data[section] = {**data[section], **values}
            if section == "sensors" and "positions_m" not in values and ("count" in values or "seed" in values):
                data[section].pop("positions_m")
        return parse_scenario(data, name=self.name)


def _offset_points(base: tuple[float, float], count: int, step_m: float) -> np.ndarray:
    """UAV 1 at `base`; auxiliary k at +step, -step, +2 step, -2 step ... north of it.

    All UAVs starting at one point (the paper's u_s) is unsafe for real vehicles."""
    pts = np.tile(np.asarray(base, dtype=float), (count, 1))
    for k in range(1, count):
        pts[k, 1] += step_m * ((k + 1) // 2) * (1 if k % 2 else -1)
    return pts


def _unknown(what: str, name: str, valid: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    hint = f"; did you mean '{close[0]}'?" if close else f"; valid: {', '.join(valid)}"
    return f"unknown {what} '{name}'{hint}"


def _check_number(path: str, value: Any, spec: _F) -> float | int:
    if spec.allow_inf and value == "inf":  # JSON has no infinity: plan.json writes it as a string
        value = math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{path}: expected a number, got {type(value).__name__} {value!r}")
    if spec.kind == "int":
        if isinstance(value, float):
            if not value.is_integer():
                raise ScenarioError(f"{path}: expected a whole number, got {value!r}")
            value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value) and not (spec.allow_inf and value == math.inf):
            raise ScenarioError(f"{path}: must be a finite number, got {value!r}")
    if spec.gt is not None and not value > spec.gt:
        raise ScenarioError(f"{path}: must be greater than {spec.gt:g}, got {value:g}")
    if spec.lo is not None and value < spec.lo:
        raise ScenarioError(f"{path}: must be at least {spec.lo:g}, got {value:g}")
    if spec.hi is not None and value > spec.hi:
        raise ScenarioError(f"{path}: must be at most {spec.hi:g}, got {value:g}")
    return value


def _check_point(path: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"{path}: expected a point [x, y] in metres, got {value!r}")
    out = []
    for i, v in enumerate(value):
        out.append(float(_check_number(f"{path}[{i}]", v, _F("float", None, ""))))
    return (out[0], out[1])


def _check_field(path: str, value: Any, spec: _F) -> Any:
    if spec.kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise ScenarioError(f"{path}: {_unknown('value', str(value), dict.fromkeys(spec.choices))}")
        return value
    if spec.kind in ("float", "int"):
        return _check_number(path, value, spec)
    if spec.kind == "point":
        return _check_point(path, value)
    if spec.kind == "points?":
        if not isinstance(value, (list, tuple)) or len(value) == 0:
            raise ScenarioError(f"{path}: expected a non-empty list of points [[x, y], ...], got {value!r}")
        return tuple(_check_point(f"{path}[{i}]", p) for i, p in enumerate(value))
    if spec.kind == "floats?":
        if not isinstance(value, (list, tuple)) or len(value) == 0:
            raise ScenarioError(f"{path}: expected a non-empty list of numbers, one per sensor, got {value!r}")
        return tuple(float(_check_number(f"{path}[{i}]", v, _F("float", None, "", lo=0))) for i, v in enumerate(value))
    if spec.kind == "strings?":
        if not isinstance(value, (list, tuple)) or len(value) == 0 or not all(isinstance(v, (str, int)) for v in value):
            raise ScenarioError(f"{path}: expected a non-empty list of names, one per sensor, got {value!r}")
        names = tuple(str(v) for v in value)
        for i, v in enumerate(names):
            if not v.strip():
                raise ScenarioError(f"{path}[{i}]: empty name; give every sensor a name")
            if v in names[:i]:
                raise ScenarioError(f"{path}[{i}]: duplicate name {v!r}; give every sensor its own")
        return names
    if spec.kind == "zones":
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{path}: expected a list of tables {{name, vertices_m, margin_m}}, got {value!r}")
        zones = []
        for i, z in enumerate(value):
            where = f"{path}[{i}]"
            if not isinstance(z, Mapping):
                raise ScenarioError(f"{where}: expected a table {{name, vertices_m, margin_m}}, got {z!r}")
            keys = {"name": None, "vertices_m": None, "margin_m": None}
            for key in z:
                if key not in keys:
                    raise ScenarioError(f"{where}: {_unknown('key', key, keys)}")
            if "vertices_m" not in z:
                raise ScenarioError(f"{where}.vertices_m: missing; give the zone's corners [[x, y], ...] (or vertices_deg)")
            verts = _check_field(f"{where}.vertices_m", z["vertices_m"], _F("points?", None, ""))
            name = str(z.get("name", f"zone {i + 1}"))
            margin = None if z.get("margin_m") is None else float(_check_number(f"{where}.margin_m", z["margin_m"], _F("float", None, "", lo=0)))
            zones.append(NoFlyZone(name=name, vertices_m=verts, margin_m=margin))
        return tuple(zones)
    if spec.kind == "home":
        if not isinstance(value, Mapping):
            raise ScenarioError(f"{path}: expected a table {{lat_deg, lon_deg, alt_m}}, got {value!r}")
        ranges = {"lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0), "alt_m": (-500.0, 9000.0)}
        for key in value:
            if key not in ranges:
                raise ScenarioError(f"{path}: {_unknown('key', key, ranges)}")
        out = {}
        for key, (lo, hi) in ranges.items():
            if key not in value:
                raise ScenarioError(f"{path}.{key}: missing; add {key} = <number>")
            out[key] = float(_check_number(f"{path}.{key}", value[key], _F("float", None, "", lo=lo, hi=hi)))
        return Home(**out)
    raise AssertionError(spec.kind)


_SECTION_TYPES = {
    "area": Area,
    "time": TimeGrid,
    "uavs": Uavs,
    "radio": Radio,
    "sensors": Sensors,
    "positioning": Positioning,
    "propulsion": Propulsion,
    "optimiser": Optimiser,
}


def parse_scenario(data: Mapping[str, Any], *, name: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Validate TOML-shaped data; missing fields take the paper default. Raises ScenarioError
    naming the field and what is wrong. Geographic keys (mission.scenario_geo) are converted to
    metres first, their files read relative to base_dir (default: the working folder)."""
    if not isinstance(data, Mapping):
        raise ScenarioError("scenario: expected a table of sections")
    if "preset" in data:
        preset = data["preset"]
        if not isinstance(preset, str) or preset not in PRESETS:
            raise ScenarioError(f"preset: {_unknown('preset', str(preset), PRESETS)}")
        merged: dict[str, Any] = {sec: dict(vals) for sec, vals in PRESETS[preset].items()}
        for section, values in data.items():
            if section == "preset":
                continue
            if isinstance(values, Mapping) and isinstance(merged.get(section), dict):
                merged[section].update(values)
            else:
                merged[section] = values
        data = merged
    from mission.scenario_geo import resolve_geographic

    data = resolve_geographic(data, base_dir, SPEC["area"]["home"].default)
    for section in data:
        if section not in SPEC:
            raise ScenarioError(_unknown("section", section, SPEC))
    sections: dict[str, Any] = {}
    for section, spec in SPEC.items():
        given = data.get(section, {})
        if not isinstance(given, Mapping):
            raise ScenarioError(f"[{section}]: expected a table, got {given!r}")
        for key in given:
            if key not in spec:
                raise ScenarioError(f"[{section}]: {_unknown('key', key, spec)}")
        values: dict[str, Any] = {}
        for key, f in spec.items():
            path = f"{section}.{key}"
            if key in given:
                values[key] = _check_field(path, given[key], f)
            elif f.default is None:
                values[key] = None
            else:
                values[key] = _check_field(path, f.default, f)
        if section == "sensors" and "positions_m" not in given and "count" in given:
            values["positions_m"] = None  # a count asks for a random layout
        sections[section] = _SECTION_TYPES[section](**values)
    scenario = Scenario(name=name, **sections)
    _check_consistency(scenario)
    return scenario


def _check_consistency(s: Scenario) -> None:
    """Cross-field checks: what no single field can say."""
    if vehicle_profile(s.uavs.profile).jerk_limited:
        for key, stock in (("max_accel_mps2", "WPNAV_ACCEL 2.5"), ("max_jerk_mps3", "WPNAV_JERK 1")):
            if not math.isfinite(getattr(s.uavs, key)):
                raise ScenarioError(
                    f"uavs.{key}: the {s.uavs.profile} profile flies jerk-limited legs and needs a finite limit "
                    f"(stock ArduCopter: {stock}); set it, or choose uavs.profile = \"paper\""
                )
    n = s.uavs.count
    for key in ("launch_m", "land_m"):
        pts = getattr(s.uavs, key)
        if pts is not None and len(pts) != n:
            raise ScenarioError(f"uavs.{key}: {len(pts)} points for uavs.count = {n}; give one per UAV")
    m = s.sensor_count
    for key in ("ids", "heights_m", "uncertainty_radii_m", "min_data_bits_each"):
        values = getattr(s.sensors, key)
        if values is not None and len(values) != m:
            raise ScenarioError(f"sensors.{key}: {len(values)} values for {m} sensors; give one per sensor")
    _check_site(s)
    for name, pts in (("launch", s.launch_points_m()), ("landing", s.landing_points_m())):
        if n > 1:
            d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
            d[np.diag_indices(n)] = np.inf
            i, k = np.unravel_index(np.argmin(d), d.shape)
            if d[i, k] < s.uavs.min_separation_m:
                raise ScenarioError(
                    f"uavs: {name} points of UAV {i + 1} and UAV {k + 1} are {d[i, k]:.1f} m apart, below "
                    f"uavs.min_separation_m = {s.uavs.min_separation_m:g}; spread them (uavs.aux_offset_m)"
                )
            r = np.linalg.norm(pts[1:] - pts[0], axis=1)
            if r.max() > s.uavs.max_range_m:
                k = int(np.argmax(r)) + 2
                raise ScenarioError(
                    f"uavs: {name} point of UAV {k} is {r.max():.1f} m from UAV 1's, beyond "
                    f"uavs.max_range_m = {s.uavs.max_range_m:g}; move it closer"
                )


def _check_polygon(path: str, poly: np.ndarray) -> None:
    from mission.geometry import self_intersection, signed_area_m2

    if len(poly) < 3:
        raise ScenarioError(f"{path}: {len(poly)} vertices; a polygon needs at least 3")
    hit = self_intersection(poly)
    if hit is not None:
        i, j = hit
        k = len(poly)
        raise ScenarioError(
            f"{path}: edge {i + 1}-{(i + 1) % k + 1} meets edge {j + 1}-{(j + 1) % k + 1} (vertices numbered from 1): "
            "the polygon crosses itself; reorder its vertices around the boundary"
        )
    if abs(signed_area_m2(poly)) < 1.0:
        raise ScenarioError(f"{path}: the polygon encloses less than 1 m^2; give its corners")


def _check_site(s: Scenario) -> None:
    """The site and the no-fly zones are simple polygons; every sensor, launch and landing point
    lies in the site and outside every zone (a launch or landing point also outside its margin)."""
    from mission.geometry import distance_to_polygon_m, points_in_polygon

    if s.area.boundary_m is not None:
        _check_polygon("area.boundary_m", np.asarray(s.area.boundary_m, float))
    zones = s.nofly_zones()
    for i, z in enumerate(zones):
        _check_polygon(f"area.nofly[{i}] ('{z.name}')", np.asarray(z.vertices_m, float))
    site = s.site_polygon_m()
    ids = s.sensor_ids()
    for j, p in enumerate(s.sensor_positions_m()):
        if not points_in_polygon(p, site):
            raise ScenarioError(
                f"sensors: sensor '{ids[j]}' at ({p[0]:.1f}, {p[1]:.1f}) m is outside the site (area.boundary_m); "
                "move it or enlarge the site"
            )
        for z in zones:
            if points_in_polygon(p, np.asarray(z.vertices_m)):
                raise ScenarioError(
                    f"sensors: sensor '{ids[j]}' at ({p[0]:.1f}, {p[1]:.1f}) m is inside no-fly zone '{z.name}'; "
                    "UAV 1 could not collect from it: correct its position or the zone"
                )
    margin = s.area.fence_margin_m
    for name, pts in (("launch", s.launch_points_m()), ("landing", s.landing_points_m())):
        for n, p in enumerate(pts):
            inside = -float(distance_to_polygon_m(p, site))
            if inside < margin:
                raise ScenarioError(
                    f"uavs: the {name} point of UAV {n + 1} at ({p[0]:.1f}, {p[1]:.1f}) m is "
                    + ("outside the site" if inside < 0 else f"{inside:.1f} m inside the site's edge")
                    + f", closer than area.fence_margin_m = {margin:g}; move it into the site"
                )
            for z in zones:
                d = float(distance_to_polygon_m(p, np.asarray(z.vertices_m)))
                if d < z.margin_m:
                    raise ScenarioError(
                        f"uavs: the {name} point of UAV {n + 1} at ({p[0]:.1f}, {p[1]:.1f}) m is "
                        + ("inside" if d < 0 else f"{d:.1f} m from")
                        + f" no-fly zone '{z.name}' (margin {z.margin_m:g} m); move it clear of the zone"
                    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file."""
    p = Path(path)
    data = read_toml(p, "scenario")
    try:
        return parse_scenario(data, name=p.stem, base_dir=p.parent)
    except ScenarioError as exc:
        raise ScenarioError(f"{p}: {exc}") from None


def default_scenario(preset: str = "paper") -> Scenario:
    """A built-in scenario: "paper" (Table I with the decisions of docs/design.md) or
    another of PRESETS."""
    if preset not in PRESETS:
        raise ScenarioError(f"preset: {_unknown('preset', preset, PRESETS)}")
    return parse_scenario({"preset": preset}, name=preset)


def _toml_value(value: Any) -> str:
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else text + ".0"
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def scenario_to_toml(scenario: Scenario, *, comments: bool = True) -> str:
    """The scenario as a TOML file that `load_scenario` reads back to an equal scenario."""
    data = scenario.to_dict()
    lines = [f"# Scenario '{scenario.name}'. Units are SI and in the key names; frame x east, y north."]
    for section in _SECTION_ORDER:
        lines.append("")
        lines.append(f"[{section}]")
        for key, f in SPEC[section].items():
            if key not in data[section]:
                if comments:
                    lines.append(f"# {key} = ...  # {f.doc}")
                continue
            line = f"{key} = {_toml_value(data[section][key])}"
            lines.append(f"{line}  # {f.doc}" if comments else line)
    return "\n".join(lines) + "\n"


def scenario_fields() -> list[str]:
    """Every settable field as 'section.key' (for sweeps and error messages)."""
    return [f"{s}.{k}" for s, spec in SPEC.items() for k in spec]


__all__ = [
    "Scenario",
    "Home",
    "SPEC",
    "PRESETS",
    "parse_scenario",
    "load_scenario",
    "default_scenario",
    "scenario_to_toml",
    "scenario_fields",
]
