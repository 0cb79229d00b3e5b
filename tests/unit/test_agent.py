"""The networked agent: assignment -> onboard tour -> mission -> flight, reported over the
bus. The ground is faked on a MemoryNetwork, the vehicle by the FakeAutopilot."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from uavcov.common.bus import MemoryBus, MemoryNetwork
from uavcov.common.errors import InputError
from uavcov.common.geometry import EnuFrame
from uavcov.common.keys import KeySpace
from uavcov.common.planning.routing import BASE_VERTEX, DETOUR_VERTEX
from uavcov.common.schema import (
    AGENT_STATES,
    Assignment,
    AssignmentCamera,
    Capture,
    Command,
    CommandAck,
    Progress,
    SchemaError,
    Telemetry,
    Tour,
    Track,
    decode,
    encode,
)
from uavcov.onboard.agent import (
    MAX_HISTORY_POINTS,
    FlightReporter,
    ProgressLog,
    ReportingAutopilot,
    decode_assignment,
    downsample,
    mission_from_assignment,
    mission_from_vehicle,
    resumed_tour_message,
    route_rng,
    solve_assignment,
    tour_message,
)
from uavcov.onboard.agent_node import AgentOptions, run_agent
from uavcov.onboard.autopilot import (
    FakeAutopilot,
    FakeFaults,
    ItemKind,
    ItemReached,
    MissionItem,
    StoredMission,
    TelemetrySample,
)
from uavcov.onboard.flight import FlightMission
from uavcov.onboard.outbox import Outbox, store_path

KEYS = KeySpace()
NOMINAL = ("waiting", "solving", "uploading", "ready", "flying", "returning", "landed", "done")


def assignment(**changes: Any) -> Assignment:
    a = Assignment(
        uav=1, mission="field", mission_id="m-1", revision=0, origin_lat_deg=45.0,
        origin_lon_deg=7.6, origin_alt_m=120.0, base_enu_m=(-20.0, -10.0),
        pad_enu_m=(-20.0, -10.0), poi_ids=(10, 11, 12, 13, 14),
        pois_enu_m=((100.0, 0.0), (100.0, 100.0), (0.0, 100.0), (300.0, 50.0),
                    (320.0, -60.0)),
        no_fly_enu_m=(((150.0, -20.0), (250.0, -20.0), (250.0, 120.0), (150.0, 120.0)),),
        altitude_m=40.0, speed_mps=10.0, endurance_s=1800.0, takeoff_delay_s=0.0,
        land_on_clearance=False, hold_timeout_s=600.0, ga="enhanced", population=None,
        generations=None, time_budget_s=0.2, clearance_m=10.0, seed=7)
    return dataclasses.replace(a, **changes)


class Ground:
    """The ground station's side: serves the assignment queryable (unless ``serve`` is
    False) and collects what the agent publishes, decoded, in arrival order."""

    def __init__(self, net: MemoryNetwork, a: Assignment | None, *, serve: bool = True) -> None:
        self.bus = net.session()
        self.a = a
        self.messages: list[Any] = []
        self.alive: list[tuple[str, bool]] = []
        self.joined = threading.Event()
        if serve and a is not None:
            self.bus.serve(KEYS.assignment(a.uav), self._answer)
        self.bus.subscribe("uavcov/uav/*/tour", self._collect)
        self.bus.subscribe("uavcov/uav/*/progress", self._collect)
        self.bus.subscribe("uavcov/uav/*/telemetry", self._collect)
        self.bus.subscribe("uavcov/uav/*/ack", self._collect)
        self.bus.subscribe("uavcov/uav/*/capture", self._collect)
        self.bus.watch_alive(KEYS.every_alive_uav(), self._on_alive)

    def _answer(self, key: str) -> list[tuple[str, bytes]]:
        assert self.a is not None
        return [(KEYS.assignment(self.a.uav), encode(self.a))]

    def _collect(self, key: str, payload: bytes) -> None:
        self.messages.append(decode(payload, key))

    def _on_alive(self, key: str, alive: bool) -> None:
        self.alive.append((key, alive))
        if alive:
            self.joined.set()

    def of(self, cls: type) -> list[Any]:
        return [m for m in self.messages if isinstance(m, cls)]


class Vehicle:
    """The autopilot factory: a FakeAutopilot at the mission's home; ``clock`` is its
    vehicle time (what the agent's clock would be on a real vehicle)."""

    def __init__(self, faults: FakeFaults | None = None,
                 cls: type[FakeAutopilot] = FakeAutopilot) -> None:
        self.faults = faults
        self.cls = cls
        self.fake: FakeAutopilot | None = None
        self.mission: FlightMission | None = None

    @contextlib.contextmanager
    def __call__(self, mission: FlightMission) -> Iterator[FakeAutopilot]:
        self.mission = mission
        self.fake = self.cls(mission.home_lat_deg, mission.home_lon_deg,
                             faults=self.faults, step_s=1.0)
        with self.fake:
            yield self.fake

    def clock(self) -> float:
        return self.fake.time_s if self.fake is not None else 0.0


def run(net: MemoryNetwork, vehicle: Vehicle, **opts: Any) -> tuple[int, MemoryBus]:
    bus = net.session()
    try:
        status = run_agent(bus, AgentOptions(uav_id=1, **opts), vehicle, clock=vehicle.clock,
                           query_timeout_s=0.1, requery_s=0.1, flush_timeout_s=0.1)
    finally:
        bus.close()
    return status, bus


@pytest.fixture
def agent_log() -> Iterator[list[logging.LogRecord]]:
    records: list[logging.LogRecord] = []

    class ListHandler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    logger = logging.getLogger("uavcov.onboard.agent")
    handler = ListHandler(logging.DEBUG)
    old_level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    yield records
    logger.removeHandler(handler)
    logger.setLevel(old_level)


# ------------------------------------------------------------------ the whole run


class ClearingGround(Ground):
    """A ground that sends ``land`` (after a malformed command and one for another
    mission) to a UAV as soon as it reports ``holding``, unless ``clear`` is False."""

    def __init__(self, net: MemoryNetwork, a: Assignment, *, clear: bool = True) -> None:
        super().__init__(net, a)
        self.clear = clear

    def _collect(self, key: str, payload: bytes) -> None:
        super()._collect(key, payload)
        last = self.messages[-1]
        if self.clear and isinstance(last, Progress) and last.state == "holding" \
                and last.event == "state":
            put = self.bus.put
            put(KEYS.command(1), b"\xc1 junk")
            put(KEYS.command(1), encode(Command(uav=1, mission_id="other", seq=1,
                                                command="land", sent_unix_s=1.0)))
            put(KEYS.command(1), encode(Command(uav=1, mission_id="m-1", seq=2,
                                                command="land", sent_unix_s=1.0)))


def test_with_land_on_clearance_the_uav_holds_over_its_pad_until_the_ground_clears_it(
        agent_log: list[logging.LogRecord]) -> None:
    net = MemoryNetwork()
    a = assignment(land_on_clearance=True, pad_enu_m=(-15.0, -10.0))
    ground = ClearingGround(net, a)
    vehicle = Vehicle()
    status, _ = run(net, vehicle)

    assert status == 0
    states = [p.state for p in ground.of(Progress) if p.event == "state"]
    assert tuple(states) == ("waiting", "solving", "uploading", "ready", "flying",
                             "returning", "holding", "landing", "landed", "done")
    assert vehicle.mission is not None
    last = vehicle.mission.items[-1]
    assert last.kind is ItemKind.WAYPOINT
    assert last.poi_id is None
    # home, take-off and the hold point are the pad, not the base
    assert (last.lat_deg, last.lon_deg) == (vehicle.mission.home_lat_deg,
                                            vehicle.mission.home_lon_deg)
    pad = EnuFrame(45.0, 7.6, 120.0).to_enu(last.lat_deg, last.lon_deg, 120.0)[0]
    assert pad[:2] == pytest.approx((-15.0, -10.0), abs=1e-3)
    texts = [r.getMessage() for r in agent_log]
    assert any("invalid command dropped" in t for t in texts)
    assert any("command dropped: not for this UAV's mission" in t for t in texts)
    # only the valid land for this mission is answered
    assert ground.of(CommandAck) == [CommandAck(
        uav=1, mission_id="m-1", seq=2, command="land", accepted=True,
        message="landing: RTL onto its pad", sent_unix_s=ground.of(CommandAck)[0].sent_unix_s)]


def test_without_clearance_the_uav_lands_after_the_hold_timeout() -> None:
    net = MemoryNetwork()
    a = assignment(land_on_clearance=True, hold_timeout_s=30.0)
    ground = ClearingGround(net, a, clear=False)
    status, _ = run(net, Vehicle())

    assert status == 0
    progress = ground.of(Progress)
    states = [p.state for p in progress if p.event == "state"]
    assert states[-4:] == ["holding", "landing", "landed", "done"]
    (landing,) = [p for p in progress if p.state == "landing" and p.event == "state"]
    assert "no landing clearance after" in landing.message


class TwoRevisionGround(Ground):
    """Answers the query with a stale revision and its re-plan together, the stale one
    first (a ground that re-planned while the agent was away)."""

    def __init__(self, net: MemoryNetwork, old: Assignment, new: Assignment) -> None:
        super().__init__(net, new)
        self.old = old

    def _answer(self, key: str) -> list[tuple[str, bytes]]:
        assert self.a is not None
        return [(KEYS.assignment(1), encode(self.old)), (KEYS.assignment(1), encode(self.a))]


def test_of_two_revisions_received_together_the_agent_flies_the_newest() -> None:
    net = MemoryNetwork()
    old = assignment()
    new = dataclasses.replace(old, revision=1, poi_ids=old.poi_ids[:2],
                              pois_enu_m=old.pois_enu_m[:2])
    ground = TwoRevisionGround(net, old, new)
    status, _ = run(net, Vehicle())
    assert status == 0
    (tour,) = ground.of(Tour)
    assert tour.revision == 1
    assert sorted(tour.poi_order) == sorted(new.poi_ids)


def test_late_joiner_gets_its_assignment_by_query_and_flies_it() -> None:
    net = MemoryNetwork()
    a = assignment()
    ground = Ground(net, a)  # the ground never puts: only its queryable answers
    vehicle = Vehicle()
    status, _ = run(net, vehicle)
    assert status == 0

    tours = ground.of(Tour)
    assert len(tours) == 1
    tour = tours[0]
    assert (tour.uav, tour.mission_id, tour.revision) == (1, "m-1", 0)
    assert sorted(tour.poi_order) == sorted(a.poi_ids)
    assert tour.path_enu_m[0] == a.base_enu_m == tour.path_enu_m[-1]
    assert len(tour.history_m) <= MAX_HISTORY_POINTS
    assert tour.flight_time_s == pytest.approx(tour.length_m / a.speed_mps)

    progress = ground.of(Progress)
    assert [p.seq for p in progress] == list(range(1, len(progress) + 1))
    assert all(p.mission_id == "m-1" and p.uav == 1 for p in progress)
    states = [p.state for p in progress if p.event == "state"]
    assert tuple(states) == NOMINAL
    visited = [p for p in progress if p.event == "visited"]
    assert [p.poi_id for p in visited] == list(tour.poi_order)  # in tour order, once each
    assert all(p.state == "flying" for p in visited)
    assert visited[-1].visited == tour.poi_order
    assert progress[-1].state == "done"
    assert progress[-1].visited == tour.poi_order
    assert all(progress[i].t_s <= progress[i + 1].t_s for i in range(len(progress) - 1))
    # the tour comes before the flight's first progress
    assert ground.messages.index(tour) < ground.messages.index(
        next(p for p in progress if p.state == "uploading"))

    telemetry = ground.of(Telemetry)
    assert len(telemetry) >= len(a.poi_ids)
    assert all(t.mission_id == "m-1" and t.mission == "field" and t.uav == 1
               for t in telemetry)
    assert telemetry[-1].visited == tour.poi_order
    assert any(t.armed and t.mode == "AUTO" for t in telemetry)
    assert (KEYS.alive_uav(1), True) in ground.alive
    assert ground.alive[-1] == (KEYS.alive_uav(1), False)  # the session closed


def test_the_flown_mission_is_the_published_tour() -> None:
    net = MemoryNetwork()
    a = assignment()
    ground = Ground(net, a)
    vehicle = Vehicle()
    assert run(net, vehicle)[0] == 0
    tour = ground.of(Tour)[0]
    assert vehicle.mission is not None
    assert vehicle.mission.poi_ids == tour.poi_order
    waypoints = [it for it in vehicle.mission.items if it.kind is ItemKind.WAYPOINT]
    assert len(waypoints) == len(tour.path_enu_m) - 2  # the base at both ends is not flown
    assert vehicle.fake is not None
    assert vehicle.fake.fence


def test_malformed_assignment_is_logged_and_dropped_then_a_valid_one_is_used(
        agent_log: list[logging.LogRecord]) -> None:
    net = MemoryNetwork()
    a = assignment()
    ground = Ground(net, a, serve=False)  # it puts, it does not answer queries
    vehicle = Vehicle()
    result: dict[str, int] = {}

    def agent() -> None:
        result["status"] = run(net, vehicle)[0]

    thread = threading.Thread(target=agent, daemon=True)
    thread.start()
    assert ground.joined.wait(10.0)  # subscribed before its token appears
    key = KEYS.assignment(1)
    bad = a.to_map()
    bad["altitude_m"] = -5.0
    ground.bus.put(key, msgpack.packb(bad))
    ground.bus.put(key, b"\xc1 not msgpack")
    ground.bus.put(key, encode(dataclasses.replace(a, uav=2)))  # not for this UAV
    ground.bus.put(key, encode(a))
    thread.join(30.0)
    assert not thread.is_alive()
    assert result["status"] == 0

    dropped = [r for r in agent_log if r.getMessage().startswith("invalid assignment dropped")]
    assert [getattr(r, "field", None) for r in dropped] == ["altitude_m", "payload", "uav"]
    assert all(getattr(r, "key", None) == key and r.levelno == logging.WARNING
               for r in dropped)
    assert ground.of(Progress)[-1].state == "done"
    assert ground.of(Tour)[0].revision == a.revision


# ------------------------------------------------------------------ operator commands


def command(seq: int, name: str, mission_id: str = "m-1") -> bytes:
    return encode(Command(uav=1, mission_id=mission_id, seq=seq, command=name,
                          sent_unix_s=1.0))


class ScriptedGround(Ground):
    """A ground that puts commands when the agent says something: ``script`` maps a
    trigger (``(event, state, message start)`` of a Progress, or ``("telemetry", mode,
    "")``) to the commands to put, each trigger used once."""

    def __init__(self, net: MemoryNetwork, a: Assignment,
                 script: list[tuple[tuple[str, str, str], list[bytes]]]) -> None:
        super().__init__(net, a)
        self.script = list(script)

    def _collect(self, key: str, payload: bytes) -> None:
        super()._collect(key, payload)
        last = self.messages[-1]
        if isinstance(last, Telemetry):
            seen = ("telemetry", last.mode, "")
        elif isinstance(last, Progress):
            seen = (last.event, last.state, last.message)
        else:
            return
        for k, ((event, state, starts), puts) in enumerate(self.script):
            if seen[:2] == (event, state) and seen[2].startswith(starts):
                del self.script[k]
                for payload_out in puts:
                    self.bus.put(KEYS.command(1), payload_out)
                return

    def acks(self, seq: int) -> list[CommandAck]:
        return [m for m in self.of(CommandAck) if m.seq == seq]

    def states(self) -> list[str]:
        return [p.state for p in self.of(Progress) if p.event == "state"]


def test_pause_and_resume_in_flight_are_acked_once_each_and_resends_are_not_re_applied() -> None:
    net = MemoryNetwork()
    ground = ScriptedGround(net, assignment(), [
        (("visited", "flying", "PoI 1/"), [command(5, "pause"), command(5, "pause"),
                                           command(7, "pause", mission_id="other")]),
        (("telemetry", "BRAKE", ""), [command(6, "resume"), command(6, "resume")]),
        (("state", "flying", "resumed: "), [command(5, "pause")]),  # a late resend
    ])
    vehicle = Vehicle()
    status, _ = run(net, vehicle)

    assert status == 0
    assert not ground.script  # every trigger came
    pause_acks = ground.acks(5)
    assert len(pause_acks) == 3  # once per copy received, the same answer each time
    assert {(a.command, a.accepted, a.message) for a in pause_acks} == {
        ("pause", True, "pausing: BRAKE, holding position until resumed")}
    assert [(a.accepted, a.message) for a in ground.acks(6)] == \
        [(True, "resuming: AUTO from the current mission item")] * 2
    assert ground.acks(7) == []  # another mission's: dropped, not answered
    states = ground.states()
    assert states.count("paused") == 1  # the late resend paused nothing
    assert states[-2:] == ["landed", "done"]
    paused = next(p for p in ground.of(Progress) if p.state == "paused")
    assert paused.message == "paused: BRAKE, holding position until resumed"
    modes = [t.mode for t in ground.of(Telemetry)]
    assert "BRAKE" in modes
    assert modes.index("BRAKE") < len(modes) - 1 - modes[::-1].index("AUTO")  # AUTO again


def test_rtl_in_flight_goes_home_and_the_run_ends_recalled_with_exit_0() -> None:
    net = MemoryNetwork()
    ground = ScriptedGround(net, assignment(), [
        (("visited", "flying", "PoI 2/"), [command(1, "rtl")])])
    status, _ = run(net, Vehicle())

    assert status == 0
    (ack,) = ground.acks(1)
    assert (ack.command, ack.accepted, ack.message) == ("rtl", True, "returning to launch")
    assert ground.states()[-3:] == ["returning", "landed", "recalled"]
    last = ground.of(Progress)[-1]
    assert (last.event, last.state) == ("state", "recalled")
    assert last.message == "returned on the operator's command: 2/5 PoIs visited"
    assert len(last.visited) == 2


def test_rtl_before_take_off_ends_the_run_recalled_without_flying() -> None:
    net = MemoryNetwork()
    ground = ScriptedGround(net, assignment(), [
        (("state", "waiting", ""), [command(3, "pause"), command(4, "rtl"), command(4, "rtl")])])
    vehicle = Vehicle()
    status, _ = run(net, vehicle)

    assert status == 0
    assert vehicle.fake is None  # never even connected
    assert ground.states() == ["waiting", "solving", "recalled"]
    assert [(a.accepted, a.message) for a in ground.acks(3)] == [
        (True, "paused on the ground: no take-off until resumed")]
    assert [(a.accepted, a.message) for a in ground.acks(4)] == [
        (True, "recalled before take-off: 0/5 PoIs visited; not flying")] * 2


def test_rtl_during_the_take_off_stagger_cuts_it_short() -> None:
    net = MemoryNetwork()
    ground = ScriptedGround(net, assignment(takeoff_delay_s=5000.0), [
        (("state", "ready", ""), [command(9, "rtl")])])
    vehicle = Vehicle()
    status, _ = run(net, vehicle)

    assert status == 0
    assert vehicle.fake is not None
    assert vehicle.fake.time_s < 50.0  # not 5000 s of stagger
    assert not vehicle.fake.armed
    assert ground.states()[-2:] == ["ready", "recalled"]
    assert "flying" not in ground.states()


def test_a_pause_before_take_off_holds_the_start_until_resumed() -> None:
    net = MemoryNetwork()
    ground = ScriptedGround(net, assignment(), [
        (("state", "waiting", ""), [command(1, "pause")]),
        (("state", "paused", ""), [command(2, "resume")])])
    status, _ = run(net, Vehicle())

    assert status == 0
    states = ground.states()
    assert states.index("paused") < states.index("flying")
    assert [(a.accepted, a.message) for a in ground.acks(2)] == [
        (True, "resumed: the start goes on")]
    assert states[-1] == "done"


def test_a_re_plan_received_while_paused_is_flown_only_after_the_resume() -> None:
    net = MemoryNetwork()
    a = assignment()
    ground = ScriptedGround(net, a, [
        (("visited", "flying", "PoI 1/"), [command(1, "pause")])])
    replan = dataclasses.replace(a, revision=1)

    def on_paused(key: str, payload: bytes) -> None:
        p = decode(payload, key)
        if isinstance(p, Progress) and p.state == "paused" and p.event == "state":
            ground.bus.put(KEYS.assignment(1), encode(replan))
            ground.bus.put(KEYS.command(1), command(2, "resume"))

    class AmendableFake(FakeAutopilot):
        """Takes a mission upload in the air (ArduCopter 4.x does, in AUTO too)."""

        def upload_mission(self, items: Sequence[MissionItem]) -> None:
            armed, self.armed = self.armed, False
            try:
                super().upload_mission(items)
            finally:
                self.armed = armed

    ground.bus.subscribe(KEYS.progress(1), on_paused)
    run(net, Vehicle(cls=AmendableFake))
    # (the fake's one-item-per-poll flight does not take an in-air upload well, pause or
    # no pause: only the order is checked here, the flight's end is not)
    order = [f"tour {m.revision}" if isinstance(m, Tour) else f"{m.state}: {m.message}"
             for m in ground.messages if isinstance(m, Tour) or (
                 isinstance(m, Progress) and m.event == "state")]
    resumed = next(i for i, o in enumerate(order) if o.startswith("flying: resumed: "))
    assert order.index("paused: paused: BRAKE, holding position until resumed") < resumed \
        < order.index("tour 1")


def test_the_stagger_clock_stops_while_paused_and_a_recall_ends_it_at_once() -> None:
    def stagger(gate_at: dict[float, str]) -> float:
        fake = FakeAutopilot(45.0, 7.6, step_s=1.0)
        reporter = FlightReporter(ProgressLog(1, "m", 0), (), lambda p: None,
                                  lambda: fake.time_s, lambda: 0.0)

        def gate() -> Any:
            return next((g for t, g in sorted(gate_at.items(), reverse=True)
                         if fake.time_s >= t), "go")
        proxy = ReportingAutopilot(fake, reporter, lambda: fake.time_s, takeoff_delay_s=10.0,
                                   gate=gate)
        proxy.wait_ready(1.0)
        return fake.time_s

    assert stagger({}) == 10.0
    assert stagger({4.0: "hold", 30.0: "go"}) == 36.0  # 26 s paused do not count
    assert stagger({4.0: "stop"}) == 4.0


def test_takeoff_waits_for_the_stagger_in_vehicle_seconds() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment(takeoff_delay_s=25.0))
    assert run(net, Vehicle())[0] == 0
    progress = {p.state: p for p in ground.of(Progress) if p.event == "state"}
    assert progress["flying"].t_s - progress["ready"].t_s >= 25.0
    assert "take-off in 25 s" in progress["ready"].message


