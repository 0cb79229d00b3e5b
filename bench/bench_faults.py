"""Fault benchmark: losing a UAV and persisting the mission, against issue 6's budgets.

Prints one JSON object; every figure carries its budget and ``ratio`` (figure / budget,
<= 1 is within budget; ``ratio`` is of the median, ``ratio_max`` of the worst run):

* ``loss_kill``: scenario 2 (4 UAVs, 80 PoIs). 4 ``uav-agent`` processes (speedup 20,
  each with its built-in simulator) and ``ground-station start --lost-after 0``; the
  bench also opens its own Zenoh client session on the ground's router, subscribed to
  every ``uav/*/assignment``. Once the ground has printed 4 "-> flying" lines, one
  agent's whole process group (agent and simulator) is SIGKILLed (UAV 1, 2, 3, ... in
  turn). Measured, per run, on the wall clock (``time.time``, one machine): kill ->
  the ground's ``uav_lost`` event (its ``t_s`` in ``events.jsonl``, stamped when the
  ground handled the liveliness change): ``detect_s``, budget 2 s; that event -> the
  last surviving recipient's new-revision assignment arriving at the bench's
  subscriber: ``publish_after_detect_s``, budget 1 s (the ground's own ``replan`` event
  time is given too, ``replan_event_after_detect_s``). ``detect_stdout_s`` is the same
  detection seen as the ground's stdout line arriving at the bench (a cross-check; the
  ground prints a batch's events after publishing its assignments).
* ``loss_freeze``: the same, but the agent process alone is SIGSTOPped (its simulator
  flies on), so its TCP link stays open and its liveliness token only disappears when
  the router's Zenoh lease on that link expires. Ground and agents run with a
  ``--zenoh-config`` file setting ``transport/link/tx/lease`` to ``--lease-ms`` (3000;
  neither CLI has a lease flag) and the ground's default ``--telemetry-timeout`` (5 s),
  so the lease should fire first; each run's ``reason`` / ``mechanism`` says which one
  did. Budgets: detection lease + 1 s, re-plan published 1 s after. The stopped agent is
  SIGKILLed (with its simulator) afterwards.
* ``persistence_cpu``: the ground station's real message handling (``_Station`` of
  ``ground/station.py``, its main loop ``run``) on an in-memory bus, fed from another
  thread with synthetic traffic paced in real time: 50 UAVs (a 500-PoI plan of the same
  synthetic mission as bench_fleet.py's ``fleet_50``) each joining (liveliness), sending
  a ``flying`` progress, then 10 Hz telemetry for ``--cpu-window`` seconds (20), each
  visiting its PoIs evenly over the window (one ``visited`` progress per PoI and the
  telemetry's ``visited`` list, so events keep the state dirty and the snapshot is
  written every 0.5 s: persistence's worst case). Messages are encoded before the clock
  starts. Three variants of the same run: ``sqlite`` (the real ``MissionStore`` and the
  JSON Lines recorder: production), ``jsonl`` (a no-op store of the same interface, and
  the station's ``MissionControl.snapshot()`` not built either since only the store
  uses it; recorder kept: the reference) and ``none`` (that, and no recorder). Measured: the
  CPU time of the thread running the ground's main loop (``time.thread_time``: decoding,
  MissionControl, recorder and SQLite all run there; the bus callbacks that only
  enqueue, and Zenoh's own threads in a real ground, are left out, which makes the share
  an upper bound). Persistence share = (cpu_sqlite - cpu_jsonl) / cpu_sqlite, median of
  ``--cpu-rounds`` (2) rounds with the variants' order alternating; budget 5 %.
  ``recording_share`` (store and JSON Lines files against ``none``) is informative.

Runs outside the test suite: ``python bench/bench_faults.py [--repeats 3] [--lease-ms 3000]
[--cpu-window 20] [--cpu-rounds 2] [--skip-kill] [--skip-freeze] [--skip-cpu] [--keep DIR]``;
``--keep DIR`` keeps each run's folder (the ground's state folder, ``ground.log`` and
agents' logs).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import logging
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_fleet import Proc, fleet_mission, ratio, stop_all  # the sibling bench

from uavcov.common.bus import MemoryNetwork
from uavcov.common.keys import KeySpace
from uavcov.common.schema import Assignment, Progress, SchemaError, Telemetry, decode, encode
from uavcov.common.zenoh_bus import ZenohBus, ZenohSettings, open_bus
from uavcov.ground.fleet_plan import FleetSettings
from uavcov.ground.local_fleet import free_loopback_port
from uavcov.ground.plan_model import Plan
from uavcov.ground.station import StationOptions, _Recorder, _Station
from uavcov.ground.store import DB_NAME, MissionStore, StoredMission, TrackRow

DETECT_KILL_BUDGET_S = 2.0
DETECT_FREEZE_SLACK_S = 1.0  # budget: lease + this
PUBLISH_BUDGET_S = 1.0
PERSISTENCE_SHARE_BUDGET = 0.05
SPEEDUP = 20.0
TELEMETRY_HZ = 10.0
CPU_UAVS = 50


SCENARIO = Path(__file__).resolve().parents[1] / "ground" / "scenarios" / \
    "paper_scenario_2.toml"


# ---- loss of a UAV: real processes over Zenoh ------------------------------------------------


class AssignmentWatch:
    """The bench's own Zenoh client on the ground's router: every assignment put, with its
    wall arrival time."""

    def __init__(self, endpoint: str, keys: KeySpace) -> None:
        self.keys = keys
        self.seen: list[tuple[float, int, int]] = []  # (unix s, uav, revision)
        self.cond = threading.Condition()
        self.bus: ZenohBus = open_bus(ZenohSettings(mode="client", connect=(endpoint,)),
                                      timeout_s=60.0)
        self.bus.subscribe(keys.every_uav("assignment"), self._on)

    def _on(self, key: str, payload: bytes) -> None:
        now = time.time()
        try:
            msg = decode(payload, key)
        except SchemaError:
            return
        if isinstance(msg, Assignment):
            with self.cond:
                self.seen.append((now, msg.uav, msg.revision))
                self.cond.notify_all()

    def wait_count(self, uav: int, since: float, count: int, timeout_s: float) -> None:
        """Until ``count`` re-planned (revision >= 1) assignments of ``uav`` arrived after
        Unix time ``since``, or ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while sum(u == uav and r >= 1 and t >= since for t, u, r in self.seen) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                self.cond.wait(min(left, 0.5))

    def first_after(self, uav: int, since: float) -> float | None:
        """Unix time of the first re-planned assignment of ``uav`` after ``since``."""
        with self.cond:
            return next((t for t, u, r in self.seen if u == uav and r >= 1 and t >= since),
                        None)

    def close(self) -> None:
        self.bus.close()


