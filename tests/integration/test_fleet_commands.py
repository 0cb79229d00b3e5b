"""The operator's commands to a flying agent, with real processes: this test is the ground
(its own Zenoh router session on loopback, no multicast), one ``uav-agent`` flies its
built-in simulator (MAVLink over loopback UDP) at 20x. The test pauses the UAV in AUTO
and sees from its telemetry that it stops in BRAKE and stays there, past the flight's stall
limit, resumes it and sees it fly on in AUTO, then recalls it (``rtl``) and sees it land
and end ``recalled``, exit 0. Every command gets its ack. Readiness is always a condition
with a deadline, never a sleep.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fleet_support import Proc, agent

from uavcov.common.keys import KeySpace
from uavcov.common.schema import (
    Assignment,
    Command,
    CommandAck,
    Progress,
    Telemetry,
    decode,
    encode,
)
from uavcov.common.zenoh_bus import ZenohBus, ZenohSettings, open_bus
from uavcov.ground.local_fleet import free_loopback_port

KEYS = KeySpace()
MISSION_ID = "commands-0001"
SPEEDUP = 20.0
STALL_S = 30.0  # FlightLimits.stall_s: a pause must outlast it without a fault


def assignment() -> Assignment:
    """UAV 1: four PoIs on a 1.2 km loop, 20 m up, 10 m/s (about 2 minutes of vehicle
    time: room for a pause, a resume and a recall before the tour ends)."""
    return Assignment(
        uav=1, mission="commands", mission_id=MISSION_ID, revision=0, origin_lat_deg=45.0,
        origin_lon_deg=7.6, origin_alt_m=0.0, base_enu_m=(0.0, 0.0), pad_enu_m=(0.0, 0.0),
        poi_ids=(0, 1, 2, 3),
        pois_enu_m=((300.0, 0.0), (300.0, 300.0), (0.0, 300.0), (150.0, 150.0)),
        no_fly_enu_m=(), altitude_m=20.0, speed_mps=10.0, endurance_s=1500.0,
        takeoff_delay_s=0.0, land_on_clearance=False, hold_timeout_s=900.0, ga="paper",
        population=8, generations=50, time_budget_s=None, clearance_m=10.0, seed=3)


class Ground:
    """The test's ground: serves the assignment, collects what the agent says (decoded,
    in arrival order) and puts commands."""

    def __init__(self, bus: ZenohBus, a: Assignment) -> None:
        self.bus = bus
        self.messages: list[Any] = []
        self._cond = threading.Condition()
        payload = encode(a)
        bus.serve(KEYS.assignment(1), lambda _key: [(KEYS.assignment(1), payload)])
        for topic in ("progress", "telemetry", "ack", "tour"):
            bus.subscribe(KEYS.uav(1, topic), self._collect)
        bus.put(KEYS.assignment(1), payload)

    def _collect(self, key: str, payload: bytes) -> None:
        message = decode(payload, key)
        with self._cond:
            self.messages.append(message)
            self._cond.notify_all()

    def wait_for(self, pred: Callable[[Any], bool], timeout_s: float, what: str,
                 since: int = 0) -> tuple[int, Any]:
        """(index, message) of the first message from ``since`` on that satisfies
        ``pred``; AssertionError naming ``what`` after ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for i in range(since, len(self.messages)):
                    if pred(self.messages[i]):
                        return i, self.messages[i]
                since = len(self.messages)
                left = deadline - time.monotonic()
                if left <= 0:
                    states = [m.state for m in self.messages if isinstance(m, Progress)]
                    raise AssertionError(f"no {what} within {timeout_s} s; states {states}")
                self._cond.wait(min(left, 0.5))

    def send(self, seq: int, command: str) -> CommandAck:
        """Put the command (and resend it every 1 s, as the ground does) until its ack."""
        payload = encode(Command(uav=1, mission_id=MISSION_ID, seq=seq, command=command,
                                 sent_unix_s=time.time()))
        for _ in range(5):
            self.bus.put(KEYS.command(1), payload)
            try:
                _, ack = self.wait_for(lambda m: isinstance(m, CommandAck) and m.seq == seq,
                                       1.0, f"ack of {command} (seq {seq})")
            except AssertionError:
                continue
            assert isinstance(ack, CommandAck)
            return ack
        raise AssertionError(f"{command} (seq {seq}) was never acknowledged")


