"""The Autopilot contract: what every implementation of the port must do.

Run against the in-memory FakeAutopilot and, when the built-in simulator is present,
against the MAVLink adapter flying the simulator as a real subprocess over loopback UDP
(speedup 100): as ArduCopter on every test ("mavlink-sim"), and as PX4
(``--autopilot=px4``, "mavlink-px4") on the tests where the two autopilots differ most on
the wire (:data:`px4_too`; the others pass on PX4 too, but would double the file's time).
Faults are named like the simulator's ``--fault-*`` flags; a mode in them is ArduCopter's,
translated to PX4's (:data:`PX4_MODES`) for PX4. Mode names in the assertions are the
factory's (:attr:`Factory.mission_mode`, :attr:`Factory.hold_mode`): each autopilot's own.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import time
from collections.abc import Callable, Iterator

import pytest

from uavcov.onboard.autopilot import (
    Autopilot,
    AutopilotError,
    Capture,
    FakeAutopilot,
    FakeFaults,
    ItemKind,
    ItemReached,
    LinkLost,
    MissionItem,
    StatusText,
    TelemetrySample,
    VehicleEvent,
)

HOME = (45.0, 7.6)
ALT_M = 30.0
HAS_SIM = importlib.util.find_spec("uavcov.onboard.sim.cli") is not None
#: the simulator can be PX4 (``uav-sim --autopilot=px4``)
HAS_PX4_SIM = HAS_SIM and importlib.util.find_spec("uavcov.onboard.sim.personality") is not None
WALL_LIMIT_S = 30.0
#: the simulator's speedup (vehicle s per wall s)
SPEEDUP = 100.0


def offset(north_m: float, east_m: float) -> tuple[float, float]:
    return (HOME[0] + north_m / 111_195.0,
            HOME[1] + east_m / (111_195.0 * math.cos(math.radians(HOME[0]))))


MISSION = (
    MissionItem(ItemKind.TAKEOFF, *HOME, alt_m=ALT_M),
    MissionItem(ItemKind.WAYPOINT, *offset(120, 0), alt_m=ALT_M, poi_id=5),
    MissionItem(ItemKind.WAYPOINT, *offset(120, 120), alt_m=ALT_M, poi_id=None),
    MissionItem(ItemKind.WAYPOINT, *offset(0, 120), alt_m=ALT_M, poi_id=2),
    MissionItem(ItemKind.RETURN_TO_LAUNCH),
)
#: the same tour with the camera's items: the mount pitched down, a 2 s hold facing north and
#: a shot at each PoI (5 and 2), none at the detour point
CAMERA_MISSION = (
    MISSION[0],
    MissionItem(ItemKind.MOUNT_PITCH, pitch_deg=-90.0),
    MissionItem(ItemKind.WAYPOINT, *offset(120, 0), alt_m=ALT_M, poi_id=5, hold_s=2.0,
                yaw_deg=0.0),
    MissionItem(ItemKind.CAMERA_TRIGGER),
    MISSION[2],
    MissionItem(ItemKind.WAYPOINT, *offset(0, 120), alt_m=ALT_M, poi_id=2, hold_s=2.0,
                yaw_deg=0.0),
    MissionItem(ItemKind.CAMERA_TRIGGER),
    MISSION[4],
)
FENCE = ((offset(50, 50), offset(50, 80), offset(80, 80), offset(80, 50)),)

#: fault name -> (FakeFaults fields, simulator flags)
FAULTS: dict[str, tuple[dict[str, object], list[str]]] = {
    "none": ({}, []),
    "arm-refuse": ({"arm_refuse": "PreArm: injected"}, ["--fault-arm-refuse"]),
    "upload-timeout": ({"upload_timeout": True}, ["--fault-upload-timeout"]),
    "mode-reject-auto": ({"mode_reject": frozenset({"AUTO"})}, ["--fault-mode-reject", "AUTO"]),
    "heartbeat-stop": ({"heartbeat_stop_at_s": 30.0}, ["--fault-heartbeat-stop-at", "30"]),
    "fence-enable-refuse": ({"fence_enable_refuse": True}, ["--fault-fence-enable-refuse"]),
    "mode-reject-brake": ({"mode_reject": frozenset({"BRAKE"})},
                          ["--fault-mode-reject", "BRAKE"]),
    "never-ready": ({"never_ready": True}, ["--ready-after-s=1000000"]),
    "drop-shot-1": ({"drop_shots": frozenset({1})}, ["--fault-drop-shots=1"]),
}
#: ArduCopter's mode names in FAULTS -> PX4's mode of the same role
PX4_MODES = {"AUTO": "AUTO.MISSION", "BRAKE": "AUTO.LOITER"}

class Factory:
    """``factory(fault)``: a new vehicle with that fault, connected; ``reconnect()``: a
    second connection to the last one made, as an agent restarted mid-flight opens it
    (the first connection is abandoned, not closed: the old agent died). ``px4``: the
    vehicle is PX4 (else ArduCopter, or the fake, which is ArduCopter-named);
    ``mission_mode`` / ``hold_mode``: its names of the modes start_mission / pause
    select."""

    def __init__(self, make: Callable[[str], Autopilot],
                 again: Callable[[], Autopilot], px4: bool = False) -> None:
        self._make, self.reconnect = make, again
        self.px4 = px4
        self.mission_mode, self.hold_mode = \
            (PX4_MODES["AUTO"], PX4_MODES["BRAKE"]) if px4 else ("AUTO", "BRAKE")

    def __call__(self, fault: str) -> Autopilot:
        return self._make(fault)


@contextlib.contextmanager
def _fake_factory() -> Iterator[Factory]:
    made: list[Autopilot] = []

    def make(fault: str) -> Autopilot:
        made.append(FakeAutopilot(*HOME, faults=FakeFaults(**FAULTS[fault][0])))  # type: ignore[arg-type]
        return made[-1]
    yield Factory(make, lambda: made[-1])  # the in-memory vehicle is its own link


def sim_flags(fault: str, px4: bool) -> tuple[str, ...]:
    """The simulator's flags for ``fault`` (PX4: ``--autopilot=px4``, PX4's mode names)."""
    flags = FAULTS[fault][1]
    if not px4:
        return tuple(flags)
    return ("--autopilot=px4", *(PX4_MODES.get(f, f) for f in flags))


@contextlib.contextmanager
def _mavlink_factory(px4: bool = False) -> Iterator[Factory]:
    from uavcov.onboard.autopilot.mavlink import MavlinkAutopilot
    from uavcov.onboard.flight import FlightMission
    from uavcov.onboard.fly import simulator

    home = FlightMission(1, *HOME, ALT_M, 10.0, MISSION)
    urls: list[str] = []
    with contextlib.ExitStack() as stack:
        def make(fault: str) -> Autopilot:
            urls.append(stack.enter_context(simulator(home, SPEEDUP, sim_flags(fault, px4))))
            return stack.enter_context(MavlinkAutopilot(urls[-1], *HOME))

        def again() -> Autopilot:
            return stack.enter_context(MavlinkAutopilot(urls[-1], *HOME))
        yield Factory(make, again, px4=px4)


_BACKENDS = [
    "fake",
    pytest.param("mavlink-sim", marks=pytest.mark.skipif(
        not HAS_SIM, reason="needs the built-in simulator (uavcov.onboard.sim)")),
]
#: a test where ArduCopter and PX4 differ on the wire runs against the PX4 simulator too
px4_too = pytest.mark.parametrize("make_autopilot", [
    *_BACKENDS,
    pytest.param("mavlink-px4", marks=pytest.mark.skipif(
        not HAS_PX4_SIM, reason="needs the simulator's PX4 personality")),
], indirect=True)


@pytest.fixture(params=_BACKENDS)
def make_autopilot(request: pytest.FixtureRequest) -> Iterator[Factory]:
    factory = _fake_factory() if request.param == "fake" else \
        _mavlink_factory(px4=request.param == "mavlink-px4")
    with factory as make:
        yield make


def poll_until(ap: Autopilot, done: Callable[[TelemetrySample], bool],
               seen: list[VehicleEvent]) -> TelemetrySample:
    """Poll until a sample satisfies ``done``; every event is appended to ``seen``."""
    deadline = time.monotonic() + WALL_LIMIT_S
    for _ in range(2000):
        events = ap.poll(0.2)
        seen += events
        for ev in events:
            if isinstance(ev, TelemetrySample) and done(ev):
                return ev
        assert time.monotonic() < deadline, "the vehicle did not get there in time"
    raise AssertionError("the vehicle did not get there in 2000 polls")


def airborne(ap: Autopilot, seen: list[VehicleEvent]) -> None:
    ap.wait_ready(10.0)
    ap.upload_mission(MISSION)
    ap.arm_and_takeoff(ALT_M)
    poll_until(ap, lambda t: t.armed and t.rel_alt_m >= 0.9 * ALT_M, seen)


def past_item_2(ap: Autopilot, seen: list[VehicleEvent]) -> None:
    """Airborne, in AUTO, once mission item 2 is reached."""
    airborne(ap, seen)
    ap.start_mission()
    poll_until(ap, lambda t: any(isinstance(e, ItemReached) and e.seq == 2 for e in seen), seen)


def landed(t: TelemetrySample) -> bool:
    return not t.armed and t.landed is not False and t.rel_alt_m < 1.0


def test_implements_the_autopilot_protocol(make_autopilot: Factory) -> None:
    assert isinstance(make_autopilot("none"), Autopilot)


@px4_too
def test_flies_the_mission_reaching_every_item_in_order_then_lands_disarmed(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    seen: list[VehicleEvent] = []
    airborne(ap, seen)
    ap.start_mission()
    last = poll_until(ap, lambda t: t.time_s > 0 and landed(t) and any(
        isinstance(e, ItemReached) and e.seq == 4 for e in seen), seen)
    reached = list(dict.fromkeys(e.seq for e in seen if isinstance(e, ItemReached)))
    assert reached[:4] == [1, 2, 3, 4]
    assert not last.armed
    here = offset(0, 0)
    assert abs(last.lat_deg - here[0]) < 1e-4
    assert abs(last.lon_deg - here[1]) < 1e-4


def test_telemetry_times_never_go_backwards(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    seen: list[VehicleEvent] = []
    airborne(ap, seen)
    times = [e.time_s for e in seen if isinstance(e, TelemetrySample)]
    assert times
    assert times == sorted(times)


def test_return_to_launch_lands_and_disarms(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    seen: list[VehicleEvent] = []
    airborne(ap, seen)
    ap.return_to_launch()
    assert landed(poll_until(ap, landed, seen))


def test_a_disarmed_vehicle_on_the_ground_says_so(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    status = ap.status()
    assert not status.armed
    assert status.mode != make_autopilot.mission_mode
    assert status.landed is not False


@px4_too
def test_the_uploaded_mission_downloads_as_stored(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    ap.upload_mission(MISSION)
    stored = ap.download_mission()
    assert [it.kind for it in stored.items] == [it.kind for it in MISSION]
    assert all(it.poi_id is None for it in stored.items)
    for got, sent in zip(stored.items, MISSION, strict=True):
        if sent.kind is ItemKind.WAYPOINT:
            assert (got.lat_deg, got.lon_deg) == pytest.approx((sent.lat_deg, sent.lon_deg),
                                                               abs=2e-7)
        if sent.kind is not ItemKind.RETURN_TO_LAUNCH:
            assert got.alt_m == pytest.approx(sent.alt_m, abs=0.01)
    assert 0 <= stored.current_seq <= 1


def test_a_second_connection_mid_flight_reads_the_mission_and_current_item_back(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    seen: list[VehicleEvent] = []
    past_item_2(ap, seen)
    before = max(e.seq for e in seen if isinstance(e, ItemReached))

    again = make_autopilot.reconnect()  # the agent restarted; the vehicle flew on
    status = again.status()
    assert (status.armed, status.mode) == (True, make_autopilot.mission_mode)
    stored = again.download_mission()
    assert [it.kind for it in stored.items] == [it.kind for it in MISSION]
    assert before < stored.current_seq <= len(MISSION)
    later: list[VehicleEvent] = []
    poll_until(again, lambda t: t.time_s > 0 and landed(t), later)
    after = [e.seq for e in later if isinstance(e, ItemReached)]
    assert after
    assert min(after) >= stored.current_seq - 1
    assert max(after) >= len(MISSION) - 1  # the last PoI (the RTL item may say nothing)


@px4_too
def test_pause_holds_in_brake_and_start_mission_flies_on_from_the_current_item(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    hold = make_autopilot.hold_mode  # ArduCopter's BRAKE, PX4's AUTO.LOITER
    seen: list[VehicleEvent] = []
    past_item_2(ap, seen)
    ap.pause()
    assert ap.status().mode == hold
    stopped = poll_until(ap, lambda t: t.mode == hold and math.hypot(
        t.vel_north_mps, t.vel_east_mps) < 0.1, seen)
    during: list[VehicleEvent] = []
    later = poll_until(ap, lambda t: t.time_s >= stopped.time_s + 20.0, during)
    samples = [e for e in during if isinstance(e, TelemetrySample)]
    assert all(t.mode == hold and t.armed for t in samples)
    assert all(math.hypot(t.vel_north_mps, t.vel_east_mps) < 0.3 for t in samples)
    moved_m = math.hypot((later.lat_deg - stopped.lat_deg) * 111_195.0,
                         (later.lon_deg - stopped.lon_deg) * 111_195.0 *
                         math.cos(math.radians(HOME[0])))
    assert moved_m < 3.0  # GPS noise only
    assert abs(later.rel_alt_m - stopped.rel_alt_m) < 2.0
    assert not [e for e in during if isinstance(e, ItemReached)]  # no progress while paused

    ap.start_mission()
    assert ap.status().mode == make_autopilot.mission_mode
    after: list[VehicleEvent] = []
    poll_until(ap, lambda t: t.time_s > later.time_s and landed(t), after)
    reached = [e.seq for e in after if isinstance(e, ItemReached)]
    assert 3 in reached  # the item it was flying to when paused
    assert min(reached) >= 3  # not the mission from its start again


def test_a_refused_pause_names_the_brake_mode_and_the_mission_goes_on(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("mode-reject-brake")
    seen: list[VehicleEvent] = []
    airborne(ap, seen)
    ap.start_mission()
    with pytest.raises(AutopilotError) as err:
        ap.pause()
    assert err.value.step == f"set mode {make_autopilot.hold_mode}"
    assert err.value.answer.startswith("MAV_RESULT_")
    assert ap.status().mode == make_autopilot.mission_mode
    ap.return_to_launch()
    poll_until(ap, landed, seen)


def test_the_fence_is_accepted(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    ap.upload_fence(FENCE)


@px4_too
def test_the_uploaded_fence_can_be_enabled_and_disabled(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    ap.upload_fence(FENCE)
    ap.enable_fence(True)  # PX4: no switch, its GF_ACTION (3, return) enforces the fence
    assert not [e for e in ap.poll(0.0) if isinstance(e, StatusText)
                and "not enforced" in e.text]
    ap.enable_fence(False)


def test_a_refused_fence_enable_names_the_step_and_the_vehicle_answer(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("fence-enable-refuse")
    ap.upload_fence(FENCE)
    with pytest.raises(AutopilotError) as err:
        ap.enable_fence(True)
    assert err.value.step == "fence enable"
    assert err.value.answer.startswith("MAV_RESULT_")
    assert "vehicle said: 'Fence" in err.value.answer


@px4_too
def test_an_arm_refusal_names_the_arm_step_and_the_vehicle_answer(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("arm-refuse")
    ap.wait_ready(10.0)
    ap.upload_mission(MISSION)
    with pytest.raises(AutopilotError) as err:
        ap.arm_and_takeoff(ALT_M)
    assert err.value.step == "arm"
    assert "MAV_RESULT_" in err.value.answer
    # ArduPilot's "PreArm: ...", PX4's "Preflight Fail: ..." / "Arming denied: ..."
    said = ("vehicle said: 'Preflight Fail", "vehicle said: 'Arming denied") \
        if make_autopilot.px4 else ("vehicle said: 'PreArm",)
    assert any(s in err.value.answer for s in said), err.value.answer


def test_a_vehicle_that_never_gets_ready_names_what_wait_ready_waited_for(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("never-ready")
    ap.upload_mission(MISSION)  # a booted vehicle takes a mission before its GPS fix
    with pytest.raises(AutopilotError) as err:
        ap.wait_ready(1.0)
    assert err.value.step == "wait ready"
    assert err.value.answer.startswith("vehicle not ready after 1 s: waiting for GPS 3D fix "
                                       "(fix_type "), err.value.answer
    if make_autopilot.px4:  # no EKF_STATUS_REPORT: PX4's prearm bit covers its estimator
        assert "EKF" not in err.value.answer
    else:
        assert "EKF (flags 0x" in err.value.answer


def test_an_upload_the_vehicle_never_acknowledges_names_the_upload_step(
        make_autopilot: Factory) -> None:
    ap = make_autopilot("upload-timeout")
    with pytest.raises(AutopilotError) as err:
        ap.upload_mission(MISSION)
    assert err.value.step == "mission upload"
    assert "MISSION_" in err.value.answer


@px4_too
def test_a_rejected_mode_names_the_mode(make_autopilot: Factory) -> None:
    ap = make_autopilot("mode-reject-auto")
    seen: list[VehicleEvent] = []
    if make_autopilot.px4:  # PX4 takes off in AUTO.MISSION: refused, it stays on the pad
        ap.wait_ready(10.0)
        ap.upload_mission(MISSION)
        with pytest.raises(AutopilotError) as err:
            ap.arm_and_takeoff(ALT_M)
        assert err.value.step == "takeoff"
        assert "AUTO.MISSION" in err.value.answer  # the vehicle's words
    else:
        airborne(ap, seen)
    with pytest.raises(AutopilotError) as err:
        ap.start_mission()
    assert err.value.step == f"set mode {make_autopilot.mission_mode}"
    assert err.value.answer.startswith("MAV_RESULT_")
    ap.return_to_launch()  # still obeys RTL
    poll_until(ap, landed, seen)


def test_a_stopped_heartbeat_is_reported_once_within_seconds(make_autopilot: Factory) -> None:
    ap = make_autopilot("heartbeat-stop")
    ap.wait_ready(10.0)
    started = time.monotonic()
    lost: list[LinkLost] = []
    while not lost:
        assert time.monotonic() - started < 10.0, "the lost link was not noticed"
        lost = [e for e in ap.poll(0.2) if isinstance(e, LinkLost)]
    assert lost[0].silence_s >= 3.0
    assert not any(isinstance(e, LinkLost) for e in ap.poll(0.2))
    with pytest.raises(AutopilotError):
        ap.arm_and_takeoff(ALT_M)


# ------------------------------------------------------------------ the MAVLink adapter only


@pytest.mark.parametrize(("url", "device"), [
    ("udp:127.0.0.1:14550", ("udpout:127.0.0.1:14550", 115200)),
    ("udpin:0.0.0.0:14550", ("udpin:0.0.0.0:14550", 115200)),
    ("tcp:127.0.0.1:5760", ("tcp:127.0.0.1:5760", 115200)),
    ("serial:/dev/ttyUSB0:57600", ("/dev/ttyUSB0", 57600)),
    ("/dev/ttyACM0", ("/dev/ttyACM0", 115200)),
])
def test_connection_urls_map_to_pymavlink_devices(url: str, device: tuple[str, int]) -> None:
    from uavcov.onboard.autopilot.mavlink import pymavlink_device

    assert pymavlink_device(url) == device


@pytest.mark.parametrize("url", ["udp:nowhere", "http://x", "tcp:host:99999", ""])
def test_a_bad_connection_url_is_an_input_error_naming_the_flag(url: str) -> None:
    from uavcov.common.errors import InputError
    from uavcov.onboard.autopilot.mavlink import pymavlink_device

    with pytest.raises(InputError, match="--mavlink"):
        pymavlink_device(url)


def fly_camera_mission(ap: Autopilot) -> list[VehicleEvent]:
    """Fly CAMERA_MISSION to the landing; every event seen."""
    seen: list[VehicleEvent] = []
    ap.wait_ready(10.0)
    ap.upload_mission(CAMERA_MISSION)
    ap.arm_and_takeoff(ALT_M)
    poll_until(ap, lambda t: t.armed and t.rel_alt_m >= 0.9 * ALT_M, seen)
    ap.start_mission()
    poll_until(ap, lambda t: t.time_s > 0 and landed(t) and any(
        isinstance(e, ItemReached) and e.seq == 6 for e in seen), seen)
    return seen


def distance_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    north = (a[0] - b[0]) * 111_195.0
    east = (a[1] - b[1]) * 111_195.0 * math.cos(math.radians(HOME[0]))
    return math.hypot(north, east)


@px4_too
def test_each_camera_trigger_is_confirmed_by_a_capture_at_its_poi(
        make_autopilot: Factory) -> None:
    seen = fly_camera_mission(make_autopilot("none"))
    shots = [e for e in seen if isinstance(e, Capture)]
    assert [c.image_index for c in shots] == [1, 2]
    for shot, poi in zip(shots, (offset(120, 0), offset(0, 120)), strict=True):
        assert distance_m((shot.lat_deg, shot.lon_deg), poi) < 5.0
        assert shot.alt_m == pytest.approx(ALT_M, abs=2.0)
    reached = list(dict.fromkeys(e.seq for e in seen if isinstance(e, ItemReached)))
    assert reached[:4] == [1, 3, 5, 6]  # DO items are never reached themselves


def test_a_dropped_shot_has_no_capture_and_the_next_photo_is_number_1(
        make_autopilot: Factory) -> None:
    seen = fly_camera_mission(make_autopilot("drop-shot-1"))
    shots = [e for e in seen if isinstance(e, Capture)]
    assert [c.image_index for c in shots] == [1]
    assert distance_m((shots[0].lat_deg, shots[0].lon_deg), offset(0, 120)) < 5.0


def test_the_camera_items_download_as_stored(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    ap.upload_mission(CAMERA_MISSION)
    stored = ap.download_mission().items
    assert [it.kind for it in stored] == [it.kind for it in CAMERA_MISSION]
    assert [it.hold_s for it in stored] == [it.hold_s for it in CAMERA_MISSION]
    assert stored[1].pitch_deg == -90.0


#: the tour with each leg's ground speed: 4 m/s out to PoI 5, 6 m/s on (the way home is
#: RTL's, at the vehicle's own speed)
SPEED_MISSION = (
    MISSION[0],
    MissionItem(ItemKind.CHANGE_SPEED, speed_mps=4.0),
    MISSION[1],
    MissionItem(ItemKind.CHANGE_SPEED, speed_mps=6.0),
    MISSION[2],
    MISSION[3],
    MISSION[4],
)


@px4_too
def test_the_leg_speeds_download_as_stored_and_are_flown(make_autopilot: Factory) -> None:
    ap = make_autopilot("none")
    seen: list[VehicleEvent] = []
    ap.wait_ready(10.0)
    ap.upload_mission(SPEED_MISSION)  # verified by read-back, speeds included
    stored = ap.download_mission().items
    assert [it.kind for it in stored] == [it.kind for it in SPEED_MISSION]
    assert [it.speed_mps for it in stored] == [it.speed_mps for it in SPEED_MISSION]
    ap.arm_and_takeoff(ALT_M)
    poll_until(ap, lambda t: t.armed and t.rel_alt_m >= 0.9 * ALT_M, seen)
    ap.start_mission()
    start = len(seen)
    poll_until(ap, lambda t: t.time_s > 0 and landed(t) and any(
        isinstance(e, ItemReached) and e.seq == 6 for e in seen), seen)
    reached = list(dict.fromkeys(e.seq for e in seen if isinstance(e, ItemReached)))
    assert reached[:4] == [1, 3, 5, 6]  # DO items are never reached themselves
    first_leg = seen[start:next(k for k, e in enumerate(seen)
                                if isinstance(e, ItemReached) and e.seq == 3)]
    speeds = [math.hypot(e.vel_north_mps, e.vel_east_mps) for e in first_leg
              if isinstance(e, TelemetrySample)]
    assert max(speeds) <= 4.0 + 0.3  # the first leg at its 4 m/s, not 10
