"""The simulator's leg speeds and battery: MAV_CMD_DO_CHANGE_SPEED flown as ArduCopter
flies it, the battery drained by the energy model (agreeing with the planner's
prediction within 5 %), BATTERY_STATUS, and the battery swap ``--swap-after-s``.

The model is driven directly (no socket, no clock), as in test_sim_model.py.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sim_model import _messages  # the simulator tests' decoding

from uavcov.common.geometry import EnuFrame
from uavcov.common.planning.energy import (
    EnergyModel,
    ground_speeds_mps,
    tour_energy_wh,
    wind_enu_mps,
)
from uavcov.onboard.autopilot import ItemKind
from uavcov.onboard.autopilot import MissionItem as DomainItem
from uavcov.onboard.autopilot.mavlink_items import wire_item
from uavcov.onboard.mission_items import with_leg_speeds
from uavcov.onboard.sim.mavlink_server import LOCATED_COMMANDS, ServerOptions, SimServer
from uavcov.onboard.sim.model import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    IDLE_POWER_FRACTION,
    Faults,
    MissionItem,
    Mode,
    Severity,
    SimConfig,
    Vehicle,
)
from uavcov.onboard.sim.testing import MemoryLink

HOME = (47.397742, 8.545594, 488.0)
REL = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
MISSION_FRAME = 2  # MAV_FRAME_MISSION


def make(**kw: object) -> Vehicle:
    cfg = SimConfig(home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2],
                    gps_noise_m=0.0, ready_after_s=0.0, **kw)  # type: ignore[arg-type]
    return Vehicle(cfg, np.random.default_rng(1))


def speed_item(speed_mps: float, speed_type: float = 1.0) -> MissionItem:
    return MissionItem(seq=0, frame=MISSION_FRAME, command=CMD_DO_CHANGE_SPEED,
                       param1=speed_type, param2=speed_mps, param3=-1.0)


def waypoint(e: float, n: float, alt_m: float, hold_s: float = 0.0) -> MissionItem:
    lat, lon, _ = EnuFrame(*HOME).to_geodetic([[e, n, 0.0]])[0].tolist()
    return MissionItem(seq=0, frame=REL, command=CMD_NAV_WAYPOINT, param1=hold_s,
                       x_lat_deg=lat, y_lon_deg=lon, z_m=alt_m)


def upload(v: Vehicle, items: list[MissionItem]) -> None:
    v.set_mission([MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT), *items])


def start(v: Vehicle) -> None:
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.start_mission() is None


def fly(v: Vehicle, until: object, limit_s: float = 3000.0, dt: float = 0.1,
        sample: list[tuple[float, int, float]] | None = None) -> list[int]:
    """Step until ``until(v)``; the reached seqs. ``sample`` gets (t, current seq, ground
    speed) after each step."""
    reached: list[int] = []
    for _ in range(round(limit_s / dt)):
        v.step(dt)
        reached += [e.seq for e in v.drain_events() if e.kind == "reached"]
        if sample is not None:
            sample.append((v.time_s, v.mission_current, float(np.hypot(*v.vel_h_mps))))
        if callable(until) and until(v):
            return reached
    raise AssertionError(f"not done in {limit_s} simulated s")


def landed(v: Vehicle) -> bool:
    return v.landed and not v.armed and v.time_s > 1.0


# ---- DO_CHANGE_SPEED ------------------------------------------------------------------------


def speeds_mission() -> list[MissionItem]:
    """1 TAKEOFF, 2 4 m/s, 3 WP 300 m east, 4 7 m/s, 5 WP 300 m north of it, 6 RTL."""
    return [MissionItem(seq=0, frame=REL, command=CMD_NAV_TAKEOFF, z_m=20.0), speed_item(4.0),
            waypoint(300.0, 0.0, 20.0), speed_item(7.0), waypoint(300.0, 300.0, 20.0),
            MissionItem(seq=0, frame=REL, command=CMD_NAV_RETURN_TO_LAUNCH)]


def test_each_leg_is_flown_at_the_speed_its_change_set_and_rtl_at_wpnav_speed() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    seen: list[tuple[float, int, float]] = []
    reached = fly(v, landed, sample=seen)
    assert reached == [1, 3, 5, 6]  # the DO items are never reached nor current
    by_seq = {seq: max(s for _, q, s in seen if q == seq) for seq in {q for _, q, _ in seen}}
    assert 2 not in by_seq
    assert 4 not in by_seq
    assert by_seq[3] == pytest.approx(4.0, abs=0.01)
    assert by_seq[5] == pytest.approx(7.0, abs=0.01)
    assert by_seq[6] == pytest.approx(10.0, abs=0.01)  # RTL: RTL_SPEED 0 = WPNAV_SPEED


def test_the_change_applies_once_the_item_before_it_completes() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    fly(v, lambda v: v.mission_current == 3)  # the take-off done: the 4 m/s ran
    assert v.wp_speed_mps == 4.0
    fly(v, lambda v: v.mission_current == 5)  # at the first waypoint: 7 m/s from here
    assert v.wp_speed_mps == 7.0
    assert float(np.hypot(*v.vel_h_mps)) <= 4.0 + 1e-9  # it arrived at the old speed


def test_a_corner_is_passed_no_faster_than_the_next_legs_speed() -> None:
    """Straight on through a waypoint without a hold: full speed, unless the leg after it
    is slower (its CHANGE_SPEED runs at the corner)."""
    def at_corner(slower: bool) -> float:
        v = make(speed_mps=10.0)
        items = [MissionItem(seq=0, frame=REL, command=CMD_NAV_TAKEOFF, z_m=20.0),
                 waypoint(200.0, 0.0, 20.0)]
        if slower:
            items.append(speed_item(3.0))
        upload(v, [*items, waypoint(400.0, 0.0, 20.0),
                   MissionItem(seq=0, frame=REL, command=CMD_NAV_RETURN_TO_LAUNCH)])
        start(v)
        fly(v, lambda v: v.mission_current == 2)
        seen: list[tuple[float, int, float]] = []
        fly(v, lambda v: v.mission_current > 2, sample=seen)
        return seen[-1][2]  # as it reached the waypoint
    assert at_corner(slower=False) == pytest.approx(10.0, abs=0.01)  # not stopped by a DO
    # reached on entering its 2 m acceptance radius, slowing down to 3 m/s at the corner
    assert at_corner(slower=True) <= math.sqrt(3.0 ** 2 + 2.0 * 2.5 * 2.0) + 0.05


def test_a_mode_change_flies_at_wpnav_speed_again() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    fly(v, lambda v: v.mission_current == 3)
    assert v.wp_speed_mps == 4.0
    assert v.set_mode(Mode.BRAKE) is None
    assert v.set_mode(Mode.AUTO) is None  # ArduCopter: AUTO starts at WPNAV_SPEED
    assert v.wp_speed_mps == 10.0
    seen: list[tuple[float, int, float]] = []
    fly(v, lambda v: v.mission_current == 5, sample=seen)
    assert max(s for _, _, s in seen) == pytest.approx(10.0, abs=0.01)


def test_a_change_speed_command_sets_the_speed_and_odd_ones_are_refused() -> None:
    v = make()
    assert v.change_speed(1.0, 5.5) is None
    assert v.wp_speed_mps == 5.5
    assert v.change_speed(0.0, 0.1) is None  # airspeed, as ground speed; at least 0.2
    assert v.wp_speed_mps == 0.2
    refused = v.change_speed(2.0, 1.0)  # a climb speed
    assert refused is not None
    assert refused.result == 3
    refused = v.change_speed(1.0, -1.0)
    assert refused is not None
    assert refused.result == 2
    assert v.wp_speed_mps == 0.2


def test_a_climb_speed_change_in_a_mission_is_ignored() -> None:
    v = make(speed_mps=10.0)
    items = speeds_mission()
    items[1] = speed_item(4.0, speed_type=2.0)
    upload(v, items)
    start(v)
    fly(v, lambda v: v.mission_current == 3)
    assert v.wp_speed_mps == 10.0
    assert math.isclose(v.config.speed_mps, 10.0)


# ---- the battery drained by the energy model: the planner's prediction within 5 % -----------

#: DJI Mavic 2 Pro (docs/energy.md's worked example)
MAVIC2 = {"battery_wh": 59.29, "p_hover_w": 122.7, "p_cruise_w": 114.8, "cruise_mps": 6.94,
          "reserve_fraction": 0.25, "climb_j_per_m": 48.0, "descent_fraction": 0.85}
ALT_M = 30.0  # above RTL_ALT (15 m): the RTL at the end climbs no further, it lands


def sortie_items(path: np.ndarray, stops: np.ndarray, hold_s: float, speed_mps: float,
                 model: EnergyModel) -> list[MissionItem]:
    """The sortie as the agent flies it: TAKEOFF, a WAYPOINT per path vertex after the base
    (the PoIs held ``hold_s``), the last one over the pad, then RTL to land; each leg's
    ground speed from the energy model commanded by :func:`with_leg_speeds`; encoded as
    the MAVLink adapter sends them."""
    geo = EnuFrame(*HOME).to_geodetic(np.c_[path, np.zeros(len(path))])
    items = [DomainItem(ItemKind.TAKEOFF, HOME[0], HOME[1], ALT_M)]
    for k in range(1, len(path)):
        held = bool(stops[k])
        items.append(DomainItem(ItemKind.WAYPOINT, float(geo[k, 0]), float(geo[k, 1]), ALT_M,
                                k if held else None, hold_s=hold_s if held else 0.0))
    g = ground_speeds_mps(np.diff(path, axis=0), speed_mps=speed_mps, model=model)
    items = [*with_leg_speeds(items, g.tolist(), speed_mps), DomainItem(ItemKind.RETURN_TO_LAUNCH)]
    out = [MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT)]  # home
    for it in items:
        w = wire_item(it)
        scale = 1e-7 if w.command in LOCATED_COMMANDS else 1.0
        out.append(MissionItem(seq=len(out), frame=w.frame, command=w.command, param1=w.param1,
                               param2=w.param2, param3=w.param3, param4=w.param4,
                               x_lat_deg=w.x * scale, y_lon_deg=w.y * scale, z_m=w.z))
    return out


def energy_vehicle(model: EnergyModel, speed_mps: float, **kw: object) -> Vehicle:
    return make(speed_mps=speed_mps, wind_en_mps=tuple(wind_enu_mps(model).tolist()),
                energy=model, **kw)


def drained_wh(path: np.ndarray, stops: np.ndarray, hold_s: float, speed_mps: float,
               model: EnergyModel) -> float:
    """Fly the sortie from arming to the disarm after landing: the energy drained (Wh)."""
    v = energy_vehicle(model, speed_mps)
    v.set_mission(sortie_items(path, stops, hold_s, speed_mps, model))
    start(v)
    fly(v, lambda v: not v.armed, dt=0.5)
    assert float(np.hypot(*v.pos_m[:2])) < 2.0  # home
    return v.energy_used_j / 3600.0


def predicted_wh(path: np.ndarray, stops: np.ndarray, hold_s: float, speed_mps: float,
                 model: EnergyModel) -> float:
    return tour_energy_wh(path, stops, speed_mps=speed_mps, model=model, hold_s=hold_s,
                          alt_m=ALT_M)


#: a lawnmower over a 200 m x 160 m field, the base at a corner
LAWNMOWER = np.array([[0.0, 0.0], [40.0, 20.0], [240.0, 20.0], [240.0, 100.0], [40.0, 100.0],
                      [40.0, 180.0], [240.0, 180.0], [0.0, 0.0]])


@pytest.mark.parametrize(("wind_mps", "from_deg", "speed_mps", "hold_s"), [
    (0.0, 0.0, 6.94, 0.0),     # still air
    (0.0, 0.0, 6.94, 3.0),     # ... with a camera's hold at each PoI
    (4.0, 0.0, 6.94, 0.0),     # from the north
    (4.0, 0.0, 6.94, 3.0),
    (5.0, 135.0, 6.94, 3.0),   # from the south-east
    (5.5, 270.0, 6.94, 0.0),   # from the west, near the airspeed
    (3.0, 200.0, 5.5, 3.0),    # slower than the cruise at which p_cruise_w was measured
])
def test_the_drain_agrees_with_the_planners_prediction_within_5_percent(
        wind_mps: float, from_deg: float, speed_mps: float, hold_s: float) -> None:
    model = EnergyModel(**MAVIC2, wind_mps=wind_mps, wind_from_deg=from_deg)
    stops = np.r_[False, np.full(len(LAWNMOWER) - 2, hold_s > 0), False]
    ratio = drained_wh(LAWNMOWER, stops, hold_s, speed_mps, model) / \
        predicted_wh(LAWNMOWER, stops, hold_s, speed_mps, model)
    assert ratio == pytest.approx(1.0, abs=0.05)
    assert ratio == pytest.approx(1.0, abs=0.01)  # measured: 0.994 to 0.998


@settings(max_examples=3, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2 ** 31), wind_mps=st.floats(0.0, 5.0),
       from_deg=st.floats(0.0, 360.0), hold_s=st.sampled_from([0.0, 2.0]))
def test_random_sorties_in_any_wind_drain_what_the_planner_predicts(
        seed: int, wind_mps: float, from_deg: float, hold_s: float) -> None:
    """Three to six PoIs within 250 m of the base, flown in angular order (no crossing)."""
    rng = np.random.default_rng(seed)
    pois = rng.uniform(-250.0, 250.0, (int(rng.integers(3, 7)), 2))
    pois = pois[np.argsort(np.arctan2(pois[:, 1], pois[:, 0]))]
    path = np.vstack([[0.0, 0.0], pois, [0.0, 0.0]])
    stops = np.r_[False, np.full(len(pois), hold_s > 0), False]
    model = EnergyModel(**MAVIC2, wind_mps=wind_mps, wind_from_deg=from_deg)
    ratio = drained_wh(path, stops, hold_s, 6.94, model) / \
        predicted_wh(path, stops, hold_s, 6.94, model)
    assert ratio == pytest.approx(1.0, abs=0.05)


def test_a_way_home_flown_by_rtl_ignores_its_leg_speed_and_misses_the_prediction() -> None:
    """Why the sortie ends over the pad before its RTL: ArduCopter's RTL flies at
    RTL_SPEED / WPNAV_SPEED, so in wind the way home is not the model's."""
    path = np.array([[0.0, 0.0], [400.0, 0.0], [0.0, 0.0]])
    stops = np.array([False, True, False])
    ratios = []
    for from_deg in (90.0, 270.0):  # the way home downwind, then into the wind
        model = EnergyModel(**MAVIC2, wind_mps=5.0, wind_from_deg=from_deg)
        items = sortie_items(path, stops, 3.0, 6.94, model)
        assert [it.command for it in items[-3:]] == [CMD_DO_CHANGE_SPEED, CMD_NAV_WAYPOINT,
                                                      CMD_NAV_RETURN_TO_LAUNCH]
        v = energy_vehicle(model, 6.94)
        v.set_mission([*items[:-2], items[-1]])  # straight home by RTL after the PoI
        start(v)
        fly(v, lambda v: not v.armed, dt=0.5)
        ratios.append(v.energy_used_j / 3600.0 / predicted_wh(path, stops, 3.0, 6.94, model))
    assert ratios[0] > 1.05
    assert ratios[1] < 0.95


