"""The tour time estimate (common/planning/tour_time.py): its speed profiles worked out by
hand, and against the built-in simulator's vehicle model flying the same camera mission,
built as the agent builds it (a plan.json document through ``mission_from_plan``), at a
few places, speeds, holds and leg lengths."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavcov.common.geometry import EnuFrame
from uavcov.common.planning.tour_time import (
    WPNAV_ACCEL_MPS2,
    WPNAV_RADIUS_M,
    corner_speeds_mps,
    tour_flight_s,
)
from uavcov.onboard.autopilot.mavlink_items import wire_item
from uavcov.onboard.mission_items import FlightMission, mission_from_plan
from uavcov.onboard.sim import model as sim
from uavcov.onboard.sim.mavlink_server import LOCATED_COMMANDS

A = WPNAV_ACCEL_MPS2
ALT_M = 30.0
#: (lat_deg, lon_deg) of the base: Zurich, Quito (on the equator), Sydney, Tromsø.
PLACES = {"zurich": (47.397742, 8.545594), "quito": (-0.180653, -78.467834),
          "sydney": (-33.856784, 151.215297), "tromso": (69.649205, 18.955324)}


# ---- the estimate on its own --------------------------------------------------------------

def out_and_back(distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Base -> one PoI ``distance_m`` east -> base, the PoI a stop."""
    path = np.array([[0.0, 0.0], [distance_m, 0.0], [0.0, 0.0]])
    return path, np.array([False, True, False])


def test_a_leg_too_short_for_cruise_speed_is_flown_as_a_triangle() -> None:
    # 20 m at 10 m/s: cruise needs 10^2 / 2.5 = 40 m of speeding up and braking
    path, stops = out_and_back(20.0)
    leg_s = 2.0 * math.sqrt(20.0 / A)
    tail_s = math.sqrt(2.0 * WPNAV_RADIUS_M / A)  # the last 2 m of braking
    assert tour_flight_s(path, stops, speed_mps=10.0, hold_s=3.0) == \
        pytest.approx(2 * leg_s + 3.0 - tail_s)


def test_a_long_leg_is_flown_as_a_trapezoid() -> None:
    path, stops = out_and_back(500.0)
    leg_s = 500.0 / 10.0 + 10.0 / A  # cruise, plus v / a lost speeding up and braking
    tail_s = math.sqrt(2.0 * WPNAV_RADIUS_M / A)
    assert tour_flight_s(path, stops, speed_mps=10.0, hold_s=3.0) == \
        pytest.approx(2 * leg_s + 3.0 - tail_s)
    # without a stop at the PoI it still stops there: the way home starts from a stop
    assert tour_flight_s(path, np.zeros(3, bool), speed_mps=10.0) == pytest.approx(2 * leg_s)


def test_vertices_straight_on_are_passed_at_cruise_speed() -> None:
    path = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [300.0, 0.0], [0.0, 0.0]])
    stops = np.zeros(5, bool)
    assert corner_speeds_mps(path, stops, speed_mps=10.0).tolist() == [0, 10, 10, 0, 0]
    assert tour_flight_s(path, stops, speed_mps=10.0) == pytest.approx(2 * (30.0 + 10.0 / A))
    # the same points as stops: braking and speeding up at each, less the last 2 m's
    # braking before the holds (none here) start
    held = np.array([False, True, True, False, False])
    assert tour_flight_s(path, held, speed_mps=10.0) > \
        tour_flight_s(path, stops, speed_mps=10.0) + 2 * (10.0 / A - 1.0)


def test_a_corner_is_passed_as_fast_as_the_acceleration_bends_it_within_the_radius() -> None:
    path = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [400.0, 200.0],
                     [400.0, 400.0], [0.0, 0.0]])
    caps = corner_speeds_mps(path, np.zeros(6, bool), speed_mps=10.0)
    right_angle = math.sqrt(A * WPNAV_RADIUS_M / 2.0)  # 1.58 m/s
    assert caps[1:4] == pytest.approx([right_angle] * 3)
    assert caps[4] == 0.0  # before the way home
    assert caps[0] == caps[-1] == 0.0  # the ends
    gentle = np.array([[0.0, 0.0], [200.0, 0.0], [400.0, 10.0], [600.0, 0.0], [0.0, 0.0]])
    assert corner_speeds_mps(gentle, np.zeros(5, bool), speed_mps=10.0)[1] == 10.0


