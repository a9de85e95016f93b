"""The mock copter behind `sitl-mock`: the communication layer (`sitl_mock.vehicle.Vehicle`)
with the autopilot of `sitl_mock.commands` plugged into its hooks, and the flight options.

    sitl-mock ... [--speedup 50] [--log flight.jsonl] [--home LAT,LON,ALT]
                  [--accel-mps2 2.5] [--wpnav-speed-mps 10] [--propulsion NAME=VALUE ...]
                  [--leg-model as-written|arducopter] [--scripts DIR] [--param NAME=VALUE ...]
                  [--wind-mps 0 --wind-dir-deg 180 --wind-gust-mps 0 --wind-seed 0]

`--home` is where the vehicle boots (SITL's --home, heading omitted): its home and the origin
of its own local frame. The flight log is written as the vehicle flies and closed on exit.
`--leg-model arducopter` flies like ArduCopter SITL (sitl_mock.arducopter: jerk, lean-limited
top speed, short legs slow); the default `as-written` flies the mission's speeds with a bounded
acceleration. An accepted mission is stored, flown and read back as ArduCopter keeps it
(mission.readback.ardupilot_readback: its home as item 0, frame 0 for commands without a
position, whole seconds and centimetres, ...), not echoed byte for byte.

The geofence: a FENCE mission uploaded (the mission protocol's mission_type 1, which the
vehicle layer stores and serves back) is the vehicle's fence, and the FENCE_* parameters decide
whether and how it is enforced (sitl_mock.fence, sitl_mock.commands).

`--scripts DIR` is the vehicle's scripts folder (SITL's working folder scripts/, an SD card's
APM/scripts/): at every boot with SCR_ENABLE 1 its `*.lua` run under sitl_mock.scripting, read
afresh, as ArduPilot loads them. `--param NAME=VALUE` is a value the vehicle has saved when it
boots (SCR_ENABLE=1 for scripting from the start). The scripts reach the vehicle through the
autopilot (`vehicle`, `mission`, `ahrs` bindings: sitl_mock.scripting, sitl_mock.commands).

Wind (sitl_mock.flight.Wind): `--wind-mps`, `--wind-dir-deg` (the direction it blows from,
clockwise from north) are the values the vehicle boots with of SITL's own parameters
SIM_WIND_SPD and SIM_WIND_DIR (default 0 m/s from 180 degrees, as SITL), which the `sitl-mock`
vehicle has as ArduPilot SITL has them: `--param SIM_WIND_SPD=5`, or a PARAM_SET at any time,
does the same, so one parameter file serves both. `--wind-gust-mps G` adds a gust of up to G
m/s on top, deterministic for `--wind-seed`. A Copter built without `wind` has no SIM_
parameters (and calm air).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import Any

from mission.argtypes import number_arg
from mission.errors import PlannerError, ScenarioError
from mission.export.fence import MISSION_TYPE_FENCE
from mission.items import MISSION_TYPE_MISSION, MissionItem
from mission.readback import ardupilot_readback
from mission.scenario import Propulsion, default_scenario
from sitl_mock.commands import Autopilot, params_header
from sitl_mock.arducopter import ArduCopterLegModel
from sitl_mock.flight import FlightParams, LegModel, Wind
from sitl_mock.frame import local_frame
from sitl_mock.log import IDLE_SAMPLE_S, FlightLogWriter
from sitl_mock.params import ARDUCOPTER_PARAMS, PARAM_MESSAGE_TYPES, REAL32, ParamSpec, ParamStore, configure_flight, fence_params, initial_values
from sitl_mock.scripting import ScriptHost
from sitl_mock.vehicle import Vehicle, VehicleConfig

#: ArduPilot SITL's default location (docs/design.md, Conventions).
DEFAULT_HOME = (-35.363261, 149.165230, 584.0)

#: SITL's wind parameters (libraries/SITL: SIM_WIND_SPD m/s, SIM_WIND_DIR degrees the wind comes
#: from), with SITL's defaults; ranged, as the parameters this project sets are (sitl_mock.params).
SIM_WIND_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(name="SIM_WIND_DIR", param_type=REAL32, default=180.0, minimum=0.0, maximum=360.0),
    ParamSpec(name="SIM_WIND_SPD", param_type=REAL32, default=0.0, minimum=0.0, maximum=50.0),
)


def copter_param_specs(with_sim: bool) -> tuple[ParamSpec, ...]:
    """The vehicle's parameter table: ArduCopter's, and SITL's wind parameters with_sim."""
    return ARDUCOPTER_PARAMS + (SIM_WIND_PARAMS if with_sim else ())


