"""Exports with a camera: the .plan and .waypoints carry the photo at each PoI as the agent
flies it (the mount pitched down after TAKEOFF, a hold and yaw on each PoI waypoint and a
DO_DIGICAM_CONTROL after it, none after a detour point); the .waypoints loads through
pymavlink's mavwp, the .plan reads back equal."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.common.flight_plan import CameraSettings, FlightPlan, Waypoint
from uavcov.ground import exports
from uavcov.ground.exports import read_qgc_plan, write_qgc_plan, write_waypoints

CAMERA = CameraSettings(hold_s=2.5, yaw_deg=0.0, pitch_deg=-90.0)
PLAN = FlightPlan(
    uav_id=3, home_lat_deg=-42.88, home_lon_deg=147.33, home_alt_m=12.0, takeoff_alt_m=35.0,
    cruise_speed_mps=8.0,
    waypoints=(Waypoint(-42.879, 147.331, 35.0, 7), Waypoint(-42.8785, 147.332, 35.0, None),
               Waypoint(-42.878, 147.331, 35.0, 4)),
    camera=CAMERA)
#: (command, param1, param4, param5) of each item after home
EXPECTED = [(mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, -42.88),
            (mavlink.MAV_CMD_DO_MOUNT_CONTROL, -90.0, 0.0, 0.0),
            (mavlink.MAV_CMD_NAV_WAYPOINT, 2.5, 0.0, -42.879),
            (mavlink.MAV_CMD_DO_DIGICAM_CONTROL, 0.0, 0.0, 1.0),
            (mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, -42.8785),
            (mavlink.MAV_CMD_NAV_WAYPOINT, 2.5, 0.0, -42.878),
            (mavlink.MAV_CMD_DO_DIGICAM_CONTROL, 0.0, 0.0, 1.0),
            (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0)]


def test_the_command_and_frame_numbers_are_mavlinks() -> None:
    assert exports.CMD_DO_DIGICAM_CONTROL == mavlink.MAV_CMD_DO_DIGICAM_CONTROL
    assert exports.CMD_DO_MOUNT_CONTROL == mavlink.MAV_CMD_DO_MOUNT_CONTROL
    assert exports.FRAME_MISSION == mavlink.MAV_FRAME_MISSION
    assert exports.MOUNT_MODE_MAVLINK_TARGETING == mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING


def test_the_waypoints_file_loads_through_mavwp_with_the_camera_items(tmp_path: Path) -> None:
    path = write_waypoints(PLAN, tmp_path / "uav-3.waypoints")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == 1 + len(EXPECTED)
    items = [loader.wp(k) for k in range(1, loader.count())]
    got = [(w.command, w.param1, w.param4, w.x) for w in items]
    assert got == [(c, pytest.approx(p1), pytest.approx(p4), pytest.approx(x))
                   for c, p1, p4, x in EXPECTED]
    do_items = [w for w in items if w.command in (mavlink.MAV_CMD_DO_MOUNT_CONTROL,
                                                  mavlink.MAV_CMD_DO_DIGICAM_CONTROL)]
    assert {w.frame for w in do_items} == {mavlink.MAV_FRAME_MISSION}
    assert items[1].z == mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING


def test_the_plan_file_carries_the_camera_items_and_reads_back_equal(tmp_path: Path) -> None:
    path = write_qgc_plan(PLAN, tmp_path / "uav-3.plan")
    doc = json.loads(path.read_text(encoding="utf-8"))
    items = doc["mission"]["items"]
    got = [(it["command"], it["params"][0], it["params"][3], it["params"][4]) for it in items]
    assert got == EXPECTED
    assert [it["doJumpId"] for it in items] == list(range(1, len(EXPECTED) + 1))
    assert all("Altitude" not in it for it in items
               if it["command"] in (exports.CMD_DO_DIGICAM_CONTROL, exports.CMD_DO_MOUNT_CONTROL))
    assert read_qgc_plan(path) == PLAN


def test_a_plan_without_a_camera_has_no_camera_item(tmp_path: Path) -> None:
    plain = dataclasses.replace(PLAN, camera=None)
    path = write_waypoints(plain, tmp_path / "plain.waypoints")
    commands = [line.split("\t")[3] for line in path.read_text().splitlines()[1:]]
    assert commands == ["16", "22", "16", "16", "16", "20"]
    assert read_qgc_plan(write_qgc_plan(plain, tmp_path / "plain.plan")) == plain


def test_a_shot_missing_after_a_poi_is_a_plan_file_error(tmp_path: Path) -> None:
    path = write_qgc_plan(PLAN, tmp_path / "uav-3.plan")
    doc = json.loads(path.read_text(encoding="utf-8"))
    del doc["mission"]["items"][6]  # the shot after PoI 4
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(exports.PlanFileError, match="DO_DIGICAM_CONTROL after each PoI"):
        read_qgc_plan(path)
