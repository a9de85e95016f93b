"""mission.studies: the numbers behind the reproduced figures, against values derived by hand."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.claims import BCD_DROP_REL, LINEAR_R2, fit_r2, judge_bcd
from mission.models import tdoa_crlb_m2
from mission.optimise.collection import min_energy_j
from mission.plan import Plan, SensorPlan, UavPlan
from mission.scenario import Scenario, default_scenario
from mission.studies import (
    best_aux_angles,
    bcd_trace,
    collection_study,
    distance_study,
    power_curve,
    reproduction_runs,
    reproduction_settings,
    simple_case,
    simple_pso_study,
)


def test_power_curve_hover_and_vmax() -> None:
    p = power_curve(default_scenario())
    # docs/design.md: 168.5 W hovering (P_0 + P_i = 79.86 + 88.63), about 356 W at 30 m/s.
    assert p.hover_w == pytest.approx(79.86 + 88.63)
    assert p.power_at_vmax_w == pytest.approx(356.3, abs=0.5)
    assert_allclose(p.blade_w + p.parasitic_w + p.induced_w, p.total_w)
    assert p.total_w[0] == pytest.approx(p.hover_w)
    assert 5.0 < p.min_power_speed_mps < 15.0 and p.min_power_w < p.hover_w


def test_fit_r2() -> None:
    x = np.linspace(0, 10, 11)
    assert fit_r2(x, 3 * x + 1, 1)[1] == pytest.approx(1.0)
    _, lin = fit_r2(x, x**2, 1)
    coef, quad = fit_r2(x, x**2, 2)
    assert lin < 0.97 and quad == pytest.approx(1.0) and coef[0] == pytest.approx(1.0)


def test_best_aux_angles_at_range_and_better_than_a_fixed_formation() -> None:
    sc = default_scenario()
    u1, s = np.zeros(2), np.array([60.0, 0.0])
    aux = best_aux_angles(sc, u1, s, 10.0)
    assert_allclose(np.linalg.norm(aux - u1, axis=1), sc.uavs.max_range_m)
    kw = dict(height_diff_m=100.0, range_noise_std_m=1.0)
    best = tdoa_crlb_m2(np.vstack([u1, aux]), s, **kw)
    for ang in ([90.0, 270.0], [0.0, 180.0], [120.0, 240.0]):
        a = np.deg2rad(ang)
        other = u1 + 50.0 * np.column_stack([np.cos(a), np.sin(a)])
        assert best <= tdoa_crlb_m2(np.vstack([u1, other]), s, **kw) + 1e-9


def test_distance_study_fit_and_estimator_efficiency() -> None:
    d = distance_study(default_scenario(), [10.0, 40.0, 70.0, 100.0], trials=600, seed=1, angle_step_deg=15.0)
    assert d.rmse_m.shape == (4,)
    # the ML estimator is near-efficient at 1 m noise: RMSE within 15% of sqrt(CRLB)
    assert_allclose(d.rmse_m, d.sqrt_crlb_m, rtol=0.15)
    assert d.linear_r2 == pytest.approx(fit_r2(d.distance_m, d.rmse_m, 1)[1])
    assert d.almost_linear == (d.linear_r2 >= LINEAR_R2)
    assert d.quadratic_r2 >= d.linear_r2
    # the bound itself grows with distance (the geometry worsens as UAV 1 moves away)
    assert d.sqrt_crlb_m[-1] > d.sqrt_crlb_m[0]


def test_distance_study_fixed_setup_keeps_the_nearest_distances_auxiliaries() -> None:
    sc = default_scenario()
    kw = dict(trials=50, seed=1, angle_step_deg=15.0)
    moved = distance_study(sc, [10.0, 60.0, 100.0], setup="re-placed", **kw)
    fixed = distance_study(sc, [10.0, 60.0, 100.0], setup="fixed", **kw)
    assert fixed.setup == "fixed" and moved.setup == "re-placed"
    assert_allclose(fixed.aux_angles_deg, np.broadcast_to(fixed.aux_angles_deg[0], fixed.aux_angles_deg.shape))
    assert_allclose(fixed.aux_angles_deg[0], moved.aux_angles_deg[0])  # the same at the nearest distance
    assert fixed.sqrt_crlb_m[0] == pytest.approx(moved.sqrt_crlb_m[0])
    # re-placing can only help: at every distance its bound is no worse than the kept formation's
    assert np.all(moved.sqrt_crlb_m <= fixed.sqrt_crlb_m + 1e-9)
    with pytest.raises(ValueError):
        distance_study(sc, [10.0], setup="moving", **kw)


def _line_plan() -> Plan:
    """UAV 1 along y = 0 at 10 m/s over 100 slots; one sensor at (500, 30) served in slots 41-60."""
    sc = default_scenario().with_values(uavs={"count": 1}, sensors={"positions_m": [[500.0, 30.0]]})
    u = np.column_stack([np.linspace(0.0, 1000.0, 101), np.zeros(101)])
    sched = np.zeros(100, int)
    sched[40:60] = 1  # slots 41..60, served from u[41..60]
    return Plan(
        scenario=sc,
        uavs=(UavPlan(id=1, role="collector", positions_m=u, altitude_m=100.0, energy_j=12.6e3, max_speed_mps=10.0),),
        sensor_per_slot=sched,
        sensors=(SensorPlan(id=1, estimate_m=np.array([500.0, 30.0]), uncertainty_radius_m=10.0, data_bits=1e8, data_bits_relaxed=1e8),),
        summary={"active_constraints": ["energy"]},
    )


def test_collection_study_by_hand() -> None:
    c = collection_study(_line_plan(), "line")
    assert c.closest_m[0] == pytest.approx(30.0)
    assert c.straight_m[0] == pytest.approx(30.0)
    assert c.slots_per_sensor.tolist() == [20]
    # served from x = 410 .. 600 (u[41..60]): distances sqrt((x - 500)^2 + 30^2)
    x = 10.0 * np.arange(41, 61)
    assert c.service_m[0] == pytest.approx(np.mean(np.hypot(x - 500.0, 30.0)))
    assert c.mean_speed_mps == pytest.approx(10.0) and c.path_length_m == pytest.approx(1000.0)
    assert c.energy_active and c.duration_s == 100.0
    # the rate is zero where nobody is served and the served sensor's worst case where it is
    assert (c.rate_bps[:40] == 0).all() and (c.rate_bps[60:] == 0).all()
    d = np.hypot(x - 500.0, 30.0) + 10.0  # worst case: the far side of the 10 m circle
    c0 = default_scenario().radio.snr_ref
    assert_allclose(c.rate_bps[40:60], 1e6 * np.log2(1 + c0 / (d**2 + 100.0**2)))


def test_reproduction_runs() -> None:
    base: Scenario = default_scenario()
    for quick in (True, False):
        st = reproduction_settings(quick)
        runs = reproduction_runs(base, st)
        labels = [r.label for r in runs]
        assert labels[:2] == ["deployment-1", "deployment-2"]
        assert [r.scenario.time.slots for r in runs if r.label.startswith("T-")] == [50, 100, 200]
        e = [r.scenario.uavs.energy_budget_j for r in runs if r.label.startswith("E-")]
        assert min(e) > min_energy_j(base) and max(e) == 700e3 and e == sorted(e)
        assert 500e3 in e  # the paper compares 500 and 700 kJ (Figs. 10-11)
        assert all(r.scenario.uavs.count == 1 for r in runs if r.label[:2] in ("T-", "E-"))
        assert runs[0].scenario == base
        # T = 100 s and E_max = 700 kJ are the same scenario: one id, planned once
        ids = {r.label: r.run_id for r in runs}
        assert ids["T-100"] == ids["E-700kJ"]
        assert len(set(ids.values())) == len(runs) - 1


def test_simple_case_spreads_to_range() -> None:
    s = simple_case(default_scenario().with_values(optimiser={"pso_restarts": 1, "pso_iterations": 60}))
    assert_allclose(s.pops_m[0], [0.0, 0.0])
    assert_allclose(s.aux_distance_m, s.usable_range_m, atol=0.1)
    assert s.usable_range_m == s.max_range_m - default_scenario().uavs.tracking_margin_m
    assert s.history_cost[-1] <= s.history_cost[0]
    assert s.final_cost <= s.history_cost[-1] + 1e-9


def test_a_claim_that_fails_on_a_further_layout_becomes_conditional() -> None:
    import dataclasses

    from mission.studies import Claim, LayoutStudy, _with_layouts

    c = collection_study(_line_plan(), "line")  # closest approach == distance from the line: does not approach
    closer = dataclasses.replace(c, closest_m=np.array([5.0]))
    pos = None  # not used by the "approach" check
    claim = Claim(key="approach", figure="6-7", claim="approaches", kind="claim", reading="r", status="yes", measured="m", criterion="(criterion)", numbers={})
    both = _with_layouts(claim, [LayoutStudy(label="a", collection=closer, positioning=pos, horizons=()),  # type: ignore[arg-type]
                                 LayoutStudy(label="b", collection=c, positioning=pos, horizons=())])  # type: ignore[arg-type]
    assert both.status == "conditional" and both.holds is None and "holds on 1 of 2 further random layouts (not b)" in both.measured
    one = _with_layouts(claim, [LayoutStudy(label="a", collection=closer, positioning=pos, horizons=())])  # type: ignore[arg-type]
    assert one.holds is True and "holds on 1 of 1" in one.measured
    no = dataclasses.replace(claim, status="no")
    assert _with_layouts(no, [LayoutStudy(label="a", collection=closer, positioning=pos, horizons=())]).holds is False  # type: ignore[arg-type]
    assert "not checked on further random layouts" in _with_layouts(claim, []).measured


def test_bcd_trace_on_a_small_scenario_does_not_go_down() -> None:
    sc = default_scenario().with_values(uavs={"count": 1}, sensors={"positions_m": [[300.0, 150.0], [700.0, -150.0]]}, time={"slots": 40})
    t = bcd_trace(sc, iterations=3, label="small")
    assert set(t.history_bits) == {"visit", "straight"} and t.stopped == {"visit": "", "straight": ""}
    for h in t.history_bits.values():
        assert h.shape == (4,)  # the initial path and three iterations
        assert h[-1] > h[0]  # the first steps gain
    # Algorithm 1's monotonicity, without the planner's stop at a step that loses data
    assert judge_bcd(t.history_bits).status == "yes", judge_bcd(t.history_bits).measured
    assert judge_bcd(t.history_bits).numbers["worst_drop_rel"] <= BCD_DROP_REL


def test_simple_pso_study_against_its_reference() -> None:
    p = simple_pso_study(default_scenario(), [1, 2])
    assert p.history_cost.shape == (2, p.iterations + 1) and p.reference_certified
    # the reference is the optimum: no swarm and no polish ends below it
    assert np.all(p.history_cost[:, -1] >= p.reference_mean_crlb_m2 * (1 - 1e-9))
    assert np.all(p.planner_mean_crlb_m2 >= p.reference_mean_crlb_m2 * (1 - 1e-9))
    assert np.all(np.diff(p.history_cost, axis=1) <= 0)  # a swarm's best never rises