def wind_of(base: Wind, store: ParamStore) -> Wind:
    """The wind SIM_WIND_SPD and SIM_WIND_DIR say now, with base's gust and response."""
    speed, from_deg = store.get("SIM_WIND_SPD"), store.get("SIM_WIND_DIR")
    return replace(base, speed_mps=base.speed_mps if speed is None else speed, from_deg=base.from_deg if from_deg is None else from_deg)


class Copter(Vehicle):
    """A Vehicle that flies: commands, simulated clock, flight log, telemetry."""

    def __init__(
        self,
        config: VehicleConfig,
        *,
        home: tuple[float, float, float] = DEFAULT_HOME,
        params: FlightParams | None = None,
        speedup: float = 1.0,
        log_path: str | Path | None = None,
        clock_origin_s: float | None = None,
        leg_model: LegModel | None = None,
        scripts_dir: str | Path | None = None,
        boot_params: dict[str, float] | None = None,
        wind: Wind | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(config, **kw)
        self.scripts_dir = None if scripts_dir is None else Path(scripts_dir)
        # Stored, flown and read back as ArduCopter keeps a mission (its home as item 0, frame
        # 0 for commands without a position, ...): a GCS that only passes against an echo fails here.
        self.mission.keep = lambda items: ardupilot_readback(items, home=home)
        params = params or FlightParams()
        # ArduPilot-like parameters (sitl_mock.params); what a GCS sets reaches the flight at once.
        # With a wind, SITL's SIM_WIND_* too, booting at the wind's values unless saved otherwise.
        initial = {**initial_values(params)}
        if wind is not None:
            initial.update({"SIM_WIND_SPD": wind.speed_mps, "SIM_WIND_DIR": wind.from_deg})
        self.parameters = ParamStore(
            sysid=config.sysid, compid=config.compid, specs=copter_param_specs(wind is not None), initial={**initial, **(boot_params or {})}
        )
        self._wind = wind
        header = params_header(params)
        if wind is not None and not wind_of(wind, self.parameters).calm:
            header["wind"] = asdict(wind_of(wind, self.parameters))
        log = FlightLogWriter(log_path, sysid=config.sysid, home=home, speedup=speedup, params=header) if log_path else None
        self.autopilot = Autopilot(
            sysid=config.sysid,
            compid=config.compid,
            frame=local_frame(home[0], home[1]),
            home=home,
            # Simulated t = 0 at clock_origin_s (a monotonic instant): vehicles started by one
            # replay share it, so their flight logs are on one time base.
            now_s=self.started_s if clock_origin_s is None else clock_origin_s,
            params=params,
            speedup=speedup,
            log=log,
            leg_model=leg_model,
        )
        self.parameters.on_change = lambda name, value: self._configure_flight()
        self._configure_flight()
        self._boot_scripts()

    def _configure_flight(self) -> None:
        configure_flight(self.autopilot.flight, self.parameters)
        if self.parameters.speed_cap_mps is not None:
            self.autopilot.flight.top_speed_mps = self.parameters.speed_cap_mps
        if self._wind is not None:
            self.autopilot.flight.set_wind(wind_of(self._wind, self.parameters))
        self.autopilot.set_fence_params(fence_params(self.parameters))

    def _boot_scripts(self) -> None:
        # A new boot: the scripts of the last one are gone, with their queue and outputs.
        self.autopilot.scripts = None
        if self.parameters.scripting and self.scripts_dir is not None:
            host = ScriptHost(self.parameters, now_ms=self.autopilot.sim_ms, vehicle=self.autopilot)
            host.load_folder(self.scripts_dir)
            self.autopilot.scripts = host

    def _sync(self) -> None:
        # The communication layer reports these in HEARTBEAT and in mission downloads.
        if self.autopilot.mode != self.custom_mode:
            # ArduCopter sends a HEARTBEAT at once on a mode change (a GCS sees a failsafe's or a
            # fence's mode without waiting for the next 1 Hz beat)
            self._next_heartbeat_s = self.clock()
        self.armed = self.autopilot.armed
        self.custom_mode = self.autopilot.mode
        self.mission.current_seq = self.autopilot.flight.state.current_seq

    def handle_message(self, msg: Any, now_s: float) -> None:
        if msg.get_type() in PARAM_MESSAGE_TYPES:
            for reply in self.parameters.handle(msg):
                self.send(reply)
            return
        for reply in self.autopilot.handle_message(msg, now_s):
            self.send(reply)
        if self.autopilot.reboot_requested:
            self.autopilot.reboot_requested = False
            self.reboot(now_s)  # after the ACK went out, as ArduPilot acknowledges first
        self._sync()

    def step(self, now_s: float) -> None:
        for out in self.autopilot.step(now_s):
            self.send(out)
        self._sync()

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        if mission_type == MISSION_TYPE_MISSION:
            self.autopilot.mission_accepted(items, now_s)
            self._sync()
        elif mission_type == MISSION_TYPE_FENCE:
            self.autopilot.fence_accepted(items, now_s)

    def rebooted(self, now_s: float) -> None:
        self.parameters.reboot()
        self.autopilot.set_fence_params(fence_params(self.parameters))
        self.autopilot.rebooted()
        self._boot_scripts()
        self._sync()

    def close(self) -> None:
        self.autopilot.close(self.clock())
        super().close()


# --- options -------------------------------------------------------------------------------


_positive = number_arg(what="a positive number", gt=0.0)
_accel = number_arg(what="a positive number or inf", gt=0.0, allow_inf=True)
_wind_speed = number_arg(what="a wind speed in m/s (0-50)", ge=0.0, le=50.0)
_wind_dir = number_arg(what="a direction in degrees (0-360)", ge=0.0, le=360.0)


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts[:3])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT in degrees and metres AMSL, got {text!r}") from None
    if len(parts) not in (3, 4) or not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT[,HEADING] with a valid latitude and longitude, got {text!r}")
    return lat, lon, alt


