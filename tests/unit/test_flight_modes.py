"""The flight core reads what a mode does, not its name: the same flights with ArduCopter's
mode names and with PX4's (MAIN.SUB), and the name the vehicle uses in what it says."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from test_flight_core import GROUND_STEPS, hold_mission, plan_doc, sample

from uavcov.onboard.autopilot import (
    FENCE_NOT_ENFORCED,
    FlightMode,
    ItemReached,
    StatusText,
    flight_mode,
)
from uavcov.onboard.flight import Action, FlightCore, mission_from_plan


@dataclass(frozen=True)
class Names:
    """One autopilot's names of the modes a flight meets."""

    mission: str
    takeoff: str
    hold: str
    home: str
    pilot: str  # a mode someone else chose


ARDUCOPTER = Names("AUTO", "GUIDED", "BRAKE", "RTL", "LOITER")
PX4 = Names("AUTO.MISSION", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.RTL", "POSCTL")
BOTH = pytest.mark.parametrize("names", [ARDUCOPTER, PX4], ids=["arducopter", "px4"])


def flying(names: Names, hold: bool = False) -> FlightCore:
    """Uploaded, armed, climbed (in the take-off mode) and flying the mission at 10 s."""
    core = FlightCore(hold_mission() if hold else mission_from_plan(plan_doc(), 1, "p.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        assert core.next_action() is action
        core.succeeded(action, 0.0)
    core.observe([sample(5.0, mode=names.takeoff)], 5.0)
    assert core.next_action() is Action.START_MISSION
    core.succeeded(Action.START_MISSION, 10.0)
    core.observe([sample(10.0, mode=names.mission)], 10.0)
    return core


@pytest.mark.parametrize(("name", "role"), [
    ("AUTO", FlightMode.MISSION), ("AUTO.MISSION", FlightMode.MISSION),
    ("GUIDED", FlightMode.TAKEOFF), ("AUTO.TAKEOFF", FlightMode.TAKEOFF),
    ("BRAKE", FlightMode.HOLD), ("AUTO.LOITER", FlightMode.HOLD),
    ("RTL", FlightMode.RETURN), ("SMART_RTL", FlightMode.RETURN), ("AUTO.RTL", FlightMode.RETURN),
    ("LAND", FlightMode.LAND), ("AUTO.LAND", FlightMode.LAND),
    ("LOITER", FlightMode.OTHER), ("POSCTL", FlightMode.OTHER), ("MODE_99", FlightMode.OTHER),
])
def test_each_mode_name_has_its_role(name: str, role: FlightMode) -> None:
    assert flight_mode(name) is role


@BOTH
def test_a_pilot_s_mode_in_flight_is_a_fault_naming_both_modes(names: Names) -> None:
    core = flying(names)
    core.observe([ItemReached(1)], 11.0)
    lines = core.observe([sample(20.0, mode=names.pilot)], 20.0)
    assert lines[0].startswith(f"fault: mode: the vehicle left {names.mission} for "
                               f"{names.pilot}")
    assert core.next_action() is Action.RETURN_TO_LAUNCH


@BOTH
def test_the_vehicle_going_home_by_itself_is_not_commanded_home(names: Names) -> None:
    core = flying(names)
    lines = core.observe([sample(20.0, mode=names.home)], 20.0)
    assert lines[0].endswith("the vehicle is going home by itself")
    assert core.next_action() is Action.POLL


@BOTH
def test_pause_and_resume_speak_the_vehicle_s_names(names: Names) -> None:
    core = flying(names)
    core.observe([ItemReached(1)], 11.0)
    answer = core.command("pause", 20.0)
    assert answer.message == f"pausing: {names.hold}, holding position until resumed"
    assert core.next_action() is Action.PAUSE
    core.succeeded(Action.PAUSE, 20.0)
    for t in (21.0, 500.0):  # holding for long: no stall, no leg timeout
        assert core.observe([sample(t, mode=names.hold)], t) == []
    # someone switched it back to the mission: resumed
    assert core.observe([sample(510.0, mode=names.mission)], 510.0) == [
        f"resumed: the vehicle is back in {names.mission}"]
    assert not core.paused


@BOTH
def test_a_mission_finished_at_the_hold_point_holds_in_either_mode(names: Names) -> None:
    core = flying(names, hold=True)
    core.observe([ItemReached(1), ItemReached(2), ItemReached(3)], 12.0)  # take-off, 2 PoIs
    # PX4 switches to AUTO.LOITER ("Mission finished, loitering") as it reaches the hold
    # point, maybe before its MISSION_ITEM_REACHED is read: not a mode change
    assert core.observe([sample(13.0, mode=names.hold)], 13.0) == []
    lines = core.observe([ItemReached(4), sample(14.0, mode=names.hold)], 14.0)
    assert core.holding, lines
    assert core.observe([sample(20.0, mode=names.hold)], 20.0) == []
    assert core.grant_landing(25.0) == ["landing clearance received; RTL"]
    assert core.next_action() is Action.RETURN_TO_LAUNCH


@BOTH
def test_a_restarted_agent_finds_the_vehicle_holding_and_keeps_it_paused(names: Names) -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    lines = core.resume_in_flight(3, names.hold, 0.0)
    assert lines[-1] == f"paused: the vehicle is in {names.hold}; holding position until resumed"
    assert core.paused
    assert core.command("resume", 1.0).message == (f"resuming: {names.mission} from the "
                                                    "current mission item")


def test_a_restarted_agent_finds_a_px4_pilot_mode_and_names_px4_s_modes() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    lines = core.resume_in_flight(3, "POSCTL", 0.0)
    assert any("armed in mode POSCTL, neither AUTO.MISSION" in ln and
               "switch it to AUTO.MISSION" in ln for ln in lines), lines


def test_a_fence_the_vehicle_will_not_enforce_is_a_warning_line_and_the_flight_goes_on() -> None:
    core = flying(PX4)
    text = f"{FENCE_NOT_ENFORCED}: PX4's GF_ACTION is 1 (warning only)"
    assert core.observe([StatusText(4, text)], 11.0) == [f"warning: {text}"]
    assert core.outcome is None
    assert core.next_action() is Action.POLL