def test_each_second_of_hold_is_a_second_at_every_stop() -> None:
    rng = np.random.default_rng(5)
    path = np.vstack([[0.0, 0.0], rng.uniform(-300.0, 300.0, (7, 2)), [0.0, 0.0]])
    stops = np.array([False, *[True] * 7, False])
    two, five = (tour_flight_s(path, stops, speed_mps=8.0, hold_s=h) for h in (2.0, 5.0))
    assert five - two == pytest.approx(7 * 3.0)


def test_bad_input_is_refused() -> None:
    path, stops = out_and_back(50.0)
    with pytest.raises(ValueError, match="path_m"):
        tour_flight_s(path[:, :1], stops, speed_mps=10.0)
    with pytest.raises(ValueError, match="stops"):
        tour_flight_s(path, stops[:2], speed_mps=10.0)
    with pytest.raises(ValueError, match="speed_mps"):
        tour_flight_s(path, stops, speed_mps=0.0)


# ---- against the simulator ----------------------------------------------------------------

def plan_doc(home: tuple[float, float], points_enu_m: list[tuple[float, float]],
             detours: frozenset[int], speed_mps: float, hold_s: float) -> dict[str, Any]:
    """A version-1 plan.json with one camera UAV flying ``points_enu_m`` (ENU m from the
    base); the indices in ``detours`` are detour points, the others PoIs."""
    frame = EnuFrame(home[0], home[1], 0.0)
    geo = frame.to_geodetic(np.asarray(points_enu_m, dtype=float))
    waypoints = [{"lat_deg": float(lat), "lon_deg": float(lon), "alt_m": ALT_M,
                  "poi_id": None if k in detours else k}
                 for k, (lat, lon, _) in enumerate(geo.tolist())]
    return {"kind": "uavcov.plan", "version": 1,
            "mission": {"base": {"lat_deg": home[0], "lon_deg": home[1]},
                        "camera": {"hold_s": hold_s, "yaw_deg": 0.0, "trigger": "digicam"}},
            "uavs": [{"id": 1, "altitude_m": ALT_M, "speed_mps": speed_mps,
                      "tour": {"waypoints": waypoints}}]}


def flown_s(mission: FlightMission) -> float:
    """Simulated seconds from the take-off's completion to the start of the landing."""
    vehicle = sim.Vehicle(sim.SimConfig(home_lat_deg=mission.home_lat_deg,
                                        home_lon_deg=mission.home_lon_deg, home_alt_m=0.0,
                                        speed_mps=mission.cruise_speed_mps),
                          np.random.default_rng(0))
    items = [sim.MissionItem(seq=0, frame=0, command=sim.CMD_NAV_WAYPOINT)]
    for seq, item in enumerate(mission.items, start=1):
        w = wire_item(item)  # the agent's MISSION_ITEM_INT fields, read as the simulator does
        scale = 1e-7 if w.command in LOCATED_COMMANDS else 1.0
        items.append(sim.MissionItem(seq=seq, frame=w.frame, command=w.command,
                                     param1=w.param1, param4=w.param4, x_lat_deg=w.x * scale,
                                     y_lon_deg=w.y * scale, z_m=w.z))
    vehicle.set_mission(items)
    while not vehicle.ready:
        vehicle.step(0.05)
    assert vehicle.arm() is None
    assert vehicle.set_mode(sim.Mode.AUTO) is None
    start_s = None
    while vehicle.time_s < 3600.0:
        vehicle.step(0.05)
        if any(e.kind == "reached" and e.seq == 1 for e in vehicle.drain_events()):
            start_s = vehicle.time_s
        if vehicle.landed_state is sim.LandedState.LANDING:
            assert start_s is not None
            return vehicle.time_s - start_s
    raise AssertionError("the vehicle never came back")