def _agents(n: int, port: int, cwd: Path, zenoh_config: Path | None) -> list[Proc]:
    """``n`` agents (speedup 20), returned once each logged its first attempt to reach the
    (not yet started) ground router."""
    extra = ["--zenoh-config", str(zenoh_config)] if zenoh_config is not None else []
    agents = [Proc(["-m", "uavcov.onboard", "--id", str(i), "--connect",
                    f"tcp/127.0.0.1:{port}", "--speedup", f"{SPEEDUP:g}",
                    "--log-format", "json", *extra], cwd, subprocess.STDOUT)
              for i in range(1, n + 1)]
    for a in agents:
        a.wait_count("no zenoh router yet", 1, 60.0 + 2.0 * n)
    return agents


def _events(state: Path) -> list[dict[str, Any]]:
    path = state / "events.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()
            if line.strip()]


def _first(events: list[dict[str, Any]], kind: str, uav: int,
           after: float) -> dict[str, Any] | None:
    return next((e for e in events if e["kind"] == kind and e["uav"] == uav
                 and e["t_s"] >= after - 0.01), None)


def _loss_run(mode: str, r: int, work: Path, lease_ms: int) -> dict[str, Any]:
    """One ground + 4 agents; lose UAV ``victim`` by ``mode`` ("kill" or "freeze")."""
    run_dir = work / f"{mode}-{r}"
    run_dir.mkdir()
    state = run_dir / "state"
    victim_id = 1 + r % 4
    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    zcfg: Path | None = None
    if mode == "freeze":
        zcfg = run_dir / "zenoh.json5"
        zcfg.write_text(json.dumps({"transport": {"link": {"tx": {"lease": lease_ms}}}}) + "\n")
    detect_timeout_s = 10.0 + (lease_ms / 1000.0 if mode == "freeze" else 0.0)
    agents = _agents(4, port, run_dir, zcfg)
    procs = list(agents)
    watch: AssignmentWatch | None = None
    victim = agents[victim_id - 1]
    with (run_dir / "ground.log").open("wb") as ground_log:
        try:
            gs = Proc(["-m", "uavcov.ground", "start", str(SCENARIO), "--listen", endpoint,
                       "--state-dir", str(state), "--no-figure", "--lost-after", "0",
                       "--status-interval", "1",
                       *(["--zenoh-config", str(zcfg)] if zcfg is not None else [])],
                      run_dir, ground_log)
            procs.append(gs)
            watch = AssignmentWatch(endpoint, KeySpace())
            gs.wait_count("-> flying", 4, 120.0)
            n_lines = len(gs.lines)
            t_kill = time.time()
            t_kill_mono = time.monotonic()
            if mode == "kill":
                os.killpg(victim.proc.pid, signal.SIGKILL)
            else:
                os.kill(victim.proc.pid, signal.SIGSTOP)
            t_line = gs.wait_count(f"UAV {victim_id} given up", 1, detect_timeout_s)
            needle = f"re-plan (UAV {victim_id}:"
            gs.wait_count(needle, 1, 10.0)
            with gs.cond:
                after = [line for _, line in gs.lines[n_lines:]]
            mine = next(line for line in after if needle in line)
            recipients = [int(u) for _, u in re.findall(r"(\d+) to UAV (\d+)", mine)]
            # every re-plan since the kill (another UAV may have been given up meanwhile)
            # put a revision for each of its recipients: wait for all of them
            for u in recipients:
                n_puts = sum(f" to UAV {u}" in line.split("): ", 1)[-1]
                             for line in after if "re-plan (" in line)
                watch.wait_count(u, t_kill, n_puts, 10.0)
        finally:
            if mode == "freeze" and victim.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(victim.proc.pid, signal.SIGKILL)
                    os.killpg(victim.proc.pid, signal.SIGCONT)
            if watch is not None:
                watch.close()
            stop_all(procs)  # the ground writes events.jsonl out on SIGTERM
    events = _events(state)
    lost = _first(events, "uav_lost", victim_id, t_kill)
    agent_lost = _first(events, "agent_lost", victim_id, t_kill)
    replan = _first(events, "replan", victim_id, t_kill)
    if lost is None or replan is None:
        raise RuntimeError(f"{mode} run {r}: no uav_lost/replan event for UAV {victim_id} "
                           f"in {state / 'events.jsonl'}")
    t_lost = float(lost["t_s"])
    # the victim's re-plan is put after the ground stamped its loss (t_s is rounded to ms)
    arrivals = {u: watch.first_after(u, t_lost - 0.001) for u in recipients}
    published = [t for t in arrivals.values() if t is not None]
    others = [e["text"] for e in events if e["t_s"] >= t_kill - 0.01 and e["uav"] != victim_id
              and e["kind"] in ("uav_lost", "failed", "warning", "replan")]
    reason = str(lost.get("reason", ""))
    return {
        "victim": victim_id, "reason": reason,
        "mechanism": "liveliness" if "liveliness" in reason else
        "telemetry_timeout" if "telemetry" in reason else reason,
        "detect_s": round(t_lost - t_kill, 3),
        "agent_lost_s": None if agent_lost is None else round(agent_lost["t_s"] - t_kill, 3),
        "detect_stdout_s": round(t_line - t_kill_mono, 3),
        "replan_event_after_detect_s": round(float(replan["t_s"]) - t_lost, 3),
        "recipients": recipients,
        "received_by_subscriber": len(published),
        "publish_after_detect_s": (round(max(published) - t_lost, 3)
                                   if len(published) == len(recipients) and published
                                   else None),
        "publish_after_kill_s": (round(max(published) - t_kill, 3)
                                 if len(published) == len(recipients) and published else None),
        "pois_moved": sum(len(v) for v in replan.get("moved", {}).values()),
        "other_events_after_kill": others,
    }


