"""Soak (issue 6): 20 agents fly a full mission at high speedup over loopback Zenoh while
a seeded chaos schedule SIGKILLs flying agents (each with its simulator) and restarts
some of them; no PoI is lost and no process leaks memory.

What runs: a ground station (``python -m uavcov.ground start``) on a 20-UAV mission this
test writes (a 1.5 km square, 180 PoIs), and 20 agents (``python -m uavcov.onboard``),
each in its own process group with its own built-in simulator. Once every UAV is flying
(the warm-up), ``KILLS`` times, after a random pause, a random flying agent that has
visited PoIs and still has some to go is SIGKILLed with its simulator; the ground gives it
up and re-plans its unvisited PoIs onto the others. ``RESTARTS`` of the killed ids are
started again after a random delay; the ground takes each back as a fresh UAV. At least
``MIN_ALIVE`` agents are in service at any time. The schedule draws from
``random.Random(SEED)`` (``UAVCOV_SOAK_SEED`` overrides it); every wait is a condition on
the ground's output with a deadline.

Asserted (one soak run, module fixture ``soak``, shared by the tests): the ground exits
0; ``report.json`` has every PoI visited (coverage 1.0), the fleet counting each PoI once
(``pois_visited`` = the number of PoIs, the ``poi_visited`` events cover every PoI),
nothing unassigned; one re-plan per kill, recorded in the report's ``replans``, moving
exactly the killed UAV's unvisited PoIs to others; every restarted id rejoined; the
agents never killed are ``done`` and exit 0.

Memory: the RSS (``/proc/PID/status`` VmRSS) of the ground station, of every agent that
lives through the whole mission and of its simulator is sampled every 0.5 s. Baseline:
the median of the first 2 s after the warm-up; end: the median of the last 2 s before the
last UAV is done. Each agent and simulator must grow by less than 10 %. The ground
accumulates the flown tracks (``UavStatus.track``: a row every 0.5 vehicle s per UAV,
whatever the speedup), so its growth is checked both raw and beyond them (rows kept after
the warm-up, from ``mission.db``, times the bytes a row takes, measured with
tracemalloc). Before the tracks were thinned to 2 Hz (they kept every 10 Hz fix) the
ground's raw growth was +16-18 %. Figures are printed and written to ``soak-rss.json``
in the run's folder.

Speedup: each agent and simulator costs CPU in proportion to the messages per wall
second (the vehicle streams 10 Hz of vehicle time: 100 per wall s at 10x); 20 of them at
5x uncapped took about 1.9 of 2 cores, and a starved agent loses its vehicle's heartbeat
(3 wall s) and aborts. So the simulators run with ``--max-wall-hz 10`` (no stream more
often than 10 per wall s; the model still steps every 0.1 vehicle s) and the default is
10x (``UAVCOV_SOAK_SPEEDUP``, ``UAVCOV_SOAK_MAX_WALL_HZ``); the chaos pauses are in
vehicle time (4-16 s before a kill, 8-24 s to a restart). At 20x this mission is too
short for 5 kills of UAVs with work left. The low altitudes keep the one-at-a-time
landings short.

No PoI is flown twice (``test_no_poi_is_flown_twice``): this soak found that a
restarted agent could fly a stale revision (the ground re-put the pre-rejoin assignment
on the rejoin, and an agent still waiting took the first assignment queued, not the
newest) and that the ground dropped a restarted agent's telemetry as out of order (a new
simulator's clock starts at 0), then gave it up while it flew; both are fixed.

Outside the default suite (marker ``soak``); run it with::

    pytest -m soak tests/soak

(about 70 s on two cores).
"""

from __future__ import annotations

import json
import os
import random
import re
import sqlite3
import statistics
import subprocess
import threading
import time
import tracemalloc
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from fleet_support import Proc

from uavcov.ground.local_fleet import free_loopback_port

pytestmark = pytest.mark.soak