def estimate_and_flight(place: str, points_enu_m: list[tuple[float, float]], speed_mps: float,
                        hold_s: float, detours: frozenset[int] = frozenset()
                        ) -> tuple[float, float, float]:
    """(estimate, flown, the old estimate: length / speed + hold_s per PoI), seconds."""
    doc = plan_doc(PLACES[place], points_enu_m, detours, speed_mps, hold_s)
    path = np.vstack([[0.0, 0.0], np.asarray(points_enu_m, dtype=float), [0.0, 0.0]])
    stops = np.array([False, *(k not in detours for k in range(len(points_enu_m))), False])
    estimate = tour_flight_s(path, stops, speed_mps=speed_mps, hold_s=hold_s)
    length_m = float(np.hypot(*np.diff(path, axis=0).T).sum())
    old = length_m / speed_mps + hold_s * int(stops.sum())
    return estimate, flown_s(mission_from_plan(doc, 1, "test plan.json")), old


SHORT = [(15.0, 0.0), (15.0, 20.0), (-5.0, 25.0), (-20.0, 5.0)]  # legs 15-25 m
LONG = [(300.0, 0.0), (300.0, 400.0), (-150.0, 250.0)]  # legs 300-500 m
MIXED = [(400.0, 0.0), (420.0, 15.0), (400.0, 30.0), (0.0, 350.0), (25.0, 360.0)]
REVERSALS = [(500.0, 0.0), (20.0, 10.0), (520.0, 20.0), (40.0, 30.0)]  # U-turns


@pytest.mark.parametrize(("place", "points", "speed_mps", "hold_s"), [
    ("zurich", SHORT, 10.0, 2.0),  # no leg reaches cruise speed
    ("quito", LONG, 5.0, 3.0),
    ("sydney", MIXED, 15.0, 1.5),
    ("tromso", REVERSALS, 12.0, 6.0),
    ("zurich", LONG, 10.0, 10.0),
])
def test_the_estimate_matches_the_simulated_camera_flight(
        place: str, points: list[tuple[float, float]], speed_mps: float, hold_s: float) -> None:
    estimate, flown, old = estimate_and_flight(place, points, speed_mps, hold_s)
    assert estimate == pytest.approx(flown, rel=0.03)
    # the estimate before the stops were modelled misses what stopping costs
    assert old < estimate - len(points) * (0.5 * speed_mps / A)


def test_detour_points_are_passed_at_their_corner_speed_in_the_simulator_too() -> None:
    # PoIs at 0 and 5; four detour points in between, each a right-angle turn
    points = [(100.0, 0.0), (200.0, 0.0), (200.0, 100.0), (300.0, 100.0), (300.0, 200.0),
              (400.0, 200.0)]
    detours = frozenset({1, 2, 3, 4})
    path = np.vstack([[0.0, 0.0], points, [0.0, 0.0]])
    stops = np.array([False, True, False, False, False, False, True, False])
    caps = corner_speeds_mps(path, stops, speed_mps=10.0)
    assert caps[2:6] == pytest.approx([math.sqrt(A * WPNAV_RADIUS_M / 2.0)] * 4)
    estimate, flown, _ = estimate_and_flight("zurich", points, 10.0, 2.0, detours)
    # flying the corners at cruise speed would make it 8 % short
    assert estimate == pytest.approx(flown, rel=0.02)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(place=st.sampled_from(sorted(PLACES)),
       speed_mps=st.floats(4.0, 15.0),
       hold_s=st.floats(1.5, 8.0),
       legs=st.lists(st.tuples(st.floats(8.0, 400.0), st.floats(-math.pi, math.pi)),
                     min_size=1, max_size=5))
def test_the_estimate_matches_the_simulator_on_random_camera_tours(
        place: str, speed_mps: float, hold_s: float, legs: list[tuple[float, float]]) -> None:
    points: list[tuple[float, float]] = []
    e = n = 0.0
    for length_m, heading_rad in legs:  # a walk of legs 8-400 m long, then home
        e, n = e + length_m * math.cos(heading_rad), n + length_m * math.sin(heading_rad)
        points.append((e, n))
    if math.hypot(e, n) < 8.0:
        points.append((e + 8.0, n))  # keep the way home longer than the radius too
    estimate, flown, _ = estimate_and_flight(place, points, speed_mps, hold_s)
    assert estimate == pytest.approx(flown, rel=0.03)
