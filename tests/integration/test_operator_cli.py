"""``ground-station pause / resume / rtl / battery-swapped`` against a running ground
station (``--http``) flying two real agents over loopback Zenoh: every UAV acknowledges,
pausing holds them in BRAKE, resuming flies on, a battery swap for a UAV in the air is
refused with the reason, RTL sends one home and the other covers its PoIs; bad requests
exit 2 naming the problem."""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any

from browser_support import wait_until
from fleet_support import Proc, agent, ground, report

from uavcov.ground.local_fleet import free_loopback_port


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uavcov.ground", *args], capture_output=True,
                          text=True, timeout=60, check=False)


def _view(url: str) -> dict[str, Any]:
    """The dashboard's current state: the first frame of its event stream."""
    with urllib.request.urlopen(url + "api/stream", timeout=10) as stream:
        line = stream.readline().decode()
    doc: dict[str, Any] = json.loads(line.removeprefix("data: "))["view"]
    return doc


def test_pause_resume_and_rtl_from_the_command_line(procs: list[Proc], tmp_path: Path,
                                                    mission: Path) -> None:
    port, http = free_loopback_port(), free_loopback_port()
    url = f"http://127.0.0.1:{http}/"
    gs = ground(procs, tmp_path, mission, port, "--http", f"127.0.0.1:{http}")
    gs.wait_for(lambda line: line.startswith("dashboard: "), 60)
    agents = [agent(procs, tmp_path, uav, port, speedup="25") for uav in (1, 2)]
    gs.wait_for(lambda line: "UAV 2: ready -> flying" in line, 90)
    wait_until("both UAVs on their missions (AUTO)", lambda: all(
        u["mode"] == "AUTO" for u in _view(url)["uavs"]), 60, lambda: "\n".join(gs.lines[-20:]))

    paused = _cli("pause", "--url", url)
    assert paused.returncode == 0, paused.stdout + paused.stderr
    assert sorted(paused.stdout.splitlines())[0].startswith("UAV 1: accepted")
    assert "UAV 2: accepted" in paused.stdout
    wait_until("both UAVs paused in BRAKE", lambda: all(
        u["state"] == "paused" and u["mode"] == "BRAKE" and u["speed_mps"] < 0.5
        for u in _view(url)["uavs"]), 30, lambda: "\n".join(gs.lines[-20:]))
    assert _view(url)["paused"]

    resumed = _cli("resume", "--url", url)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    wait_until("both UAVs flying in AUTO again", lambda: all(
        u["state"] in ("flying", "returning") and u["mode"] == "AUTO"
        for u in _view(url)["uavs"]), 30, lambda: "\n".join(gs.lines[-20:]))

    # a battery swap for a UAV that is not waiting for one: refused with the reason
    swapped = _cli("battery-swapped", "--uav", "2", "--url", url)
    assert swapped.returncode == 1, swapped.stdout + swapped.stderr
    assert swapped.stdout.startswith("UAV 2: REFUSED: not waiting for a battery swap"), \
        swapped.stdout
    assert _cli("battery-swapped", "--url", url).returncode == 2  # which UAV?

    # bad requests: exit 2, the problem named, nothing sent
    assert _cli("rtl", "--url", url).returncode == 2  # neither --uav nor --all
    wrong = _cli("rtl", "--uav", "9", "--url", url)
    assert wrong.returncode == 2
    assert "uavs" in wrong.stderr
    assert "9" in wrong.stderr
    nobody = _cli("rtl", "--uav", "1", "--url", f"http://127.0.0.1:{free_loopback_port()}/")
    assert nobody.returncode == 2
    assert "no ground station answers" in nobody.stderr

    rtl = _cli("rtl", "--uav", "1", "--url", url)
    assert rtl.returncode == 0, rtl.stdout + rtl.stderr
    assert rtl.stdout.startswith("UAV 1: accepted")
    assert gs.finish(150) == 0, "\n".join(gs.lines)
    doc = report(tmp_path)
    assert doc["complete"]
    by_uav = {u["uav"]: u for u in doc["uavs"]}
    assert by_uav[1]["state"] == "recalled"
    assert by_uav[2]["state"] == "done"
    for a in agents:
        assert a.finish(30) == 0, "\n".join(a.lines)