def test_flight_failure_is_reported_in_the_vehicles_words() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment())
    status, _ = run(net, Vehicle(FakeFaults(arm_refuse="PreArm: Compass not calibrated")))
    assert status == 1
    progress = ground.of(Progress)
    last = progress[-1]
    assert (last.event, last.state) == ("failed", "failed")
    assert "PreArm: Compass not calibrated" in last.message
    assert "flying" not in [p.state for p in progress]


def test_fault_in_the_air_returns_then_fails() -> None:
    net = MemoryNetwork()
    a = assignment()
    ground = Ground(net, a)
    status, _ = run(net, Vehicle(FakeFaults(low_battery_at_s=5.0)))
    assert status == 1
    progress = ground.of(Progress)
    states = [p.state for p in progress if p.event == "state"]
    assert states[-2:] == ["returning", "landed"]
    assert any(p.event == "warning" and "battery" in p.message for p in progress)
    assert (progress[-1].event, progress[-1].state) == ("failed", "failed")
    assert "battery" in progress[-1].message


def test_refused_fence_is_a_warning_and_the_flight_goes_on() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment())
    assert run(net, Vehicle(FakeFaults(fence_unsupported=True)))[0] == 0
    warnings = [p for p in ground.of(Progress) if p.event == "warning"]
    assert len(warnings) == 1
    assert "fence not accepted" in warnings[0].message
    assert ground.of(Progress)[-1].state == "done"