# ---- the energy model's parts, step by step ------------------------------------------------


def still_model(**kw: float) -> EnergyModel:
    return EnergyModel(**{**MAVIC2, **kw})


def test_a_climb_costs_its_metres_and_idling_armed_a_tenth_of_the_hover() -> None:
    v = energy_vehicle(still_model(), 10.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    v.step(2.0)  # armed on the ground: the motors idle
    assert v.energy_used_j == pytest.approx(2.0 * IDLE_POWER_FRACTION * 122.7)
    assert v.power_w == pytest.approx(IDLE_POWER_FRACTION * 122.7)
    before = v.energy_used_j
    assert v.takeoff(20.0) is None
    fly(v, lambda v: v.pos_m[2] >= 20.0 - 1e-9)
    assert v.energy_used_j - before == pytest.approx(20.0 * 48.0)


def test_hovering_in_wind_draws_the_power_of_the_winds_airspeed() -> None:
    model = still_model(wind_mps=5.0, wind_from_deg=0.0)  # blowing south
    v = energy_vehicle(model, 10.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.takeoff(20.0) is None
    fly(v, lambda v: v.pos_m[2] >= 20.0 - 1e-9)
    before = v.energy_used_j
    v.step(10.0)
    assert v.energy_used_j - before == pytest.approx(10.0 * model.power_w(5.0), rel=1e-3)


def test_a_landing_costs_the_descent_fraction_of_its_metres_and_disarmed_nothing() -> None:
    v = energy_vehicle(still_model(), 10.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.takeoff(20.0) is None
    fly(v, lambda v: v.pos_m[2] >= 20.0 - 1e-9)
    before = v.energy_used_j
    assert v.set_mode(Mode.LAND) is None
    fly(v, lambda v: not v.armed)
    assert v.energy_used_j - before == pytest.approx(0.85 * 48.0 * 20.0, rel=1e-6)
    before = v.energy_used_j
    v.step(60.0)
    assert v.energy_used_j == before
    assert v.battery_pct == pytest.approx(100.0 * (1.0 - before / (59.29 * 3600.0)))


def test_the_low_battery_fault_leaves_a_tenth_of_the_energy_model_battery() -> None:
    v = energy_vehicle(still_model(), 10.0, faults=Faults(low_battery_at_s=3.0))
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.takeoff(20.0) is None
    v.step(5.0)
    texts = [e.text for e in v.drain_events() if e.kind == "text"]
    assert any(t.startswith("Battery 1 is low") for t in texts)
    assert v.battery_pct < 10.0  # 10 % at 3 s, then the climb drains on
    assert v.energy_used_j >= 0.9 * 59.29 * 3600.0


def test_without_the_energy_model_the_flat_drain_is_as_before() -> None:
    v = make(battery_s=100.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    v.step(5.0)  # armed on the ground: a tenth of the flying rate
    assert v.battery_frac == pytest.approx(1.0 - 0.1 * 5.0 / 100.0)
    assert v.takeoff(20.0) is None
    v.step(10.0)
    assert v.battery_frac == pytest.approx(1.0 - 0.005 - 10.0 / 100.0)
    assert v.energy_used_j == 0.0


# ---- BATTERY_STATUS --------------------------------------------------------------------------


def battery_messages(v: Vehicle, seconds: float) -> list[Any]:
    clock = [0.0]
    link = MemoryLink()
    server = SimServer(v, link, ServerOptions(), clock=lambda: clock[0])
    server.start_clock()
    for k in range(round(seconds * 10) + 1):
        clock[0] = 0.1 * k
        server.tick()
    return [m for d in link.datagrams for m in _messages(d)
            if m.get_type() in ("BATTERY_STATUS", "SYS_STATUS")]


def test_battery_status_goes_out_at_1_hz_with_the_energy_used() -> None:
    v = energy_vehicle(still_model(), 10.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.takeoff(20.0) is None
    msgs = battery_messages(v, 4.0)
    status = [m for m in msgs if m.get_type() == "BATTERY_STATUS"]
    assert len(status) == 5  # at 0, 1, .. 4 s
    last = status[-1]
    assert last.energy_consumed == round(v.energy_used_j / 100.0)  # hJ
    assert last.energy_consumed == round(4.0 * 2.5 * 48.0 / 100.0)  # 4 s climbing at 2.5 m/s
    assert last.current_consumed == round(v.energy_used_j / 14.8 / 3.6)  # mAh
    assert last.battery_remaining == round(v.battery_pct)
    assert last.voltages[0] == int(v.battery_voltage_v * 1000)
    assert last.current_battery == round(2.5 * 48.0 / v.battery_voltage_v * 100.0)  # cA
    sys_status = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert sys_status.battery_remaining == round(v.battery_pct)
    assert sys_status.current_battery == last.current_battery


def test_without_the_energy_model_battery_status_says_the_energy_is_unknown() -> None:
    status = [m for m in battery_messages(make(), 1.0) if m.get_type() == "BATTERY_STATUS"]
    assert [(m.energy_consumed, m.current_consumed, m.battery_remaining) for m in status] == \
        [(-1, -1, 100)] * 2


# ---- the battery swap (--swap-after-s) -----------------------------------------------------


def flown_and_landed(v: Vehicle) -> None:
    """A short GUIDED hop, then LAND: disarmed on the ground with some battery used."""
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.takeoff(10.0) is None
    fly(v, lambda v: v.pos_m[2] >= 10.0 - 1e-9)
    assert v.set_mode(Mode.LAND) is None
    fly(v, lambda v: not v.armed)


@pytest.mark.parametrize("energy", [True, False])
def test_the_battery_is_full_again_swap_after_s_after_landing_and_disarming(
        energy: bool) -> None:
    v = energy_vehicle(still_model(), 10.0, swap_after_s=30.0) if energy \
        else make(swap_after_s=30.0, battery_s=100.0)
    flown_and_landed(v)
    used = v.battery_pct
    assert used < 100.0
    said: list[str] = []
    for _ in range(29):
        v.step(1.0)
        said += [e.text for e in v.drain_events() if e.kind == "text"]
    assert v.battery_pct == used  # not yet
    v.step(1.0)
    events = v.drain_events()
    assert [(e.text, e.severity) for e in events if e.kind == "text"] == [
        ("Battery swapped (simulated)", Severity.INFO)]
    assert v.battery_pct == 100.0
    assert v.energy_used_j == 0.0
    assert v.swaps == 1
    v.step(100.0)  # once per landing
    assert v.swaps == 1
    assert said == []


def test_no_swap_while_armed_and_the_wait_starts_again_at_the_next_disarm() -> None:
    v = energy_vehicle(still_model(), 10.0, swap_after_s=5.0)
    flown_and_landed(v)
    v.step(3.0)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None  # armed on the ground: it auto-disarms after 10 s
    v.step(9.0)
    assert v.armed
    assert v.swaps == 0
    v.step(1.5)
    assert not v.armed
    v.step(4.5)
    assert v.swaps == 0  # 5 s from the auto-disarm, not from the landing
    v.step(1.0)
    assert v.swaps == 1
    assert v.battery_pct == 100.0


def test_by_default_the_battery_is_never_swapped() -> None:
    v = energy_vehicle(still_model(), 10.0)
    flown_and_landed(v)
    v.step(3600.0)
    assert v.swaps == 0
    assert v.battery_pct < 100.0


# ---- uav-sim's flags -----------------------------------------------------------------------


@pytest.mark.parametrize(("flags", "words"), [
    (["--swap-after-s=-5"], "swap_after_s: -5.0 must not be negative (--swap-after-s"),
    (["--battery-wh=60", "--p-hover-w=120"],
     "p_cruise_w: the energy model also needs --p-cruise-w, --cruise-mps"),
    (["--battery-wh=60", "--p-hover-w=120", "--p-cruise-w=110", "--cruise-mps=0"],
     "cruise_mps: 0.0 must be positive"),
    (["--battery-wh=60", "--p-hover-w=120", "--p-cruise-w=110", "--cruise-mps=7",
      "--descent-fraction=1.5"], "descent_fraction: 1.5 is not a fraction 0..1"),
    (["--climb-j-per-m=-1", "--battery-wh=60", "--p-hover-w=120", "--p-cruise-w=110",
      "--cruise-mps=7"], "climb_j_per_m: -1.0 must not be negative"),
])
def test_uav_sim_refuses_a_bad_battery_setting_naming_it(
        flags: list[str], words: str, capsys: pytest.CaptureFixture[str]) -> None:
    from uavcov.onboard.sim.cli import main

    assert main(["--listen", "udp:127.0.0.1:0", *flags]) == 2
    err = capsys.readouterr().err
    assert words in err
    assert err.count("\n") == 1  # one line


def test_uav_sim_builds_the_energy_model_from_flags_or_its_config_file(
        tmp_path: Path) -> None:
    from uavcov.onboard.sim.cli import _parser, _settings, build

    toml = tmp_path / "sim.toml"
    toml.write_text("battery_wh = 59.29\np-hover-w = 122.7\np_cruise_w = 114.8\n"
                    "cruise_mps = 6.94\nclimb_j_per_m = 48\nswap_after_s = 120\n",
                    encoding="utf-8")
    args = _parser().parse_args(["--listen", "udp:127.0.0.1:0", "--config", str(toml),
                                 "--descent-fraction=0.85", "--wind=3,-1"])
    vehicle, server = build(*_settings(args))
    server.link.close()
    c = vehicle.config
    assert c.energy == EnergyModel(battery_wh=59.29, p_hover_w=122.7, p_cruise_w=114.8,
                                   cruise_mps=6.94, reserve_fraction=0.0, climb_j_per_m=48.0,
                                   descent_fraction=0.85)
    assert c.swap_after_s == 120.0
    assert c.wind_en_mps == (3.0, -1.0)
    vehicle, server = build(*_settings(_parser().parse_args(["--listen", "udp:127.0.0.1:0"])))
    server.link.close()
    assert (vehicle.config.energy, vehicle.config.swap_after_s) == (None, None)