SEED = int(os.environ.get("UAVCOV_SOAK_SEED", "6"))
N_UAVS = 20
POIS = 180
SIDE_M = 1500.0
SPEEDUP = os.environ.get("UAVCOV_SOAK_SPEEDUP", "10")
#: each simulator's stream cap, messages per wall s (``uav-sim --max-wall-hz``)
MAX_WALL_HZ = os.environ.get("UAVCOV_SOAK_MAX_WALL_HZ", "10")
SPEED_MPS = 10.0
ENDURANCE_S = 3000.0  # the simulators' battery too (--battery-s)
ALTITUDE_M = 6.0  # low (and 0.25 m apart): the landings, one at a time, are short
KILLS = 5
RESTARTS = 3
MIN_ALIVE = 12
RSS_EVERY_S = 0.5
RSS_GROWTH_LIMIT = 0.10
MISSION_TIMEOUT_S = 240.0  # the ground's and the agents' --timeout

#: a status-block row: "  UAV   3  flying             AUTO    PoIs    2/9  ..."
STATUS_ROW = re.compile(r"^\s+UAV\s+(\d+)\s+(.*?)\s+PoIs\s+(\d+)/(\d+)\s")
FLYING = re.compile(r"\bUAV (\d+): \S+ -> flying$")
GIVEN_UP = re.compile(r"\bUAV (\d+) given up \(")


def soak_mission(path: Path) -> None:
    """The mission file: 20 UAVs, a 1.5 km square, 180 PoIs, the base in the middle."""
    uavs = "\n".join(f"[[uav]]\nid = {i}\nspeed_mps = {SPEED_MPS}\n"
                     f"endurance_s = {ENDURANCE_S}\naltitude_m = {ALTITUDE_M}\n"
                     for i in range(1, N_UAVS + 1))
    path.write_text(f"""version = 1
name = "soak-{N_UAVS}"
seed = {SEED}

[frame]
coordinates = "local"
origin_lat_deg = 45.0
origin_lon_deg = 7.6

[region]
outer = [[0.0, 0.0], [{SIDE_M}, 0.0], [{SIDE_M}, {SIDE_M}], [0.0, {SIDE_M}]]

[base]
position = [{SIDE_M / 2}, {SIDE_M / 2}]

[sensor]
footprint = "circle:70"

[meshing]
pois = {POIS}
max_iterations = 30

[allocation]
mode = "kmeans"

[routing]
ga = "paper"

{uavs}""")


# ---- memory -------------------------------------------------------------------------------


def rss_kib(pid: int) -> int | None:
    """VmRSS of ``pid`` (KiB), None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None  # a zombie has no VmRSS


def group_members(pgid: int) -> list[int]:
    """The pids of process group ``pgid`` (an agent and its simulator)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid:  # state, ppid, pgrp, ...
            out.append(int(entry))
    return out