_PROPULSION_FIELDS = tuple(f.name for f in fields(Propulsion))


def add_flight_arguments(parser: argparse.ArgumentParser) -> None:
    """The flight options of the mock vehicle (beside the link options of sitl_mock.__main__)."""
    g = parser.add_argument_group("flight")
    g.add_argument("--speedup", type=_positive, default=1.0, help="simulated seconds per wall second (default %(default)s)")
    g.add_argument(
        "--log",
        metavar="FILE",
        help="write the flight log to FILE (JSONL: the missions accepted, every event, and the state every 0.1 simulated s "
        f"while armed or changing; disarmed and still, every {IDLE_SAMPLE_S:g} s)",
    )
    g.add_argument("--home", type=_home, default=DEFAULT_HOME, metavar="LAT,LON,ALT", help="boot location and home (default: ArduPilot SITL's)")
    g.add_argument(
        "--clock-origin",
        type=float,
        default=None,
        metavar="S",
        help="time.monotonic() instant of simulated t = 0 (default: start-up); vehicles given one share a time base",
    )
    g.add_argument(
        "--accel-mps2",
        type=_accel,
        default=FlightParams.accel_mps2,
        help="horizontal acceleration bound (default %(default)s, WPNAV_ACCEL); inf: none, speeds change at the waypoint as written",
    )
    g.add_argument("--wpnav-speed-mps", type=_positive, default=FlightParams.default_speed_mps, help="leg speed before any DO_CHANGE_SPEED (default %(default)s)")
    g.add_argument(
        "--leg-model",
        choices=LEG_MODELS,
        default="as-written",
        help="how the along-track speed is flown: as-written (default: the mission's speeds, bounded acceleration) "
        "or arducopter (like ArduCopter SITL: jerk-limited, lean-capped, short legs slow)",
    )
    g.add_argument(
        "--propulsion",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"energy model constant ({', '.join(_PROPULSION_FIELDS)}; default: the paper scenario's)",
    )
    v = parser.add_argument_group("onboard")
    v.add_argument(
        "--scripts",
        metavar="DIR",
        help="the vehicle's scripts folder (SITL's scripts/): its *.lua run as ArduPilot's Lua scripting at a boot with SCR_ENABLE 1",
    )
    v.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"a parameter as saved on the vehicle when it boots, e.g. SCR_ENABLE=1 ({', '.join(s.name for s in copter_param_specs(True))})",
    )
    w = parser.add_argument_group("wind (SITL's SIM_WIND_SPD, SIM_WIND_DIR; sitl_mock.flight.Wind)")
    w.add_argument("--wind-mps", type=_wind_speed, default=0.0, metavar="SPEED", help="steady wind speed: SIM_WIND_SPD at boot (default %(default)s)")
    w.add_argument(
        "--wind-dir-deg",
        type=_wind_dir,
        default=180.0,
        metavar="DIR",
        help="direction the wind blows FROM, degrees clockwise from north: SIM_WIND_DIR at boot (default %(default)s, as SITL)",
    )
    w.add_argument(
        "--wind-gust-mps",
        type=_wind_speed,
        default=0.0,
        metavar="G",
        help="gust on top of the steady wind, 0 to G m/s: G (2 + sin(2 pi t / 7 s + p1) + sin(2 pi t / 23 s + p2)) / 4 (default %(default)s)",
    )
    w.add_argument("--wind-seed", type=int, default=0, metavar="S", help="seed of the gust's phases p1, p2 (default %(default)s)")


