"""What a booting vehicle shows (onboard/autopilot/readiness.py): when a mission may be
uploaded, when the vehicle could arm, and what a timeout names as still missing."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.onboard.autopilot import readiness
from uavcov.onboard.autopilot.readiness import (
    Readiness,
    capacity_from_text,
    no_space_verdict,
)

ARDUPILOT, PX4 = 3, 12
BOOT, STANDBY = 1, 3
PREARM = 1 << 28
EKF_GOOD = 0x033F  # attitude, velocities, positions, predictions; not constant-position
SENSORS = 0x0020_002F | PREARM  # gyro, accel, mag, baro, GPS ... and the prearm bit


def ardupilot_ready() -> Readiness:
    r = Readiness()
    r.heartbeat(ARDUPILOT, STANDBY)
    r.sys_status(SENSORS, SENSORS)
    r.gps(3)
    r.ekf(EKF_GOOD)
    return r


def test_its_mavlink_numbers_are_pymavlinks() -> None:
    assert readiness.MAV_AUTOPILOT_ARDUPILOTMEGA == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert readiness.MAV_AUTOPILOT_PX4 == mavlink.MAV_AUTOPILOT_PX4
    assert readiness.MAV_SYS_STATUS_PREARM_CHECK == mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert readiness.GPS_FIX_TYPE_3D_FIX == mavlink.GPS_FIX_TYPE_3D_FIX
    assert readiness.EKF_NEEDED == (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ
                                    | mavlink.EKF_POS_HORIZ_ABS)
    assert readiness.EKF_CONST_POS_MODE == mavlink.EKF_CONST_POS_MODE
    for value, name in readiness.BOOTING_STATES.items():
        assert getattr(mavlink, name) == value


def test_nothing_seen_yet_is_not_ready_and_says_what_it_waits_for() -> None:
    r = Readiness()
    assert r.missing_for_upload() == []  # no HEARTBEAT state yet: nothing says "booting"
    assert r.missing_to_arm() == ["GPS 3D fix (no GPS_RAW_INT)",
                                  "prearm checks (no SYS_STATUS prearm report)"]


def test_an_ardupilot_vehicle_with_fix_ekf_and_prearm_is_ready() -> None:
    r = ardupilot_ready()
    assert r.missing_for_upload() == []
    assert r.missing_to_arm() == []


@pytest.mark.parametrize(("state", "name"), [(0, "MAV_STATE_UNINIT"), (1, "MAV_STATE_BOOT"),
                                             (2, "MAV_STATE_CALIBRATING")])
def test_a_booting_heartbeat_holds_the_upload_and_the_arming(state: int, name: str) -> None:
    r = ardupilot_ready()
    r.heartbeat(ARDUPILOT, state)
    expected = f"the vehicle to boot (HEARTBEAT {name})"
    assert r.missing_for_upload() == [expected]
    assert r.missing_to_arm() == [expected]


def test_an_armed_or_critical_heartbeat_is_not_booting() -> None:
    r = ardupilot_ready()
    for state in (mavlink.MAV_STATE_ACTIVE, mavlink.MAV_STATE_CRITICAL):
        r.heartbeat(ARDUPILOT, state)
        assert r.booting() == []


def test_only_0_items_holds_uploads_until_one_is_accepted() -> None:
    r = ardupilot_ready()
    r.mission_storage(empty=True)
    assert r.missing_for_upload() == [
        "mission storage (the vehicle said 'Only 0 items are supported')"]
    r.mission_storage(empty=False)
    assert r.missing_for_upload() == []


def test_ardupilot_lists_each_missing_piece_with_its_value() -> None:
    r = ardupilot_ready()
    r.gps(1)
    r.ekf(mavlink.EKF_ATTITUDE | mavlink.EKF_CONST_POS_MODE)
    r.sys_status(SENSORS, SENSORS & ~PREARM)
    assert r.missing_to_arm() == ["GPS 3D fix (fix_type 1)", "EKF (flags 0x0081)",
                                  "prearm checks (SYS_STATUS prearm bit not healthy)"]


def test_ardupilot_without_an_ekf_report_is_not_ready() -> None:
    r = Readiness()
    r.heartbeat(ARDUPILOT, STANDBY)
    r.sys_status(SENSORS, SENSORS)
    r.gps(3)
    assert r.missing_to_arm() == ["EKF (no EKF_STATUS_REPORT)"]


def test_a_good_ekf_in_constant_position_mode_is_not_ready() -> None:
    r = ardupilot_ready()
    r.ekf(EKF_GOOD | mavlink.EKF_CONST_POS_MODE)
    assert r.missing_to_arm() == [f"EKF (flags 0x{EKF_GOOD | 0x80:04x})"]


def test_ardupilot_with_arming_checks_off_reports_no_prearm_bit_and_needs_none() -> None:
    r = ardupilot_ready()
    r.sys_status(SENSORS & ~PREARM, SENSORS & ~PREARM)  # ARMING_CHECK = 0
    assert r.prearm_ok is None
    assert r.missing_to_arm() == []


def px4(health: int) -> Readiness:
    """PX4 (SIH): no EKF_STATUS_REPORT; the prearm bit only ever in ``_health``."""
    r = Readiness()
    r.heartbeat(PX4, STANDBY)
    r.gps(3)
    r.sys_status(SENSORS & ~PREARM, health)
    return r


def test_px4_with_the_prearm_bit_only_in_health_is_ready() -> None:
    assert px4(SENSORS).missing_to_arm() == []


def test_px4_without_the_prearm_bit_in_health_is_not_ready() -> None:
    r = px4(SENSORS & ~PREARM)
    assert r.prearm_ok is False
    assert r.missing_to_arm() == ["prearm checks (SYS_STATUS prearm bit not healthy)"]


def test_the_prearm_bit_counts_in_health_before_the_heartbeat_names_px4() -> None:
    r = Readiness()
    r.sys_status(0, PREARM)
    assert r.prearm_ok is True


def test_the_message_names_the_wait_what_is_missing_and_the_last_warning() -> None:
    r = ardupilot_ready()
    r.gps(1)
    r.ekf(0)
    r.text(mavlink.MAV_SEVERITY_CRITICAL, "PreArm: Need 3D Fix")
    r.text(mavlink.MAV_SEVERITY_INFO, "EKF3 IMU0 initialised")  # boot chatter: not kept
    assert r.not_ready(60.0, r.missing_to_arm()) == (
        "vehicle not ready after 60 s: waiting for GPS 3D fix (fix_type 1), EKF (flags "
        "0x0000); last STATUSTEXT 'PreArm: Need 3D Fix'")


def test_without_a_warning_the_message_quotes_no_text() -> None:
    r = Readiness()
    r.heartbeat(ARDUPILOT, BOOT)
    r.text(mavlink.MAV_SEVERITY_INFO, "Initialising ArduPilot")
    assert r.not_ready(3.0, r.missing_for_upload()) == (
        "vehicle not ready after 3 s: waiting for the vehicle to boot (HEARTBEAT "
        "MAV_STATE_BOOT)")


@pytest.mark.parametrize(("text", "capacity"), [
    ("Only 0 items are supported", 0), ("Only 700 items are supported", 700),
    ("Mission upload timeout", None), ("", None)])
def test_the_capacity_is_read_from_ardupilots_text(text: str, capacity: int | None) -> None:
    assert capacity_from_text(text) == capacity


def test_no_space_with_0_items_is_not_ready_yet_and_a_real_one_gives_both_numbers() -> None:
    assert no_space_verdict(812, 0) is None
    assert no_space_verdict(812, 700) == "the mission has 812 items, the vehicle holds 700"
    assert no_space_verdict(812, None) == "the mission has 812 items, more than the vehicle holds"


def test_px4_is_never_waited_for_an_ekf_report_and_its_denial_is_the_last_warning() -> None:
    r = px4(SENSORS & ~PREARM)
    r.text(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
    missing = r.missing_to_arm()
    assert not any("EKF" in m for m in missing)
    assert r.not_ready(5.0, missing) == (
        "vehicle not ready after 5 s: waiting for prearm checks (SYS_STATUS prearm bit not "
        "healthy); last STATUSTEXT 'Arming denied: Resolve system health failures first'")
