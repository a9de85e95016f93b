"""The mock's wind (sitl_mock.flight.Wind; `sitl-mock --wind-*`, SIM_WIND_SPD / SIM_WIND_DIR): the
power is paid at the airspeed, a steady wind moves nothing, a change of wind displaces the copter
by the documented transient, calm air changes no figure, and the options and the parameters are
the same wind."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from mission.models import propulsion_power_w
from mission.scenario import default_scenario
from sitl_mock.arducopter import ArduCopterLegModel
from sitl_mock.copter import Copter, build_parser, copter_from_args
from sitl_mock.flight import FlightModel, FlightParams, Wind, gust_fraction
from sitl_mock.frame import FlatFrame
from sitl_mock.vehicle import VehicleConfig

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)
PROP = default_scenario().propulsion


def hand_power_w(v: float) -> float:
    """Zeng, Xu, Zhang 2019, eq. 14, written out: blade profile, induced, parasitic."""
    p = PROP
    blade = p.blade_profile_w * (1.0 + 3.0 * v * v / p.tip_speed_mps**2)
    v0 = p.induced_velocity_mps
    induced = p.induced_w * math.sqrt(math.sqrt(1.0 + v**4 / (4.0 * v0**4)) - v * v / (2.0 * v0 * v0))
    parasitic = 0.5 * p.fuselage_drag_ratio * p.air_density_kgpm3 * p.rotor_solidity * p.rotor_area_m2 * v**3
    return blade + induced + parasitic


def at(seq: int, x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=20.0)


#: Take-off done (the model starts at 20 m), 400 m east, land there.
MISSION = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=20.0),
    at(2, 400.0, 0.0),
    at(3, 400.0, 0.0, MAV_CMD_NAV_LAND),
]


def hovering(wind: Wind | None) -> FlightModel:
    return FlightModel(frame=FRAME, start_alt_m=20.0, wind=wind)


def fly(model: FlightModel, until_s: float = 200.0) -> list[tuple[float, float, float, float, float]]:
    model.load_mission(MISSION)
    model.start_mission()
    out = []
    while model.state.t_s < until_s and model.state.phase != "ground":
        events = model.step(0.1)
        s = model.state
        out.append((s.t_s, s.x_m, s.y_m, s.speed_mps, s.energy_j))
        out.extend((e.t_s, e.x_m, e.y_m, float(e.seq or 0), 0.0) for e in events)
    return out


def test_the_hand_formula_is_the_planners() -> None:
    for v in (0.0, 3.0, 5.0, 12.0):
        assert hand_power_w(v) == pytest.approx(float(propulsion_power_w(v, PROP)), rel=1e-12)


@pytest.mark.parametrize("from_deg", [0.0, 90.0, 225.0])
def test_a_hover_in_a_steady_wind_costs_forward_flight_at_the_wind_speed(from_deg: float) -> None:
    # Holding still over the ground in 5 m/s of wind is flying at 5 m/s through the air.
    model = hovering(Wind(speed_mps=5.0, from_deg=from_deg))
    model.step(10.0)
    s = model.state
    assert s.energy_j == pytest.approx(10.0 * hand_power_w(5.0), rel=1e-9)
    assert s.airspeed_mps == pytest.approx(5.0, rel=1e-12) and s.speed_mps == 0.0
    assert (s.x_m, s.y_m) == (0.0, 0.0)  # a steady wind moves nothing: the controller holds it
    calm = hovering(None)
    calm.step(10.0)
    assert calm.state.energy_j == pytest.approx(10.0 * hand_power_w(0.0), rel=1e-12)
    assert hand_power_w(5.0) < hand_power_w(0.0)  # induced power falls with airspeed: cheaper


def test_head_and_tail_wind_cost_the_airspeed_in_cruise() -> None:
    """A 400 m leg east; cruise at the leg's 10 m/s (as-written model). Wind from the east (90 deg)
    is a head wind: airspeed 13 m/s; from the west (270): 7 m/s. The power over one cruise
    second is P(13) or P(7), by hand."""

    def cruise_power_w(wind: Wind | None) -> float:
        model = FlightModel(frame=FRAME, start_alt_m=20.0, wind=wind)
        model.load_mission(MISSION)
        model.start_mission()
        model.step(10.0)  # up to speed (2.5 m/s^2: 4 s), far from the braking point
        s0 = model.state
        model.step(1.0)
        s1 = model.state
        assert s0.speed_mps == s1.speed_mps == 10.0 and s1.vy_mps == 0.0
        return (s1.energy_j - s0.energy_j) / (s1.t_s - s0.t_s)

    assert cruise_power_w(Wind(speed_mps=3.0, from_deg=90.0)) == pytest.approx(hand_power_w(13.0), rel=1e-9)
    assert cruise_power_w(Wind(speed_mps=3.0, from_deg=270.0)) == pytest.approx(hand_power_w(7.0), rel=1e-9)
    # A cross wind (from the north): airspeed sqrt(10^2 + 3^2).
    assert cruise_power_w(Wind(speed_mps=3.0, from_deg=0.0)) == pytest.approx(hand_power_w(math.hypot(10.0, 3.0)), rel=1e-9)
    assert cruise_power_w(None) == pytest.approx(hand_power_w(10.0), rel=1e-12)


@pytest.mark.parametrize("leg_model", [None, ArduCopterLegModel()], ids=["as-written", "arducopter"])
def test_calm_air_changes_no_figure(leg_model: ArduCopterLegModel | None) -> None:
    """Without wind, with Wind() and with a calm wind from anywhere: every sample and event the
    same to the bit (positions, speeds, times, energy)."""
    runs = []
    for wind in (None, Wind(), Wind(speed_mps=0.0, from_deg=33.0, seed=7)):
        lm = None if leg_model is None else replace(leg_model)
        runs.append(fly(FlightModel(frame=FRAME, start_alt_m=20.0, wind=wind, leg_model=lm)))
    assert runs[0] == runs[1] == runs[2]
    assert len(runs[0]) > 300


def test_a_steady_wind_changes_the_energy_only() -> None:
    calm = fly(FlightModel(frame=FRAME, start_alt_m=20.0))
    windy = fly(FlightModel(frame=FRAME, start_alt_m=20.0, wind=Wind(speed_mps=6.0, from_deg=135.0)))
    assert [r[:4] for r in windy] == [r[:4] for r in calm]  # track and timing: the calm ones
    assert max(r[4] for r in windy) != max(r[4] for r in calm)  # paid at another airspeed


def test_a_change_of_wind_displaces_the_copter_by_the_documented_transient() -> None:
    """Wind from the north (0 deg) rising from 0 to 5 m/s at once: the copter is carried south
    by o(t) = beta dw t exp(-t / tau) (beta 0.3, tau 1 s), largest at t = tau, beta dw tau / e =
    0.552 m, then pulled back."""
    model = hovering(None)
    model.step(1.0)
    model.set_wind(Wind(speed_mps=5.0, from_deg=0.0))
    t0 = model.state.t_s
    peak = 0.0
    for _ in range(100):
        model.step(0.1)
        s = model.state
        t = s.t_s - t0
        expected = -0.3 * 5.0 * t * math.exp(-t)
        assert s.y_m == pytest.approx(expected, abs=1e-9) and abs(s.x_m) < 1e-12
        peak = min(peak, s.y_m)
    assert peak == pytest.approx(-0.3 * 5.0 / math.e, abs=1e-3)
    assert abs(model.state.y_m) < 0.003  # 10 s on: back over its point
    assert model.state.airspeed_mps == pytest.approx(5.0, abs=0.01)


def test_the_gust_is_deterministic_bounded_and_seeded() -> None:
    for t in (0.0, 1.3, 7.0, 100.0, 1234.5):
        assert 0.0 <= gust_fraction(t, 3) <= 1.0
    wind = Wind(speed_mps=4.0, gust_mps=3.0, seed=3)
    speeds = [wind.speed_at(0.1 * k) for k in range(3000)]
    assert 4.0 <= min(speeds) and max(speeds) <= 7.0 and max(speeds) - min(speeds) > 2.0

    def energy(w: Wind) -> tuple[float, float]:
        m = hovering(w)
        worst = 0.0
        for _ in range(600):
            m.step(0.1)
            worst = max(worst, math.hypot(m.state.x_m, m.state.y_m))
        return m.state.energy_j, worst

    e1, worst = energy(wind)
    assert energy(Wind(speed_mps=4.0, gust_mps=3.0, seed=3)) == (e1, worst)  # the same flight again
    assert energy(Wind(speed_mps=4.0, gust_mps=3.0, seed=4))[0] != e1
    # A gust moves the copter a little, never far: its changes are slower than the controller.
    assert 0.0 < worst < 0.3 * 3.0 * 1.0


def test_the_options_and_the_sitl_parameters_are_the_same_wind() -> None:
    parser = build_parser()
    by_options = copter_from_args(parser.parse_args(["--wind-mps", "5", "--wind-dir-deg", "90", "--wind-gust-mps", "2", "--wind-seed", "9"]))
    by_params = copter_from_args(parser.parse_args(["--param", "SIM_WIND_SPD=5", "--param", "SIM_WIND_DIR=90", "--wind-gust-mps", "2", "--wind-seed", "9"]))
    plain = copter_from_args(parser.parse_args([]))
    try:
        expected = Wind(speed_mps=5.0, from_deg=90.0, gust_mps=2.0, seed=9)
        assert by_options.autopilot.flight.wind == by_params.autopilot.flight.wind == expected
        assert by_options.parameters.get("SIM_WIND_SPD") == 5.0 and by_options.parameters.get("SIM_WIND_DIR") == 90.0
        assert plain.autopilot.flight.wind.calm and plain.parameters.get("SIM_WIND_DIR") == 180.0  # SITL's default
        # A GCS setting them (a parameter file) changes the wind from then on.
        assert plain.parameters.set("SIM_WIND_SPD", 7.0) is None and plain.parameters.set("SIM_WIND_DIR", 45.0) is None
        assert plain.autopilot.flight.wind == Wind(speed_mps=7.0, from_deg=45.0)
        assert plain.parameters.set("SIM_WIND_SPD", -1.0) is not None  # out of range: refused
    finally:
        for c in (by_options, by_params, plain):
            c.close()


def test_a_copter_built_without_wind_has_no_sim_parameters() -> None:
    vehicle = Copter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=3))
    try:
        assert "SIM_WIND_SPD" not in vehicle.parameters.names and vehicle.autopilot.flight.wind.calm
    finally:
        vehicle.close()


def test_wind_is_checked() -> None:
    for bad in ({"speed_mps": -1.0}, {"gust_mps": math.nan}, {"from_deg": math.inf}, {"drag_fraction": 2.0}, {"response_s": 0.0}):
        with pytest.raises(ValueError):
            Wind(**bad)  # type: ignore[arg-type]
    assert FlightParams().tick_s == 0.02  # the transient test's exactness is per tick
