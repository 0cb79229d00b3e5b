"""Radio links that come and go, over loopback Zenoh with real processes: UAV 1's agent
reaches the ground through a link cutter (tests/integration/link_relay.py), UAV 2's
directly. The relay cuts UAV 1's link mid-tour while its vehicle flies on:

* an outage shorter than the grace period: UAV 1 is out of contact, not lost; nothing is
  re-planned; every PoI it visited in the dark reaches the record with the time it was
  visited; it ends ``done`` and the fleet covers every PoI once;
* an outage longer than the grace period (``--lost-after=2``): UAV 1 is presumed lost and
  UAV 2 takes its PoIs; when the link is back UAV 1 is the same UAV, its PoIs are re-split
  and what it flew meanwhile is cancelled from UAV 2, so few PoIs are flown twice and
  every PoI is covered;
* a slow, lossy link (200 ms, 5 % of chunks retransmitted) for the whole mission;
* an agent restarted while out of contact: what its first run kept on disk is delivered.
"""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path
from typing import Any

from fleet_support import Proc, agent, ground, report, uav_sim, wait_for_file_line
from link_relay import LinkRelay

from uavcov.common.argv import option
from uavcov.common.geometry import EnuFrame
from uavcov.ground.local_fleet import free_loopback_port

SPEEDUP = "20"
VISITED = re.compile(r"PoI (\d+)/(\d+) visited: id (\d+)")


def relay_port(relay: LinkRelay) -> int:
    return int(relay.endpoint.rsplit(":", 1)[1])


def visits_in(log: Path) -> list[int]:
    """The PoI ids an agent's log says its vehicle visited, in order."""
    text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
    return [int(m.group(3)) for m in VISITED.finditer(text)]


def wait_visits(log: Path, at_least: int, p: Proc, timeout_s: float) -> list[int]:
    """Once the agent's log shows ``at_least`` PoIs visited: the visits."""
    wait_for_file_line(log, lambda line: (m := VISITED.search(line)) is not None
                       and int(m.group(1)) >= at_least, timeout_s,
                       alive=lambda: p.proc.poll() is None)
    return visits_in(log)


def progress_records(state: Path) -> list[dict[str, Any]]:
    path = state / "progress.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def first_told(state: Path, uav: int) -> dict[int, float]:
    """PoI -> the earliest ``sent_unix_s`` of a visit of it UAV ``uav`` reported (when the
    agent made the report: a visit delivered late keeps its time)."""
    out: dict[int, float] = {}
    for r in progress_records(state):
        if r.get("uav") == uav and r.get("event") == "visited":
            out[r["poi_id"]] = min(out.get(r["poi_id"], math.inf), r["sent_unix_s"])
    return out


def finished(tmp_path: Path, gs: Proc, agents: tuple[Proc, ...]) -> dict[str, Any]:
    """Every process exited 0 and the mission is complete: the report."""
    assert gs.finish(150) == 0, "\n".join(gs.lines)
    for p in agents:
        assert p.finish(30) == 0, "\n".join(p.lines)
    doc = report(tmp_path)
    assert doc["complete"]
    return doc


def fly(procs: list[Proc], tmp_path: Path, mission: Path,
        *ground_args: str) -> tuple[Proc, Proc, Proc, LinkRelay]:
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port, *ground_args)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    relay = LinkRelay(port).start()
    one = agent(procs, tmp_path, 1, relay_port(relay), speedup=SPEEDUP)
    two = agent(procs, tmp_path, 2, port, speedup=SPEEDUP, autopilot="px4")  # a mixed fleet
    return gs, one, two, relay


