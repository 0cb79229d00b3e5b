"""The PX4 dialect of the MAVLink adapter (onboard/autopilot/px4.py): PX4's mode numbers
and names, the port's mission numbering on PX4's wire, the TAKEOFF and RTL items PX4
accepts, the dialect chosen from the HEARTBEAT, and the GF_ACTION warning; each step's
commands checked against a recording link (and ArduPilot's, which must not change), and the
adapter against a wire-level PX4 on loopback UDP."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.onboard.autopilot import base
from uavcov.onboard.autopilot.ardupilot import ArduPilot
from uavcov.onboard.autopilot.base import (
    AutopilotError,
    ItemKind,
    MissionItem,
    StatusText,
    VehicleEvent,
    VehicleStatus,
)
from uavcov.onboard.autopilot.dialect import port_seq, wire_seq
from uavcov.onboard.autopilot.mavlink import dialect_for
from uavcov.onboard.autopilot.mavlink_items import capture, wire_item
from uavcov.onboard.autopilot.px4 import (
    PX4,
    fence_warning,
    mode_name,
    mode_numbers,
    pack_mode,
    param_int,
    px4_wire_item,
    unpack_mode,
)

HOME = (47.3977, 8.5456)
HERE = (47.3979, 8.5459)
MISSION = (
    MissionItem(ItemKind.TAKEOFF, *HOME, alt_m=20.0),
    MissionItem(ItemKind.WAYPOINT, 47.3990, 8.5460, 20.0, poi_id=1),
    MissionItem(ItemKind.CAMERA_TRIGGER),
    MissionItem(ItemKind.RETURN_TO_LAUNCH),
)

#: (main, sub) -> PX4's name (px4_custom_mode.h)
NAMES = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (3, 1): "POSCTL.ORBIT",
    (5, 0): "ACRO", (6, 0): "OFFBOARD", (7, 0): "STABILIZED",
    (4, 1): "AUTO.READY", (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND",
    (4, 9): "AUTO.PRECLAND",
}


# ------------------------------------------------------------------------------- modes


def test_custom_mode_packs_main_in_bits_16_to_23_and_sub_in_24_to_31() -> None:
    assert pack_mode(4, 4) == 0x0404_0000
    assert pack_mode(3, 0) == 0x0003_0000
    assert unpack_mode(0x0305_0000) == (5, 3)
    assert unpack_mode(0x0604_ABCD) == (4, 6)  # the low 16 bits are reserved


@pytest.mark.parametrize(("numbers", "name"), sorted(NAMES.items()))
def test_each_px4_mode_is_named_as_px4_names_it_and_back(numbers: tuple[int, int],
                                                         name: str) -> None:
    assert mode_name(pack_mode(*numbers)) == name
    assert mode_numbers(name) == numbers


@pytest.mark.parametrize(("numbers", "name"), [((9, 0), "MODE_9.0"), ((4, 0), "MODE_4.0"),
                                               ((4, 42), "MODE_4.42"), ((2, 1), "MODE_2.1")])
def test_an_unknown_mode_is_named_by_its_numbers(numbers: tuple[int, int], name: str) -> None:
    assert mode_name(pack_mode(*numbers)) == name


@pytest.mark.parametrize("name", ["BRAKE", "AUTO", "AUTO.BRAKE", "POSCTL.MISSION", ""])
def test_a_mode_px4_has_not_cannot_be_set(name: str) -> None:
    with pytest.raises(KeyError):
        mode_numbers(name)


def test_the_port_steps_select_modes_whose_role_is_theirs() -> None:
    flight_mode = getattr(base, "flight_mode", None)
    if flight_mode is None:
        pytest.skip("base.flight_mode not there yet")
    px4, ardupilot = PX4(), ArduPilot(HOME)
    for dialect in (px4, ardupilot):
        assert flight_mode(dialect.mission_mode) is base.FlightMode.MISSION
        assert flight_mode(dialect.hold_mode) is base.FlightMode.HOLD
        assert flight_mode(dialect.return_modes[0]) is base.FlightMode.RETURN
        assert flight_mode(dialect.return_modes[1]) is base.FlightMode.LAND


# ------------------------------------------------------------------ choosing the dialect


@pytest.mark.parametrize(("autopilot", "name"), [
    (mavlink.MAV_AUTOPILOT_PX4, "PX4"), (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "ArduPilot"),
    (mavlink.MAV_AUTOPILOT_GENERIC, "ArduPilot")])
def test_the_dialect_is_chosen_from_the_heartbeats_autopilot(autopilot: int,
                                                             name: str) -> None:
    assert dialect_for(autopilot, HOME).name == name


# ------------------------------------------------------------------ mission numbering


def test_px4_counts_the_ports_items_from_wire_seq_0_and_ardupilot_from_1() -> None:
    px4, ardupilot = PX4(), ArduPilot(HOME)
    assert [wire_seq(px4, k) for k in (1, 2, 5)] == [0, 1, 4]
    assert [port_seq(px4, k) for k in (0, 1, 4)] == [1, 2, 5]
    assert [wire_seq(ardupilot, k) for k in (1, 2, 5)] == [1, 2, 5]
    assert [port_seq(ardupilot, k) for k in (0, 1, 5)] == [0, 1, 5]


def test_px4s_mission_has_no_home_item_and_ardupilots_a_placeholder_at_seq_0() -> None:
    px4 = PX4().mission_wire(MISSION, HERE)
    assert len(px4) == len(MISSION)
    assert [w.command for w in px4] == [mavlink.MAV_CMD_NAV_TAKEOFF,
                                        mavlink.MAV_CMD_NAV_WAYPOINT,
                                        mavlink.MAV_CMD_DO_DIGICAM_CONTROL,
                                        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    ardupilot = ArduPilot(HOME).mission_wire(MISSION, HERE)
    assert len(ardupilot) == len(MISSION) + 1
    assert (ardupilot[0].x, ardupilot[0].y) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
    assert ardupilot[1:] == [wire_item(it) for it in MISSION]


def test_px4s_takeoff_carries_the_vehicles_position_and_its_altitude() -> None:
    item = px4_wire_item(MISSION[0], HERE)
    assert item.command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert (item.x, item.y) == (round(HERE[0] * 1e7), round(HERE[1] * 1e7))
    assert (item.x, item.y) != (0, 0)  # PX4: MAV_MISSION_INVALID_PARAM5_X
    assert item.z == 20.0
    assert not item.positioned  # the read-back does not compare it: the vehicle's own


def test_px4s_return_to_launch_is_in_the_mission_frame_with_no_position() -> None:
    item = px4_wire_item(MISSION[3], HERE)
    assert item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert item.frame == mavlink.MAV_FRAME_MISSION
    assert (item.x, item.y, item.z) == (0, 0, 0.0)


def test_the_other_items_go_to_px4_as_to_ardupilot() -> None:
    for it in MISSION[1:3]:
        assert px4_wire_item(it, HERE) == wire_item(it)


# ------------------------------------------------------------------------ the GF_ACTION


@pytest.mark.parametrize("value", [0, 1, 2, 3, 4, 5])
def test_an_integer_parameter_reads_right_bytewise_and_cast(value: int) -> None:
    bytewise = struct.unpack("<f", struct.pack("<i", value))[0]  # PX4's encoding
    assert param_int(bytewise) == value
    assert param_int(float(value)) == value  # a C cast, as ArduPilot sends it


def test_gf_action_none_or_warning_only_is_a_warning_naming_it() -> None:
    for action, name in ((0, "none"), (1, "warning")):
        text = fence_warning(action)
        assert text is not None
        assert "not enforced" in text
        assert f"GF_ACTION is {action} ({name})" in text
    assert [fence_warning(a) for a in (2, 3, 4, 5)] == [None] * 4


# ------------------------------------------------------------------ a recording link


@dataclass
class Link:
    """A :class:`~uavcov.onboard.autopilot.dialect.Link` that records the commands sent,
    answers each with ``answers`` (command -> MAV_RESULT name, ACCEPTED if absent; None:
    no COMMAND_ACK) and takes the mode a DO_SET_MODE names at once."""

    answers: dict[int, str | None] = field(default_factory=dict)
    ardupilot: bool = False  # DO_SET_MODE param2 is an ArduCopter mode number
    gf_action: float | None = None
    mode: str = "AUTO.LOITER"
    armed: bool = False
    sent: list[tuple[int, tuple[float, ...]]] = field(default_factory=list)
    reported: list[VehicleEvent] = field(default_factory=list)

    def command(self, step: str, command: int, *params: float) -> None:
        self.sent.append((command, params))
        answer = self.answers.get(command, "MAV_RESULT_ACCEPTED")
        if answer is None:
            raise AutopilotError(step, "no COMMAND_ACK for it after 3 tries")
        if answer != "MAV_RESULT_ACCEPTED":
            raise AutopilotError(step, answer)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            self.mode = ArduPilot(HOME).mode_name(int(params[1])) if self.ardupilot else \
                mode_name(pack_mode(int(params[1]), int(params[2])))
        elif command == 262:
            self.mode = {6: "AUTO.MISSION", 5: "AUTO.RTL"}[int(params[0])]
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = True

    def send_command(self, command: int, *params: float) -> None:
        self.sent.append((command, params))

    def send_set_mode(self, custom_mode: int) -> None:
        self.sent.append((-11, (float(custom_mode),)))  # the SET_MODE message
        self.mode = ArduPilot(HOME).mode_name(custom_mode)

    def confirm(self, step: str, done: Callable[[], bool], why: str) -> None:
        if not done():
            raise AutopilotError(step, why)

    def status(self) -> VehicleStatus:
        return VehicleStatus(armed=self.armed, mode=self.mode, landed=None)

    def read_param(self, step: str, name: str) -> float | None:
        assert name == "GF_ACTION"
        return self.gf_action

    def report(self, event: VehicleEvent) -> None:
        self.reported.append(event)


DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


def test_a_px4_mode_is_set_with_do_set_mode_main_and_sub() -> None:
    link = Link()
    PX4().set_mode(link, "AUTO.MISSION")
    assert link.sent == [(DO_SET_MODE, (CUSTOM, 4, 4))]
    assert link.mode == "AUTO.MISSION"


def test_the_mode_it_is_in_is_not_set_again() -> None:
    link = Link(mode="AUTO.MISSION")
    PX4().set_mode(link, "AUTO.MISSION")
    assert link.sent == []


@pytest.mark.parametrize("answer", ["MAV_RESULT_UNSUPPORTED", None])
def test_an_unsupported_or_unanswered_do_set_mode_falls_back_to_the_standard_mode(
        answer: str | None) -> None:
    link = Link(answers={DO_SET_MODE: answer})
    PX4().set_mode(link, "AUTO.RTL")
    assert link.sent == [(DO_SET_MODE, (CUSTOM, 4, 5)),
                         (262, (float(mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY),))]
    assert link.mode == "AUTO.RTL"


def test_a_refused_mode_names_px4s_mode_and_the_result() -> None:
    link = Link(answers={DO_SET_MODE: "MAV_RESULT_DENIED"}, mode="AUTO.MISSION")
    with pytest.raises(AutopilotError) as err:
        PX4().set_mode(link, "AUTO.LOITER")
    assert err.value.step == "set mode AUTO.LOITER"
    assert err.value.answer == "MAV_RESULT_DENIED"
    assert len(link.sent) == 1  # a denial is final: no standard mode tried


def test_both_refusals_are_named_when_the_standard_mode_fails_too() -> None:
    link = Link(answers={DO_SET_MODE: "MAV_RESULT_UNSUPPORTED", 262: "MAV_RESULT_FAILED"})
    with pytest.raises(AutopilotError) as err:
        PX4().set_mode(link, "AUTO.MISSION")
    assert err.value.step == "set mode AUTO.MISSION"
    assert err.value.answer == ("MAV_RESULT_UNSUPPORTED; MAV_CMD_DO_SET_STANDARD_MODE: "
                                "MAV_RESULT_FAILED")


def test_px4_takes_off_by_arming_then_starting_the_mission() -> None:
    link = Link(mode="AUTO.LOITER")
    PX4().arm_and_takeoff(link, 20.0)
    assert [c for c, _ in link.sent] == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                         mavlink.MAV_CMD_MISSION_START]
    assert link.sent[0][1] == (1.0,)
    assert link.armed


@pytest.mark.parametrize("landed_in", ["AUTO.RTL", "AUTO.LAND"])
def test_px4_landed_by_a_return_holds_before_it_arms_for_the_next_sortie(
        landed_in: str) -> None:
    link = Link(mode=landed_in)  # PX4: "Arming denied: not in an armable mode"
    PX4().arm_and_takeoff(link, 20.0)
    assert link.sent == [(DO_SET_MODE, (CUSTOM, 4, 3)),  # AUTO.LOITER
                         (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
                         (mavlink.MAV_CMD_MISSION_START, (0, 0))]
    assert link.armed


def test_an_arm_refusal_on_px4_names_the_arm_step() -> None:
    link = Link(answers={mavlink.MAV_CMD_COMPONENT_ARM_DISARM: "MAV_RESULT_DENIED"})
    with pytest.raises(AutopilotError) as err:
        PX4().arm_and_takeoff(link, 20.0)
    assert err.value.step == "arm"
    assert [c for c, _ in link.sent] == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM]


def test_a_blind_return_asks_for_auto_rtl_once() -> None:
    link = Link()
    dialect = PX4()
    dialect.send_mode_blind(link, dialect.return_modes[0])
    assert link.sent == [(DO_SET_MODE, (CUSTOM, 4, 5))]


@pytest.mark.parametrize("action", [0, 1])
def test_enabling_the_fence_with_gf_action_none_or_warning_reports_a_warning(
        action: int) -> None:
    link = Link(gf_action=struct.unpack("<f", struct.pack("<i", action))[0])
    PX4().enable_fence(link, True)
    text = fence_warning(action)
    assert text is not None
    assert "fence not enforced" in text
    assert link.reported == [StatusText(mavlink.MAV_SEVERITY_WARNING, text)]
    assert link.sent == []  # PX4 has no fence switch to send


@pytest.mark.parametrize("gf_action", [2.0, 3.0, 5.0, None])
def test_an_enforcing_or_unanswered_gf_action_says_nothing_and_does_not_fail(
        gf_action: float | None) -> None:
    link = Link(gf_action=gf_action)
    PX4().enable_fence(link, True)
    PX4().enable_fence(link, False)
    assert link.reported == []


# ---------------------------------------------------------------------------- camera


def test_px4s_camera_trigger_is_no_capture_its_image_captured_is() -> None:
    mav = mavlink.MAVLink(None)
    trigger = mavlink.MAVLink_camera_trigger_message(time_usec=1_000_000, seq=0)
    captured = mavlink.MAVLink_camera_image_captured_message(
        time_boot_ms=5000, time_utc=0, camera_id=0, lat=round(HERE[0] * 1e7),
        lon=round(HERE[1] * 1e7), alt=500_000, relative_alt=20_000, q=[1.0, 0, 0, 0],
        image_index=0, capture_result=1, file_url=b"")
    for msg in (trigger, captured):
        msg.pack(mav)
    assert capture(trigger) is None
    shot = capture(captured)
    assert shot is not None
    assert shot.image_index == 1
    assert (shot.lat_deg, shot.lon_deg) == pytest.approx(HERE, abs=1e-7)
    assert shot.alt_m == pytest.approx(20.0)
    assert math.isclose(shot.time_s, 5.0)


# ---------------------------------------------------- the adapter against a wire-level PX4


class WirePX4:
    """A few of PX4's answers on a loopback UDP link (pymavlink), enough for the adapter's
    PX4 paths: HEARTBEAT (autopilot 12, PX4 custom_mode), position, the mission protocol
    from seq 0 (refusing a TAKEOFF at 0, 0 and an RTL in a global frame as PX4 does),
    DO_SET_MODE main/sub, arming, MISSION_START, MISSION_SET_CURRENT, GF_ACTION (bytewise
    INT32 1: warning only); ``send`` puts any message on the wire."""

    def __init__(self) -> None:
        import threading

        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1,
                                               source_component=1)
        self.url = f"udp:127.0.0.1:{self.conn.port.getsockname()[1]}"
        self.mode = pack_mode(4, 3)  # AUTO.LOITER on the ground
        self.armed = False
        self.items: list[Any] = []
        self.expected = 0
        self.current = 0
        self.commands: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.conn.close()

    def _run(self) -> None:
        import time

        m = self.conn.mav
        last = 0.0
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            now = time.monotonic()
            if now - last >= 0.1 and self.conn.clients:
                last = now
                base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                 base_mode, self.mode, mavlink.MAV_STATE_STANDBY)
                m.global_position_int_send(int(now * 1000) % 2**32, round(HERE[0] * 1e7),
                                           round(HERE[1] * 1e7), 500_000, 0, 0, 0, 0, 0)
                m.mission_current_send(self.current)
            if msg is not None and msg.get_srcSystem() == 255:
                self._answer(msg)

    def _answer(self, msg: Any) -> None:
        m = self.conn.mav
        kind = msg.get_type()
        mtype = getattr(msg, "mission_type", 0)
        if kind == "MISSION_COUNT" and mtype == 0:
            self.items, self.expected = [], msg.count
            m.mission_request_int_send(255, 190, 0, 0)
        elif kind == "MISSION_ITEM_INT" and mtype == 0:
            if msg.seq != len(self.items):
                return
            bad = None
            if msg.command == mavlink.MAV_CMD_NAV_TAKEOFF and msg.x == msg.y == 0:
                bad = mavlink.MAV_MISSION_INVALID_PARAM5_X
            if msg.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH and \
                    msg.frame != mavlink.MAV_FRAME_MISSION:
                bad = mavlink.MAV_MISSION_INVALID_PARAM5_X
            if bad is not None:
                m.mission_ack_send(255, 190, bad, 0)
                return
            self.items.append(msg)
            if len(self.items) < self.expected:
                m.mission_request_int_send(255, 190, len(self.items), 0)
            else:
                m.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, 0)
        elif kind == "MISSION_REQUEST_LIST" and mtype == 0:
            m.mission_count_send(255, 190, len(self.items), 0)
        elif kind == "MISSION_REQUEST_INT" and mtype == 0:
            it = self.items[msg.seq]
            m.mission_item_int_send(255, 190, it.seq, it.frame, it.command, 0, 1,
                                    it.param1, it.param2, it.param3, it.param4,
                                    it.x, it.y, it.z, 0)
        elif kind == "MISSION_SET_CURRENT":
            self.current = msg.seq
            m.mission_current_send(self.current)
        elif kind == "PARAM_REQUEST_READ":
            raw = struct.unpack("<f", struct.pack("<i", 1))[0]
            m.param_value_send(b"GF_ACTION", raw, mavlink.MAV_PARAM_TYPE_INT32, 900, 3)
        elif kind == "COMMAND_LONG":
            cmd = msg.command
            self.commands.append(cmd)
            if cmd == mavlink.MAV_CMD_DO_SET_MODE:
                self.mode = pack_mode(int(msg.param2), int(msg.param3))
            elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
            elif cmd == mavlink.MAV_CMD_MISSION_START:
                self.mode = pack_mode(4, 4)
            m.command_ack_send(cmd, mavlink.MAV_RESULT_ACCEPTED)


@pytest.fixture
def wire_px4() -> Iterator[WirePX4]:
    vehicle = WirePX4()
    yield vehicle
    vehicle.close()


def test_the_adapter_flies_a_px4_vehicle_in_px4s_numbering_and_modes(
        wire_px4: WirePX4) -> None:
    from uavcov.onboard.autopilot.base import Capture, ItemReached, MissionCurrent
    from uavcov.onboard.autopilot.mavlink import MavlinkAutopilot

    with MavlinkAutopilot(wire_px4.url, *HOME) as ap:
        assert ap.dialect.name == "PX4"
        assert ap.status().mode == "AUTO.LOITER"
        ap.poll(0.3)  # a position from the vehicle: its takeoff item's
        ap.upload_mission(MISSION)  # no home item, TAKEOFF and RTL as PX4 takes them
        assert [it.seq for it in wire_px4.items] == [0, 1, 2, 3]
        takeoff = wire_px4.items[0]
        assert (takeoff.x, takeoff.y) == (round(HERE[0] * 1e7), round(HERE[1] * 1e7))
        stored = ap.download_mission()
        assert [it.kind for it in stored.items] == [it.kind for it in MISSION]
        assert stored.current_seq == 1  # wire seq 0

        ap.arm_and_takeoff(20.0)
        assert ap.status() == VehicleStatus(armed=True, mode="AUTO.MISSION", landed=None)
        assert wire_px4.commands[-2:] == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                          mavlink.MAV_CMD_MISSION_START]
        ap.start_mission()  # already in AUTO.MISSION: nothing sent
        assert wire_px4.commands[-1] == mavlink.MAV_CMD_MISSION_START
        ap.pause()
        assert ap.status().mode == "AUTO.LOITER"
        ap.set_current(2)
        assert wire_px4.current == 1

        wire_px4.send(mavlink.MAVLink_mission_item_reached_message(1))
        wire_px4.send(mavlink.MAVLink_camera_trigger_message(1_000_000, 0))
        wire_px4.send(mavlink.MAVLink_camera_image_captured_message(
            5000, 0, 0, round(HERE[0] * 1e7), round(HERE[1] * 1e7), 500_000, 20_000,
            [1.0, 0, 0, 0], 0, 1, b""))
        ap.enable_fence(True)  # GF_ACTION 1: warning only
        seen: list[VehicleEvent] = []
        deadline = time.monotonic() + 5.0
        while not (ItemReached(2) in seen and any(isinstance(e, Capture) for e in seen)
                   and any(isinstance(e, StatusText) for e in seen)):
            assert time.monotonic() < deadline, seen
            seen += ap.poll(0.2)
        seen += ap.poll(0.3)  # a second Capture, were CAMERA_TRIGGER taken for one
        assert ItemReached(2) in seen
        assert MissionCurrent(2) in seen
        assert len([e for e in seen if isinstance(e, Capture)]) == 1
        warnings = [e for e in seen if isinstance(e, StatusText)]
        assert [w.severity for w in warnings] == [mavlink.MAV_SEVERITY_WARNING]
        assert "GF_ACTION is 1 (warning)" in warnings[0].text

        ap.return_to_launch()
        assert ap.status().mode == "AUTO.RTL"


# ------------------------------------------------- ArduPilot's steps, as they always were


def test_ardupilot_takes_off_in_guided_arms_then_commands_the_takeoff() -> None:
    link = Link(ardupilot=True, mode="STABILIZE")
    ArduPilot(HOME).arm_and_takeoff(link, 30.0)
    assert [c for c, _ in link.sent] == [DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                         mavlink.MAV_CMD_NAV_TAKEOFF]
    assert link.sent[0][1] == (CUSTOM, 4)  # GUIDED
    assert link.sent[2][1][6] == 30.0
    assert link.armed


def test_ardupilot_sends_set_mode_when_do_set_mode_is_unsupported() -> None:
    link = Link(answers={DO_SET_MODE: "MAV_RESULT_UNSUPPORTED"}, ardupilot=True,
                mode="GUIDED")
    ArduPilot(HOME).set_mode(link, "BRAKE")
    assert link.sent == [(DO_SET_MODE, (CUSTOM, 17)), (-11, (17.0,))]
    assert link.mode == "BRAKE"


def test_px4_is_never_sent_the_set_mode_message() -> None:
    link = Link(answers={DO_SET_MODE: "MAV_RESULT_UNSUPPORTED"})
    PX4().set_mode(link, "AUTO.MISSION")
    assert -11 not in [c for c, _ in link.sent]
