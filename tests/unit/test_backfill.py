"""The ground's side of an agent back in reach (MissionControl.on_progress, on_track): what
its outbox delivers again changes nothing, across a ground restart too; the track it flew
out of reach fills the hole of the flown track and of ``flown_m``."""

from __future__ import annotations

import contextlib
import io
import json
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Polygon

from uavcov.common.bus import AliveCallback, MemoryBus, MemoryNetwork, SampleCallback
from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    RoutingSettings,
    UavSpec,
)
from uavcov.common.schema import AGENT_STATES, Assignment, Progress, Telemetry, Track
from uavcov.ground.mission_control import FleetSettings, MissionControl
from uavcov.ground.mission_record import load_record
from uavcov.ground.planner import plan_mission
from uavcov.ground.station import StationOptions, run_station
from uavcov.onboard.agent_node import AgentOptions, run_agent
from uavcov.onboard.autopilot import FakeAutopilot
from uavcov.onboard.flight import FlightMission

FRAME = EnuFrame(45.0, 7.6, 120.0)


def assignment(uav: int = 1) -> Assignment:
    return Assignment(
        uav=uav, mission="bf", mission_id="bf-1", revision=0, origin_lat_deg=45.0,
        origin_lon_deg=7.6, origin_alt_m=120.0, base_enu_m=(0.0, 0.0), pad_enu_m=(0.0, 0.0),
        poi_ids=(1, 2, 3), pois_enu_m=((100.0, 0.0), (200.0, 0.0), (200.0, 200.0)),
        no_fly_enu_m=(), altitude_m=40.0, speed_mps=10.0, endurance_s=1800.0,
        takeoff_delay_s=0.0, land_on_clearance=False, hold_timeout_s=600.0, ga="paper",
        population=None, generations=None, time_budget_s=None, clearance_m=5.0, seed=1)


def control() -> MissionControl:
    mc = MissionControl({1: assignment()}, started_s=0.0)
    mc.on_alive(1, True, 0.0)
    return mc


def progress(seq: int, state: str, event: str = "state", poi: int | None = None,
             sent: float | None = None) -> Progress:
    return Progress(uav=1, mission_id="bf-1", revision=0, seq=seq, event=event, state=state,
                    poi_id=poi, visited=() if poi is None else (poi,), message="",
                    t_s=float(seq), sent_unix_s=1000.0 + seq if sent is None else sent)