def test_an_assignment_without_pois_is_done_without_flying() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment(poi_ids=(), pois_enu_m=()))
    vehicle = Vehicle()
    assert run(net, vehicle)[0] == 0
    assert vehicle.fake is None
    assert [p.state for p in ground.of(Progress)] == ["waiting", "solving", "done"]
    assert ground.of(Tour)[0].poi_order == ()


def test_an_assignment_that_cannot_be_routed_is_bad_input() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment(pois_enu_m=((200.0, 50.0), (100.0, 100.0), (0.0, 100.0),
                                                (300.0, 50.0), (320.0, -60.0))))
    with pytest.raises(InputError, match="PoI 10"):
        run(net, Vehicle())
    assert ground.of(Progress)[-1].state == "failed"


def test_no_assignment_before_the_timeout_exits_1() -> None:
    net = MemoryNetwork()
    status, _ = run(net, Vehicle(), timeout_s=0.3)
    assert status == 1


@pytest.mark.parametrize(("opts", "flag"), [({"uav_id": 0}, "--id"),
                                            ({"speedup": 0.0}, "--speedup"),
                                            ({"timeout_s": -1.0}, "--timeout"),
                                            ({"namespace": "a/*"}, "--namespace"),
                                            ({"store_max_records": 0},
                                             "--store-max-records")])
