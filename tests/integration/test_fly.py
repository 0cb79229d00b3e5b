"""End to end: ``uav-agent --id 1 fly`` flies a ``ground-station plan`` tour on the built-in
simulator, both real processes talking MAVLink 2 over loopback UDP (speedup 50).

The plan (one UAV, 20 PoIs, the paper's GA) is made once per module. Faults are injected
with ``--sim-arg`` (the simulator ``fly`` starts) or into a simulator the test starts
itself and hands over with ``--mavlink``. Every run has a wall timeout.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from fleet_support import mission_toml

pytest.importorskip("uavcov.onboard.sim.cli", reason="needs the built-in simulator")

SPEEDUP = "100"
RUN_TIMEOUT_S = 120
MISSION_TOML = mission_toml("fly-20", seed=3, outer_m=(600.0, 500.0), base_m=(-50.0, -50.0),
                            footprint_m=70.0, pois=20, uavs=1, altitude_m=40.0,
                            no_fly=((250.0, 200.0, 330.0, 280.0),))
VISITED = re.compile(r"PoI (\d+)/(\d+) visited: id (\d+)")


def run(module: str, *args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)


def fly(plan: Path, *args: object) -> subprocess.CompletedProcess[str]:
    return run("uavcov.onboard", "--id", 1, "fly", plan, "--speedup", SPEEDUP,
               "--timeout", 90, *args, cwd=plan.parent)


def explain(r: subprocess.CompletedProcess[str]) -> str:
    return f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fly")
    (folder / "mission.toml").write_text(MISSION_TOML, encoding="utf-8")
    r = run("uavcov.ground", "plan", "mission.toml", "--out", "out", cwd=folder)
    assert r.returncode == 0, explain(r)
    return folder / "out" / "plan.json"


def tour(plan: Path) -> list[int]:
    doc: dict[str, Any] = json.loads(plan.read_text(encoding="utf-8"))
    return [int(i) for i in doc["uavs"][0]["tour"]["poi_ids"]]


def failure_line(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 1, explain(r)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("uav-agent: flight failed: ")]
    assert len(lines) == 1, explain(r)
    return lines[0].removeprefix("uav-agent: flight failed: ")


def sims_running(tag: str) -> list[str]:
    """Command lines of live simulator processes whose arguments contain ``tag``."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            args = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        text = " ".join(a.decode(errors="replace") for a in args)
        if "uavcov.onboard.sim" in text and tag in text:
            found.append(text)
    return found


def test_flies_every_poi_in_tour_order_and_ends_landed_and_disarmed(plan: Path) -> None:
    r = fly(plan)
    assert r.returncode == 0, explain(r)
    visits = [(int(k), int(n), int(pid)) for k, n, pid in VISITED.findall(r.stdout)]
    expected = tour(plan)
    assert len(expected) == 20
    assert [pid for _, _, pid in visits] == expected
    assert [k for k, _, _ in visits] == list(range(1, 21))
    lines = r.stdout.splitlines()
    for step in ("uploaded mission", "uploaded fence", "fence enabled", "armed", "took off",
                 "RTL", "landed and disarmed"):
        assert any(step in ln for ln in lines), f"no {step!r} line\n{r.stdout}"
    assert lines[-1] == "uav 1: done: 20/20 PoIs visited, landed and disarmed"


def test_the_simulator_it_started_is_stopped(plan: Path) -> None:
    speedup = "49.9871"  # tags this run's simulator command line
    r = run("uavcov.onboard", "--id", 1, "fly", plan, "--speedup", speedup,
            "--sim-arg=--fault-arm-refuse", cwd=plan.parent)
    assert r.returncode == 1, explain(r)
    assert sims_running(speedup) == []