def bench_loss(mode: str, repeats: int, work: Path, lease_ms: int) -> dict[str, Any]:
    runs = [_loss_run(mode, r, work, lease_ms) for r in range(repeats)]
    detect = [x["detect_s"] for x in runs]
    pub = [x["publish_after_detect_s"] for x in runs]
    budget_detect = (DETECT_KILL_BUDGET_S if mode == "kill"
                     else lease_ms / 1000.0 + DETECT_FREEZE_SLACK_S)
    out: dict[str, Any] = {
        "scenario": SCENARIO.name, "uavs": 4, "pois": 80, "speedup": SPEEDUP,
        "signal": "SIGKILL agent+simulator group" if mode == "kill" else "SIGSTOP agent",
    }
    if mode == "freeze":
        out["lease_ms"] = lease_ms
        out["telemetry_timeout_s"] = 5.0
        out["mechanisms"] = sorted({x["mechanism"] for x in runs})
    med_d, max_d = statistics.median(detect), max(detect)
    out.update({
        "runs": runs,
        "detect_median_s": med_d, "detect_max_s": max_d, "budget_detect_s": budget_detect,
        "ratio_detect": ratio(med_d, budget_detect),
        "ratio_detect_max": ratio(max_d, budget_detect),
    })
    if all(p is not None for p in pub):
        vals = [float(p) for p in pub if p is not None]
        med_p, max_p = statistics.median(vals), max(vals)
        out.update({"publish_median_s": med_p, "publish_max_s": max_p,
                    "budget_publish_s": PUBLISH_BUDGET_S,
                    "ratio_publish": ratio(med_p, PUBLISH_BUDGET_S),
                    "ratio_publish_max": ratio(max_p, PUBLISH_BUDGET_S)})
    else:
        out.update({"publish_median_s": None, "publish_max_s": None,
                    "budget_publish_s": PUBLISH_BUDGET_S, "ratio_publish": None,
                    "ratio_publish_max": None,
                    "note": "a recipient's new assignment never reached the subscriber"})
    return out