def test_bad_options_are_input_errors(opts: dict[str, Any], flag: str) -> None:
    options = {"uav_id": 1, **opts}
    with pytest.raises(InputError, match=flag):
        run_agent(MemoryBus(), AgentOptions(**options), Vehicle())


def test_cli_without_a_command_checks_the_options_before_joining() -> None:
    from uavcov.onboard.cli import main

    assert main(["--id", "0"]) == 2
    assert main(["--id", "1", "--speedup", "-1"]) == 2
    assert main(["--id", "1", "--mavlink", "carrier-pigeon"]) == 2
    assert main(["--id", "1", "--zenoh-config", "/nonexistent/zenoh.json5"]) == 2
    assert main(["--id", "1", "--store-max-records", "0"]) == 2


def test_a_store_dir_that_is_not_a_folder_of_outboxes_is_bad_input(tmp_path: Path) -> None:
    from uavcov.onboard.cli import main

    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["--id", "1", "--store-dir", str(afile)]) == 2
    with pytest.raises(InputError, match="--store-dir: is not a folder"):
        run_agent(MemoryBus(), AgentOptions(uav_id=1, store_dir=afile), Vehicle())
    (tmp_path / "s" / "uav-1.db").mkdir(parents=True)
    with pytest.raises(InputError, match="is not a file"):
        run_agent(MemoryBus(), AgentOptions(uav_id=1, store_dir=tmp_path / "s"), Vehicle())
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "uav-1.db").write_bytes(b"\x00" * 4096)
    with pytest.raises(InputError, match="not a uavcov agent outbox"):
        run_agent(MemoryBus(), AgentOptions(uav_id=1, store_dir=junk), Vehicle())


