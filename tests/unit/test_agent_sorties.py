"""The agent flies an energy assignment sortie after sortie, swapping on its pad between
two, and an agent restarted between sorties flies none of its PoIs again. The ground is
faked on a MemoryNetwork, the vehicle by a FakeAutopilot whose battery drains in flight
and is swapped after a while on the ground (the simulator's ``--swap-after-s``)."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from uavcov.common.bus import MemoryBus, MemoryNetwork
from uavcov.common.keys import KeySpace
from uavcov.common.schema import (
    Assignment,
    AssignmentCamera,
    AssignmentEnergy,
    Capture,
    Command,
    CommandAck,
    Progress,
    Sortie,
    Tour,
    decode,
    encode,
)
from uavcov.onboard.agent_node import AgentOptions, run_agent
from uavcov.onboard.autopilot import FakeAutopilot, ItemKind
from uavcov.onboard.flight import FlightMission
from uavcov.onboard.sortie_book import SortieBook, SwapWait, restored

KEYS = KeySpace()

#: A battery of 5 Wh, 20 % reserve: a sortie may spend 4 Wh, about 144 s at 100 W.
SMALL_BATTERY = AssignmentEnergy(battery_wh=5.0, reserve_fraction=0.2, p_hover_w=110.0,
                                 p_cruise_w=100.0, cruise_mps=10.0, climb_j_per_m=0.0,
                                 descent_fraction=0.0, wind_mps=0.0, wind_from_deg=0.0,
                                 swap_s=60.0)


def assignment(**changes: Any) -> Assignment:
    """Fifteen PoIs in three rows up to ~470 m from the pad, south of the equator, west
    of Greenwich: more than one battery."""
    pois = tuple((float(x), float(y)) for y in (40.0, 140.0, 240.0)
                 for x in (60.0, 160.0, 260.0, 340.0, 400.0))
    a = Assignment(
        uav=1, mission="field", mission_id="m-1", revision=0, origin_lat_deg=-33.9,
        origin_lon_deg=-70.6, origin_alt_m=500.0, base_enu_m=(0.0, 0.0),
        pad_enu_m=(0.0, 0.0), poi_ids=tuple(range(20, 35)), pois_enu_m=pois,
        no_fly_enu_m=(), altitude_m=30.0, speed_mps=10.0, endurance_s=600.0,
        takeoff_delay_s=0.0, land_on_clearance=False, hold_timeout_s=600.0, ga="enhanced",
        population=None, generations=None, time_budget_s=0.2, clearance_m=10.0, seed=11,
        energy=SMALL_BATTERY)
    return dataclasses.replace(a, **changes)


class SwappingFake(FakeAutopilot):
    """Drains ``drain_pct`` per step while armed; ``swap_after`` steps after it is down
    and disarmed its battery is full again (None: never)."""

    def __init__(self, *args: Any, drain_pct: float, swap_after: int | None,
                 **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.drain_pct, self.swap_after = drain_pct, swap_after
        self.down_steps = 0
        self.swaps = 0
        self.uploads: list[tuple[int | None, ...]] = []

    def upload_mission(self, items: Any) -> None:
        super().upload_mission(items)
        self.uploads.append(tuple(it.poi_id for it in items if it.poi_id is not None))

    def poll(self, timeout_s: float) -> list[Any]:
        if self.armed:
            self.battery_pct = max(0.0, self.battery_pct - self.drain_pct + 0.1)
            self.down_steps = 0
        else:
            self.down_steps += 1
            if self.swap_after is not None and self.down_steps == self.swap_after \
                    and self.battery_pct < 90.0:
                self.battery_pct = 100.1  # the base class takes its 0.1 per step
                self.swaps += 1
        return super().poll(timeout_s)


class Vehicle:
    """The autopilot factory: one SwappingFake for the whole run (the same vehicle
    across its sorties), kept for the next run when ``fake`` is given."""

    def __init__(self, *, drain_pct: float = 1.5, swap_after: int | None = 5,
                 fake: SwappingFake | None = None) -> None:
        self.drain_pct, self.swap_after = drain_pct, swap_after
        self.fake = fake
        self.missions: list[FlightMission] = []

    @contextlib.contextmanager
    def __call__(self, mission: FlightMission) -> Iterator[FakeAutopilot]:
        self.missions.append(mission)
        if self.fake is None:
            self.fake = SwappingFake(mission.home_lat_deg, mission.home_lon_deg, step_s=1.0,
                                     drain_pct=self.drain_pct, swap_after=self.swap_after)
        yield self.fake

    def clock(self) -> float:
        return self.fake.time_s if self.fake is not None else 0.0


class Ground:
    """Serves the assignment; collects what the agent publishes; puts ``on_swapping``
    commands once each time the agent says it is swapping."""

    def __init__(self, net: MemoryNetwork, a: Assignment,
                 on_swapping: list[list[bytes]] | None = None) -> None:
        self.bus = net.session()
        self.a = a
        self.messages: list[Any] = []
        self.on_swapping = list(on_swapping or [])
        self.bus.serve(KEYS.assignment(1), lambda key: [(KEYS.assignment(1), encode(self.a))])
        for topic in ("tour", "progress", "sortie", "ack", "capture"):
            self.bus.subscribe(f"uavcov/uav/*/{topic}", self._collect)

    def _collect(self, key: str, payload: bytes) -> None:
        m = decode(payload, key)
        self.messages.append(m)
        if isinstance(m, Progress) and m.event == "state" and m.state == "swapping" \
                and self.on_swapping:
            for out in self.on_swapping.pop(0):
                self.bus.put(KEYS.command(1), out)

    def of(self, cls: type) -> list[Any]:
        return [m for m in self.messages if isinstance(m, cls)]

    def states(self) -> list[str]:
        return [p.state for p in self.of(Progress) if p.event == "state"]


def run(net: MemoryNetwork, vehicle: Vehicle, **opts: Any) -> int:
    bus: MemoryBus = net.session()
    try:
        return run_agent(bus, AgentOptions(uav_id=1, **opts), vehicle, clock=vehicle.clock,
                         query_timeout_s=0.1, requery_s=0.1, flush_timeout_s=0.1)
    finally:
        bus.close()


def command(seq: int, name: str) -> bytes:
    return encode(Command(uav=1, mission_id="m-1", seq=seq, command=name, sent_unix_s=1.0))


def test_a_share_longer_than_one_battery_is_flown_in_sorties_with_a_swap_between() -> None:
    net = MemoryNetwork()
    a = assignment(camera=AssignmentCamera(hold_s=1.0, yaw_deg=0.0, trigger="digicam",
                                           altitude_m=30.0, gsd_cm=1.0))
    ground = Ground(net, a)
    vehicle = Vehicle()
    assert run(net, vehicle) == 0

    (tour,) = ground.of(Tour)
    assert tour.sorties is not None
    assert len(tour.sorties) >= 2
    assert sorted(p for s in tour.sorties for p in s) == sorted(a.poi_ids)
    sorties = ground.of(Sortie)
    starts = [s for s in sorties if s.state == "flying"]
    ends = [s for s in sorties if s.state != "flying"]
    assert [s.index for s in starts] == [s.index for s in ends] == \
        list(range(1, len(tour.sorties) + 1))
    assert [s.poi_ids for s in starts] == list(tour.sorties)
    assert all(s.state == "done" and s.visited == s.poi_ids for s in ends)
    for s, predicted in zip(ends, tour.sortie_energy_wh or (), strict=True):
        assert s.predicted_wh == pytest.approx(predicted)
        assert s.used_wh is not None
        assert s.used_wh > 0
    # each sortie its own upload, each PoI in exactly one
    assert vehicle.fake is not None
    assert [tuple(u) for u in vehicle.fake.uploads] == list(tour.sorties)
    visited = [p.poi_id for p in ground.of(Progress) if p.event == "visited"]
    assert sorted(visited) == sorted(a.poi_ids)
    states = ground.states()
    assert states.count("swapping") == len(tour.sorties) - 1
    assert vehicle.fake.swaps == len(tour.sorties) - 1
    # a photo of every PoI reaches the ground, whichever sortie took it
    assert sorted(c.poi_id for c in ground.of(Capture)) == sorted(a.poi_ids)
    assert states[-2:] == ["landed", "done"]
    k = states.index("swapping")
    assert states[k - 1:k + 3] == ["landed", "swapping", "uploading", "ready"] or \
        states[k - 1:k + 2] == ["landed", "swapping", "uploading"]


def test_the_operators_swap_is_refused_while_the_battery_reads_low_and_rtl_there_ends_it(
        ) -> None:
    net = MemoryNetwork()
    ground = Ground(net, assignment(), on_swapping=[
        [command(1, "battery_swapped"), command(2, "rtl")]])
    vehicle = Vehicle(drain_pct=6.0, swap_after=None)  # a hungry one nobody swaps
    assert run(net, vehicle) == 0

    acks = {a.seq: a for a in ground.of(CommandAck)}
    assert not acks[1].accepted
    assert "needs" in acks[1].message
    assert "%" in acks[1].message
    assert acks[2].accepted
    assert ground.states()[-1] == "recalled"
    ends = [s for s in ground.of(Sortie) if s.state != "flying"]
    assert len(ends) == 1  # one sortie flown, then stopped on the pad


def test_battery_swapped_during_a_flight_is_refused_naming_what_it_does() -> None:
    a = assignment()
    wait = SwapWait(next_index=2, pois_left=4, need_pct=70.0, landed_pct=30.0)
    assert not wait.command("battery_swapped", 0.0).accepted
    assert wait.observe(armed=False, battery_pct=62.0)  # +32 points: a fresh battery
    assert wait.swapped is not None
    from uavcov.onboard.agent import route_rng
    from uavcov.onboard.flight import FlightCore
    from uavcov.onboard.sortie_missions import mission_from_sortie, solve_onboard_sorties

    plan = solve_onboard_sorties(a, a.poi_ids, route_rng(a), "test")
    core = FlightCore(mission_from_sortie(a, plan, 0))
    answer = core.command("battery_swapped", 0.0)
    assert not answer.accepted
    assert "not waiting for a battery swap" in answer.message


def test_an_agent_restarted_between_sorties_flies_only_what_is_left(tmp_path: Path) -> None:
    net = MemoryNetwork()
    a = assignment()
    first = Ground(net, a)
    vehicle = Vehicle(swap_after=None)
    # the first run stops while it waits for a swap nobody makes (its --timeout)
    status = run(net, vehicle, store_dir=tmp_path, timeout_s=3.0)
    assert status == 1
    assert "swapping" in first.states()
    flown = {p for s in first.of(Sortie) if s.state != "flying" for p in s.visited}
    assert flown
    assert flown < set(a.poi_ids)
    fake = vehicle.fake
    assert fake is not None
    fake.uploads.clear()
    fake.battery_pct, fake.down_steps, fake.swap_after = 40.0, 0, 5  # swapped soon
    swaps = fake.swaps
    first.bus.close()

    net2 = MemoryNetwork()
    second = Ground(net2, a)
    again = Vehicle(fake=fake)
    assert run(net2, again, store_dir=tmp_path) == 0
    before_seq = max(p.seq for p in first.of(Progress))
    states = [p.state for p in second.of(Progress) if p.event == "state" and p.seq > before_seq]
    # on its pad with a used battery: it waits for the swap before flying on
    assert states.index("swapping") < states.index("uploading")
    assert fake.swaps > swaps
    uploaded = {p for u in fake.uploads for p in u}
    assert uploaded == set(a.poi_ids) - flown  # nothing flown twice
    before = max(s.index for s in first.of(Sortie))
    sorties = second.of(Sortie)  # the earlier run's, delivered again, then the new ones
    assert {s.index for s in sorties if s.index <= before} == {s.index for s in
                                                               first.of(Sortie)}
    new = [s for s in sorties if s.index > before]
    assert min(s.index for s in new) == before + 1
    assert all(s.state == "done" for s in new if s.state != "flying")
    (tour,) = second.of(Tour)
    assert set(tour.poi_order) == set(a.poi_ids)
    assert second.states()[-1] == "done"


def test_the_sortie_book_numbers_on_and_measures_the_energy_used() -> None:
    book = SortieBook(1, "m-1", 50.0, last_index=2)
    s = book.start(revision=0, poi_ids=(5, 6, 7), predicted_wh=20.0, t_s=10.0,
                   battery_pct=100.0, sent_unix_s=1.0)
    assert s.index == 3
    assert s.state == "flying"
    end = book.end(visited=(1, 5, 7), t_s=200.0, battery_pct=60.0, sent_unix_s=2.0)
    assert end is not None
    assert end.state == "cut"
    assert end.visited == (5, 7)
    assert end.used_wh == pytest.approx(20.0)
    assert book.end(visited=(), t_s=0.0, battery_pct=None, sent_unix_s=0.0) is None
    back = restored([], [s, end])
    assert back.last_index == 3
    assert back.open_sortie is None
    assert back.flown == (((5, 7), 20.0),)
    assert restored([], [s]).open_sortie == s
    # a sortie an earlier run began: flown on, its energy not measured
    resumed = SortieBook(1, "m-1", 50.0, last_index=3, open_sortie=s)
    resumed.note_battery(80.0)
    end = resumed.end(visited=(5, 6, 7), t_s=300.0, battery_pct=40.0, sent_unix_s=3.0)
    assert end is not None
    assert end.used_wh is None
    assert end.state == "done"


def test_a_mission_per_sortie_starts_with_a_takeoff_and_ends_with_the_way_home() -> None:
    from uavcov.onboard.agent import route_rng
    from uavcov.onboard.sortie_missions import mission_from_sortie, solve_onboard_sorties

    a = assignment(energy=dataclasses.replace(SMALL_BATTERY, wind_mps=4.0,
                                              wind_from_deg=250.0))
    plan = solve_onboard_sorties(a, a.poi_ids, route_rng(a), "test")
    for k in range(plan.count):
        m = mission_from_sortie(a, plan, k)
        assert m.items[0].kind is ItemKind.TAKEOFF
        assert m.items[-1].kind is ItemKind.RETURN_TO_LAUNCH
        assert m.items[-2].kind is ItemKind.WAYPOINT  # over the pad: the way home
        assert m.items[-2].poi_id is None
        assert m.poi_ids == plan.poi_orders[k]
        # in the wind, legs flown at other ground speeds than the cruise speed
        assert any(it.kind is ItemKind.CHANGE_SPEED for it in m.items)