def geo(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = FRAME.to_geodetic([[e, n]])[0]
    return float(lat), float(lon)


def telemetry(t_s: float, e: float, n: float) -> Telemetry:
    lat, lon = geo(e, n)
    return Telemetry(uav=1, mission="bf", mission_id="bf-1", t_s=t_s, lat_deg=lat,
                     lon_deg=lon, alt_m=40.0, vel_enu_mps=(10.0, 0.0, 0.0), pos_std_m=0.3,
                     vel_std_mps=0.1, mode="AUTO", armed=True, battery_pct=90.0,
                     current_seq=2, visited=(), sent_unix_s=1.0)


def track(points: list[tuple[float, float, float]], mission_id: str = "bf-1") -> Track:
    return Track(uav=1, mission_id=mission_id,
                 points=tuple((t, *geo(e, n), 40.0) for t, e, n in points),
                 sent_unix_s=2000.0)


def path(t_s: float) -> tuple[float, float]:
    """Where the UAV is at ``t_s``: 10 m/s east for 20 s, then north (a corner at 200 m)."""
    return (10.0 * t_s, 0.0) if t_s <= 20.0 else (200.0, 10.0 * (t_s - 20.0))


def flown(mc: MissionControl, ts: list[float]) -> None:
    for t in ts:
        mc.on_telemetry(telemetry(t, *path(t)), 10.0 + t)


def steps(mc: MissionControl) -> tuple[float, float]:
    """The flown track's longest step: in vehicle time (s) and on the ground (m)."""
    tr = mc.tracks()[1]
    return (float(np.diff(tr[:, 0]).max()),
            float(np.hypot(*np.diff(tr[:, 1:3], axis=0).T).max()))


# ---- progress delivered again -----------------------------------------------------------------


def test_a_progress_delivered_again_changes_nothing() -> None:
    mc = control()
    mc.on_progress(progress(1, "flying"), 1.0)
    assert [e.kind for e in mc.on_progress(progress(2, "flying", "visited", 1), 2.0)] == \
        ["poi_visited"]
    mc.on_progress(progress(3, "returning"), 3.0)
    for seq, state, event, poi in ((1, "flying", "state", None),
                                   (2, "flying", "visited", 1)):  # the outbox, again
        assert mc.on_progress(progress(seq, state, event, poi), 4.0) == []
    assert mc.uavs[1].state == "returning"  # not back to flying
    assert [e.kind for e in mc.on_progress(progress(4, "landed"), 5.0)] == ["state"]


def test_the_progress_seen_survives_a_ground_restart() -> None:
    mc = control()
    for seq in (1, 2, 3, 5):
        mc.on_progress(progress(seq, "flying"), 1.0)
    mc.on_progress(progress(6, "returning"), 2.0)
    doc = json.loads(json.dumps(mc.snapshot()))
    assert doc["uavs"]["1"]["progress_seqs"] == [[1, 3], [5, 6]]  # compact runs
    again = MissionControl.restore(doc, fleet=FleetSettings(), tracks={}, now_s=3.0)
    again.on_alive(1, True, 3.0)
    assert again.on_progress(progress(2, "flying"), 4.0) == []
    assert again.uavs[1].state == "returning"
    assert [e.kind for e in again.on_progress(progress(4, "returning", "visited", 2),
                                              5.0)] == ["poi_visited"]  # never seen: taken
    older = {k: v for k, v in doc["uavs"]["1"].items()
             if k not in ("progress_seqs", "progress_sent_s")}
    plain = MissionControl.restore({**doc, "uavs": {"1": older}}, fleet=FleetSettings(),
                                   tracks={}, now_s=3.0)  # a snapshot from before: nothing seen
    assert plain.uavs[1].progress_seqs == set()


def test_an_agent_that_lost_its_outbox_numbers_from_1_again_and_is_still_heard() -> None:
    mc = control()
    for seq in (1, 2, 3):
        mc.on_progress(progress(seq, "flying", sent=1000.0 + seq), 1.0)
    # a new run without its outbox: seq 1 again, sent after everything heard before
    events = mc.on_progress(progress(1, "waiting", sent=5000.0), 2.0)
    assert [e.kind for e in events] == ["state"]
    assert mc.uavs[1].state == "waiting"
    assert mc.on_progress(progress(1, "waiting", sent=5000.0), 3.0) == []  # its own copy


def test_progress_of_another_mission_is_still_dropped_with_an_event() -> None:
    mc = control()
    p = Progress(uav=1, mission_id="old", revision=0, seq=1, event="state", state="flying",
                 poi_id=None, visited=(), message="", t_s=1.0, sent_unix_s=1.0)
    assert [e.kind for e in mc.on_progress(p, 1.0)] == ["dropped"]
    assert mc.uavs[1].progress_seqs == set()


# ---- the track flown out of reach -------------------------------------------------------------


def test_a_track_fills_the_hole_past_the_last_position_and_flown_m_follows_the_corner() -> None:
    mc = control()
    flown(mc, [0.5 * k for k in range(21)])           # 0-10 s, live
    gap = [float(t) for t in range(12, 31, 2)]         # 12-30 s out of reach, every 2 s
    events = mc.on_track(track([(t, *path(t)) for t in gap]), 50.0)
    assert [e.kind for e in events] == ["track_backfill"]
    assert events[0].data == {"points": len(gap), "from_t_s": 12.0, "to_t_s": 30.0}
    assert mc.uavs[1].last_enu_m == pytest.approx(path(30.0), abs=0.01)
    flown(mc, [31.0 + 0.5 * k for k in range(10)])    # live again
    true_m = 200.0 + 10.0 * (35.5 - 20.0)
    st = mc.uavs[1]
    assert st.flown_m == pytest.approx(true_m, abs=1.0)  # a chord would be 40 m shorter
    dt, dm = steps(mc)
    assert dt <= 2.0
    assert dm <= 21.0
    assert mc.report(60.0)["uavs"][0]["flown_distance_m"] == pytest.approx(true_m, abs=1.0)


def test_a_track_after_live_telemetry_resumed_fills_the_hole_between() -> None:
    mc = control()
    flown(mc, [0.5 * k for k in range(21)])           # 0-10 s
    flown(mc, [31.0 + 0.5 * k for k in range(10)])    # 31-35.5 s: a chord across the hole
    chord = mc.uavs[1].flown_m
    events = mc.on_track(track([(float(t), *path(t)) for t in range(12, 31, 2)]), 50.0)
    assert events[0].data["points"] == 10
    times = mc.tracks()[1][:, 0]
    assert list(times) == sorted(times)
    assert steps(mc)[0] <= 2.0
    true_m = 200.0 + 10.0 * (35.5 - 20.0)
    assert mc.uavs[1].flown_m == pytest.approx(true_m, abs=1.0)
    assert mc.uavs[1].flown_m > chord + 30.0


def test_a_track_delivered_again_or_over_a_stretch_the_ground_has_changes_nothing() -> None:
    mc = control()
    flown(mc, [0.5 * k for k in range(41)])           # 0-20 s, all of it live
    before = (mc.uavs[1].flown_m, len(mc.uavs[1].track))
    covered = track([(float(t), *path(t)) for t in range(1, 20, 2)])  # odd seconds: new t_s
    assert mc.on_track(covered, 30.0) == []
    assert (mc.uavs[1].flown_m, len(mc.uavs[1].track)) == before
    out = track([(float(t), *path(t)) for t in range(22, 31, 2)])
    assert mc.on_track(out, 31.0)
    after = (mc.uavs[1].flown_m, len(mc.uavs[1].track))
    assert mc.on_track(out, 32.0) == []                # the same again (an outbox resend)
    assert (mc.uavs[1].flown_m, len(mc.uavs[1].track)) == after


def test_a_track_of_another_mission_is_dropped_and_a_first_one_starts_the_track() -> None:
    mc = control()
    assert [e.kind for e in mc.on_track(track([(1.0, 0.0, 0.0)], "old"), 1.0)] == ["dropped"]
    assert mc.uavs[1].track == []
    assert mc.on_track(track([(1.0, 10.0, 0.0), (3.0, 30.0, 0.0)]), 2.0)
    assert mc.uavs[1].flown_m == pytest.approx(20.0, abs=0.1)
    flown(mc, [4.0])  # at 40 m east: 10 m on from the track's last point
    assert mc.uavs[1].flown_m == pytest.approx(30.0, abs=0.1)
    assert math.isclose(mc.tracks()[1][-1, 0], 4.0)


# ---- the whole path: an agent out of reach and back, and the ground station's record -----------


class RadioLink:
    """An agent's session behind a radio link the test cuts: while ``cut`` nothing crosses
    (its puts are lost, samples for it are not delivered); once the lease runs out
    (:meth:`expire`) each side sees the other's liveliness go; :meth:`restore` brings
    link and liveliness back."""

    def __init__(self, bus: MemoryBus) -> None:
        self.bus = bus
        self.cut = False
        self.expired = False
        self.lost = 0
        self._token_key: str | None = None
        self._token: Any = None
        self._watches: list[tuple[AliveCallback, dict[str, bool]]] = []

    def put(self, key: str, payload: bytes) -> None:
        if self.cut:
            self.lost += 1
        else:
            self.bus.put(key, payload)

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Any:
        return self.bus.subscribe(key_expr,
                                  lambda k, p: None if self.cut else callback(k, p))

    def declare_alive(self, key: str) -> Any:
        self._token_key, self._token = key, self.bus.declare_alive(key)
        return self._token

    def watch_alive(self, key_expr: str, callback: AliveCallback) -> Any:
        state: dict[str, bool] = {}

        def seen(key: str, alive: bool) -> None:
            state[key] = alive
            if not self.expired:
                callback(key, alive)

        self._watches.append((callback, state))
        return self.bus.watch_alive(key_expr, seen)

    def expire(self) -> None:
        self.expired = True
        self._token.undeclare()
        for callback, state in self._watches:
            for key, alive in list(state.items()):
                if alive:
                    callback(key, False)

    def restore(self) -> None:
        self.cut = self.expired = False
        assert self._token_key is not None
        self._token = self.bus.declare_alive(self._token_key)
        for callback, state in self._watches:
            for key, alive in list(state.items()):
                if alive:
                    callback(key, True)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


class DarkVehicle:
    """A FakeAutopilot at the mission's home whose link goes dark after ``cut_at_seq``
    mission items: cut, the lease runs out 2 vehicle s later, back 10 s after the cut."""

    def __init__(self, link: RadioLink, cut_at_seq: int = 4) -> None:
        self.link, self.cut_at_seq = link, cut_at_seq
        self.fake: FakeAutopilot | None = None
        self.cut_s: float | None = None
        self.back_s: float | None = None

    def clock(self) -> float:
        return self.fake.time_s if self.fake is not None else 0.0

    @contextlib.contextmanager
    def __call__(self, mission: FlightMission) -> Iterator[FakeAutopilot]:
        fake = self.fake = FakeAutopilot(mission.home_lat_deg, mission.home_lon_deg, step_s=1.0)
        poll = fake.poll

        def polled(timeout_s: float) -> list[Any]:
            events = poll(timeout_s)
            t = fake.time_s
            if self.cut_s is None and fake.current_seq >= self.cut_at_seq:
                self.cut_s, self.link.cut = t, True
            elif self.cut_s is not None and not self.link.expired and self.back_s is None \
                    and t >= self.cut_s + 2.0:
                self.link.expire()
            elif self.link.expired and t >= self.cut_s + 10.0:  # type: ignore[operator]
                self.back_s = t
                self.link.restore()
            return events

        fake.poll = polled  # type: ignore[method-assign]
        with fake:
            yield fake


def test_an_agent_out_of_reach_mid_tour_is_recorded_whole_by_the_ground_station(
        tmp_path: Path) -> None:
    mission = Mission(
        name="dark", source="dark.toml", frame=EnuFrame(45.0, 7.6),
        area=Polygon([(0, 0), (900, 0), (900, 300), (0, 300)]), no_fly=(),
        base_m=(-20.0, -20.0), footprint=parse_footprint("circle:80"),
        mesh=MeshSettings(pois=14), allocation=AllocationSettings(mode="kmeans"),
        fleet=(UavSpec(1, 10.0, 1800.0, 30.0),), seed=4, routing=RoutingSettings(ga="paper"))
    plan = plan_mission(mission)
    net = MemoryNetwork()
    link = RadioLink(net.session())
    vehicle = DarkVehicle(link)
    statuses: list[int] = []
    threads: list[threading.Thread] = []

    def agent() -> None:
        statuses.append(run_agent(
            link, AgentOptions(uav_id=1, namespace="test", store_dir=tmp_path / "store"),
            vehicle, clock=vehicle.clock, query_timeout_s=0.1, requery_s=0.1,
            flush_timeout_s=0.1, final_wait_s=0.1))

    def on_ready() -> None:
        threads.append(threading.Thread(target=agent, daemon=True))
        threads[0].start()

    state = tmp_path / "state"
    status = run_station(plan, net.session(), StationOptions(
        state_dir=state, namespace="test", timeout_s=60.0, figure=False),
        on_ready=on_ready, out=io.StringIO())
    threads[0].join(timeout=30.0)
    link.bus.close()

    assert status == 0
    assert statuses == [0]
    assert vehicle.back_s is not None  # the outage was mid-tour, and ended in it
    assert link.lost > 0               # what was put into the dead link was lost ...
    report = json.loads((state / "report.json").read_text())
    assert report["complete"]          # ... and still everything reached the record
    assert report["pois_visited"] == report["pois"] == 14
    events = [json.loads(line) for line in (state / "events.jsonl").read_text().splitlines()]
    states = [(e["from"], e["to"]) for e in events if e["kind"] == "state"]
    steps_to = [AGENT_STATES.index(to) for _, to in states]
    assert steps_to == sorted(set(steps_to))  # forward only, none twice (no stale copy)
    assert states[-1][1] == "done"
    assert [e["kind"] for e in events].count("track_backfill") >= 1
    rows = [json.loads(line) for line in (state / "telemetry.jsonl").read_text().splitlines()]
    backfill = [r for r in rows if r.get("backfill")]
    assert backfill
    assert all(r["kind"] == "track" for r in backfill)
    record = load_record(state)
    tr = record.tracks[1]
    assert float(np.diff(tr.t_s).max()) <= 2.0  # no straight-line gap across the outage
    assert tr.t_s.min() < vehicle.cut_s < vehicle.back_s < tr.t_s.max()  # type: ignore[operator]
    (uav,) = report["uavs"]
    assert uav["flown_distance_m"] == pytest.approx(tr.flown_m, rel=0.02)