# ------------------------------------------------------------------ the pure parts


def test_decode_assignment_names_the_field_and_checks_the_uav() -> None:
    a = assignment()
    assert decode_assignment(encode(a), "k", 1) == a
    with pytest.raises(SchemaError, match="k: uav: 1 is not this agent's UAV id"):
        decode_assignment(encode(a), "k", 3)
    doc = a.to_map()
    del doc["seed"]
    with pytest.raises(SchemaError, match="seed"):
        decode_assignment(msgpack.packb(doc), "k", 1)


def test_mission_from_assignment_flies_the_path_in_the_assignment_frame() -> None:
    a = assignment()
    route = solve_assignment(a, route_rng(a), "k")
    mission = mission_from_assignment(a, route.path_m, route.path_poi)
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    kinds = [it.kind for it in mission.items]
    assert kinds[0] is ItemKind.TAKEOFF
    assert kinds[-1] is ItemKind.RETURN_TO_LAUNCH
    assert set(kinds[1:-1]) == {ItemKind.WAYPOINT}
    assert mission.takeoff_alt_m == a.altitude_m
    assert all(it.alt_m == a.altitude_m for it in mission.items[:-1])
    assert mission.poi_ids == route.poi_order
    inner = route.path_poi != BASE_VERTEX
    tags = [None if t == DETOUR_VERTEX else int(t) for t in route.path_poi[inner]]
    assert [it.poi_id for it in mission.items[1:-1]] == tags
    back = frame.to_enu([it.lat_deg for it in mission.items[1:-1]],
                        [it.lon_deg for it in mission.items[1:-1]])[:, :2]
    np.testing.assert_allclose(back, route.path_m[inner], atol=0.05)
    home = frame.to_enu(mission.home_lat_deg, mission.home_lon_deg)[0, :2]
    np.testing.assert_allclose(home, a.base_enu_m, atol=0.05)
    assert len(mission.fence) == 1
    assert len(mission.fence[0]) == 4
    assert mission.cruise_speed_mps == a.speed_mps


def test_the_onboard_tour_is_seeded_by_the_assignment() -> None:
    a = assignment(ga="paper", population=8, generations=400, time_budget_s=None)
    one = tour_message(a, solve_assignment(a, route_rng(a), "k"))
    two = tour_message(a, solve_assignment(a, route_rng(a), "k"))
    assert one.poi_order == two.poi_order
    assert one.path_enu_m == two.path_enu_m
    assert one.generations == 400
    assert len(one.history_m) == MAX_HISTORY_POINTS
    assert one.history_m[-1] == pytest.approx(min(one.history_m))


def test_downsample_keeps_the_ends_and_at_most_the_limit() -> None:
    values = np.arange(1000, dtype=float)
    out = downsample(values, 200)
    assert len(out) == 200
    assert out[0] == 0.0
    assert out[-1] == 999.0
    assert downsample([3.0, 2.0]) == (3.0, 2.0)


def test_progress_messages_are_numbered_and_valid() -> None:
    sent: list[Progress] = []
    reporter = FlightReporter(ProgressLog(1, "m-1", 2), (5, 6), sent.append,
                              lambda: 1.5, lambda: 1e9)
    reporter.set_state("waiting")
    reporter.set_state("solving")
    reporter.set_state("solving")  # no change, no message
    reporter.warning("x" * 900)
    reporter.fail("arm: MAV_RESULT_FAILED")
    reporter.set_state("flying")  # after the end, nothing
    assert [p.seq for p in sent] == [1, 2, 3, 4]
    assert [(p.event, p.state) for p in sent] == [
        ("state", "waiting"), ("state", "solving"), ("warning", "solving"),
        ("failed", "failed")]
    assert all(p.state in AGENT_STATES for p in sent)
    for p in sent:
        assert decode(encode(p), "k") == p  # every field within the schema's limits
    assert sent[0].revision == 2
    assert sent[0].t_s == 1.5


def test_proxy_buffers_what_the_vehicle_said_during_the_stagger() -> None:
    fake = FakeAutopilot(45.0, 7.6, step_s=2.0)
    sent: list[Progress] = []
    reporter = FlightReporter(ProgressLog(1, "m", 0), (), sent.append, lambda: fake.time_s,
                              lambda: 0.0)
    proxy = ReportingAutopilot(fake, reporter, lambda: fake.time_s, takeoff_delay_s=10.0)
    proxy.wait_ready(1.0)
    assert fake.time_s == 10.0
    assert reporter.state == "ready"
    events = proxy.poll(0.1)
    samples = [e for e in events if isinstance(e, TelemetrySample)]
    assert [s.time_s for s in samples] == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert fake.time_s == 10.0  # handed out without polling the vehicle again
    assert proxy.poll(0.1)[-1].time_s == 12.0  # type: ignore[union-attr]


# ------------------------------------------------------------------ an agent restarted mid-flight


def flown_mission(a: Assignment) -> FlightMission:
    route = solve_assignment(a, route_rng(a), "k")
    return mission_from_assignment(a, route.path_m, route.path_poi)


