"""The energy model (common/planning/energy.py): against tour_time's flight time in still
air, worked out by hand on an out-and-back, the wind triangle's head, tail and cross
winds, the climb, the battery's boundaries, and every bad value naming its field."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavcov.common.planning.energy import (
    EnergyModel,
    check_reach,
    fits_one_battery,
    ground_speeds_mps,
    leg_energy_j,
    longest_out_and_back_m,
    tour_energy_j,
    tour_energy_wh,
    wind_enu_mps,
)
from uavcov.common.planning.tour_time import WPNAV_ACCEL_MPS2, tour_flight_s

A = WPNAV_ACCEL_MPS2
V = 10.0  # m/s


def model(**kw: Any) -> EnergyModel:
    base: dict[str, Any] = {"battery_wh": 60.0, "p_hover_w": 120.0, "p_cruise_w": 110.0,
                            "cruise_mps": V, "reserve_fraction": 0.2}
    base.update(kw)
    return EnergyModel(**base)


def out_and_back(d_m: float, bearing_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Base -> a PoI ``d_m`` away on ``bearing_deg`` (clockwise from north) -> base."""
    b = math.radians(bearing_deg)
    far = [d_m * math.sin(b), d_m * math.cos(b)]
    return np.array([[0.0, 0.0], far, [0.0, 0.0]]), np.array([False, True, False])


def camera_tour() -> tuple[np.ndarray, np.ndarray]:
    """A tour with held PoIs, a passed detour corner and legs of a few lengths."""
    path = np.array([[0, 0], [120, 0], [120, 35], [60, 80], [0, 300], [-40, 120], [0, 0]],
                    dtype=float)
    stops = np.array([False, True, True, False, True, True, False])
    return path, stops


@pytest.mark.parametrize("hold_s", [0.0, 0.5, 2.0, 6.0])
def test_in_still_air_at_one_power_the_energy_is_power_times_tour_time(hold_s: float) -> None:
    path, stops = camera_tour()
    m = model(p_hover_w=150.0, p_cruise_w=150.0)
    t_s = tour_flight_s(path, stops, speed_mps=V, hold_s=hold_s)
    assert tour_energy_j(path, stops, speed_mps=V, model=m, hold_s=hold_s) == \
        pytest.approx(150.0 * t_s, rel=1e-8)  # tour_time's sqrt(~0) on braking: 1e-9


def test_in_still_air_the_moving_time_is_at_cruise_power_and_the_holds_at_hover() -> None:
    # with speed changes (almost) instantaneous, the energy is cruise power x the flight
    # time of tour_time without holds plus hover power x the holds' extra time
    path, stops = camera_tour()
    m = model(p_hover_w=160.0, p_cruise_w=120.0)
    accel = 1e7
    moving_s = tour_flight_s(path, stops, speed_mps=V, accel_mps2=accel)
    held_s = tour_flight_s(path, stops, speed_mps=V, accel_mps2=accel, hold_s=3.0) - moving_s
    # four held PoIs, each hold counted from 2 m out (WPNAV_RADIUS), 0.2 s at 10 m/s
    assert held_s == pytest.approx(4 * (3.0 - 2.0 / V), rel=1e-5)
    got = tour_energy_j(path, stops, speed_mps=V, model=m, hold_s=3.0, accel_mps2=accel)
    assert got == pytest.approx(120.0 * moving_s + 160.0 * held_s, rel=1e-6)


def test_an_out_and_back_in_still_air_matches_its_energy_worked_by_hand() -> None:
    # each leg from rest to rest: speeding up and slowing down take V / a each at the power
    # of V / 2 (the mean of hover and cruise), cruising (L - V^2 / a) / V at cruise power:
    # L P_c / V + V P_h / a per leg
    m = model(p_hover_w=170.0, p_cruise_w=100.0)
    path, stops = out_and_back(800.0, 30.0)
    by_hand = 2 * (800.0 * 100.0 / V + V * 170.0 / A)
    assert tour_energy_j(path, stops, speed_mps=V, model=m) == pytest.approx(by_hand)
    assert tour_energy_wh(path, stops, speed_mps=V, model=m) == \
        pytest.approx(by_hand / 3600.0)


def test_a_speed_change_costs_its_time_at_the_power_of_its_mean_speed() -> None:
    # a leg just long enough to speed up from rest to cruise: V / a at the power of V / 2
    m = model(p_hover_w=170.0, p_cruise_w=100.0)
    got = leg_energy_j(V * V / (2 * A), 0.0, V, ground_mps=V, speed_mps=V, model=m)
    assert got == pytest.approx(V / A * 135.0)
    # and slowing down from cruise to 4 m/s: (V - 4) / a at the power of 7 m/s
    got = leg_energy_j((V * V - 16.0) / (2 * A), V, 4.0, ground_mps=V, speed_mps=V, model=m)
    assert got == pytest.approx((V - 4.0) / A * (170.0 - 70.0 * 0.7))