@pytest.mark.parametrize(("sim_args", "step", "words"), [
    (["--fault-upload-timeout", "--autopilot=px4"], "mission upload: ", "no MISSION_ACK"),
    (["--fault-arm-refuse"], "arm: ", "MAV_RESULT_FAILED; vehicle said: 'PreArm"),
    (["--fault-arm-refuse", "--autopilot=px4"], "arm: ",
     "MAV_RESULT_DENIED; vehicle said: 'Preflight Fail"),
    (["--fault-mode-reject=GUIDED"], "set mode GUIDED: ", "MAV_RESULT_FAILED"),
])
def test_a_fault_on_the_ground_exits_1_naming_the_step_and_the_answer(
        plan: Path, sim_args: list[str], step: str, words: str) -> None:
    r = fly(plan, *(f"--sim-arg={a}" for a in sim_args))
    message = failure_line(r)
    assert message.startswith(step), message
    assert words in message, message
    assert "armed," not in r.stdout  # never took off


@pytest.mark.parametrize(("sim_args", "step"), [
    (["--fault-mode-reject=AUTO"], "set mode AUTO: MAV_RESULT_FAILED"),
    (["--fault-stuck-waypoint=5"], "waypoint: mission item 5 "),
    # PX4 counts its items from 0: its item 4 is the port's (and the log's) 5
    (["--fault-stuck-waypoint=4", "--autopilot=px4"], "waypoint: mission item 5 "),
    (["--fault-low-battery-at=150", "--autopilot=px4"], "battery: 10% remaining"),
])
def test_a_fault_in_the_air_sends_the_vehicle_home_then_exits_1(
        plan: Path, sim_args: list[str], step: str) -> None:
    r = fly(plan, *(f"--sim-arg={a}" for a in sim_args))
    assert failure_line(r).startswith(step), explain(r)
    assert "landed and disarmed" in r.stdout, explain(r)


def test_a_refused_fence_enable_is_a_warning_and_the_tour_is_flown(plan: Path) -> None:
    r = fly(plan, "--sim-arg=--fault-fence-enable-refuse")
    assert r.returncode == 0, explain(r)
    assert "uav 1: warning: fence not enabled (fence enable: MAV_RESULT_FAILED; vehicle " \
           "said: 'Fence: enable refused (injected)'); flying without it" in r.stdout, explain(r)