def speed_mps(t: Telemetry) -> float:
    return math.hypot(t.vel_enu_mps[0], t.vel_enu_mps[1])


def distance_m(a: Telemetry, b: Telemetry) -> float:
    north = (a.lat_deg - b.lat_deg) * 111_195.0
    east = (a.lon_deg - b.lon_deg) * 111_195.0 * math.cos(math.radians(a.lat_deg))
    return math.hypot(north, east)


@pytest.fixture
def ground_bus() -> Iterator[tuple[ZenohBus, int]]:
    port = free_loopback_port()
    bus = open_bus(ZenohSettings(mode="router", listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        yield bus, port
    finally:
        bus.close()


def test_pause_resume_and_rtl_of_a_flying_agent(procs: list[Proc], tmp_path: Path,
                                                 ground_bus: tuple[ZenohBus, int]) -> None:
    bus, port = ground_bus
    ground = Ground(bus, assignment())
    # on PX4 (the operator CLI's test flies ArduPilot): its pause is AUTO.LOITER, its
    # mission mode AUTO.MISSION
    uav = agent(procs, tmp_path, 1, port, speedup=f"{SPEEDUP:g}", autopilot="px4")

    def cruising(m: Any) -> bool:
        return isinstance(m, Telemetry) and m.mode == "AUTO.MISSION" and speed_mps(m) > 8.0
    ground.wait_for(cruising, 40, "cruise in AUTO.MISSION")

    # pause: hold, the UAV stops and stays stopped past the stall limit, no fault
    ack = ground.send(1, "pause")
    assert (ack.command, ack.accepted) == ("pause", True), ack
    at, _ = ground.wait_for(lambda m: isinstance(m, Progress) and m.state == "paused", 5,
                            "paused state")
    at, stopped = ground.wait_for(lambda m: isinstance(m, Telemetry) and
                                  m.mode == "AUTO.LOITER" and speed_mps(m) < 0.3, 5,
                                  "a stop in AUTO.LOITER", since=at)
    until, later = ground.wait_for(lambda m: isinstance(m, Telemetry) and
                                   m.t_s > stopped.t_s + STALL_S + 5.0, 10,
                                   "telemetry past the stall limit", since=at)
    held = [m for m in ground.messages[at:until + 1] if isinstance(m, Telemetry)]
    assert all(m.mode == "AUTO.LOITER" for m in held)
    assert max(speed_mps(m) for m in held) < 0.5
    assert distance_m(stopped, later) < 2.0
    assert abs(later.alt_m - stopped.alt_m) < 1.0
    said = [m for m in ground.messages[at:until + 1] if isinstance(m, Progress)]
    assert not said, [(p.event, p.message) for p in said]  # no fault, no state change

    # resume: AUTO.MISSION again, moving on
    ack = ground.send(2, "resume")
    assert (ack.command, ack.accepted) == ("resume", True), ack
    at, _ = ground.wait_for(lambda m: isinstance(m, Progress) and m.state == "flying" and
                            m.message.startswith("resumed: "), 5, "flying again", since=until)
    ground.wait_for(cruising, 10, "cruise in AUTO.MISSION after the resume", since=at)

    # rtl: home, landed, recalled; the agent exits 0
    ack = ground.send(3, "rtl")
    assert (ack.command, ack.accepted, ack.message) == ("rtl", True, "returning to launch")
    _, last = ground.wait_for(lambda m: isinstance(m, Progress) and m.state == "recalled",
                              20, "recalled state")
    assert last.event == "state"
    assert last.message.startswith("returned on the operator's command: ")
    assert uav.finish(20) == 0, "\n".join(uav.lines)
    states = [m.state for m in ground.messages if isinstance(m, Progress) and
              m.event == "state"]
    assert states[-3:] == ["returning", "landed", "recalled"], states
    final = [m for m in ground.messages if isinstance(m, Telemetry)][-1]
    assert not final.armed
    assert final.alt_m < 1.0
    assert len(last.visited) < 4  # recalled before the end of its tour