def test_the_wind_blows_from_its_direction() -> None:
    west = model(wind_mps=4.0, wind_from_deg=270.0)
    np.testing.assert_allclose(wind_enu_mps(west), [4.0, 0.0], atol=1e-12)
    g = ground_speeds_mps(np.array([[100.0, 0.0], [-100.0, 0.0]]), speed_mps=V, model=west)
    np.testing.assert_allclose(g, [V + 4.0, V - 4.0])


def test_a_head_wind_leg_costs_more_than_a_tail_wind_leg() -> None:
    m = model(wind_mps=5.0, wind_from_deg=0.0)  # a north wind
    g_head, g_tail = ground_speeds_mps(np.array([[0.0, 500.0], [0.0, -500.0]]),
                                       speed_mps=V, model=m)
    assert g_head == pytest.approx(V - 5.0)
    assert g_tail == pytest.approx(V + 5.0)
    head_j = leg_energy_j(500.0, 0.0, 0.0, ground_mps=g_head, speed_mps=V, model=m)
    tail_j = leg_energy_j(500.0, 0.0, 0.0, ground_mps=g_tail, speed_mps=V, model=m)
    assert head_j > 1.5 * tail_j


def test_a_crosswind_reduces_the_ground_speed_and_costs_energy() -> None:
    m = model(wind_mps=6.0, wind_from_deg=90.0)  # an east wind across a north leg
    (g,) = ground_speeds_mps(np.array([[0.0, 400.0]]), speed_mps=V, model=m)
    assert g == pytest.approx(math.sqrt(V ** 2 - 6.0 ** 2))  # 8 m/s, crabbing 37 degrees
    path, stops = out_and_back(400.0, 0.0)
    still = dataclasses.replace(m, wind_mps=0.0)
    assert tour_energy_j(path, stops, speed_mps=V, model=m) > \
        tour_energy_j(path, stops, speed_mps=V, model=still)


@settings(max_examples=150, deadline=None)
@given(wind_frac=st.floats(0.01, 0.95), wind_from_deg=st.floats(0.0, 360.0),
       bearing_deg=st.floats(0.0, 360.0), d_m=st.floats(200.0, 3000.0),
       speed_mps=st.floats(3.0, 15.0), p_ratio=st.floats(0.8, 1.5), hold_s=st.floats(0, 5))
def test_any_wind_below_cruise_makes_an_out_and_back_cost_more(
        wind_frac: float, wind_from_deg: float, bearing_deg: float, d_m: float,
        speed_mps: float, p_ratio: float, hold_s: float) -> None:
    # the time of an out-and-back in wind is 2 d sqrt(V^2 - w_c^2) / (V^2 - |w|^2) >= 2 d / V;
    # on legs long against V^2 / a (here >= 200 m against at most 90 m) the longer cruise
    # outweighs the shorter speed changes of a crosswind
    m = model(cruise_mps=speed_mps, p_cruise_w=110.0, p_hover_w=110.0 * p_ratio,
              wind_mps=wind_frac * speed_mps, wind_from_deg=wind_from_deg)
    still = dataclasses.replace(m, wind_mps=0.0)
    path, stops = out_and_back(d_m, bearing_deg)
    windy_j = tour_energy_j(path, stops, speed_mps=speed_mps, model=m, hold_s=hold_s)
    still_j = tour_energy_j(path, stops, speed_mps=speed_mps, model=still, hold_s=hold_s)
    assert windy_j > still_j


@pytest.mark.parametrize("descent_fraction", [0.0, 0.6])
def test_the_climb_cost_scales_with_the_altitude(descent_fraction: float) -> None:
    path, stops = camera_tour()
    m = model(climb_j_per_m=40.0, descent_fraction=descent_fraction)
    e = [tour_energy_j(path, stops, speed_mps=V, model=m, alt_m=h) for h in (0, 30, 60, 120)]
    climbs = [x - e[0] for x in e[1:]]
    assert climbs[0] == pytest.approx(30 * 40.0 * (1 + descent_fraction))
    assert climbs[1] == pytest.approx(2 * climbs[0])
    assert climbs[2] == pytest.approx(4 * climbs[0])


def test_the_usable_energy_keeps_the_reserve() -> None:
    assert model(battery_wh=90.0, reserve_fraction=0.25).usable_wh == pytest.approx(67.5)
    assert model(reserve_fraction=0.0).usable_wh == 60.0


def test_a_tour_fits_one_battery_up_to_its_usable_energy_exactly() -> None:
    path, stops = camera_tour()
    kw: dict[str, Any] = {"speed_mps": V, "hold_s": 2.0, "alt_m": 50.0}
    m = model(climb_j_per_m=40.0, wind_mps=3.0, wind_from_deg=200.0, reserve_fraction=0.3)
    need_wh = tour_energy_wh(path, stops, model=m, **kw)
    exact = dataclasses.replace(m, battery_wh=need_wh / 0.7 * (1 + 1e-12))
    short = dataclasses.replace(m, battery_wh=need_wh / 0.7 * (1 - 1e-6))
    assert fits_one_battery(path, stops, model=exact, **kw)
    assert not fits_one_battery(path, stops, model=short, **kw)


