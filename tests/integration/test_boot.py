"""An autopilot fresh from boot (issue #14): ``uav-sim --boot-s`` and ``uav-agent fly`` are
started at the same moment, as on a companion computer that boots with its autopilot, and
the flight succeeds; a vehicle that never gets ready fails naming what the agent waited
for; a mission larger than the vehicle's storage fails at once giving both numbers.

Both are real processes talking MAVLink 2 over loopback UDP (speedup 50). Every run has a
wall timeout; nothing sleeps.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from fleet_support import mission_toml

from uavcov.common.argv import option

pytest.importorskip("uavcov.onboard.sim.cli", reason="needs the built-in simulator")

SPEEDUP = 50.0
RUN_TIMEOUT_S = 120
#: the boot phase of the simulator started with the agent (simulated s): 5 wall s at 50x,
#: longer than the agent takes to start, load the plan and connect
BOOT_S = 250.0
MISSION_TOML = mission_toml("boot-8", seed=5, outer_m=(400.0, 300.0), base_m=(-40.0, -40.0),
                            footprint_m=60.0, pois=8, uavs=1, altitude_m=30.0,
                            no_fly=((150.0, 100.0, 200.0, 150.0),))
VISITED = re.compile(r"PoI (\d+)/(\d+) visited: id (\d+)")


def explain(r: subprocess.CompletedProcess[str], sim_err: str = "") -> str:
    return f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}\nsim:\n{sim_err}"


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("boot")
    (folder / "mission.toml").write_text(MISSION_TOML, encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "uavcov.ground", "plan", "mission.toml",
                        option("out", "out")], cwd=folder, capture_output=True, text=True,
                       timeout=RUN_TIMEOUT_S, check=False)
    assert r.returncode == 0, explain(r)
    return folder / "out" / "plan.json"


def tour(plan: Path) -> list[int]:
    return [int(i) for i in json.loads(plan.read_text())["uavs"][0]["tour"]["poi_ids"]]


def mission_items(plan: Path) -> int:
    """How many items the agent uploads for UAV 1 (home included)."""
    from uavcov.onboard.flight import mission_from_plan

    return len(mission_from_plan(json.loads(plan.read_text()), 1, str(plan)).items) + 1


def fly_cmd(plan: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "uavcov.onboard", option("id", 1), "fly", str(plan),
            option("speedup", SPEEDUP), option("timeout", 90.0), *args]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_with_booting_sim(plan: Path, *sim_flags: str) -> tuple[subprocess.CompletedProcess[str],
                                                                str]:
    """Start ``uav-sim --boot-s=BOOT_S`` and ``fly --mavlink`` to it at the same moment; the
    agent's run and the simulator's stderr."""
    from uavcov.onboard.flight import mission_from_plan

    mission = mission_from_plan(json.loads(plan.read_text()), 1, str(plan))
    url = f"udp:127.0.0.1:{free_udp_port()}"
    sim = subprocess.Popen(
        [sys.executable, "-m", "uavcov.onboard.sim", option("listen", url),
         option("speedup", SPEEDUP), option("boot-s", BOOT_S),
         option("home", f"{mission.home_lat_deg!r},{mission.home_lon_deg!r},0"), *sim_flags],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        agent = subprocess.run(fly_cmd(plan, option("mavlink", url)), cwd=plan.parent,
                               capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                               check=False)
    finally:
        sim.terminate()
        _, sim_err = sim.communicate(timeout=10)
    return agent, sim_err


@pytest.mark.parametrize(("autopilot", "boot_state", "agent_saw", "sim_said"), [
    # the heartbeat shows the boot: the upload waits for it (PX4 booting, as it does)
    ("px4", "BOOT", "vehicle booting: the mission upload waits", ""),
    # it does not (ArduCopter once landed-complete): "Only 0 items" is retried
    ("ardupilot", "STANDBY", "mission storage not ready (Only 0 items are supported)",
     "Only 0 items are supported"),
])
def test_started_with_a_booting_vehicle_the_agent_waits_and_flies_the_whole_tour(
        plan: Path, autopilot: str, boot_state: str, agent_saw: str, sim_said: str) -> None:
    r, sim_err = fly_with_booting_sim(plan, option("boot-state", boot_state),
                                      option("autopilot", autopilot))
    assert r.returncode == 0, explain(r, sim_err)
    assert agent_saw in r.stderr, explain(r, sim_err)  # it did meet the vehicle booting
    assert sim_said in sim_err
    assert [int(pid) for _, _, pid in VISITED.findall(r.stdout)] == tour(plan)
    lines = r.stdout.splitlines()
    assert any("uploaded fence" in ln for ln in lines), r.stdout
    assert lines[-1] == f"uav 1: done: {len(tour(plan))}/{len(tour(plan))} PoIs visited, " \
                        "landed and disarmed"


def failure(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 1, explain(r)
    assert "Traceback" not in r.stderr, explain(r)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("uav-agent: flight failed: ")]
    assert len(lines) == 1, explain(r)
    assert "armed," not in r.stdout  # never took off
    return lines[0].removeprefix("uav-agent: flight failed: ")


@pytest.mark.parametrize(("sim_args", "message"), [
    (["--boot-s=1000000"], "mission upload: vehicle not ready after 3 s: waiting for the "
                           "vehicle to boot (HEARTBEAT MAV_STATE_BOOT)"),
    (["--boot-s=1000000", "--boot-state=STANDBY"],
     "mission upload: vehicle not ready after 3 s: waiting for mission storage (the vehicle "
     "said 'Only 0 items are supported')"),
    (["--ready-after-s=1000000"],
     "wait ready: vehicle not ready after 3 s: waiting for GPS 3D fix (fix_type 1), EKF "
     "(flags 0x0081), prearm checks (SYS_STATUS prearm bit not healthy)"),
    # PX4 sends no EKF_STATUS_REPORT: its prearm bit (in SYS_STATUS health) covers it
    (["--ready-after-s=1000000", "--autopilot=px4"],
     "wait ready: vehicle not ready after 3 s: waiting for GPS 3D fix (fix_type 1), prearm "
     "checks (SYS_STATUS prearm bit not healthy)"),
])
def test_a_vehicle_that_never_gets_ready_fails_naming_what_the_agent_waited_for(
        plan: Path, sim_args: list[str], message: str) -> None:
    r = subprocess.run(fly_cmd(plan, option("ready-timeout", 3.0),
                               *(option("sim-arg", a) for a in sim_args)),
                       cwd=plan.parent, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                       check=False)
    assert failure(r) == message


def test_a_mission_larger_than_the_vehicle_holds_fails_at_once_giving_both_numbers(
        plan: Path) -> None:
    r = subprocess.run(fly_cmd(plan, option("sim-arg", "--max-mission-items=5")),
                       cwd=plan.parent, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                       check=False)
    assert failure(r) == (f"mission upload: MAV_MISSION_NO_SPACE: the mission has "
                          f"{mission_items(plan)} items, the vehicle holds 5")
    assert "tried again" not in r.stderr  # not taken for a vehicle still booting


def test_a_ready_timeout_that_is_not_positive_is_bad_input(plan: Path) -> None:
    r = subprocess.run(fly_cmd(plan, option("ready-timeout", 0.0)), cwd=plan.parent,
                       capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    assert r.returncode == 2, explain(r)
    assert r.stderr.startswith("uav-agent: error: ")
    assert "--ready-timeout" in r.stderr