@pytest.mark.parametrize(("autopilot", "left", "said"), [
    ("ardupilot", "AUTO for RTL", "Fence Breached: exclusion polygon 2"),
    ("px4", "AUTO.MISSION for AUTO.RTL", "Geofence exclusion polygon 2 violated, returning"),
])
def test_a_fence_breach_brings_the_vehicle_home_and_exits_1_quoting_it(
        plan: Path, tmp_path: Path, autopilot: str, left: str, said: str) -> None:
    doc: dict[str, Any] = json.loads(plan.read_text(encoding="utf-8"))
    wp = doc["uavs"][0]["tour"]["waypoints"][4]  # a no-fly zone around the 5th waypoint
    d_lat, d_lon = 20 / 111_195.0, 20 / (111_195.0 * math.cos(math.radians(wp["lat_deg"])))
    ring = [[wp["lon_deg"] + dx * d_lon, wp["lat_deg"] + dy * d_lat]
            for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
    doc["mission"]["no_fly"].append({"name": "late notice", "polygon_lonlat": ring})
    breached = tmp_path / "plan.json"
    breached.write_text(json.dumps(doc), encoding="utf-8")
    r = fly(breached, f"--sim-arg=--autopilot={autopilot}")
    message = failure_line(r)
    assert message == f"fence: the vehicle breached the geofence and left {left}; " \
                      f"vehicle said: '{said}'", explain(r)
    assert "the vehicle is going home by itself" in r.stdout
    assert "landed and disarmed" in r.stdout
    assert len(VISITED.findall(r.stdout)) < 5


def test_a_stopped_heartbeat_is_detected_and_exits_1(plan: Path) -> None:
    r = fly(plan, "--sim-arg=--fault-heartbeat-stop-at=120")
    assert failure_line(r).startswith("heartbeat: no HEARTBEAT from the vehicle for 3"), \
        explain(r)


def test_flies_an_autopilot_given_by_url(plan: Path) -> None:
    from uavcov.onboard.flight import mission_from_plan
    from uavcov.onboard.fly import simulator

    mission = mission_from_plan(json.loads(plan.read_text()), 1, str(plan))
    with simulator(mission, float(SPEEDUP), ("--request-int", "--duplicate-requests")) as url:
        r = fly(plan, "--mavlink", url)
    assert r.returncode == 0, explain(r)
    assert [int(pid) for _, _, pid in VISITED.findall(r.stdout)] == tour(plan)


@pytest.mark.parametrize(("args", "words"), [
    (["--id", 9, "fly", "plan.json"], "no UAV with id 9"),
    (["--id", 1, "fly", "missing.json"], "cannot read plan"),
    (["--id", 1, "fly", "plan.json", "--mavlink", "udp:nowhere"], "--mavlink"),
    (["--id", 1, "fly", "plan.json", "--speedup", 0], "--speedup"),
    (["--id", 1, "fly", "plan.json", "--telemetry", "no/such/dir/t.jsonl"], "--telemetry"),
])
def test_bad_input_exits_2_with_one_line(plan: Path, args: list[object], words: str) -> None:
    r = run("uavcov.onboard", *args, cwd=plan.parent)
    assert r.returncode == 2, explain(r)
    assert r.stdout == ""
    assert r.stderr.startswith("uav-agent: error: "), r.stderr
    assert words in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1


TELEMETRY_FIELDS = {"uav", "mission", "t_s", "lat_deg", "lon_deg", "alt_m", "vel_enu_mps",
                    "pos_std_m", "vel_std_mps", "mode", "armed", "battery_pct", "current_seq",
                    "visited"}
SIM_GPS_NOISE_M = 0.5  # the simulator's default 1-sigma GPS noise per horizontal axis


def test_telemetry_is_filtered_published_at_10_hz_and_follows_the_flight(plan: Path) -> None:
    out = plan.parent / "telemetry.jsonl"
    # every position fix of the vehicle's 10 Hz stream (in vehicle time): the fast-time
    # cap of the simulator the agent starts (20 per wall s) lifted
    r = fly(plan, "--telemetry", out, "--sim-arg=--max-wall-hz=10000", "--speedup=50")
    assert r.returncode == 0, explain(r)
    records = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert len(records) > 100
    for rec in records:
        assert set(rec) == TELEMETRY_FIELDS, rec
        assert rec["uav"] == 1
        assert rec["mission"] == "fly-20"
        assert len(rec["vel_enu_mps"]) == 3
    t = [rec["t_s"] for rec in records]
    assert all(b > a for a, b in itertools.pairwise(t)), "timestamps not increasing"

    flying = [rec["t_s"] for rec in records if rec["armed"] and rec["alt_m"] > 1.0]
    airborne = [x for x in t if flying[0] <= x <= flying[-1]]  # take-off to touch-down
    span_s = airborne[-1] - airborne[0]
    assert span_s > 60
    rate_hz = len(airborne) / span_s
    gaps = sorted((b - a, a) for a, b in itertools.pairwise(airborne))
    assert rate_hz >= 10.0, f"{rate_hz:.2f} Hz; longest gaps (s, after t_s) {gaps[-5:]}"
    assert gaps[int(0.99 * len(gaps))][0] <= 0.15, gaps[-20:]

    expected = tour(plan)
    visited = [tuple(rec["visited"]) for rec in records]
    for before, after in itertools.pairwise(visited):
        assert after[:len(before)] == before, (before, after)
    assert all(list(v) == expected[:len(v)] for v in visited)
    assert list(visited[-1]) == expected
    seqs = [rec["current_seq"] for rec in records]
    assert max(seqs) >= len(expected)

    last = records[-1]
    assert last["armed"] is False, last
    assert last["alt_m"] < 1.0, last
    assert any(rec["mode"] == "AUTO" and rec["armed"] for rec in records)
    assert all(0 <= rec["battery_pct"] <= 100 for rec in records
               if rec["battery_pct"] is not None)

    settled = [rec for rec in records if rec["t_s"] > t[0] + 3.0]
    assert settled
    for rec in settled:
        assert math.isfinite(rec["pos_std_m"]), rec
        assert rec["pos_std_m"] < SIM_GPS_NOISE_M, rec
        assert math.isfinite(rec["vel_std_mps"]), rec