class RssSampler:
    """Samples the RSS of named pids every ``RSS_EVERY_S`` on a thread."""

    def __init__(self) -> None:
        self.pids: dict[str, int] = {}
        self.samples: dict[str, list[tuple[float, int]]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def watch(self, name: str, pid: int) -> None:
        with self._lock:
            self.pids[name] = pid
            self.samples.setdefault(name, [])

    def forget(self, name: str) -> None:
        with self._lock:
            self.pids.pop(name, None)
            self.samples.pop(name, None)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while not self._stop.wait(RSS_EVERY_S):
            now = time.monotonic()
            with self._lock:
                for name, pid in self.pids.items():
                    kib = rss_kib(pid)
                    if kib is not None:
                        self.samples[name].append((now, kib))

    def growth(self, name: str, base_t: float, end_t: float) -> dict[str, float]:
        """Baseline: the median of the samples of the first 2 s from ``base_t``; end: the
        median of the last 2 s before ``end_t``; peak: the largest in between."""
        with self._lock:
            s = [(t, k) for t, k in self.samples[name] if base_t <= t <= end_t]
        assert len(s) >= 10, f"{name}: only {len(s)} RSS samples in the window"
        base = statistics.median(k for t, k in s if t <= s[0][0] + 2.0)
        end = statistics.median(k for t, k in s if t >= s[-1][0] - 2.0)
        peak = max(k for _, k in s)
        return {"baseline_mib": round(base / 1024, 1), "end_mib": round(end / 1024, 1),
                "peak_mib": round(peak / 1024, 1), "growth": round(end / base - 1.0, 4),
                "peak_growth": round(peak / base - 1.0, 4), "samples": len(s)}


def track_rows(db: Path) -> int:
    """The flown-track rows the ground has committed to its mission database so far (it
    keeps the same rows in memory: ``UavStatus.track``)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        return int(con.execute("SELECT count(*) FROM track").fetchone()[0])
    finally:
        con.close()


def track_row_bytes() -> float:
    """The Python heap one in-memory track row takes (a tuple of 7 floats, the altitude
    twice, in a list), as the ground builds it in ``MissionControl.on_telemetry``."""
    rng = random.Random(0)
    tracemalloc.start()
    try:
        rows = []
        for i in range(20_000):
            alt = rng.uniform(5.0, 15.0)
            rows.append((i / 10, rng.uniform(0, SIDE_M), rng.uniform(0, SIDE_M), alt,
                         45.0 + rng.random() * 1e-2, 7.6 + rng.random() * 1e-2, alt))
        size, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return size / len(rows)


# ---- the fleet as the ground sees it -------------------------------------------------------


@dataclass
class UavView:
    state: str = "not joined"
    offline: bool = False
    visited: int = 0
    assigned: int = 0


@dataclass
class FleetView:
    """The ground's stdout, parsed as it comes: each UAV's latest status row, the UAVs
    seen taking off, and every line (to look for an event after a given line)."""

    gs: Proc
    uavs: dict[int, UavView] = field(default_factory=dict)
    took_off: set[int] = field(default_factory=set)
    given_up: set[int] = field(default_factory=set)
    last_done_s: float = 0.0  # when the latest "-> done" line was read (monotonic)
    seen: int = 0

    def update(self) -> None:
        lines = self.gs.lines[self.seen:]
        self.seen += len(lines)
        for line in lines:
            if (m := STATUS_ROW.match(line)) is not None:
                uav = int(m.group(1))
                v = self.uavs.setdefault(uav, UavView())
                v.state = m.group(2).split()[0]
                v.offline = "(offline)" in m.group(2)
                v.visited, v.assigned = int(m.group(3)), int(m.group(4))
            elif (m := FLYING.search(line)) is not None:
                self.took_off.add(int(m.group(1)))
            elif (m := GIVEN_UP.search(line)) is not None:
                self.given_up.add(int(m.group(1)))
            elif line.endswith(" -> done"):
                self.last_done_s = time.monotonic()

    def find(self, pred: Callable[[str], bool], start: int) -> str | None:
        for line in self.gs.lines[start:]:
            if pred(line):
                return line
        return None


# ---- the soak ----------------------------------------------------------------------------


@dataclass
class SoakRun:
    """What one soak run left: its folder, the ground's exit status and stdout, the
    chaos (killed ids in order, restarted ids), the exit statuses of the agents never
    killed and the RSS figures per process."""

    folder: Path
    ground_status: int
    ground_lines: list[str]
    killed: list[int]
    restarted: list[int]
    survivors_status: dict[int, int | None]
    rss: dict[str, dict[str, float]]
    wall_s: dict[str, float]

    @property
    def report(self) -> dict[str, Any]:
        doc: dict[str, Any] = json.loads((self.folder / "state" / "report.json").read_text())
        return doc

    @property
    def events(self) -> list[dict[str, Any]]:
        with (self.folder / "state" / "events.jsonl").open() as f:
            return [json.loads(line) for line in f]


def start_agent(procs: list[Proc], folder: Path, uav: int, port: int, run: int) -> Proc:
    p = Proc(["-m", "uavcov.onboard", "--id", str(uav), "--connect", f"tcp/127.0.0.1:{port}",
              "--speedup", SPEEDUP, "--timeout", str(MISSION_TIMEOUT_S),
              f"--sim-arg=--battery-s={ENDURANCE_S:g}", "--sim-arg=--rtl-alt-m=5",
              f"--sim-arg=--max-wall-hz={MAX_WALL_HZ}"],
             folder, folder / f"agent-{uav}-{run}.err")
    procs.append(p)
    return p


def wait_until(cond: Callable[[], bool], timeout_s: float, what: str,
               idle: Callable[[], None] = lambda: None) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        idle()
        time.sleep(0.1)


def stop_all(procs: list[Proc]) -> None:
    """SIGTERM every process still running first, then stop each (its group too)."""
    for p in procs:
        if p.proc.poll() is None:
            p.proc.terminate()
    for p in procs:
        p.stop()


def fly_soak(folder: Path, procs: list[Proc]) -> SoakRun:
    t_start = time.monotonic()
    rng = random.Random(SEED)
    mission = folder / "soak.toml"
    soak_mission(mission)
    port = free_loopback_port()
    gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
               f"tcp/127.0.0.1:{port}", "--state-dir", str(folder / "state"),
               "--timeout", str(MISSION_TIMEOUT_S), "--no-figure", "--status-interval", "0.5",
               "--lost-after", "1", "--telemetry-timeout", "15", "--takeoff-stagger", "2",
               "--altitude-separation", "0.25"], folder, folder / "ground.err")
    procs.append(gs)
    gs.wait_for(lambda line: line.startswith("ground station on"), 120)
    agents = {uav: start_agent(procs, folder, uav, port, 1) for uav in range(1, N_UAVS + 1)}
    view = FleetView(gs)
    rss = RssSampler()
    rss.watch("ground", gs.proc.pid)
    rss.start()
    killed: list[int] = []
    restarted: dict[int, Proc] = {}
    try:
        # warm-up: every UAV airborne on its tour
        wait_until(lambda: len(view.took_off | view.given_up) == N_UAVS, 180,
                   "every UAV to take off", view.update)
        assert not view.given_up, f"UAVs given up before the chaos: {view.given_up}"
        for uav, p in agents.items():
            sims = [pid for pid in group_members(p.proc.pid) if pid != p.proc.pid]
            assert len(sims) == 1, f"agent {uav}: process group {sims}"
            rss.watch(f"agent-{uav}", p.proc.pid)
            rss.watch(f"sim-{uav}", sims[0])
        t_warm = time.monotonic()
        rows_warm = track_rows(folder / "state" / "mission.db")
        print(f"\n{t_warm - t_start:6.1f} s  warm-up over: every UAV flying")

        # chaos
        restart_after = set(rng.sample(range(KILLS), RESTARTS))
        pending: list[tuple[float, int]] = []  # (when, uav) to restart
        kill_line: dict[int, int] = {}  # uav -> the ground's line count at its kill

        def restart_due() -> None:
            for when, uav in list(pending):
                if time.monotonic() >= when:
                    pending.remove((when, uav))
                    restarted[uav] = start_agent(procs, folder, uav, port, 2)
                    print(f"{time.monotonic() - t_start:6.1f} s  chaos: restarted agent {uav}")

        def idle() -> None:
            view.update()
            restart_due()

        def in_service() -> int:
            return N_UAVS - len(killed) + len(restarted)

        def victims() -> list[int]:
            view.update()
            return sorted(uav for uav, p in agents.items()
                          if uav not in killed and p.proc.poll() is None
                          and (v := view.uavs.get(uav)) is not None and v.state == "flying"
                          and not v.offline and v.visited >= 2 and v.assigned - v.visited >= 3)

        def seen_after(text: str, start: int) -> Callable[[], bool]:
            return lambda: view.find(lambda line: text in line, start) is not None

        for k in range(KILLS):
            pause = time.monotonic() + rng.uniform(4.0, 16.0) / float(SPEEDUP)
            wait_until(lambda: time.monotonic() >= pause, 10, "the pause", idle)  # noqa: B023
            wait_until(lambda: bool(victims()), 60, f"a victim for kill {k + 1}", idle)
            assert in_service() - 1 >= MIN_ALIVE
            uav = rng.choice(victims())
            kill_line[uav] = len(gs.lines)
            agents[uav].kill_group()
            killed.append(uav)
            rss.forget(f"agent-{uav}")
            rss.forget(f"sim-{uav}")
            print(f"{time.monotonic() - t_start:6.1f} s  chaos: killed agent {uav} "
                  f"({in_service()} in service)")
            wait_until(seen_after(f"re-plan (UAV {uav}:", kill_line[uav]), 30,
                       f"the re-plan of UAV {uav}", idle)
            if k in restart_after:
                pending.append((time.monotonic() + rng.uniform(8.0, 24.0) / float(SPEEDUP),
                                uav))
        wait_until(lambda: not pending, 10, "the restarts", idle)
        for uav in restarted:
            wait_until(seen_after(f"UAV {uav} is back", kill_line[uav]), 60,
                       f"UAV {uav} to rejoin", idle)

        # the end: every UAV done, failed or lost; the ground writes the report and exits
        wait_until(lambda: gs.proc.poll() is not None, MISSION_TIMEOUT_S,
                   "the end of the mission", idle)
        status = gs.finish(10)
        view.update()
        t_exit = time.monotonic()
        # the last UAV done: the report and the tracks are written after it
        t_end = view.last_done_s or t_exit
        for p in restarted.values():  # still flying if given up again (see the docstring)
            if p.proc.poll() is None:
                p.proc.terminate()
        # each agent done waits up to 30 s for a vanished ground station before exiting
        survivors = {uav: p for uav, p in agents.items() if uav not in killed}
        survivors_status: dict[int, int | None] = {}
        for uav, p in survivors.items():
            try:
                survivors_status[uav] = p.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                survivors_status[uav] = None
    finally:
        rss.stop()
    figures = {name: rss.growth(name, t_warm, t_end) for name in sorted(rss.samples)}
    # what the ground legitimately accumulates: one track row per telemetry fix
    g = figures["ground"]
    g["track_rows"] = track_rows(folder / "state" / "mission.db") - rows_warm
    g["track_row_bytes"] = round(track_row_bytes(), 1)
    g["tracks_mib"] = round(g["track_rows"] * g["track_row_bytes"] / 2**20, 1)
    g["growth_beyond_tracks"] = round(
        (g["end_mib"] - g["tracks_mib"]) / g["baseline_mib"] - 1.0, 4)
    wall = {"warm_up_s": round(t_warm - t_start, 1), "mission_s": round(t_end - t_start, 1),
            "ground_exit_s": round(t_exit - t_start, 1)}
    timeline = [(round(t - t_start, 1), round(k / 1024, 1)) for t, k in rss.samples["ground"]]
    (folder / "soak-rss.json").write_text(json.dumps(
        {"wall": wall, "rss": figures, "ground_rss_mib_by_wall_s": timeline}) + "\n")
    worst = max(figures, key=lambda n: figures[n]["growth"])
    print(f"{t_end - t_start:6.1f} s  mission over (ground exit {status}); kills {killed}, "
          f"restarts {sorted(restarted)}")
    print(f"RSS growth after the warm-up, largest: {worst} "
          f"{100 * figures[worst]['growth']:+.1f} %")
    for name, f in figures.items():
        print(f"  {name:9} {f['baseline_mib']:6.1f} -> {f['end_mib']:6.1f} MiB "
              f"({100 * f['growth']:+5.1f} %, peak {100 * f['peak_growth']:+5.1f} %)")
    print(f"  ground: {g['track_rows']} track rows kept after the warm-up x "
          f"{g['track_row_bytes']:.0f} B = {g['tracks_mib']:.1f} MiB; growth beyond them "
          f"{100 * g['growth_beyond_tracks']:+.1f} %")
    return SoakRun(folder, status, list(gs.lines), killed, sorted(restarted),
                   survivors_status, figures, wall)


@pytest.fixture(scope="module")
def soak(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SoakRun]:
    """One soak run, shared by the tests below."""
    procs: list[Proc] = []
    try:
        yield fly_soak(tmp_path_factory.mktemp("soak"), procs)
    finally:
        stop_all(procs)


@pytest.mark.timeout(300)
def test_the_mission_completes_and_counts_every_poi_once(soak: SoakRun) -> None:
    assert soak.ground_status == 0, "\n".join(soak.ground_lines[-80:])
    report = soak.report
    assert report["complete"]
    assert report["coverage_fraction"] == 1.0
    assert report["pois"] == report["pois_visited"] == POIS
    assert report["unassigned"] == []
    visits = {e["poi"] for e in soak.events if e["kind"] == "poi_visited"}
    assert visits == set(range(POIS))


def test_every_kill_is_re_planned_and_every_restart_rejoins(soak: SoakRun) -> None:
    report, events = soak.report, soak.events
    assert len(soak.killed) == KILLS
    assert len(soak.restarted) == RESTARTS
    lost: dict[int, dict[str, Any]] = {}
    for e in events:  # the first loss of each killed UAV: its kill
        if e["kind"] == "uav_lost" and e["uav"] in soak.killed:
            lost.setdefault(e["uav"], e)
    assert set(lost) == set(soak.killed)
    for uav in soak.killed:
        assert lost[uav]["reason"].startswith("agent gone"), lost[uav]
        rp = next(r for r in report["replans"] if r["from_uav"] == uav)
        moved = [i for ids in rp["moved"].values() for i in ids]
        assert moved, rp
        assert sorted(moved) == sorted(lost[uav]["unvisited"]), rp
        assert str(uav) not in rp["moved"]
    assert len(report["replans"]) >= KILLS
    rejoined = {e["uav"] for e in events if e["kind"] == "rejoined"}
    assert rejoined == set(soak.restarted)
    by_uav = {u["uav"]: u for u in report["uavs"]}
    for uav, status in soak.survivors_status.items():
        assert by_uav[uav]["state"] == "done", by_uav[uav]
        assert status == 0, f"agent {uav} exit status {status}"


def test_no_agent_or_simulator_grows_its_rss_by_10_percent_after_the_warm_up(
        soak: SoakRun) -> None:
    expected = {f"{kind}-{uav}" for uav in soak.survivors_status for kind in ("agent", "sim")}
    assert set(soak.rss) - {"ground"} == expected
    leaking = {name: f for name, f in soak.rss.items()
               if name != "ground" and f["growth"] >= RSS_GROWTH_LIMIT}
    assert not leaking, leaking


def test_the_ground_grows_by_less_than_10_percent_beyond_its_flown_tracks(
        soak: SoakRun) -> None:
    g = soak.rss["ground"]
    assert g["track_rows"] > 0
    assert g["growth_beyond_tracks"] < RSS_GROWTH_LIMIT, g


def test_the_ground_grows_its_rss_by_less_than_10_percent_after_the_warm_up(
        soak: SoakRun) -> None:
    g = soak.rss["ground"]
    assert g["growth"] < RSS_GROWTH_LIMIT, g


def test_no_poi_is_flown_twice(soak: SoakRun) -> None:
    report = soak.report
    assert sum(u["pois_visited"] for u in report["uavs"]) == POIS
    per_poi: dict[int, list[int]] = {}
    for e in soak.events:
        if e["kind"] == "poi_visited":
            per_poi.setdefault(e["poi"], []).append(e["uav"])
    twice = {poi: uavs for poi, uavs in per_poi.items() if len(uavs) > 1}
    assert not twice, f"PoIs flown by two UAVs: {twice}"