@pytest.mark.parametrize(("wind_mps", "wind_from_deg"), [(0.0, 0.0), (4.0, 20.0), (7.5, 300.0)])
def test_the_longest_out_and_back_just_fits_the_battery(wind_mps: float,
                                                        wind_from_deg: float) -> None:
    m = model(battery_wh=5.0, climb_j_per_m=40.0, wind_mps=wind_mps,
              wind_from_deg=wind_from_deg)
    kw: dict[str, Any] = {"speed_mps": V, "hold_s": 2.0, "alt_m": 40.0}
    reach_m = longest_out_and_back_m(model=m, **kw)
    assert reach_m > 100.0
    # every bearing fits at the reach; in still air they all cost the same
    for bearing in (wind_from_deg, wind_from_deg + 90.0, wind_from_deg + 180.0):
        path, stops = out_and_back(reach_m, bearing)
        assert fits_one_battery(path, stops, model=m, **kw)
    # a centimetre farther does not fit, out upwind or out downwind (the hold's overlap with
    # the braking makes the second a little dearer)
    assert not all(fits_one_battery(*out_and_back(reach_m + 0.01, bearing), model=m, **kw)
                   for bearing in (wind_from_deg, wind_from_deg + 180.0))
    check_reach(reach_m - 0.01, model=m, **kw)
    with pytest.raises(ValueError, match=r"battery_wh 5\.0 .*farthest PoI"):
        check_reach(reach_m + 1.0, model=m, **kw)


def test_the_wind_shortens_the_reach_and_a_battery_spent_on_the_climb_has_none() -> None:
    kw: dict[str, Any] = {"speed_mps": V, "alt_m": 40.0}
    still = model(battery_wh=5.0, climb_j_per_m=40.0)
    windy = dataclasses.replace(still, wind_mps=6.0)
    assert longest_out_and_back_m(model=windy, **kw) < \
        longest_out_and_back_m(model=still, **kw)
    # 40 m up and down at 40 J/m is 1600 J, 0.44 Wh; 0.5 Wh less 20 % is 0.4 Wh
    tiny = dataclasses.replace(still, battery_wh=0.5)
    assert longest_out_and_back_m(model=tiny, **kw) == 0.0
    with pytest.raises(ValueError, match=r"battery_wh 0\.5 "):
        check_reach(1.0, model=tiny, **kw)


@pytest.mark.parametrize(("field", "value"), [
    ("battery_wh", 0.0), ("battery_wh", -5.0), ("battery_wh", math.nan),
    ("battery_wh", math.inf), ("p_hover_w", 0.0), ("p_hover_w", -1.0),
    ("p_cruise_w", 0.0), ("p_cruise_w", math.nan), ("cruise_mps", 0.0),
    ("cruise_mps", -3.0), ("reserve_fraction", -0.1), ("reserve_fraction", 1.0),
    ("reserve_fraction", math.nan), ("climb_j_per_m", -1.0), ("climb_j_per_m", math.inf),
    ("descent_fraction", -0.5), ("descent_fraction", 1.5), ("wind_mps", -1.0),
    ("wind_mps", math.nan), ("wind_mps", V), ("wind_mps", V + 5.0),
    ("wind_from_deg", math.nan), ("wind_from_deg", math.inf), ("battery_wh", "60"),
])
def test_every_bad_value_is_an_error_naming_its_field(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=rf"^{field} ") as err:
        model(**{field: value})
    assert repr(value) in str(err.value)


@pytest.mark.parametrize(("kw", "field"), [
    ({"speed_mps": 0.0}, "speed_mps"), ({"speed_mps": V + 1.0}, "speed_mps"),
    ({"speed_mps": 4.0}, "wind_mps"),  # the model's wind, 5 m/s, is above the airspeed
    ({"hold_s": -1.0}, "hold_s"), ({"alt_m": -10.0}, "alt_m"), ({"alt_m": math.nan}, "alt_m"),
    ({"accel_mps2": 0.0}, "accel_mps2"), ({"radius_m": -2.0}, "radius_m"),
])
def test_bad_flight_arguments_are_errors_naming_them(kw: dict[str, Any], field: str) -> None:
    path, stops = camera_tour()
    args: dict[str, Any] = {"speed_mps": V}
    args.update(kw)
    with pytest.raises(ValueError, match=rf"^{field} "):
        tour_energy_j(path, stops, model=model(wind_mps=5.0), **args)


def test_a_wind_at_the_cruise_airspeed_names_the_wind() -> None:
    with pytest.raises(ValueError, match=r"^wind_mps 10\.0 must be below .*cruise_mps 10\.0"):
        model(wind_mps=10.0)