def test_an_outage_within_the_grace_loses_nothing_and_replans_nothing(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    gs, one, two, relay = fly(procs, tmp_path, mission)
    log = tmp_path / "agent-1.err"
    try:
        before = wait_visits(log, 1, one, 90)
        cut_unix_s = time.time()
        relay.cut()
        gs.wait_for(lambda line: "UAV 1 out of contact while" in line, 15)
        # the vehicle flies on in the dark: two more PoIs
        dark = wait_visits(log, len(before) + 2, one, 60)[len(before):]
        restore_unix_s = time.time()
        relay.restore()
        gs.wait_for(lambda line: "UAV 1 agent is back" in line, 30)
        doc = finished(tmp_path, gs, (one, two))
    finally:
        relay.stop()
    assert doc["replans"] == []
    assert doc["pois_flown_twice"] == 0
    rows = {r["uav"]: r for r in doc["uavs"]}
    assert rows[1]["state"] == "done"
    assert rows[1]["pois_visited"] == rows[1]["pois_assigned"]
    # every PoI visited in the dark is in the record, stamped when it was visited
    told = first_told(tmp_path / "state", 1)
    for poi in dark:
        assert poi in told, (poi, sorted(told))
        assert cut_unix_s <= told[poi] <= restore_unix_s
    out = "\n".join(gs.lines)
    assert "re-plan (UAV 1" not in out


def test_an_outage_past_the_grace_replans_and_reconciles_when_the_uav_is_back(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    gs, one, two, relay = fly(procs, tmp_path, mission, "--lost-after=2")
    log = tmp_path / "agent-1.err"
    try:
        before = wait_visits(log, 1, one, 90)
        relay.cut()
        gs.wait_for(lambda line: "re-plan (UAV 1" in line, 20)
        wait_visits(log, len(before) + 1, one, 60)
        relay.restore()
        gs.wait_for(lambda line: "re-split (UAV 1 back)" in line, 30)
        doc = finished(tmp_path, gs, (one, two))
    finally:
        relay.stop()
    assert doc["pois_visited"] == doc["pois"]
    rows = {r["uav"]: r for r in doc["uavs"]}
    assert rows[1]["state"] == "done"  # the same UAV, not a fresh one
    reasons = [r["reason"] for r in doc["replans"]]
    assert any("out of contact" in r for r in reasons), reasons
    assert "UAV 1 back after presumed lost" in reasons
    # UAV 2 may have flown a PoI UAV 1 flew in the dark before it heard: only those
    moved = {i for r in doc["replans"] if r["from_uav"] == 1 for i in r["moved"].get("2", [])}
    assert doc["pois_flown_twice"] <= len(moved)
    assert set(doc["flown_twice"]) <= moved


def test_a_slow_lossy_link_delivers_every_reliable_message_and_thins_telemetry_only(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    """200 ms each way and 5 % of the chunks held back a retransmission (0.2 s) on UAV 1's
    link for the whole mission: it completes, UAV 1's progress arrives whole and in
    order, and its telemetry still arrives at a useful rate."""
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    relay = LinkRelay(port, seed=3).start()
    try:
        relay.set_delay(0.2)
        relay.set_loss(0.05)
        one = agent(procs, tmp_path, 1, relay_port(relay), speedup=SPEEDUP)
        two = agent(procs, tmp_path, 2, port, speedup=SPEEDUP)
        doc = finished(tmp_path, gs, (one, two))
        assert relay.stats().lost_chunks > 0
    finally:
        relay.stop()
    assert doc["replans"] == []
    seqs = [r["seq"] for r in progress_records(tmp_path / "state") if r.get("uav") == 1]
    assert sorted(set(seqs)) == list(range(1, max(seqs) + 1))  # none missing
    state = tmp_path / "state"
    rows = [json.loads(line) for line in (state / "telemetry.jsonl").read_text().splitlines()]
    per_uav = {u: [r["t_s"] for r in rows if r.get("uav") == u] for u in (1, 2)}
    rate = {u: len(ts) / (max(ts) - min(ts)) for u, ts in per_uav.items()}  # per vehicle s
    assert rate[1] >= 0.5 * rate[2], rate


def test_an_agent_restarted_while_out_of_contact_delivers_what_it_kept(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    """UAV 1 flies a separately started ``uav-sim`` (a vehicle that outlives its agent);
    its link is cut, its vehicle visits PoIs in the dark, its agent is SIGKILLed and
    started again with the same store while still cut; once the link is back, the visits
    the first agent kept on disk reach the record, with the time they were made."""
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port, "--lost-after=60")
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    frame = EnuFrame(-33.45, -70.66)  # fleet_support's default origin
    pad = frame.to_geodetic([[-40.0, -40.0]])[0]  # UAV 1's pad: the base
    _, url = uav_sim(procs, tmp_path, "sim-1", (float(pad[0]), float(pad[1])), SPEEDUP)
    relay = LinkRelay(port).start()

    def agent_1(log: str) -> Proc:
        p = Proc(["-m", "uavcov.onboard", option("id", 1), option("connect", relay.endpoint),
                  option("mavlink", url), option("speedup", SPEEDUP), option("timeout", 150),
                  option("store-dir", tmp_path / "store")], tmp_path, tmp_path / log)
        procs.append(p)
        return p

    try:
        first = agent_1("agent-1.err")
        two = agent(procs, tmp_path, 2, port, speedup=SPEEDUP)
        log = tmp_path / "agent-1.err"
        before = wait_visits(log, 1, first, 90)
        cut_unix_s = time.time()
        relay.cut()
        dark = wait_visits(log, len(before) + 2, first, 60)[len(before):]
        first.kill_group()
        kill_unix_s = time.time()
        again = agent_1("agent-1-restarted.err")
        # it cannot reach the ground yet (the vehicle flies on by itself meanwhile)
        wait_for_file_line(tmp_path / "agent-1-restarted.err",
                           lambda line: "waiting for the ground station" in line, 60,
                           alive=lambda: again.proc.poll() is None)
        relay.restore()
        gs.wait_for(lambda line: "UAV 1 agent is back" in line, 30)
        doc = finished(tmp_path, gs, (again, two))
    finally:
        relay.stop()
    assert doc["replans"] == []
    told = first_told(tmp_path / "state", 1)
    for poi in dark:  # from the first agent's store, not re-announced by the second
        assert poi in told, (poi, sorted(told))
        assert cut_unix_s <= told[poi] <= kill_unix_s