# ---- persistence CPU: the ground's message handling in-process --------------------------------

class NullStore(MissionStore):
    """A :class:`MissionStore` that stores nothing (the reference)."""

    def __init__(self) -> None:  # no database
        self.path = Path(os.devnull)

    def set_meta(self, **values: str) -> None:
        pass

    def add_track(self, uav: int, row: TrackRow) -> None:
        pass

    def add_assignment(self, uav: int, revision: int, doc: dict[str, Any]) -> None:
        pass

    def add_event(self, doc: dict[str, Any]) -> None:
        pass

    def set_snapshot(self, doc: dict[str, Any]) -> None:
        pass

    def flush(self, *, force: bool = False) -> bool:
        return False

    def close(self) -> None:
        pass

    def load(self) -> StoredMission:
        return StoredMission({}, None, {})


class TimedStore(MissionStore):
    """The real :class:`MissionStore`, with the CPU time (of the calling thread) spent in
    each of its writing methods added up in ``cpu``."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.cpu: dict[str, float] = {}

    def _add(self, what: str, t0: float) -> None:
        self.cpu[what] = self.cpu.get(what, 0.0) + time.thread_time() - t0

    def set_meta(self, **values: str) -> None:
        t0 = time.thread_time()
        super().set_meta(**values)
        self._add("set_meta", t0)

    def add_track(self, uav: int, row: TrackRow) -> None:
        t0 = time.thread_time()
        super().add_track(uav, row)
        self._add("add_track", t0)

    def add_assignment(self, uav: int, revision: int, doc: dict[str, Any]) -> None:
        t0 = time.thread_time()
        super().add_assignment(uav, revision, doc)
        self._add("add_assignment", t0)

    def add_event(self, doc: dict[str, Any]) -> None:
        t0 = time.thread_time()
        super().add_event(doc)
        self._add("add_event", t0)

    def set_snapshot(self, doc: dict[str, Any]) -> None:
        t0 = time.thread_time()
        super().set_snapshot(doc)
        self._add("set_snapshot", t0)

    def flush(self, *, force: bool = False) -> bool:
        # The main loop calls flush after every batch; when no commit is due it reads one
        # clock and returns (~0.1 us): not timed, since two thread_time() calls around it
        # would cost ten times that and be counted as persistence.
        if not force and self._clock() - self._last_commit < self._every:
            return False
        t0 = time.thread_time()
        done = super().flush(force=force)
        self._add("flush_commit" if done else "flush_skip", t0)
        return done


class NullRecorder(_Recorder):
    """A recorder that writes no JSON Lines files."""

    def __init__(self) -> None:
        pass

    def write(self, stream: str, doc: dict[str, Any]) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def _traffic(plan: Plan, mission_id: str, keys: KeySpace,
             window_s: float) -> list[tuple[float, str, bytes]]:
    """Every message of the run, (offset s, key, payload), sorted by offset."""
    frame = plan.mission.frame
    msgs: list[tuple[float, str, bytes]] = []
    n_ticks = int(window_s * TELEMETRY_HZ)
    for k, share in enumerate(sorted(plan.shares, key=lambda s: s.uav.id)):
        uid = share.uav.id
        ids = [int(i) for i in share.poi_ids]
        seq = 1
        msgs.append((0.0, keys.progress(uid), encode(Progress(
            uav=uid, mission_id=mission_id, revision=0, seq=seq, event="state",
            state="flying", poi_id=None, visited=(), message="", t_s=0.0,
            sent_unix_s=1.0))))
        pts = plan.pois_m[ids] if ids else np.asarray([plan.mission.base_m], dtype=float)
        geo = frame.to_geodetic(pts)
        visit_tick = {int((j + 1) * n_ticks / (len(ids) + 1)): pid for j, pid in enumerate(ids)}
        visited: list[int] = []
        phase = k / (CPU_UAVS * TELEMETRY_HZ)  # agents are not in step
        for tick in range(n_ticks):
            t = 0.05 + phase + tick / TELEMETRY_HZ
            if tick in visit_tick:
                visited.append(visit_tick[tick])
                seq += 1
                msgs.append((t, keys.progress(uid), encode(Progress(
                    uav=uid, mission_id=mission_id, revision=0, seq=seq, event="visited",
                    state="flying", poi_id=visit_tick[tick], visited=tuple(visited),
                    message="", t_s=10.0 + tick / TELEMETRY_HZ, sent_unix_s=1.0))))
            j = min(len(visited), len(geo) - 1)
            lat, lon = float(geo[j, 0]), float(geo[j, 1])
            wobble = 1e-6 * (tick % 50)
            msgs.append((t, keys.telemetry(uid), encode(Telemetry(
                uav=uid, mission=plan.mission.name, mission_id=mission_id,
                t_s=10.0 + tick / TELEMETRY_HZ, lat_deg=lat + wobble, lon_deg=lon,
                alt_m=30.0, vel_enu_mps=(8.0, 0.0, 0.0), pos_std_m=0.5, vel_std_mps=0.1,
                mode="AUTO", armed=True, battery_pct=max(0.0, 90.0 - 0.01 * tick),
                current_seq=j + 1, visited=tuple(visited), sent_unix_s=1.0))))
    msgs.sort(key=lambda m: m[0])
    return msgs


def _cpu_run(plan: Plan, variant: str, window_s: float, run_dir: Path) -> dict[str, Any]:
    """One paced run of the ground's main loop; its thread's CPU time."""
    state = run_dir / "state"
    net = MemoryNetwork()
    ground_bus, fleet_bus = net.session(), net.session()
    timed = TimedStore(state / DB_NAME) if variant == "sqlite" else None
    store = timed if timed is not None else NullStore()
    opts = StationOptions(state_dir=state, figure=False, status_interval_s=5.0,
                          fleet=FleetSettings(takeoff_stagger_s=0.0, altitude_separation_m=1.0))
    station = _Station(plan, ground_bus, opts, io.StringIO(), time.time, store, None)
    snapshot_cpu = [0.0]
    if timed is None:
        # the snapshot the station builds every 0.5 s is only for the store: not built
        station.core.snapshot = lambda *, whole=True: {}  # type: ignore[method-assign]
    else:
        build = station.core.snapshot

        def timed_snapshot(*, whole: bool = True) -> dict[str, Any]:
            t0 = time.thread_time()
            doc = build(whole=whole)
            snapshot_cpu[0] += time.thread_time() - t0
            return doc

        station.core.snapshot = timed_snapshot  # type: ignore[method-assign]
    if variant == "none":
        station.recorder.close()
        station.recorder = NullRecorder()
    keys = KeySpace()
    traffic = _traffic(plan, station.mission_id, keys, window_s)
    done = threading.Event()
    lag: list[float] = []

    def feed() -> None:
        tokens = [fleet_bus.declare_alive(keys.alive_uav(s.uav.id)) for s in plan.shares]
        t0 = time.monotonic()
        for off, key, payload in traffic:
            wait = t0 + off - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:
                lag.append(-wait)
            fleet_bus.put(key, payload)
        # let the ground drain what is queued, as it would in a steady stream
        time.sleep(0.3)
        done.set()
        del tokens

    gc.collect()
    with contextlib.ExitStack() as stack:
        station.declare(stack)
        feeder = threading.Thread(target=feed, daemon=True)
        if timed is not None:
            timed.cpu.clear()  # what the station's set-up stored is not counted
        snapshot_cpu[0] = 0.0
        w0, c0 = time.monotonic(), time.thread_time()
        feeder.start()
        station.run(done.is_set)
        cpu = time.thread_time() - c0
        wall = time.monotonic() - w0
        feeder.join()
    in_store = dict(timed.cpu) if timed is not None else {}
    station.store.close()
    station.recorder.close()
    fleet_bus.close()
    ground_bus.close()
    n = len(traffic)
    db = state / DB_NAME
    out: dict[str, Any] = {
        "variant": variant, "messages": n, "wall_s": round(wall, 2), "cpu_s": round(cpu, 3),
        "cpu_us_per_message": round(1e6 * cpu / n, 1),
        "cpu_pct_of_one_core": round(100.0 * cpu / wall, 1),
        "feeder_late_max_ms": round(1000.0 * max(lag, default=0.0), 1)}
    if timed is not None:
        persist = sum(in_store.values()) + snapshot_cpu[0]
        out.update({
            "persistence_cpu_s": round(persist, 4),
            "persistence_cpu_by_call_s": {k: round(v, 4) for k, v in sorted(in_store.items())}
            | {"snapshot_build": round(snapshot_cpu[0], 4)},
            "persistence_share_in_run": round(persist / cpu, 4),
            "db_bytes": db.stat().st_size + sum(p.stat().st_size
                                                for p in state.glob(DB_NAME + "-*"))})
    return out


def bench_persistence(window_s: float, rounds: int, work: Path) -> dict[str, Any]:
    from uavcov.common.mission_file import load_mission
    from uavcov.ground.cli import SWITCH_INTERVAL_S
    from uavcov.ground.planner import plan_mission

    base = work / "cpu"
    base.mkdir()
    mission = base / "mission.toml"
    fleet_mission(CPU_UAVS, mission)
    plan = plan_mission(load_mission(mission))
    # the station's warnings (the "mission timeout" that ends each run) are not printed
    logging.getLogger("uavcov").addHandler(logging.NullHandler())
    # as ground-station start does (ground/cli.py _run_start)
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()
    runs: list[dict[str, Any]] = []
    variants = ["jsonl", "sqlite", "none"]
    try:
        for r in range(rounds):
            for v in (variants if r % 2 == 0 else variants[::-1]):
                run_dir = base / f"{v}-{r}"
                run_dir.mkdir()
                runs.append({"round": r, **_cpu_run(plan, v, window_s, run_dir)})
    finally:
        gc.unfreeze()
        sys.setswitchinterval(old_switch)

    def med(v: str) -> float:
        return float(statistics.median(x["cpu_s"] for x in runs if x["variant"] == v))

    in_run = [x["persistence_share_in_run"] for x in runs if x["variant"] == "sqlite"]
    share = statistics.median(in_run)
    cpu_sqlite, cpu_jsonl, cpu_none = med("sqlite"), med("jsonl"), med("none")
    ab_share = (cpu_sqlite - cpu_jsonl) / cpu_sqlite
    return {
        "uavs": CPU_UAVS, "telemetry_hz": TELEMETRY_HZ, "window_s": window_s,
        "pois": int(plan.pois_m.shape[0]), "paced": "real time", "rounds": rounds,
        "runs": runs,
        "persistence_share_per_run": in_run,
        "persistence_share": round(share, 4), "persistence_share_max": max(in_run),
        "budget_share": PERSISTENCE_SHARE_BUDGET,
        "ratio": ratio(share, PERSISTENCE_SHARE_BUDGET),
        "ratio_max": ratio(max(in_run), PERSISTENCE_SHARE_BUDGET),
        "cpu_sqlite_median_s": cpu_sqlite, "cpu_reference_no_store_median_s": cpu_jsonl,
        "cpu_no_recording_median_s": cpu_none,
        "ab_persistence_share": round(ab_share, 4),
        "ab_ratio": ratio(ab_share, PERSISTENCE_SHARE_BUDGET),
        "ab_recording_share": round((cpu_sqlite - cpu_none) / cpu_sqlite, 4),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="runs of each loss (3)")
    p.add_argument("--lease-ms", type=int, default=3000, help="Zenoh lease of the freeze runs")
    p.add_argument("--cpu-window", type=float, default=10.0,
                   help="telemetry window of each persistence run, wall s (10)")
    p.add_argument("--cpu-rounds", type=int, default=4, help="rounds of the 3 variants (4)")
    p.add_argument("--skip-kill", action="store_true")
    p.add_argument("--skip-freeze", action="store_true")
    p.add_argument("--skip-cpu", action="store_true")
    p.add_argument("--keep", type=Path, help="keep the runs' folders here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        out: dict[str, Any] = {"bench": "faults", "cpus": os.cpu_count()}
        if not args.skip_kill:
            out["loss_kill"] = bench_loss("kill", args.repeats, work, args.lease_ms)
        if not args.skip_freeze:
            out["loss_freeze"] = bench_loss("freeze", args.repeats, work, args.lease_ms)
        if not args.skip_cpu:
            out["persistence_cpu"] = bench_persistence(args.cpu_window, args.cpu_rounds, work)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