def test_a_mission_read_back_from_the_vehicle_maps_to_the_assignments_pois() -> None:
    a = assignment()
    mission = flown_mission(a)
    fake = FakeAutopilot(mission.home_lat_deg, mission.home_lon_deg)
    fake.upload_mission(mission.items)
    stored = fake.download_mission()
    assert all(it.poi_id is None for it in stored.items)  # the vehicle knows no PoI ids

    back = mission_from_vehicle(a, stored)
    assert back.poi_ids == mission.poi_ids
    assert [it.poi_id for it in back.items] == [it.poi_id for it in mission.items]  # detours
    assert (back.home_lat_deg, back.home_lon_deg) == pytest.approx(
        (mission.home_lat_deg, mission.home_lon_deg))
    assert back.fence == mission.fence
    tour = resumed_tour_message(a, back)
    assert tour.poi_order == mission.poi_ids
    assert tour.path_enu_m[0] == pytest.approx(a.pad_enu_m)
    assert tour.solve_s == 0.0


def _shifted(stored: StoredMission, north_deg: float) -> StoredMission:
    return StoredMission(tuple(dataclasses.replace(it, lat_deg=it.lat_deg + north_deg)
                               if it.kind is ItemKind.WAYPOINT else it
                               for it in stored.items), stored.current_seq)


def test_a_different_mission_on_the_vehicle_is_refused_naming_what_differs() -> None:
    a = assignment()
    fake = FakeAutopilot(45.0, 7.6)
    fake.upload_mission(flown_mission(a).items)
    stored = fake.download_mission()
    # 2 m north of every PoI: no longer this assignment's
    with pytest.raises(ValueError, match="PoIs are not on it"):
        mission_from_vehicle(a, _shifted(stored, 2.0 / 111_195.0))
    # within the tolerance: the same mission (MAVLink stores 1e-7 deg)
    assert mission_from_vehicle(a, _shifted(stored, 0.5 / 111_195.0)).poi_ids
    with pytest.raises(ValueError, match="does not end with RETURN_TO_LAUNCH"):
        mission_from_vehicle(a, StoredMission(stored.items[:-1], 2))
    with pytest.raises(ValueError, match="holds no mission"):
        mission_from_vehicle(a, StoredMission((), 0))


def test_an_amended_mission_on_the_vehicle_may_hold_only_some_of_the_pois() -> None:
    a = assignment()
    items = [it for it in flown_mission(a).items if it.kind is not ItemKind.TAKEOFF]
    fake = FakeAutopilot(45.0, 7.6)
    fake.upload_mission(items[2:])  # re-planned in flight: the first PoIs were visited before
    back = mission_from_vehicle(a, fake.download_mission())
    assert set(back.poi_ids) < set(a.poi_ids)
    assert back.items[0].kind is ItemKind.WAYPOINT


class KeptVehicle(Vehicle):
    """A vehicle that outlives its agent: already in the air flying ``items``, with
    ``reached`` items done (the first agent died there); it counts uploads and arms."""

    def __init__(self, items: tuple[MissionItem, ...], reached: int) -> None:
        super().__init__()
        fake = FakeAutopilot(45.0, 7.6, step_s=1.0)
        fake.upload_mission(items)
        fake.arm_and_takeoff(40.0)
        fake.start_mission()
        self.before = [e.seq for _ in range(reached) for e in fake.poll(0.0)
                       if isinstance(e, ItemReached)]
        self.fake = fake
        self.calls: list[str] = []
        upload, arm = fake.upload_mission, fake.arm_and_takeoff

        def counted_upload(items: Sequence[MissionItem]) -> None:
            self.calls.append("upload")
            upload(items)

        def counted_arm(alt_m: float) -> None:
            self.calls.append("arm")
            arm(alt_m)

        fake.upload_mission = counted_upload  # type: ignore[method-assign]
        fake.arm_and_takeoff = counted_arm  # type: ignore[method-assign]

    @contextlib.contextmanager
    def __call__(self, mission: FlightMission) -> Iterator[FakeAutopilot]:
        self.mission = mission
        assert self.fake is not None
        yield self.fake


def test_a_restarted_agent_resumes_the_vehicles_mission_without_revisiting(
        agent_log: list[logging.LogRecord]) -> None:
    net = MemoryNetwork()
    a = assignment()
    mission = flown_mission(a)
    vehicle = KeptVehicle(mission.items, reached=3)  # takeoff + 2 more items
    ground = Ground(net, a)
    status, _ = run(net, vehicle)

    assert status == 0
    assert vehicle.calls == []  # neither uploaded nor armed again
    first_seen = [p for seq in vehicle.before if (p := mission.poi_at(seq)) is not None]
    assert first_seen  # at least one PoI was visited before the restart
    progress = ground.of(Progress)
    states = [p.state for p in progress if p.event == "state"]
    assert states == ["waiting", "solving", "flying", "returning", "landed", "done"]
    visited = [p.poi_id for p in progress if p.event == "visited"]
    assert visited == list(mission.poi_ids)  # each once, in tour order
    assert progress[-1].visited == mission.poi_ids
    (tour,) = ground.of(Tour)
    assert tour.poi_order == mission.poi_ids
    texts = [r.getMessage() for r in agent_log]
    assert any(t.startswith("resumed in flight at mission item 4 of") for t in texts), texts
    assert not any(t.startswith("uploaded mission") for t in texts)


def test_a_restarted_agent_leaves_a_vehicle_flying_another_mission_alone() -> None:
    net = MemoryNetwork()
    a = assignment()
    other = assignment(pois_enu_m=tuple((x + 30.0, y) for x, y in assignment().pois_enu_m))
    vehicle = KeptVehicle(flown_mission(other).items, reached=2)
    ground = Ground(net, a)
    status, _ = run(net, vehicle)

    assert status == 1
    assert vehicle.calls == []
    assert vehicle.fake is not None
    assert vehicle.fake.mode == "AUTO"
    (failed,) = [p for p in ground.of(Progress) if p.event == "failed"]
    assert failed.message.startswith("resume: the vehicle (armed, AUTO) flies a mission that "
                                     "is not this assignment's: ")


def test_the_command_desk_answers_early_replays_into_the_flight_and_forgets_on_request(
        ) -> None:
    from uavcov.onboard.command_desk import CommandDesk
    from uavcov.onboard.flight import FlightCore

    acks: list[CommandAck] = []
    desk = CommandDesk(assignment(), acks.append, lambda: 5.0)
    desk.offer("k", command(1, "pause"))  # before the flight: answered at once
    desk.offer("k", command(1, "pause"))  # a resend: the same answer, applied once
    assert [(a.seq, a.accepted, a.message, a.sent_unix_s) for a in acks] == [
        (1, True, "paused on the ground: no take-off until resumed", 5.0)] * 2
    core = FlightCore(flown_mission(assignment()))
    assert desk.attach(core, 0.0) == ["paused on the ground: no take-off until resumed"]
    assert core.paused
    desk.offer("k", command(2, "resume"))  # in flight: queued for the main thread
    assert len(acks) == 2
    assert desk.handle(1.0) == ["resumed: the start goes on"]
    assert acks[-1].message == "resumed: the start goes on"
    desk.offer("k", command(1, "pause"))
    assert desk.handle(2.0) == []  # seq 1 was answered: not paused again
    assert not core.paused
    desk.forget()  # the ground restarted: its seq 1 is a new command
    desk.offer("k", command(1, "pause"))
    assert desk.handle(3.0) == ["paused on the ground: no take-off until resumed"]
    desk.close(4.0)
    desk.offer("k", command(9, "resume"))  # after the end: answered at once, changing nothing
    assert (acks[-1].seq, acks[-1].accepted, acks[-1].message) == \
        (9, False, "the flight is over")


