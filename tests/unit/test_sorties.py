"""Sorties (common/planning/sorties.py): what a user of a split relies on. Every PoI in
exactly one sortie, every sortie within the battery by the exact model and from the pad
back to the pad, clear of the no-fly zones; one sortie when one battery does; never worse
than the naive cut of the same tour; the out-of-reach error; determinism; the wind's
ground speeds; and energy.tour_leg_costs against tour_energy_j."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon

from uavcov.common.mission import RoutingSettings
from uavcov.common.planning.energy import (
    EnergyModel,
    ground_speeds_mps,
    tour_energy_j,
    tour_energy_wh,
    tour_flight_wind_s,
    tour_leg_costs,
)
from uavcov.common.planning.routing import BASE_VERTEX, DETOUR_VERTEX, solve_route
from uavcov.common.planning.sorties import SortiePlan, naive_sorties, solve_sorties
from uavcov.common.planning.tour_time import tour_flight_s

ROUTING = RoutingSettings(clearance_m=5.0)
SPEED = 8.0
ALT = 30.0
ZONE = Polygon([(150, 150), (250, 150), (250, 260), (150, 260)])


def model(battery_wh: float = 8.0, **kw: Any) -> EnergyModel:
    base: dict[str, Any] = {"battery_wh": battery_wh, "p_hover_w": 120.0,
                            "p_cruise_w": 110.0, "cruise_mps": 10.0,
                            "reserve_fraction": 0.25, "climb_j_per_m": 40.0,
                            "descent_fraction": 0.8}
    base.update(kw)
    return EnergyModel(**base)


def grid(n_side: int = 8, spacing_m: float = 50.0, seed: int = 3) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(n_side) * spacing_m, np.arange(n_side) * spacing_m)
    pts = np.column_stack([xs.ravel(), ys.ravel()]) + 20.0
    out: np.ndarray = pts + np.random.default_rng(seed).normal(0.0, 2.0, pts.shape)
    return out


def solve(pad: Any, pois: np.ndarray, *, naive: bool = False, no_fly: Any = (),
          seed: int = 0, giant: bool = True, **kw: Any) -> SortiePlan:
    ids = list(range(100, 100 + pois.shape[0]))
    args: dict[str, Any] = {"model": model(), "swap_s": 60.0, "speed_mps": SPEED,
                            "alt_m": ALT, "hold_s": 1.0}
    args.update(kw)
    order = None
    if giant and pois.shape[0]:
        order = solve_route(pad, pois, ids, list(no_fly), ROUTING,
                            np.random.default_rng(seed)).poi_order
    fn = naive_sorties if naive else solve_sorties
    return fn(pad, pois, ids, list(no_fly), ROUTING, np.random.default_rng(seed),
              giant_order=order, **args)


def check_plan(plan: SortiePlan, pad: Any, pois: np.ndarray, m: EnergyModel,
               hold_s: float | None, no_fly: Any = ()) -> None:
    """Everything a flyable sortie plan promises."""
    ids = list(range(100, 100 + pois.shape[0]))
    assert sorted(plan.poi_order) == ids  # each PoI in exactly one sortie
    assert plan.count == len(plan.paths_m) == len(plan.energy_wh) == len(plan.flight_s)
    for order, path, tags, speeds, wh, flight, length in zip(
            plan.poi_orders, plan.paths_m, plan.path_pois, plan.leg_speeds_mps,
            plan.energy_wh, plan.flight_s, plan.lengths_m, strict=True):
        assert order
        assert np.allclose(path[0], pad)
        assert np.allclose(path[-1], pad)
        assert tags[0] == tags[-1] == BASE_VERTEX
        assert set(tags[1:-1].tolist()) <= {*order, DETOUR_VERTEX}
        assert tuple(int(t) for t in tags if t >= 0) == order
        for t, xy in zip(tags.tolist(), path, strict=True):
            if t >= 0:
                assert np.allclose(xy, pois[t - 100])
        stops = tags >= 0 if hold_s is not None else np.zeros(tags.shape, bool)
        exact = tour_energy_wh(path, stops, speed_mps=SPEED, model=m, hold_s=hold_s or 0.0,
                               alt_m=ALT)
        assert wh == pytest.approx(exact, rel=1e-9)
        assert exact <= m.usable_wh
        assert flight == pytest.approx(tour_flight_wind_s(
            path, stops, speed_mps=SPEED, model=m, hold_s=hold_s or 0.0), rel=1e-9)
        assert length == pytest.approx(float(np.hypot(*np.diff(path, axis=0).T).sum()))
        assert speeds.shape == (path.shape[0] - 1,)
        assert np.allclose(speeds, ground_speeds_mps(np.diff(path, axis=0), speed_mps=SPEED,
                                                     model=m))
        for zone in no_fly:
            assert not shapely.relate_pattern(LineString(path), zone, "T********")
    assert plan.mission_s == pytest.approx(sum(plan.flight_s) + plan.swap_s * (plan.count - 1))
    assert plan.path_m.shape[0] == sum(p.shape[0] for p in plan.paths_m) - (plan.count - 1)
    assert plan.path_poi.shape == (plan.path_m.shape[0],)
    assert plan.length_m == pytest.approx(sum(plan.lengths_m))


@pytest.mark.parametrize("naive", [False, True])
@pytest.mark.parametrize(("pad", "hold_s", "wind"), [
    ((0.0, 0.0), 1.0, 0.0), ((200.0, 120.0), None, 0.0), ((-60.0, 200.0), 1.0, 4.0),
    ((400.0, 0.0), None, 3.0)])
def test_a_long_share_is_split_into_feasible_sorties(pad: Any, hold_s: float | None,
                                                     wind: float, naive: bool) -> None:
    pois = grid()
    m = model(wind_mps=wind, wind_from_deg=300.0)
    plan = solve(pad, pois, naive=naive, model=m, hold_s=hold_s)
    assert plan.count >= 3
    check_plan(plan, pad, pois, m, hold_s)


@pytest.mark.parametrize("hold_s", [1.0, None])
@pytest.mark.parametrize("naive", [False, True])
def test_sorties_fly_around_a_no_fly_zone(naive: bool, hold_s: float | None) -> None:
    pois = grid()
    inside = np.array([ZONE.buffer(1.0).contains(shapely.Point(p)) for p in pois])
    pois = pois[~inside]
    m = model(wind_mps=2.0, wind_from_deg=45.0)
    plan = solve((200.0, 100.0), pois, naive=naive, no_fly=[ZONE], model=m, hold_s=hold_s)
    check_plan(plan, (200.0, 100.0), pois, m, hold_s, [ZONE])
    assert any((t == DETOUR_VERTEX).any() for t in plan.path_pois)  # it did detour


def test_without_a_giant_order_the_ga_solves_the_tour_and_reports_it() -> None:
    pois = grid(6)
    seen: list[int] = []
    plan = solve_sorties((0.0, 0.0), pois, list(range(100, 136)), [], ROUTING,
                         np.random.default_rng(1), model=model(), swap_s=60.0,
                         speed_mps=SPEED, alt_m=ALT, hold_s=1.0,
                         progress=lambda g, total, info: seen.append(g))
    check_plan(plan, (0.0, 0.0), pois, model(), 1.0)
    assert plan.generations > 0
    assert plan.history_m.shape == (plan.generations,)
    assert seen
    assert plan.solve_s > 0


def test_no_poi_no_sortie() -> None:
    for naive in (False, True):
        plan = solve((5.0, 6.0), np.zeros((0, 2)), naive=naive)
        assert plan.count == 0
        assert plan.mission_s == 0.0
        assert plan.poi_order == ()
        assert plan.path_m.tolist() == [[5.0, 6.0], [5.0, 6.0]]
        assert plan.path_poi.tolist() == [BASE_VERTEX, BASE_VERTEX]


def test_one_poi_is_one_sortie_out_and_back() -> None:
    pois = np.array([[300.0, 40.0]])
    plan = solve((0.0, 0.0), pois)
    check_plan(plan, (0.0, 0.0), pois, model(), 1.0)
    assert plan.poi_orders == ((100,),)
    assert plan.paths_m[0].tolist() == [[0.0, 0.0], [300.0, 40.0], [0.0, 0.0]]


@pytest.mark.parametrize("hold_s", [1.0, None])
def test_a_share_that_fits_one_battery_is_one_sortie_its_tour(hold_s: float | None) -> None:
    pois = grid(4)
    big = model(battery_wh=60.0)
    plan = solve((0.0, 0.0), pois, model=big, hold_s=hold_s)
    assert plan.count == 1
    check_plan(plan, (0.0, 0.0), pois, big, hold_s)
    naive = solve((0.0, 0.0), pois, model=big, hold_s=hold_s, naive=True)
    assert naive.count == 1
    assert plan.mission_s <= naive.mission_s + 1e-9


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 40), seed=st.integers(0, 10_000),
       pad=st.tuples(st.floats(-100, 400), st.floats(-100, 400)),
       battery=st.floats(2.5, 12.0), wind=st.floats(0.0, 5.0),
       camera=st.booleans(), swap=st.floats(0.0, 300.0))
def test_never_worse_than_the_naive_cut_and_always_feasible(
        n: int, seed: int, pad: tuple[float, float], battery: float, wind: float,
        camera: bool, swap: float) -> None:
    pois = np.random.default_rng(seed).uniform(0.0, 350.0, (n, 2))
    m = model(battery_wh=battery, wind_mps=wind, wind_from_deg=float(seed % 360))
    hold_s = 1.5 if camera else None
    kw: dict[str, Any] = {"model": m, "hold_s": hold_s, "swap_s": swap}
    try:
        naive = solve(pad, pois, naive=True, seed=seed, **kw)
    except ValueError as exc:  # a PoI out of reach: both refuse it
        message = str(exc)
        with pytest.raises(ValueError, match="battery_wh"):
            solve(pad, pois, seed=seed, **kw)
        assert "battery_wh" in message
        return
    ours = solve(pad, pois, seed=seed, **kw)
    check_plan(ours, pad, pois, m, hold_s)
    check_plan(naive, pad, pois, m, hold_s)
    assert ours.mission_s <= naive.mission_s + 1e-6


def test_a_poi_out_of_reach_is_an_error_naming_battery_wh_and_the_poi() -> None:
    pois = np.array([[100.0, 0.0], [2500.0, 0.0], [120.0, 30.0]])
    for fn in (solve_sorties, naive_sorties):
        with pytest.raises(ValueError, match="battery_wh") as info:
            fn((0.0, 0.0), pois, [7, 8, 9], [], ROUTING, np.random.default_rng(0),
               model=model(battery_wh=4.0), swap_s=60.0, speed_mps=SPEED, alt_m=ALT,
               hold_s=1.0)
        text = str(info.value)
        assert "battery_wh 4.0" in text
        assert "PoI 8" in text
        assert "2500 m" in text
        assert "Wh" in text
        assert "reach" in text
        assert "\n" not in text


def test_a_pad_inside_a_no_fly_zone_is_refused_as_solve_route_does() -> None:
    with pytest.raises(ValueError, match=r"pad at .* inside no-fly zone 0"):
        solve((200.0, 200.0), grid(3), no_fly=[ZONE], giant=False)


def test_a_bad_giant_order_is_refused() -> None:
    with pytest.raises(ValueError, match="giant_order"):
        solve_sorties((0.0, 0.0), grid(2), [1, 2, 3, 4], [], ROUTING,
                      np.random.default_rng(0), model=model(), swap_s=60.0,
                      speed_mps=SPEED, alt_m=ALT, hold_s=None, giant_order=[1, 2, 3, 3])


def test_deterministic_given_the_generator() -> None:
    pois = grid(6)

    def run() -> SortiePlan:
        return solve_sorties((0.0, 0.0), pois, list(range(100, 136)), [], ROUTING,
                             np.random.default_rng(42), model=model(wind_mps=2.0),
                             swap_s=60.0, speed_mps=SPEED, alt_m=ALT, hold_s=1.0)

    a, b = run(), run()
    assert a.poi_orders == b.poi_orders
    assert a.energy_wh == b.energy_wh
    assert all(np.array_equal(p, q) for p, q in zip(a.paths_m, b.paths_m, strict=True))


def test_the_wind_changes_the_commanded_ground_speeds() -> None:
    pois = grid(5)
    still = solve((0.0, 0.0), pois)
    assert all(np.all(s == SPEED) for s in still.leg_speeds_mps)
    windy = solve((0.0, 0.0), pois, model=model(wind_mps=3.0, wind_from_deg=270.0))
    speeds = np.concatenate(windy.leg_speeds_mps)
    assert speeds.min() < SPEED - 1.0
    assert speeds.max() > SPEED + 1.0
    legs = np.concatenate([np.diff(p, axis=0) for p in windy.paths_m])
    east = legs[:, 0] > 10.0 * np.abs(legs[:, 1])
    assert np.all(speeds[east] > SPEED)  # a west wind pushes the eastward legs
    assert windy.mission_s > still.mission_s


def test_swap_time_is_counted_between_sorties_only() -> None:
    pois = grid()
    plan = solve((0.0, 0.0), pois, swap_s=500.0)
    assert plan.mission_s == pytest.approx(sum(plan.flight_s) + 500.0 * (plan.count - 1))


# ------------------------------------------------------------- energy.tour_leg_costs


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), wind=st.floats(0.0, 7.0),
       hold=st.floats(0.0, 5.0), scale=st.floats(0.5, 400.0))
def test_leg_costs_add_up_to_tour_energy_and_still_air_time(seed: int, wind: float,
                                                            hold: float, scale: float) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 25))
    path = np.vstack([[0.0, 0.0], rng.uniform(-1, 1, (k, 2)) * scale, [0.0, 0.0]])
    if k > 2:
        path[2] = path[1]  # a leg of zero length
    stops = rng.random(k + 2) < 0.5
    m = model(battery_wh=60.0, wind_mps=wind, wind_from_deg=float(seed % 360))
    leg_j, leg_s, hold_j, hold_t = tour_leg_costs(path, stops, speed_mps=SPEED, model=m,
                                                  hold_s=hold)
    assert leg_j.shape == leg_s.shape == (k + 1,)
    assert hold_j.shape == (k + 2,)
    climb = ALT * m.climb_j_per_m * (1 + m.descent_fraction)
    assert leg_j.sum() + hold_j.sum() + climb == pytest.approx(
        tour_energy_j(path, stops, speed_mps=SPEED, model=m, hold_s=hold, alt_m=ALT),
        rel=1e-7, abs=1e-6)  # vectorised: rounding differs on legs of centimetres
    assert hold_t[0] == hold_t[-1] == 0.0
    still = model(battery_wh=60.0)
    assert tour_flight_wind_s(path, stops, speed_mps=SPEED, model=still, hold_s=hold) == \
        pytest.approx(tour_flight_s(path, stops, speed_mps=SPEED, hold_s=hold), rel=1e-7,
                      abs=1e-6)


def test_a_head_wind_makes_a_leg_slower() -> None:
    path = np.array([[0.0, 0.0], [0.0, 800.0], [0.0, 0.0]])
    stops = np.array([False, True, False])
    m = model(wind_mps=4.0, wind_from_deg=0.0)  # from the north
    _, leg_s, _, _ = tour_leg_costs(path, stops, speed_mps=SPEED, model=m)
    assert leg_s[0] > leg_s[1]  # out into the wind, back with it
    assert leg_s[0] == pytest.approx(800.0 / (SPEED - 4.0) + (SPEED - 4.0) / 2.5, rel=1e-9)
    assert math.isfinite(tour_flight_wind_s(path, stops, speed_mps=SPEED, model=m))