def _name_value(option: str, text: str, names: Sequence[str]) -> tuple[str, float]:
    """NAME=VALUE of a repeatable option, NAME one of names; ScenarioError naming the option."""
    name, sep, value = text.partition("=")
    if not sep or name not in names:
        raise ScenarioError(f"{option} {text!r}: expected NAME=VALUE with NAME one of {', '.join(names)}")
    try:
        return name, float(value)
    except ValueError:
        raise ScenarioError(f"{option} {text!r}: {value!r} is not a number") from None


def flight_params(args: argparse.Namespace) -> FlightParams:
    prop = {f: getattr(default_scenario().propulsion, f) for f in _PROPULSION_FIELDS}
    for text in args.propulsion:
        name, value = _name_value("--propulsion", text, _PROPULSION_FIELDS)
        prop[name] = value
    try:
        return FlightParams(accel_mps2=args.accel_mps2, default_speed_mps=args.wpnav_speed_mps, propulsion=Propulsion(**prop))
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def boot_params(texts: list[str], *, with_sim: bool = True) -> dict[str, float]:
    """--param NAME=VALUE options as values; ScenarioError for a name the vehicle does not have
    (with_sim: the `sitl-mock` vehicle's, SITL's SIM_WIND_* included) or a value it would refuse
    from a GCS."""
    store = ParamStore(sysid=1, compid=1, specs=copter_param_specs(with_sim))
    out: dict[str, float] = {}
    for text in texts:
        name, number = _name_value("--param", text, store.names)
        why = store.check(name, number, store.specs[name].param_type) if math.isfinite(number) else "not a finite number"
        if why is not None:
            raise ScenarioError(f"--param {text!r}: {why}")
        out[name] = number
    return out


def scripts_dir(text: str | None) -> Path | None:
    """--scripts DIR, which must be a folder; ScenarioError otherwise."""
    if text is None:
        return None
    path = Path(text)
    if not path.is_dir():
        raise ScenarioError(f"--scripts {text!r}: no such folder (the vehicle's scripts folder, e.g. the scripts/ gcs export writes)")
    return path


#: --leg-model choices. None is FlightModel's own default (AsWrittenLegModel).
LEG_MODELS = ("as-written", "arducopter")


def leg_model(args: argparse.Namespace) -> LegModel | None:
    """The leg model --leg-model names, with --accel-mps2 as its acceleration."""
    if getattr(args, "leg_model", "as-written") != "arducopter":
        return None
    if math.isinf(args.accel_mps2):
        raise ScenarioError("--leg-model arducopter needs a finite --accel-mps2 (ArduCopter's WPNAV_ACCEL)")
    return ArduCopterLegModel(accel_mps2=args.accel_mps2)


def build_parser() -> argparse.ArgumentParser:
    from sitl_mock.__main__ import add_link_arguments

    parser = argparse.ArgumentParser(prog="sitl-mock", description="A mock ArduPilot-like copter on a MAVLink connection.")
    add_link_arguments(parser)
    add_flight_arguments(parser)
    return parser


def wind_from_args(args: argparse.Namespace) -> Wind:
    """The wind of the --wind-* options (its speed and direction: SIM_WIND_* at boot)."""
    try:
        return Wind(
            speed_mps=getattr(args, "wind_mps", 0.0),
            from_deg=getattr(args, "wind_dir_deg", 180.0),
            gust_mps=getattr(args, "wind_gust_mps", 0.0),
            seed=getattr(args, "wind_seed", 0),
        )
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def copter_from_args(args: argparse.Namespace) -> Copter:
    from sitl_mock.__main__ import link_config

    return Copter(
        link_config(args),
        home=args.home,
        params=flight_params(args),
        speedup=args.speedup,
        log_path=args.log,
        clock_origin_s=args.clock_origin,
        leg_model=leg_model(args),
        scripts_dir=scripts_dir(args.scripts),
        boot_params=boot_params(args.param),
        wind=wind_from_args(args),
    )


def main(argv: list[str] | None = None) -> int:
    from sitl_mock.__main__ import serve

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        vehicle = copter_from_args(args)
    except PlannerError as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return 2
    return serve(vehicle)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