CAMERA = AssignmentCamera(hold_s=3.0, yaw_deg=90.0, trigger="digicam", altitude_m=40.0,
                          gsd_cm=1.1)


def test_a_camera_assignment_flies_a_hold_and_a_shot_at_every_poi() -> None:
    a = assignment(camera=CAMERA)
    route = solve_assignment(a, route_rng(a), "k")
    plain = mission_from_assignment(assignment(), route.path_m, route.path_poi)
    mission = mission_from_assignment(a, route.path_m, route.path_poi)
    assert plain.camera is None
    assert mission.camera is not None
    assert (mission.camera.hold_s, mission.camera.yaw_deg) == (3.0, 90.0)
    kinds = [it.kind for it in mission.items]
    assert kinds[:2] == [ItemKind.TAKEOFF, ItemKind.MOUNT_PITCH]
    assert kinds.count(ItemKind.CAMERA_TRIGGER) == len(a.poi_ids)
    for k, it in enumerate(mission.items):
        if it.poi_id is not None:
            assert (it.hold_s, it.yaw_deg) == (3.0, 90.0)
            assert mission.items[k + 1].kind is ItemKind.CAMERA_TRIGGER
    # the same waypoints as without the camera, in the same order
    wps = [(it.lat_deg, it.lon_deg, it.poi_id) for it in mission.items
           if it.kind is ItemKind.WAYPOINT]
    assert wps == [(it.lat_deg, it.lon_deg, it.poi_id) for it in plain.items
                   if it.kind is ItemKind.WAYPOINT]
    amended = mission_from_assignment(a, route.path_m, route.path_poi, takeoff=False)
    assert amended.items[0].kind is ItemKind.MOUNT_PITCH
    assert amended.camera == mission.camera


def test_a_camera_mission_read_back_from_the_vehicle_keeps_its_camera() -> None:
    a = assignment(camera=CAMERA)
    route = solve_assignment(a, route_rng(a), "k")
    flown = mission_from_assignment(a, route.path_m, route.path_poi)
    stored = StoredMission(tuple(dataclasses.replace(it, poi_id=None) for it in flown.items), 3)
    back = mission_from_vehicle(a, stored)
    assert back.camera == flown.camera
    assert back.poi_ids == flown.poi_ids


def test_the_agent_publishes_one_capture_per_photo_with_the_poi_it_shows() -> None:
    net = MemoryNetwork()
    a = assignment(camera=CAMERA)
    ground = Ground(net, a)
    vehicle = Vehicle(FakeFaults(drop_shots=frozenset({2})))
    assert run(net, vehicle)[0] == 0
    tour = ground.of(Tour)[0]
    captures = ground.of(Capture)
    assert vehicle.fake is not None
    # the 2nd shot was lost and retaken: one photo per PoI, in tour order
    assert len(captures) == vehicle.fake.triggers - 1 == len(a.poi_ids)
    assert [c.image_index for c in captures] == sorted({c.image_index for c in captures})
    assert all(c.uav == 1 and c.mission_id == "m-1" for c in captures)
    shown = [c.poi_id for c in captures]
    assert shown == list(tour.poi_order)
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    pois = dict(zip(a.poi_ids, a.pois_enu_m, strict=True))
    for c in captures:
        assert c.poi_id is not None
        assert c.distance_m is not None
        assert c.distance_m <= 5.0
        e, n = frame.to_enu(c.lat_deg, c.lon_deg)[0, :2]
        assert np.hypot(e - pois[c.poi_id][0], n - pois[c.poi_id][1]) <= 5.0


def test_an_agent_without_a_camera_publishes_no_capture() -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment())
    assert run(net, Vehicle())[0] == 0
    assert ground.of(Tour)
    assert ground.of(Capture) == []


def test_a_camera_tour_reports_its_stops_and_holds_in_its_flight_time() -> None:
    """The agent's Tour carries the same estimate as plan.json: with a camera the vehicle
    stops and hovers at every PoI, so the tour takes longer than its length at cruise
    speed plus the holds; read back from the vehicle, the same mission says the same."""
    a = assignment(camera=CAMERA)
    route = solve_assignment(a, route_rng(a), "k")
    tour = tour_message(a, route)
    cruise = tour.length_m / a.speed_mps
    holds = CAMERA.hold_s * len(a.poi_ids)
    # each of the 5 stops costs the braking and the speeding up again: v / a at least
    assert tour.flight_time_s > cruise + holds + 0.9 * len(a.poi_ids) * a.speed_mps / 2.5
    plain = tour_message(assignment(), route)
    assert plain.flight_time_s == pytest.approx(plain.length_m / a.speed_mps)
    mission = mission_from_assignment(a, route.path_m, route.path_poi)
    back = resumed_tour_message(a, mission)
    assert back.flight_time_s == pytest.approx(tour.flight_time_s, rel=1e-6)


# ------------------------------------------------------------------ out of the ground's reach


class CutLink:
    """The agent's session behind a radio link the test cuts: puts made while ``cut`` are
    lost without an error (as Zenoh's are on a dead link); the rest is the session's."""

    def __init__(self, bus: MemoryBus) -> None:
        self.bus = bus
        self.cut = False
        self.lost: list[str] = []

    def put(self, key: str, payload: bytes) -> None:
        if self.cut:
            self.lost.append(key)
        else:
            self.bus.put(key, payload)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


class Outage:
    """A radio outage in vehicle seconds: the link dies once the ground has ``after``
    visited PoIs; the ground's token is seen gone ``lease_s`` later (Zenoh's lease); link
    and token are back ``length_s`` after the cut. Driven from the vehicle's polls."""

    def __init__(self, ground: Ground, link: CutLink, *, after: int = 2, lease_s: float = 2.0,
                 length_s: float = 8.0, comes_back: bool = True) -> None:
        self.ground, self.link = ground, link
        self.after, self.lease_s, self.length_s = after, lease_s, length_s
        self.comes_back = comes_back
        self.token: Any = ground.bus.declare_alive(KEYS.alive_ground())
        self.cut_at: float | None = None
        self.gone_at: float | None = None
        self.back_at: float | None = None

    def on_poll(self, now_s: float) -> None:
        visits = {p.poi_id for p in self.ground.of(Progress) if p.event == "visited"}
        if self.cut_at is None and len(visits) >= self.after:
            self.cut_at, self.link.cut = now_s, True
        elif self.cut_at is not None and self.gone_at is None and \
                now_s >= self.cut_at + self.lease_s:
            self.gone_at = now_s
            self.token.undeclare()
        elif self.comes_back and self.cut_at is not None and self.gone_at is not None \
                and self.back_at is None and now_s >= self.cut_at + self.length_s:
            self.back_at, self.link.cut = now_s, False
            self.token = self.ground.bus.declare_alive(KEYS.alive_ground())


class OutageVehicle(Vehicle):
    def __init__(self, outage: Outage | None = None) -> None:
        super().__init__()
        self.outage = outage

    @contextlib.contextmanager
    def __call__(self, mission: FlightMission) -> Iterator[FakeAutopilot]:
        with super().__call__(mission) as fake:
            poll = fake.poll

            def polled(timeout_s: float) -> list[Any]:
                events = poll(timeout_s)
                if self.outage is not None:
                    self.outage.on_poll(fake.time_s)
                return events

            fake.poll = polled  # type: ignore[method-assign]
            yield fake


def line_assignment(**changes: Any) -> Assignment:
    """Twelve PoIs 60 m apart along a line, no no-fly zone: a flight of ~15 polls."""
    return assignment(poi_ids=tuple(range(20, 32)),
                      pois_enu_m=tuple((60.0 * k, 30.0) for k in range(12)),
                      no_fly_enu_m=(), **changes)


def run_cut(link: CutLink, vehicle: Vehicle, store: Path, **kw: Any) -> int:
    return run_agent(link, AgentOptions(uav_id=1, store_dir=store), vehicle,
                     clock=vehicle.clock, query_timeout_s=0.1, requery_s=0.1,
                     flush_timeout_s=0.1, **kw)


def first_copies(progress: list[Progress]) -> list[Progress]:
    """What the ground keeps: the first copy of each (uav, mission_id, seq)."""
    seen: set[tuple[int, str, int]] = set()
    out = []
    for p in progress:
        if (p.uav, p.mission_id, p.seq) not in seen:
            seen.add((p.uav, p.mission_id, p.seq))
            out.append(p)
    return out


def test_an_outage_mid_flight_loses_nothing_each_visit_arrives_once_and_the_track_fills_it(
        tmp_path: Path) -> None:
    net = MemoryNetwork()
    a = line_assignment(camera=CAMERA)
    ground = Ground(net, a)
    ground.bus.subscribe("uavcov/uav/*/track", ground._collect)
    link = CutLink(net.session())
    outage = Outage(ground, link)
    vehicle = OutageVehicle(outage)
    try:
        status = run_cut(link, vehicle, tmp_path / "store")
    finally:
        link.bus.close()

    assert status == 0
    assert outage.back_at is not None  # the outage happened mid-flight, and ended in it
    assert KEYS.progress(1) in link.lost  # puts made before the token went were lost
    raw = ground.of(Progress)
    kept = first_copies(raw)
    assert len(raw) > len(kept)  # what the ground had came again: it deduplicates
    assert [p.seq for p in kept] == sorted(p.seq for p in kept)  # in order, none skipped
    assert [p.seq for p in kept] == list(range(1, len(kept) + 1))
    (tour,) = ground.of(Tour)
    visits = [p.poi_id for p in kept if p.event == "visited"]
    assert visits == list(tour.poi_order)  # every PoI once, the ones in the dark included
    assert kept[-1].state == "done"
    photos = {c.image_index: c.poi_id for c in ground.of(Capture)}
    assert sorted(photos.values()) == sorted(a.poi_ids)  # one photo per PoI
    # live telemetry stops while away; the track messages fill the hole
    tele = sorted(t.t_s for t in ground.of(Telemetry))
    assert outage.cut_at is not None
    hole = max(b - a_ for a_, b in itertools.pairwise(tele))
    assert hole >= outage.length_s - 1.0
    tracks = ground.of(Track)
    assert tracks
    points = sorted({p[0] for m in tracks for p in m.points})
    known = sorted(set(tele) | set(points))
    assert max(b - a_ for a_, b in itertools.pairwise(known)) <= 2.0
    assert min(points) <= outage.cut_at
    assert max(points) >= outage.back_at - 1.0
    # live telemetry resumes only once what was kept, the track last, is delivered
    order = ground.messages
    resumed = next(i for i, m in enumerate(order)
                   if isinstance(m, Telemetry) and m.t_s > outage.cut_at)
    assert any(isinstance(m, Track) for m in order[:resumed])


def test_a_restarted_agent_numbers_on_and_delivers_what_it_kept_while_out_of_reach(
        tmp_path: Path) -> None:
    net = MemoryNetwork()
    a = line_assignment()
    ground = Ground(net, a)
    link = CutLink(net.session())
    outage = Outage(ground, link, after=3, comes_back=False)  # never back in this run
    try:
        assert run_cut(link, OutageVehicle(outage), tmp_path / "store",
                       final_wait_s=0.05) == 0
    finally:
        link.bus.close()
    before = first_copies(ground.of(Progress))
    assert before[-1].state != "done"  # the end of the first run never reached the ground
    box = Outbox(store_path(tmp_path / "store", 1))
    kept_seqs = box.last_seq("progress", a.mission_id)
    box.close()
    assert kept_seqs > before[-1].seq

    outage.token = ground.bus.declare_alive(KEYS.alive_ground())  # the ground in reach again
    ground.messages.clear()
    second = CutLink(net.session())
    try:
        assert run_cut(second, OutageVehicle(), tmp_path / "store") == 0
    finally:
        second.bus.close()
    got = ground.of(Progress)
    first_run = [p for p in got if p.seq <= kept_seqs]
    assert [p.seq for p in first_run] == list(range(1, kept_seqs + 1))  # delivered first
    assert got[:kept_seqs] == first_run
    assert first_run[-1].state == "done"
    rest = got[kept_seqs:]
    assert rest[0].state == "waiting"
    assert [p.seq for p in rest] == list(range(kept_seqs + 1, kept_seqs + 1 + len(rest)))
